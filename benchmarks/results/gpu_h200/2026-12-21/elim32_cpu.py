import sys, time; sys.path.insert(0, "tests")
import numpy as np, jax, jax.numpy as jnp
from _qp_fixtures import wbc_batch
from wbqp_jax.qp import InteriorPoint, solve_qp
form = sys.argv[1]; B = int(sys.argv[2])
qp = wbc_batch(0, B, form)
qp32 = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32) if hasattr(a, "dtype") and np.issubdtype(a.dtype, np.floating) else a, qp)
f = jax.jit(jax.vmap(lambda q: solve_qp(q, solver=InteriorPoint(eliminate_equalities=True))))
t = time.time(); s = f(qp32); jax.block_until_ready(s.x); print("time", time.time() - t)
st = np.asarray(s.status); it = np.asarray(s.iterations)
print("statuses", np.unique(st, return_counts=True), "iters max", it.max(), "median", np.median(it))
bad = np.nonzero(st != 0)[0]; print("bad lanes", bad[:20])
for i in bad[:3]:
    print(i, "res", float(s.primal_residual[i]), float(s.dual_residual[i]), float(s.gap[i]) if hasattr(s, "gap") else None)
A = np.asarray(qp.A, np.float64)
for i in bad:
    Ai = A[i] / np.linalg.norm(A[i], axis=1, keepdims=True)
    sv = np.linalg.svd(Ai, compute_uv=False)
    print(i, "status", st[i], "A", Ai.shape, "smin/smax", sv[-1] / sv[0])
good = [i for i in range(8) if st[i] == 0]
for i in good[:3]:
    Ai = A[i] / np.linalg.norm(A[i], axis=1, keepdims=True); sv = np.linalg.svd(Ai, compute_uv=False); print("good", i, sv[-1] / sv[0])
jax.config.update("jax_enable_x64", True)
s64 = jax.jit(jax.vmap(lambda q: solve_qp(q, solver=InteriorPoint(eliminate_equalities=True))))(jax.tree.map(lambda a: jnp.asarray(a[bad]) if hasattr(a, "shape") and a.ndim and a.shape[0] == B else a, qp))
print("f64 statuses on bad lanes", np.asarray(s64.status), np.asarray(s64.iterations))
