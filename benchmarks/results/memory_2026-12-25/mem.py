# XLA's buffers for one solve_qp, against the sizes: square problems, then tall ones (many rows, few variables).
import numpy as np, jax
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wb
rng = np.random.default_rng(0)
SHAPES = [(200, 50, 100), (400, 100, 200), (400, 0, 0), (400, 0, 400), (800, 200, 400),
          (20, 0, 2000), (50, 40, 2000), (400, 400, 0), (100, 0, 800), (30, 1000, 0)]
for n, me, mi in SHAPES:
    M = rng.standard_normal((n, n))
    kw = dict(P=M @ M.T, q=rng.standard_normal(n), lb=-np.ones(n), ub=np.ones(n))
    if me: kw.update(A=rng.standard_normal((me, n)), b=np.zeros(me))
    if mi: kw.update(C=rng.standard_normal((mi, n)), l=-np.ones(mi), u=np.ones(mi))
    qp = wb.QP(**kw)
    for solver in (wb.InteriorPoint(), wb.ADMM()):
        ma = jax.jit(lambda q: wb.solve_qp(q, solver=solver)).lower(qp).compile().memory_analysis()
        N = n + me + mi
        t = ma.temp_size_in_bytes
        print(n, me, mi, type(solver).__name__, f"temp {t/1e6:.1f} MB",
              f"/(8 N^2) {t/(8*N*N):.3f}, /(8 n^2) {t/(8*n*n):.1f}, /(8 n N) {t/(8*n*N):.1f}", flush=True)
