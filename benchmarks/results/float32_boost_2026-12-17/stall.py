import sys, dataclasses
sys.path.insert(0, "tests")
import jax; jax.config.update("jax_enable_x64", True)
from wbqp_jax.compile_cache import enable_compilation_cache; enable_compilation_cache(0.5)
import jax.numpy as jnp, numpy as np
from test_hierarchy import Cascade, _to_f32, DOUBLE, LEFT_ONLY
from wbqp_jax.hierarchy import solve_hierarchy, level_problem, Regularization as R
from wbqp_jax import solve_qp, InteriorPoint
c = Cascade()
rng = np.random.default_rng(3)
n = 16
qpos = np.tile(np.asarray(c.qpos0), (n, 1)); qpos[:, 7:] += 0.03 * rng.standard_normal((n, qpos.shape[1] - 7))
qvel = 0.1 * rng.standard_normal((n, qpos.shape[1] - 1))
actives = np.asarray([DOUBLE, LEFT_ONLY, (0.0, 1.0), DOUBLE] * 4)
offsets = {k: 0.3 * rng.standard_normal((n,) + v.shape) for k, v in c.offsets.items()}
P = jax.jit(jax.vmap(c.inputs))(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actives), jax.tree_util.tree_map(jnp.asarray, offsets))
st = dataclasses.replace(c.stack, reg=R(1e-5, 1e-5, 1e-5), reg_final=R(1e-4, 1e-4, 1e-4))
P32 = _to_f32(P)
s = jax.jit(jax.vmap(lambda t, tt, w: solve_hierarchy(st, t, tt, w)))(*P32)
status = np.asarray(s.status)
bad = np.argwhere(status == 1)
print("stalled (lane, level):", bad.tolist())
print("pinned fields", type(s.pinned), len(s.pinned))
st32 = st.resolve(np.float32)
print("solver", st32.solver, "pin_tol", st32.pin_tol)
lane, k = bad[0]
take = lambda tree: jax.tree_util.tree_map(lambda a: a[lane], tree)
terms, tt, w = take(P32)
pinned = [jnp.asarray(s.pinned[i])[lane] for i in range(k)]
qp = level_problem(st, terms, tt, int(k), pinned, w)
print("qp n", qp.P.shape, "A", qp.A.shape, "C", qp.C.shape)
for its in (20, 50, 100, 200):
    sol = jax.jit(lambda q: solve_qp(q, solver=dataclasses.replace(st32.solver, max_iter=its)))(qp)
    print(its, "status", int(sol.status), "it", int(sol.iterations), "prim %.2e dual %.2e gap %.2e" % (float(sol.primal_residual), float(sol.dual_residual), float(sol.gap)))
qp64 = jax.tree_util.tree_map(lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a, qp)
sol = jax.jit(lambda q: solve_qp(q))(qp64)
print("f64", "status", int(sol.status), "it", int(sol.iterations), "prim %.2e dual %.2e gap %.2e" % (float(sol.primal_residual), float(sol.dual_residual), float(sol.gap)))
import pickle; pickle.dump(jax.tree_util.tree_map(np.asarray, qp), open("/tmp/diag/stalled_qp.pkl", "wb"))
