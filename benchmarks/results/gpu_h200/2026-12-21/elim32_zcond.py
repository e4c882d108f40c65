import sys; sys.path.insert(0, "tests")
import numpy as np, scipy.linalg as sl
from _qp_fixtures import wbc_batch
qp = wbc_batch(0, 256, "full")
A = np.asarray(qp.A, np.float64); P = np.asarray(qp.P, np.float64)
for i in [10, 51, 65, 139, 164, 0, 1, 2, 3, 4]:
    Ai = A[i] / np.linalg.norm(A[i], axis=1, keepdims=True)
    p, l, u = sl.lu(Ai.T)   # Aᵀ = p l u
    m = Ai.shape[0]; L1, L2 = l[:m], l[m:]
    X = np.linalg.solve(L1.T, L2.T)
    Zt = np.vstack([-X, np.eye(110 - m)])
    Z = p @ Zt
    Pz = Z.T @ P[i] @ Z
    ev = np.linalg.eigvalsh(Pz)
    print(i, "cond Z", f"{np.linalg.cond(Z):.1e}", "max|X|", f"{np.abs(X).max():.1e}", "ZtPZ eig", f"{ev[0]:.1e} {ev[-1]:.1e}")
