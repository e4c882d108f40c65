import sys, dataclasses
sys.path.insert(0, "tests")
import jax; jax.config.update("jax_enable_x64", True)
from wbqp_jax.compile_cache import enable_compilation_cache; enable_compilation_cache(0.5)
import jax.numpy as jnp, numpy as np
import wbqp_jax.qp.interior_point as ipm
from test_hierarchy import Cascade, _to_f32, DOUBLE, LEFT_ONLY
from wbqp_jax.hierarchy import solve_hierarchy, Regularization as R
orig = ipm._params
c = Cascade()
rng = np.random.default_rng(int(sys.argv[1]))
n = 32
qpos = np.tile(np.asarray(c.qpos0), (n, 1)); qpos[:, 7:] += 0.03 * rng.standard_normal((n, qpos.shape[1] - 7))
qvel = 0.1 * rng.standard_normal((n, qpos.shape[1] - 1))
actives = np.asarray([DOUBLE, LEFT_ONLY, (0.0, 1.0), DOUBLE, (0.0, 0.0), DOUBLE, LEFT_ONLY, DOUBLE] * 4)
offsets = {k: 0.3 * rng.standard_normal((n,) + v.shape) for k, v in c.offsets.items()}
P = jax.jit(jax.vmap(c.inputs))(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actives), jax.tree_util.tree_map(jnp.asarray, offsets))
t64 = np.asarray(jax.jit(jax.vmap(c.solve))(*P).tau)
P32 = _to_f32(P)
for boost in (1e-5, 1e-6, 3e-7):
    ipm._params = lambda cfg, dtype, b=boost: dataclasses.replace(orig(cfg, dtype), boost=b if np.dtype(dtype) == np.float32 else 0.0)
    for name, st in [("defaults", c.stack), ("reg 1e-5/1e-4", dataclasses.replace(c.stack, reg=R(1e-5, 1e-5, 1e-5), reg_final=R(1e-4, 1e-4, 1e-4)))]:
        s = jax.jit(jax.vmap(lambda t, tt, w: solve_hierarchy(st, t, tt, w)))(*P32)
        err = np.max(np.abs(np.asarray(s.tau, np.float64) - t64), axis=1) / (1 + np.max(np.abs(t64), axis=1))
        st_ = np.asarray(s.status); it = np.asarray(s.iterations)
        print(f"boost {boost:.0e} {name:14s} not SOLVED {int((st_!=0).sum()):3d}/{st_.size} statuses {np.unique(st_).tolist()} fallback {int(np.asarray(s.fallback).sum())} nan {int((~np.isfinite(np.asarray(s.tau))).sum())} iters mean {it.mean(0).round(1).tolist()} max {it.max(0).tolist()} err med {np.median(err):.3g} max {err.max():.3g}", flush=True)
