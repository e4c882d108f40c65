"""Random QP fuzz vs Clarabel: statuses and objectives, float64, default InteriorPoint and ADMM."""
import sys, numpy as np, jax, jax.numpy as jnp, scipy.sparse as sp, clarabel
jax.config.update("jax_enable_x64", True)
# `fuzz.py SEED N [float32]`: float64 by default (objective to 1e-5 relative), float32 to 1e-3
DT = np.float32 if len(sys.argv) > 3 and sys.argv[3] == "float32" else np.float64
OBJ_RTOL = 1e-3 if DT == np.float32 else 1e-5
from wbqp_jax import QP, solve_qp, Status
from wbqp_jax.qp import ADMM, InteriorPoint

def clar(P, q, A, b, C, l, u, lb, ub):
    n = q.size
    rows, cones_eq, rhs = [], [], []
    Aeq = A; beq = b
    G = [Aeq]; h = [beq]; cones = []
    if A.shape[0]: cones.append(clarabel.ZeroConeT(A.shape[0]))
    ineqG, ineqh = [], []
    for M, lo, hi in ((C, l, u), (np.eye(n), lb, ub)):
        f = np.isfinite(hi); ineqG.append(M[f]); ineqh.append(hi[f])
        f = np.isfinite(lo); ineqG.append(-M[f]); ineqh.append(-lo[f])
    Gi = np.vstack(ineqG); hi_ = np.concatenate(ineqh)
    if Gi.shape[0]: cones.append(clarabel.NonnegativeConeT(Gi.shape[0]))
    Gall = np.vstack([Aeq, Gi]); hall = np.concatenate([beq, hi_])
    s = clarabel.DefaultSettings(); s.verbose = False; s.tol_gap_abs = 1e-10; s.tol_gap_rel=1e-10; s.tol_feas=1e-10
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(Gall), hall, cones, s).solve()
    return str(sol.status), np.array(sol.x), sol.obj_val

def gen(rng, kind):
    n = int(rng.integers(1, 12)); me = int(rng.integers(0, min(n, 4) + 1)); mi = int(rng.integers(0, 8))
    r = int(rng.integers(0, n + 1)) if kind in ("lowrank", "lp") else n
    M = rng.normal(size=(n, r)); P = M @ M.T if r else np.zeros((n, n))
    if kind == "lp": P = np.zeros((n, n))
    if kind == "scaled": P = P * 10.0 ** rng.uniform(-4, 4)
    q = rng.normal(size=n) * (10.0 ** rng.uniform(-3, 3) if kind == "scaled" else 1)
    A = rng.normal(size=(me, n)); x0 = rng.normal(size=n)
    if kind == "dependent" and me >= 2: A[-1] = A[0] + A[1]
    b = A @ x0
    C = rng.normal(size=(mi, n)); cx = C @ x0
    l = cx - rng.uniform(0, 2, mi); u = cx + rng.uniform(0, 2, mi)
    drop = rng.random(mi); l[drop < 0.3] = -np.inf; u[(drop > 0.3) & (drop < 0.6)] = np.inf
    lb = x0 - rng.uniform(0, 3, n); ub = x0 + rng.uniform(0, 3, n)
    drop = rng.random(n); lb[drop < 0.4] = -np.inf; ub[drop > 0.6] = np.inf
    if kind == "equalband" and mi: u[0] = l[0] = cx[0]
    if kind == "fixedvar": lb[0] = ub[0] = x0[0]
    if kind == "infeasible" and mi: l[0], u[0] = cx[0] + 1e3, np.inf; C[0] = 0; C[0, 0] = 1e-9  # near-zero row
    return P, q, A, b, C, l, u, lb, ub

kinds = ["full", "lowrank", "lp", "scaled", "dependent", "equalband", "fixedvar", "infeasible"]
rng = np.random.default_rng(int(sys.argv[1]) if len(sys.argv) > 1 else 0)
solvers = {"ip": jax.jit(lambda p: solve_qp(p)), "admm": jax.jit(lambda p: solve_qp(p, ADMM()))}
bad = 0
N = int(sys.argv[2]) if len(sys.argv) > 2 else 100
for t in range(N):
    kind = kinds[t % len(kinds)]
    data = gen(rng, kind)
    cs, cx, cobj = clar(*data)
    P, q, A, b, C, l, u, lb, ub = data
    def cast(v, keep=True):
        return v.astype(DT) if keep else None
    qp = QP(P=cast(P), q=cast(q), A=cast(A, A.shape[0]), b=cast(b, A.shape[0]),
            C=cast(C, C.shape[0]), l=cast(l, C.shape[0]), u=cast(u, C.shape[0]), lb=cast(lb), ub=cast(ub))
    for name, f in solvers.items():
        try:
            s = f(qp)
        except Exception as e:
            print(t, kind, name, "EXC", type(e).__name__, str(e)[:200]); bad += 1; continue
        st = Status(int(s.status)).name
        x = np.asarray(s.x); obj = 0.5 * x @ P @ x + q @ x
        ok = True
        if cs == "Solved":
            ok = st == "SOLVED" and abs(obj - cobj) <= OBJ_RTOL * (1 + abs(cobj))
            if name == "admm" and st == "MAX_ITER": ok = True  # ADMM may not reach
        elif cs == "PrimalInfeasible": ok = st == "PRIMAL_INFEASIBLE" or (name == "admm" and st == "MAX_ITER")
        elif cs == "DualInfeasible": ok = st == "DUAL_INFEASIBLE" or (name == "admm" and st == "MAX_ITER")
        else: ok = True
        if not ok:
            bad += 1
            print(t, kind, name, "clarabel", cs, f"{cobj:.6g}", "ours", st, int(s.iterations), f"{obj:.6g}", "n,me,mi", q.size, A.shape[0], C.shape[0], flush=True)
print("bad", bad, "of", N * 2)
