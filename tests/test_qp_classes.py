"""The OSQP benchmark suite's problem classes (`problems.OSQP_CLASSES`: random QP, equality QP, portfolio,
MPC, Huber fitting, SVM, Lasso; dense, n = 40–310) against Clarabel, default interior point in float64.
Structure the WBC levels lack: P singular on most variables, equality rows tying free variables together,
ten times more rows than variables."""

import jax
import numpy as np
import pytest

from _qp_fixtures import clarabel_solve, kkt_residuals, objective
from wbqp_jax import Status, solve_qp
from wbqp_jax.qp.problems import OSQP_CLASSES


@pytest.mark.parametrize("name", list(OSQP_CLASSES))
def test_osqp_class_matches_clarabel(name):
    rng = np.random.default_rng(7)
    qps = [OSQP_CLASSES[name](rng) for _ in range(2)]
    solve = jax.jit(solve_qp)
    for qp in qps:
        sol = solve(qp)
        assert int(sol.status) == Status.SOLVED, (name, Status(int(sol.status)).name, int(sol.iterations))
        assert int(sol.iterations) <= 25
        _, f_ref, st = clarabel_solve(qp, tol=1e-10)
        assert st == "Solved"
        assert abs(objective(qp, np.asarray(sol.x)) - f_ref) <= 1e-7 * max(1.0, abs(f_ref))
        prim, dual = kkt_residuals(qp, sol)
        assert prim <= 1e-7 and dual <= 1e-7
