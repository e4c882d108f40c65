import numpy as np, jax
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wq
for s in (1e4, 1e6, 1e7, 1e8, 1e10):
    qp = wq.QP(P=np.eye(3)*s, q=np.ones(3)*s, lb=-np.ones(3), ub=np.ones(3))
    r = wq.solve_qp(qp)
    qp2 = wq.QP(P=np.diag([1., 2, 3])*s, q=np.array([1., -5, 0.5])*s, A=np.ones((1,3))*s, b=np.ones(1)*s*0.3, lb=-np.ones(3), ub=np.ones(3))
    r2 = wq.solve_qp(qp2)
    print(f"{s:.0e}", wq.Status(int(r.status)).name, int(r.iterations), f"{float(r.dual_residual):.1e} {float(r.gap):.1e}", "|", wq.Status(int(r2.status)).name, int(r2.iterations), f"{float(r2.primal_residual):.1e} {float(r2.dual_residual):.1e} {float(r2.gap):.1e}")
