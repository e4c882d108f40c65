import numpy as np, jax
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wb
rng = np.random.default_rng(0)
for n, me, mi in [(200, 50, 100), (400, 100, 200), (400, 0, 0), (400, 0, 400), (800, 200, 400)]:
    M = rng.standard_normal((n, n)); P = M @ M.T
    kw = dict(P=P, q=rng.standard_normal(n), lb=-np.ones(n), ub=np.ones(n))
    if me: kw.update(A=rng.standard_normal((me, n)), b=np.zeros(me))
    if mi: kw.update(C=rng.standard_normal((mi, n)), l=-np.ones(mi), u=np.ones(mi))
    qp = wb.QP(**kw)
    for solver in (wb.InteriorPoint(), wb.ADMM()):
        c = jax.jit(lambda q: wb.solve_qp(q, solver=solver)).lower(qp).compile()
        ma = c.memory_analysis()
        tot = ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes
        N = n + me + mi
        print(n, me, mi, type(solver).__name__, f"temp {ma.temp_size_in_bytes/1e6:.1f} MB args {ma.argument_size_in_bytes/1e6:.1f}", f"ratio temp/(8 N^2) {ma.temp_size_in_bytes/(8*N*N):.2f}, /(8 n^2) {ma.temp_size_in_bytes/(8*n*n):.2f}", flush=True)
