import sys, dataclasses
sys.path.insert(0, "tests")
import jax; jax.config.update("jax_enable_x64", True)
from wbqp_jax.compile_cache import enable_compilation_cache; enable_compilation_cache(0.5)
import jax.numpy as jnp, numpy as np
from test_hierarchy import Cascade, _to_f32, DOUBLE, LEFT_ONLY
from wbqp_jax.hierarchy import Stack, solve_hierarchy, Regularization as R
from wbqp_jax.qp.solvers import InteriorPoint
c = Cascade()
rng = np.random.default_rng(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
n = 16
qpos = np.tile(np.asarray(c.qpos0), (n, 1)); qpos[:, 7:] += 0.03 * rng.standard_normal((n, qpos.shape[1] - 7))
qvel = 0.1 * rng.standard_normal((n, qpos.shape[1] - 1))
actives = np.asarray([DOUBLE, LEFT_ONLY, (0.0, 1.0), DOUBLE] * 4)
offsets = {k: 0.3 * rng.standard_normal((n,) + v.shape) for k, v in c.offsets.items()}
P = jax.jit(jax.vmap(c.inputs))(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actives), jax.tree_util.tree_map(jnp.asarray, offsets))
s64 = jax.jit(jax.vmap(c.solve))(*P)
t64 = np.asarray(s64.tau)
def run(name, st):
    s = jax.jit(jax.vmap(lambda t, tt, w: solve_hierarchy(st, t, tt, w)))(*_to_f32(P))
    err = np.max(np.abs(np.asarray(s.tau, np.float64) - t64), axis=1) / (1 + np.max(np.abs(t64), axis=1))
    st_ = np.asarray(s.status); it = np.asarray(s.iterations)
    print(f"{name:40s} status!=0 {int((st_!=0).sum()):3d}/{st_.size} fallback {int(np.asarray(s.fallback).sum())} iters mean {it.mean(0).round(1).tolist()} max {it.max(0).tolist()} rel tau err vs f64 median {np.median(err):.3g} max {err.max():.3g}", flush=True)
base = c.stack
run("defaults (1e-3/1e-2)", base)
for reg, regf in [(1e-5, 1e-4), (1e-4, 1e-3)]:
    run(f"reg {reg}/{regf}", dataclasses.replace(base, reg=R(reg, reg, reg), reg_final=R(regf, regf, regf)))
    run(f"reg {reg}/{regf} max_iter 200", dataclasses.replace(base, reg=R(reg, reg, reg), reg_final=R(regf, regf, regf), solver=InteriorPoint(max_iter=200)))
