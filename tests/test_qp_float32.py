"""float32 and the equality-eliminating interior point.

Documented float32 tolerance (wbqp_jax.qp.solvers): tol = 1e-4 + rtol 1e-5 · scale on each residual.
Against float64 references on WBC-shaped levels we assert a relative objective error ≤ 1e-4.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _qp_fixtures import clarabel_solve, mpc, objective, planted, stack, wbc_batch
from wbqp_jax import QP, Status
from wbqp_jax.qp import ADMM, InteriorPoint, solve_qp

ELIM = InteriorPoint(eliminate_equalities=True)
ELIM_TIGHT = InteriorPoint(eliminate_equalities=True, tol=1e-10)


def _f32(qp):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), qp)


def _objectives(qp, X):
    return np.array([objective(jax.tree_util.tree_map(lambda a: np.asarray(a)[i], qp), X[i]) for i in range(X.shape[0])])


def test_eliminated_ipm_float64_matches_clarabel_and_default():
    qp, star = planted(np.random.default_rng(41), 20, 5, 8)
    sol = jax.jit(lambda p: solve_qp(p, ELIM_TIGHT))(qp)
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, star["x"], atol=1e-8)
    np.testing.assert_allclose(sol.y, star["y"], atol=1e-7)
    np.testing.assert_allclose(sol.z, star["z"], atol=1e-7)
    np.testing.assert_allclose(sol.z_box, star["z_box"], atol=1e-7)
    x_ref, _, _ = clarabel_solve(qp)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-8)
    # gradients through the eliminated solver equal those of the default one
    w = np.random.default_rng(0).standard_normal(20)

    def loss(b, solver):
        return jnp.dot(w, solve_qp(qp.replace(b=b), solver).x)

    g1 = jax.grad(loss)(jnp.asarray(qp.b), ELIM_TIGHT)
    g2 = jax.grad(loss)(jnp.asarray(qp.b), InteriorPoint(tol=1e-10))
    np.testing.assert_allclose(g1, g2, atol=1e-6)


def test_eliminated_ipm_rank_deficient_A_is_a_status():
    qp, _ = planted(np.random.default_rng(42), 12, 4, 5, redundant_eq=2)
    sol = solve_qp(qp, ELIM)
    assert int(sol.status) == Status.NUMERICAL_ERROR
    assert np.all(np.isfinite(np.asarray(sol.x)))
    assert int(solve_qp(qp).status) == Status.SOLVED  # the default handles it


def test_eliminated_ipm_rows_in_different_units_and_more_rows_than_variables():
    """Equality rows of norms 1e-3 and 1e3 (the same rows in other units): the rows are scaled before
    the LU, so the least-squares y is exact (unscaled, A Aᵀ's regularization relative to its largest
    diagonal wiped out the small row's dual: MAX_ITER with the dual residual at 2e-8). More rows than
    variables (dependent by count) solve without elimination (they crashed in the LU's shapes)."""
    n = 4
    A = np.array([[1e-3, 0, 1, 0], [0, 1e3, 0, 1]])
    qp = QP(P=np.eye(n), q=np.ones(n), A=A, b=A @ np.ones(n), lb=-3 * np.ones(n))
    sol, ref = solve_qp(qp, ELIM), solve_qp(qp)
    assert int(sol.status) == Status.SOLVED and int(ref.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-8)
    A = np.random.default_rng(0).normal(size=(5, n))
    qp = QP(P=np.eye(n), q=np.ones(n), A=A, b=A @ np.ones(n))
    sol = solve_qp(qp, ELIM)
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, np.ones(n), atol=1e-8)


def test_float32_linear_term_dominating_P():
    """float32, a cost dominated by its linear part (‖q‖∞ ≈ 10⁴ ‖P‖): SOLVED within the documented
    tolerance. Scaled by P alone (before `InteriorPoint.cost_ratio`) every such problem ended at
    MAX_ITER with a relative objective error near 1: the optimal duals of size ‖q‖ made the
    δ ≥ 1e-3 regularization of float32 large against them."""
    for seed in range(3):
        qp, star = planted(np.random.default_rng(seed), 40, 10, 30, dual_scale=1e4)
        sol = jax.jit(solve_qp)(_f32(qp))
        assert int(sol.status) == Status.SOLVED
        f_ref = objective(qp, star["x"])
        assert abs(objective(qp, np.asarray(sol.x, np.float64)) - f_ref) <= 1e-4 * max(1.0, abs(f_ref))


def test_float32_equality_against_box_is_primal_infeasible():
    """float32, an equality row x₀ = ub₀ + 1 against the box x₀ ≤ ub₀, 16 planted problems in one batch:
    every one PRIMAL_INFEASIBLE within 20 iterations. Two fixes made it: the slack step of near-active
    rows from the complementarity row (from the linearized row 7 of 16 ended at MAX_ITER: slacks at
    their floor, step length 0), and the certificate on each row's net dual step (`kkt.net_split`;
    clipping each group's step at 0 left one at MAX_ITER and the rest at 11-65 iterations)."""
    qps = []
    for seed in range(16):
        qp, _ = planted(np.random.default_rng(seed), 40, 10, 30)
        A, b = np.array(qp.A), np.array(qp.b)
        A[0] = 0.0
        A[0, 0] = 1.0
        b[0] = qp.ub[0] + 1.0
        qps.append(qp.replace(A=A, b=b))
    batch = jax.tree_util.tree_map(lambda *a: np.stack(a), *qps)
    sol = jax.jit(jax.vmap(solve_qp))(_f32(batch))
    status = np.asarray(sol.status)
    assert np.all(status == Status.PRIMAL_INFEASIBLE), status
    assert np.all(np.asarray(sol.iterations) <= 20), np.asarray(sol.iterations)
    assert np.all(np.isfinite(np.asarray(sol.x)))


def test_float32_mpc_equalities_fix_what_P_leaves_free():
    """float32, 6 linear-MPC problems (OSQP benchmarks' Control class, `problems.mpc`) in one batch:
    every one SOLVED, objective within 1e-4 of Clarabel's. Zero state weights leave P singular where
    only the dynamics rows fix the states; the Schur form's K_p = P + ρI + JᵀW⁻¹J held those directions
    by ρ = 1e-6 alone, and without the augmentation γAᵀA (`InteriorPoint.augment=0`) most of them
    stall at MAX_ITER with the equality residual near 1e-4."""
    rng = np.random.default_rng(1)
    qps = [mpc(rng) for _ in range(6)]
    batch = _f32(stack(qps))
    sol = jax.jit(jax.vmap(solve_qp))(batch)
    assert np.all(np.asarray(sol.status) == Status.SOLVED), np.asarray(sol.status)
    for i, qp in enumerate(qps):
        _, f_ref, st = clarabel_solve(qp, tol=1e-10)
        assert st == "Solved"
        f = objective(qp, np.asarray(sol.x[i], np.float64))
        assert abs(f - f_ref) <= 1e-4 * max(1.0, abs(f_ref)), (i, f, f_ref)
    off = jax.jit(jax.vmap(lambda p: solve_qp(p, InteriorPoint(augment=0.0))))(batch)
    assert np.sum(np.asarray(off.status) == Status.MAX_ITER) >= 2, np.asarray(off.status)


@pytest.fixture(scope="module", params=["full", "reduced"])
def wbc64(request):
    """64 WBC levels of one form and their float64 reference objectives (tight default IPM)."""
    qp = wbc_batch(43, 64, request.param)
    ref = jax.jit(jax.vmap(lambda p: solve_qp(p, InteriorPoint(tol=1e-9))))(qp)
    assert np.all(np.asarray(ref.status) == Status.SOLVED)
    return request.param, qp, _objectives(qp, np.asarray(ref.x)), np.asarray(ref.iterations)


def test_float64_iteration_tail(wbc64):
    """float64 default IPM at tol 1e-9 on 64 WBC levels: the slowest lane needs at most 1.5x the median
    (+1); before the balanced start z0 = sqrt(mean(s0)/s0) and the fraction to the boundary
    max(0.99, 1 - mu) it was median 8, max 16 (tol 1e-8)."""
    form, _, _, it = wbc64
    assert it.max() <= 1.5 * np.median(it) + 1, (form, np.median(it), it.max())


def _check_f32(form, qp, f_ref, solver, must_solve):
    sol = jax.jit(jax.vmap(lambda p: solve_qp(p, solver)))(_f32(qp))
    assert sol.x.dtype == jnp.float32
    status = np.asarray(sol.status)
    assert np.all(np.isfinite(np.asarray(sol.x)))
    assert np.isin(status, [Status.SOLVED, Status.MAX_ITER]).all(), (form, solver, status)
    assert np.mean(status == Status.SOLVED) >= must_solve, (form, solver, status)
    ok = status == Status.SOLVED
    # no lane is SOLVED with a non-finite value anywhere in its solution
    for field in (sol.x, sol.y, sol.z, sol.z_box):
        assert np.all(np.isfinite(np.asarray(field)[ok]))
    f = _objectives(qp, np.asarray(sol.x, np.float64))
    rel = np.abs(f - f_ref) / np.maximum(1.0, np.abs(f_ref))
    assert rel[ok].max() <= 1e-4, (form, solver, rel[ok].max())
    return sol


def test_float32_default_ipm_solves_wbc_levels(wbc64):
    """The default InteriorPoint in float32 (Schur form): >= 99 % of 64 lanes SOLVED, objective 1e-4."""
    form, qp, f_ref, _ = wbc64
    sol = _check_f32(form, qp, f_ref, InteriorPoint(), 0.99)
    it = np.asarray(sol.iterations)
    # the iteration tail stays short: no lane needs more than 2.5x the median (+1)
    assert it.max() <= 2.5 * np.median(it) + 1, (form, np.median(it), it.max())


def test_float32_normal_form_solves_but_schur_is_faster(wbc64):
    """The normal-form step (AᵀA/δ added to P) in float32: with the factor's 1e-5 diagonal boost it
    stalled 8-22 % of these lanes at MAX_ITER (median 40-70 iterations); with 1e-6
    (`interior_point.FLOAT32_BOOST`) it solves them, and the default Schur form stays the faster one."""
    form, qp, f_ref, _ = wbc64
    sub = jax.tree_util.tree_map(lambda a: a[:16], qp)
    normal = _check_f32(form, sub, f_ref[:16], InteriorPoint(kkt="normal", max_iter=50), 0.95)
    schur = _check_f32(form, sub, f_ref[:16], InteriorPoint(max_iter=50), 1.0)
    assert np.median(np.asarray(schur.iterations)) <= np.median(np.asarray(normal.iterations))


def test_float32_wbc_batches_other_solvers(wbc64):
    form, qp, f_ref, _ = wbc64
    sub = jax.tree_util.tree_map(lambda a: a[:16], qp)
    # eliminated IPM: every lane solves; ADMM in float32 may stop at MAX_ITER on the
    # ill-conditioned full form (measured in benchmarks/RESULTS.md) but never lies about it
    for solver, must_solve in ((ELIM, 1.0), (ADMM(), 0.0)):
        _check_f32(form, sub, f_ref[:16], solver, must_solve)


def test_float32_statuses_and_dtype_of_outputs():
    P = np.eye(2, dtype=np.float32)
    infeasible = QP(P=P, q=np.zeros(2, np.float32), C=np.ones((1, 2), np.float32), l=np.array([2.0], np.float32),
                    u=np.array([np.inf], np.float32), ub=np.full(2, 0.5, np.float32))
    sol = solve_qp(infeasible)
    assert int(sol.status) == Status.PRIMAL_INFEASIBLE
    # strictly complementary (z_box = ∓2), so x is determined to the order of the tolerance
    good = QP(P=P, q=np.array([3.0, -3.0], np.float32), lb=-np.ones(2, np.float32), ub=np.ones(2, np.float32))
    sol = solve_qp(good)
    assert int(sol.status) == Status.SOLVED
    assert sol.x.dtype == jnp.float32 and sol.z_box.dtype == jnp.float32
    np.testing.assert_allclose(sol.x, [-1.0, 1.0], atol=1e-4)
    np.testing.assert_allclose(sol.z_box, [-2.0, 2.0], atol=1e-3)


def test_float32_degenerate_cases_default_ipm():
    """Redundant equality rows, singular PSD P, an LP: SOLVED in float32, objective within 1e-4."""
    rng = np.random.default_rng
    cases = [
        planted(rng(11), 12, 4, 5, redundant_eq=3)[0],
        planted(rng(12), 10, 3, 6, rank_P=3, n_active_box=6)[0],
        planted(rng(3), 60, 20, 30)[0],
        QP(q=rng(13).standard_normal(5), A=np.ones((1, 5)), b=np.array([1.0]), lb=np.zeros(5), ub=np.ones(5)),
    ]
    for qp in cases:
        sol = solve_qp(_f32(qp))
        assert int(sol.status) == Status.SOLVED
        _, f_ref, _ = clarabel_solve(qp)
        f = objective(qp, np.asarray(sol.x, np.float64))
        assert abs(f - f_ref) <= 1e-4 * max(1.0, abs(f_ref)), (f, f_ref)
