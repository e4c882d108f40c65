"""Two thin bands on rows that differ by η (3 variables): where the interior point stalls (MAX_ITER) at the default δ floor."""
import sys, numpy as np, jax
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import wbqp_jax as wb
from _qp_fixtures import clarabel_solve
eps = 1e-5
for eta, c2 in ((1e-3, 10.0), (1e-3, 5.0), (1e-3, 20.0), (1e-3, 1.0), (1e-2, 10.0), (1e-4, 10.0)):
    qp = wb.QP(P=np.eye(3), q=-np.array([0.0, c2, 1.0]), A=np.array([[0.0, 0.0, 1.0]]), b=np.array([0.5]),
               C=np.array([[1.0, 0.0, 0.0], [1.0, eta, 0.0]]), l=np.full(2, -eps), u=np.full(2, eps))
    for tol in (1e-6, 1e-8):
        s = wb.solve_qp(qp, solver=wb.InteriorPoint(tol=tol, max_iter=200))
        print(eta, c2, tol, wb.Status(int(s.status)).name, int(s.iterations), "rp %.1e rd %.1e gap %.1e" % (float(s.primal_residual), float(s.dual_residual), float(s.gap)), np.asarray(s.x), np.asarray(s.z))
    print("  clarabel", clarabel_solve(qp)[0])
