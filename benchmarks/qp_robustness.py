"""Robustness sweep of `solve_qp` on random problem families, against Clarabel (not a test: it measures).

Each family is a dense QP of one shape (40 variables, 10 equality rows, 30 two-sided general rows, box
bounds) with one difficulty: singular or zero P, columns scaled over six orders of magnitude, redundant
equality rows, fixed variables, equality rows among the general ones, a linear term 10⁴ times P,
one-sided rows, and primal infeasible or unbounded variants. Per family and dtype it reports the
iterations (mean / max), how many statuses disagree with Clarabel's, and the largest relative objective
error of the SOLVED lanes against Clarabel's (float64, 1e-10).

    python benchmarks/qp_robustness.py --dtype float64 float32 --problems 12
    python benchmarks/qp_robustness.py --cost-ratio inf      # the cost scaled by P alone
    python benchmarks/qp_robustness.py --inf-as 1e20         # infinite bounds written as ±1e20
    python benchmarks/qp_robustness.py --dtype float32 --delta-min 1e-5   # another floor of δ
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

# the tests' reference wrapper and objective (_qp_fixtures)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

N, M_EQ, M_IN = 40, 10, 30
FAMILIES = ("generic", "lowrank", "lp", "scaled", "redundant", "fixed_vars", "eq_rows_in_C", "big_q",
            "one_sided", "infeasible_eq_box", "infeasible_rows", "unbounded")
EXPECTED = {"infeasible_eq_box": "PRIMAL_INFEASIBLE", "infeasible_rows": "PRIMAL_INFEASIBLE",
            "unbounded": "DUAL_INFEASIBLE"}
CLARABEL = {"Solved": "SOLVED", "AlmostSolved": "SOLVED", "PrimalInfeasible": "PRIMAL_INFEASIBLE",
            "DualInfeasible": "DUAL_INFEASIBLE"}


def feasible(rng, rank_P=None, P_zero=False, scale_cols=False):
    """A QP with a feasible point x0 strictly inside every inequality."""
    x0 = rng.normal(size=N)
    Mp = rng.normal(size=(N if rank_P is None else rank_P, N))
    P = np.zeros((N, N)) if P_zero else Mp.T @ Mp / N
    A, C = rng.normal(size=(M_EQ, N)), rng.normal(size=(M_IN, N))
    Cx = C @ x0
    d = dict(P=P, q=rng.normal(size=N), A=A, b=A @ x0, C=C, l=Cx - rng.uniform(0, 1, M_IN),
             u=Cx + rng.uniform(0, 1, M_IN), lb=x0 - rng.uniform(0, 2, N), ub=x0 + rng.uniform(0, 2, N))
    if scale_cols:  # x = D x': the same problem in badly scaled variables
        D = 10.0 ** rng.uniform(-3, 3, N)
        d.update(P=D[:, None] * P * D[None, :], q=d["q"] * D, A=A * D, C=C * D, lb=d["lb"] / D, ub=d["ub"] / D)
    return d


def family(name, rng):
    if name == "generic":
        return feasible(rng)
    if name == "lowrank":
        return feasible(rng, rank_P=5)
    if name in ("lp", "unbounded"):
        d = feasible(rng, P_zero=True)
        if name == "unbounded":  # free variables, one-sided rows, 2 equalities: a descent ray exists
            d.update(lb=np.full(N, -np.inf), ub=np.full(N, np.inf), l=np.full(M_IN, -np.inf),
                     A=d["A"][:2], b=d["b"][:2])
        return d
    if name == "scaled":
        return feasible(rng, scale_cols=True)
    d = feasible(rng)
    if name == "redundant":  # the last 5 equality rows are twice the first 5
        d["A"][5:], d["b"][5:] = 2 * d["A"][:5], 2 * d["b"][:5]
    elif name == "fixed_vars":  # 8 variables with lb = ub
        i = rng.choice(N, 8, replace=False)
        mid = (d["lb"] + d["ub"]) / 2
        d["lb"][i] = d["ub"][i] = mid[i]
        x0 = np.clip(rng.normal(size=N), d["lb"], d["ub"])
        x0[i] = mid[i]
        A = d["A"][:2]
        d.update(A=A, b=A @ x0, l=d["C"] @ x0 - 0.5, u=d["C"] @ x0 + 0.5)
    elif name == "eq_rows_in_C":
        d["l"][:10] = d["u"][:10]
    elif name == "big_q":
        d["q"] = d["q"] * 1e4
    elif name == "one_sided":
        d["l"][:] = -np.inf
        d["ub"][:] = np.inf
    elif name == "infeasible_eq_box":  # x_0 = ub_0 + 1 against x_0 ≤ ub_0
        d["A"][0] = 0.0
        d["A"][0, 0] = 1.0
        d["b"][0] = d["ub"][0] + 1.0
    elif name == "infeasible_rows":  # two copies of a row with disjoint ranges
        d["C"][1] = d["C"][0]
        d["l"][1], d["u"][1] = d["u"][0] + 0.5, d["u"][0] + 1.0
    return d


def score(solve, problems, refs, dtype, expected=None, inputs=None):
    """Solve each problem in `dtype`: iterations, statuses off the reference's (or `expected`), and the
    worst relative objective error where both solved. `refs` holds (status in our names, objective);
    `inputs`, if given, are the problems as handed to the solver (e.g. infinite bounds spelled ±1e20)."""
    import jax
    import jax.numpy as jnp
    from _qp_fixtures import objective

    from wbqp_jax import Status

    its, wrong, err = [], 0, 0.0
    for qp, qp_in, (st_ref, obj_ref) in zip(problems, inputs or problems, refs):
        sol = solve(jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), qp_in))
        st = Status(int(sol.status)).name
        its.append(int(sol.iterations))
        wrong += st != (expected or st_ref)
        if st == "SOLVED" and st_ref == "SOLVED":
            f = objective(qp, np.asarray(sol.x, np.float64))
            err = max(err, abs(f - obj_ref) / max(1.0, abs(obj_ref)))
    return its, wrong, err


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dtype", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    ap.add_argument("--problems", type=int, default=12, help="problems per family")
    ap.add_argument("--solver", choices=["ipm", "admm"], default="ipm", help="InteriorPoint() or ADMM()")
    ap.add_argument("--cost-ratio", type=float, default=None, help="InteriorPoint.cost_ratio (default: dtype's)")
    ap.add_argument("--delta-min", type=float, default=None, help="InteriorPoint.delta_min (default: dtype's)")
    ap.add_argument("--refine", type=int, default=None, help="InteriorPoint.refine (default: dtype's)")
    ap.add_argument("--refine-predictor", type=int, default=None, help="InteriorPoint.refine_predictor (default: --refine)")
    ap.add_argument("--inf-as", type=float, default=None,
                    help="write every infinite bound as ±this number (how QP formats spell infinity)")
    ap.add_argument("--out", default=None, help="write the table as JSON here")
    a = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    from _qp_fixtures import clarabel_solve  # the tests' reference wrapper

    from wbqp_jax import ADMM, QP, InteriorPoint, solve_qp

    solver = InteriorPoint(cost_ratio=a.cost_ratio, delta_min=a.delta_min, refine=a.refine,
                           refine_predictor=a.refine_predictor) if a.solver == "ipm" else ADMM()
    solve = jax.jit(lambda qp: solve_qp(qp, solver))
    rows = []
    print(f"# {solver}, {a.problems} problems per family, shape n={N}, m_eq={M_EQ}, m_in={M_IN}"
          + ("" if a.inf_as is None else f", infinite bounds written as ±{a.inf_as:g}"))
    print("| family | dtype | iterations mean / max | status ≠ Clarabel | max rel. objective error |")
    print("|---|---|---|---|---|")
    for name in a.families:
        rng = np.random.default_rng(0)
        problems = [QP(**family(name, rng)) for _ in range(a.problems)]
        spelled = None
        if a.inf_as is not None:  # the references keep ±inf
            spelled = [jax.tree_util.tree_map(lambda v: np.where(np.isinf(v), np.sign(v) * a.inf_as, v), qp)
                       for qp in problems]
        refs = []
        for qp in problems:
            _, obj, st = clarabel_solve(qp, tol=1e-10)
            refs.append((CLARABEL.get(st, st), obj))
        for dt in a.dtype:
            its, wrong, err = score(solve, problems, refs, dt, EXPECTED.get(name), spelled)
            rows.append(dict(family=name, dtype=dt, it_mean=float(np.mean(its)), it_max=max(its),
                             status_mismatch=wrong, rel_obj_err=err))
            print(f"| {name} | {dt} | {np.mean(its):.1f} / {max(its)} | {wrong} | {err:.1e} |", flush=True)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        cr = a.cost_ratio if a.cost_ratio is None or math.isfinite(a.cost_ratio) else "inf"
        Path(a.out).write_text(json.dumps(dict(cost_ratio=cr, delta_min=a.delta_min, refine=a.refine,
                                               refine_predictor=a.refine_predictor, inf_as=a.inf_as,
                                               problems=a.problems, rows=rows), indent=1))


if __name__ == "__main__":
    main()
