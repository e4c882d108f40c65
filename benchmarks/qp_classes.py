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
from pathlib import Path

import numpy as np
from qp_robustness import CLARABEL, score  # this script's folder is on sys.path

from wbqp_jax.qp.problems import OSQP_CLASSES as CLASSES


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--solver", choices=["ipm", "admm"], default="ipm")
    ap.add_argument("--classes", nargs="+", default=list(CLASSES), choices=list(CLASSES))
    ap.add_argument("--dtype", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    ap.add_argument("--problems", type=int, default=6)
    ap.add_argument("--delta-min", type=float, default=None, help="InteriorPoint.delta_min (default: dtype's)")
    ap.add_argument("--out", default=None, help="output prefix: PREFIX.json and PREFIX.md")
    a = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    from _qp_fixtures import clarabel_solve

    from wbqp_jax import ADMM, InteriorPoint, solve_qp

    solver = InteriorPoint(delta_min=a.delta_min) if a.solver == "ipm" else ADMM()
    solve = jax.jit(lambda qp: solve_qp(qp, solver))
    lines = [f"# {solver}, {a.problems} problems per class",
             "| class | n | dtype | iterations mean / max | status ≠ Clarabel | max rel. objective error |",
             "|---|---|---|---|---|---|"]
    print("\n".join(lines))
    rows = []
    for name in a.classes:
        rng = np.random.default_rng(1)
        problems = [CLASSES[name](rng) for _ in range(a.problems)]
        refs = [clarabel_solve(qp, tol=1e-10)[1:] for qp in problems]
        refs = [(CLARABEL.get(st, st), obj) for obj, st in refs]
        for dt in a.dtype:
            its, wrong, err = score(solve, problems, refs, dt)
            n = problems[0].P.shape[0]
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
