"""The problem classes of the OSQP benchmarks (Stellato et al. 2020, §7), dense and small, against Clarabel.

Random QP, equality QP, portfolio, control (linear MPC), Huber fitting, SVM and Lasso, generated as in
the OSQP benchmark suite (sparse random data of density 0.15–0.5), 6 problems per class, solved by our
solver in float64 and float32 and compared with Clarabel at 1e-10 (status; relative objective error).
Structure the WBC levels do not have: P singular on many variables (portfolio, Huber, Lasso, MPC with
zero state weights), many equality rows tying free variables together (MPC dynamics, Huber and Lasso
residual rows), many more rows than variables (random QP: m = 10 n).

    python benchmarks/qp_classes.py --solver ipm --out benchmarks/results/qp_classes/ipm
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def sprandn(rng, m, n, dens):
    return rng.normal(size=(m, n)) * (rng.uniform(size=(m, n)) < dens)


def random_qp(rng, n=40):
    M, C = sprandn(rng, n, n, 0.15), sprandn(rng, 10 * n, n, 0.15)
    return dict(P=M @ M.T + 1e-2 * np.eye(n), q=rng.normal(size=n), C=C,
                l=-rng.uniform(size=10 * n), u=rng.uniform(size=10 * n))


def eq_qp(rng, n=40):
    M, A = sprandn(rng, n, n, 0.15), sprandn(rng, n // 2, n, 0.15)
    return dict(P=M @ M.T + 1e-2 * np.eye(n), q=rng.normal(size=n), A=A, b=A @ rng.normal(size=n))


def portfolio(rng, k=5):
    """min xᵀDx + yᵀy − μᵀx  s.t. y = Fᵀx, 1ᵀx = 1, x ≥ 0 (n = 10 k assets, k factors)."""
    n = 10 * k
    F, D, mu = sprandn(rng, n, k, 0.5), rng.uniform(size=n) * np.sqrt(k), rng.normal(size=n)
    P = np.diag(np.concatenate([2 * D, 2 * np.ones(k)]))
    A = np.zeros((k + 1, n + k))
    A[:k, :n], A[:k, n:], A[k, :n] = F.T, -np.eye(k), 1.0
    return dict(P=P, q=np.concatenate([-mu, np.zeros(k)]), A=A, b=np.concatenate([np.zeros(k), [1.0]]),
                lb=np.concatenate([np.zeros(n), np.full(k, -np.inf)]), ub=np.full(n + k, np.inf))


def control(rng):
    from _qp_fixtures import mpc

    qp = mpc(rng)  # the tests' generator (OSQP's Control class, zero weights on ~30 % of the states)
    return {k: np.asarray(getattr(qp, k)) for k in ("P", "q", "A", "b", "lb", "ub")}


def huber(rng, n=10):
    """min ½uᵀu + 2·1ᵀ(r + s)  s.t. A x − u − r + s = b, r, s ≥ 0 (m = 10 n data points, 5 % outliers)."""
    m = 10 * n
    Ad = sprandn(rng, m, n, 0.5)
    b = Ad @ (rng.normal(size=n) / n) + np.where(rng.uniform(size=m) < 0.95, 0.1 * rng.normal(size=m),
                                                 10 * rng.uniform(size=m))
    N = n + 3 * m
    P = np.zeros((N, N))
    P[n:n + m, n:n + m] = np.eye(m)
    return dict(P=P, q=np.concatenate([np.zeros(n + m), 2 * np.ones(2 * m)]),
                A=np.hstack([Ad, -np.eye(m), -np.eye(m), np.eye(m)]), b=b,
                lb=np.concatenate([np.full(n + m, -np.inf), np.zeros(2 * m)]), ub=np.full(N, np.inf))


def svm(rng, n=10):
    """min xᵀx + 1ᵀt  s.t. t ≥ diag(b) A x + 1, t ≥ 0 (m = 10 n points of two classes)."""
    m, h = 10 * n, 5 * n
    Ad = np.vstack([rng.normal(1 / n, 1 / n, (h, n)) * (rng.uniform(size=(h, n)) < 0.5),
                    rng.normal(-1 / n, 1 / n, (m - h, n)) * (rng.uniform(size=(m - h, n)) < 0.5)])
    bv = np.concatenate([np.ones(h), -np.ones(m - h)])
    P = np.zeros((n + m, n + m))
    P[:n, :n] = 2 * np.eye(n)
    return dict(P=P, q=np.concatenate([np.zeros(n), np.ones(m)]), C=np.hstack([bv[:, None] * Ad, -np.eye(m)]),
                l=np.full(m, -np.inf), u=-np.ones(m),
                lb=np.concatenate([np.full(n, -np.inf), np.zeros(m)]), ub=np.full(n + m, np.inf))


def lasso(rng, n=10):
    """min yᵀy + λ1ᵀt  s.t. y = A x − b, −t ≤ x ≤ t (m = 10 n, λ = ‖Aᵀb‖∞ / 5)."""
    m = 10 * n
    Ad = sprandn(rng, m, n, 0.5)
    xt = np.where(rng.uniform(size=n) < 0.5, 0, rng.normal(size=n) / np.sqrt(n))
    b = Ad @ xt + rng.normal(size=m)
    lam = 0.2 * np.linalg.norm(Ad.T @ b, np.inf)
    N = 2 * n + m
    P = np.zeros((N, N))
    P[n:n + m, n:n + m] = 2 * np.eye(m)
    I, Z = np.eye(n), np.zeros((n, m))
    return dict(P=P, q=np.concatenate([np.zeros(n + m), lam * np.ones(n)]),
                A=np.hstack([Ad, -np.eye(m), np.zeros((m, n))]), b=b,
                C=np.vstack([np.hstack([I, Z, -I]), np.hstack([I, Z, I])]),
                l=np.concatenate([np.full(n, -np.inf), np.zeros(n)]), u=np.concatenate([np.zeros(n), np.full(n, np.inf)]))


CLASSES = dict(random_qp=random_qp, eq_qp=eq_qp, portfolio=portfolio, control=control, huber=huber, svm=svm,
               lasso=lasso)
CLARABEL = {"Solved": "SOLVED", "AlmostSolved": "SOLVED", "PrimalInfeasible": "PRIMAL_INFEASIBLE",
            "DualInfeasible": "DUAL_INFEASIBLE"}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--solver", choices=["ipm", "admm"], default="ipm")
    ap.add_argument("--classes", nargs="+", default=list(CLASSES), choices=list(CLASSES))
    ap.add_argument("--dtype", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    ap.add_argument("--problems", type=int, default=6)
    ap.add_argument("--out", default=None, help="output prefix: PREFIX.json and PREFIX.md")
    a = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from _qp_fixtures import clarabel_solve, objective

    from wbqp_jax import ADMM, QP, InteriorPoint, Status, solve_qp

    solver = InteriorPoint() if a.solver == "ipm" else ADMM()
    solve = jax.jit(lambda qp: solve_qp(qp, solver))
    lines = [f"# {solver}, {a.problems} problems per class",
             "| class | n | dtype | iterations mean / max | status ≠ Clarabel | max rel. objective error |",
             "|---|---|---|---|---|---|"]
    print("\n".join(lines))
    rows = []
    for name in a.classes:
        rng = np.random.default_rng(1)
        problems = [CLASSES[name](rng) for _ in range(a.problems)]
        refs = [clarabel_solve(QP(**d), tol=1e-10)[1:] for d in problems]
        for dt in a.dtype:
            its, wrong, err = [], 0, 0.0
            for d, (obj_ref, st_ref) in zip(problems, refs):
                sol = solve(QP(**{k: jnp.asarray(v, dt) for k, v in d.items()}))
                st = Status(int(sol.status)).name
                its.append(int(sol.iterations))
                wrong += st != CLARABEL.get(st_ref, st_ref)
                if st == "SOLVED":
                    f = objective(QP(**d), np.asarray(sol.x, np.float64))
                    err = max(err, abs(f - obj_ref) / max(1.0, abs(obj_ref)))
            n = problems[0]["P"].shape[0]
            rows.append(dict(cls=name, n=n, dtype=dt, it_mean=float(np.mean(its)), it_max=max(its),
                             status_mismatch=wrong, rel_obj_err=err))
            line = f"| {name} | {n} | {dt} | {np.mean(its):.1f} / {max(its)} | {wrong} | {err:.1e} |"
            lines.append(line)
            print(line, flush=True)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out + ".json").write_text(json.dumps(dict(solver=str(solver), rows=rows), indent=1))
        Path(a.out + ".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
