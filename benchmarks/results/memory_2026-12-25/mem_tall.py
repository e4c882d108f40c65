import numpy as np, jax
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wb
rng = np.random.default_rng(0)
for n, me, mi in [(20, 0, 2000), (50, 40, 2000), (400, 400, 0), (100, 0, 800), (30, 1000, 0)]:
    kw = dict(P=np.eye(n), q=rng.standard_normal(n))
    if me: kw.update(A=rng.standard_normal((me, n)), b=np.zeros(me))
    if mi: kw.update(C=rng.standard_normal((mi, n)), l=-np.ones(mi), u=np.ones(mi))
    qp = wb.QP(**kw)
    for solver in (wb.InteriorPoint(), wb.ADMM()):
        c = jax.jit(lambda q: wb.solve_qp(q, solver=solver)).lower(qp).compile()
        ma = c.memory_analysis()
        N = n + me + mi
        print(n, me, mi, type(solver).__name__, f"temp {ma.temp_size_in_bytes/1e6:.1f} MB", f"/(8 N^2) {ma.temp_size_in_bytes/(8*N*N):.3f}, /(8 n^2) {ma.temp_size_in_bytes/(8*n*n):.1f} /(8 n N) {ma.temp_size_in_bytes/(8*n*N):.1f}", flush=True)
