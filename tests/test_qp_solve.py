"""Interior point (default solver): planted optima, agreement with Clarabel, degenerate cases, status."""

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _qp_fixtures import clarabel_solve, kkt_residuals, objective, planted, stack, wbc_level
from wbqp_jax import QP, Status
from wbqp_jax.qp import ADMM, InteriorPoint, solve_qp

TIGHT = InteriorPoint(tol=1e-10)
solve_tight = jax.jit(lambda qp: solve_qp(qp, TIGHT))
solve_default = jax.jit(solve_qp)


@pytest.mark.parametrize("n,m_eq,m_in", [(1, 0, 1), (6, 2, 3), (20, 5, 8), (110, 60, 30)])
def test_planted_optimum_and_clarabel(n, m_eq, m_in):
    rng = np.random.default_rng(n)
    qp, star = planted(rng, n, m_eq, m_in)
    sol = solve_tight(qp)
    assert int(sol.status) == Status.SOLVED
    x_ref, _, st = clarabel_solve(qp)
    assert st == "Solved"
    np.testing.assert_allclose(sol.x, star["x"], atol=1e-8, rtol=0)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-8, rtol=0)
    np.testing.assert_allclose(sol.z_box, star["z_box"], atol=1e-7)
    np.testing.assert_allclose(sol.z, star["z"], atol=1e-7)
    if m_eq:
        np.testing.assert_allclose(sol.y, star["y"], atol=1e-7)
    prim, dual = kkt_residuals(qp, sol)
    assert prim <= 1e-9 and dual <= 1e-9
    # the reported residuals are the true ones
    assert float(sol.primal_residual) <= 1e-10 and float(sol.dual_residual) <= 1e-10 and float(sol.gap) <= 1e-10


@pytest.mark.parametrize("form", ["full", "reduced"])
def test_wbc_shapes_against_clarabel(form):
    rng = np.random.default_rng(7)
    for _ in range(2):
        qp = wbc_level(rng, form)
        assert qp.q.shape == ((110,) if form == "full" else (68,))
        sol = solve_tight(qp)
        assert int(sol.status) == Status.SOLVED
        x_ref, obj_ref, st = clarabel_solve(qp)
        assert st == "Solved"
        f = objective(qp, sol.x)
        assert abs(f - obj_ref) <= 1e-8 * max(1.0, abs(obj_ref))
        # x is determined up to the conditioning of the regularized level (reg = 1e-4, |x| ~ 1e2)
        np.testing.assert_allclose(sol.x, x_ref, atol=1e-6 * max(1.0, np.abs(x_ref).max()))
        prim, dual = kkt_residuals(qp, sol)
        assert prim <= 1e-9 and dual <= 1e-9


def test_default_tolerance_float64_is_1e_8():
    qp, _ = planted(np.random.default_rng(3), 20, 5, 8)
    sol = solve_default(qp)
    assert int(sol.status) == Status.SOLVED
    for r in (sol.primal_residual, sol.dual_residual, sol.gap):
        assert float(r) <= 1e-8


def _check_against_clarabel(qp, atol=1e-7):
    sol = solve_tight(qp)
    assert int(sol.status) == Status.SOLVED, Status(int(sol.status)).message
    x_ref, obj_ref, st = clarabel_solve(qp)
    assert st == "Solved"
    assert abs(objective(qp, sol.x) - obj_ref) <= atol * max(1.0, abs(obj_ref))
    prim, dual = kkt_residuals(qp, sol)
    assert prim <= 1e-8 and dual <= 1e-8
    assert np.all(np.isfinite(np.asarray(sol.x)))
    return sol, x_ref


def test_linear_term_dominating_P():
    """A cost dominated by its linear part (planted duals × 1e4, so ‖q‖∞ ≈ 10⁴ ‖P‖) is SOLVED at the
    planted optimum in as few iterations as PIQP needs (12-13): `InteriorPoint.cost_ratio` scales
    the cost down to ‖q‖∞ ≤ 100 ‖P‖. Scaled by P alone it took 52-64 iterations."""
    for seed in range(3):
        qp, star = planted(np.random.default_rng(seed), 40, 10, 30, dual_scale=1e4)
        sol = solve_default(qp)
        assert int(sol.status) == Status.SOLVED
        assert int(sol.iterations) <= 25, int(sol.iterations)
        np.testing.assert_allclose(sol.x, star["x"], atol=1e-7)
        np.testing.assert_allclose(sol.z_box, star["z_box"], rtol=1e-7, atol=1e-3)
        # without the q-based scaling the same problem still solves, only slower
        slow = jax.jit(lambda p: solve_qp(p, InteriorPoint(cost_ratio=math.inf)))(qp)
        assert int(slow.status) == Status.SOLVED and int(slow.iterations) > int(sol.iterations)


@pytest.mark.parametrize("scale", [1e8, 1e10])
def test_data_beyond_the_tolerance_round_off_solve(scale):
    """Planted problems with every coefficient ×`scale`: their residuals' round-off (eps × 1e8 ≈ 2e-8)
    exceeds float64's absolute 1e-8, which therefore could not be met; they ended MAX_ITER after 100
    iterations at the right x. A residual within 10 eps (ADMM: 50) of its terms' size now counts as met
    (`kkt.converged`), and the same x comes out SOLVED, as Clarabel finds it."""
    qp, star = planted(np.random.default_rng(7), 20, 5, 10)
    big = qp.replace(P=qp.P * scale, q=qp.q * scale, A=qp.A * scale, b=qp.b * scale, C=qp.C * scale,
                     l=qp.l * scale, u=qp.u * scale)
    sol = solve_default(big)
    assert int(sol.status) == Status.SOLVED
    assert int(sol.iterations) <= 40, int(sol.iterations)
    np.testing.assert_allclose(sol.x, star["x"], atol=1e-6)
    _, f_ref, status = clarabel_solve(big)
    assert status == "Solved"
    assert abs(objective(big, sol.x) - f_ref) <= 1e-9 * abs(f_ref)
    # ADMM's gap stalls at ~30 eps of its terms (a 3-variable QP with an equality row, ×scale)
    small = QP(P=np.diag([1.0, 2.0, 3.0]) * scale, q=np.array([1.0, -5.0, 0.5]) * scale, A=np.ones((1, 3)) * scale,
               b=np.full(1, 0.3 * scale), lb=-np.ones(3), ub=np.ones(3))
    admm = jax.jit(lambda p: solve_qp(p, ADMM()))(small)
    assert int(admm.status) == Status.SOLVED
    np.testing.assert_allclose(admm.x, [-0.65, 1.0, -0.05], atol=1e-6)


def test_redundant_equalities():
    qp, star = planted(np.random.default_rng(11), 12, 4, 5, redundant_eq=3)
    sol, _ = _check_against_clarabel(qp)
    np.testing.assert_allclose(sol.x, star["x"], atol=1e-7)


def test_singular_psd_P():
    # rank-3 P on 10 variables: the optimum is pinned by the active constraints and bounds only
    qp, _ = planted(np.random.default_rng(12), 10, 3, 6, rank_P=3, n_active_box=6)
    _check_against_clarabel(qp)


def test_linear_program():
    rng = np.random.default_rng(13)
    n = 5
    qp = QP(q=rng.standard_normal(n), A=np.ones((1, n)), b=np.array([1.0]), lb=np.zeros(n), ub=np.ones(n))
    sol, x_ref = _check_against_clarabel(qp)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-7)


@pytest.mark.parametrize("big", [1e20, 1e30])
def test_large_bounds_mean_no_bound(big):
    """Upper bounds ≥ 1e20 and lower bounds ≤ −1e20 mean "no bound", as ±inf (how QPS files, OSQP,
    PIQP and Clarabel spell infinity): same solution, same iterations. Kept finite, they pulled the
    initial point out to 1e20 and the solve ended at MAX_ITER with the objective off by 100 %."""
    qp, star = planted(np.random.default_rng(11), 20, 5, 8)
    k_box, k_in = 20 // 4, 8 // 3  # planted's active counts: rows/bounds past them are inactive
    ub, l = np.array(qp.ub), np.array(qp.l)
    ub[k_box:], l[k_in:] = np.inf, -np.inf
    ref = solve_default(qp.replace(ub=ub, l=l))
    spelled = solve_default(qp.replace(ub=np.where(np.isinf(ub), big, ub), l=np.where(np.isinf(l), -big, l)))
    assert int(ref.status) == int(spelled.status) == Status.SOLVED
    assert int(spelled.iterations) == int(ref.iterations)
    np.testing.assert_allclose(spelled.x, star["x"], atol=1e-8)
    np.testing.assert_allclose(spelled.x, ref.x, atol=1e-12)
    # a lower bound of +1e20 is no "no bound": it stays a constraint (here an impossible one)
    lb = np.array(qp.lb)
    lb[0] = 1e20
    assert int(solve_default(qp.replace(lb=lb, ub=np.where(np.arange(20) == 0, np.inf, qp.ub))).status) != Status.SOLVED


def test_all_infinite_bounds_and_absent_blocks():
    rng = np.random.default_rng(14)
    n = 6
    M = rng.standard_normal((n, n))
    P = M @ M.T + np.eye(n)
    q = rng.standard_normal(n)
    x_unc = np.linalg.solve(P, -q)
    inf = np.full(n, np.inf)
    cases = [
        QP(P=P, q=q),
        QP(P=P, q=q, lb=-inf, ub=inf),
        QP(P=P, q=q, C=rng.standard_normal((3, n)), l=-np.full(3, np.inf), u=np.full(3, np.inf)),
        QP(P=P, q=q, A=np.zeros((0, n)), b=np.zeros(0), C=np.zeros((0, n)), l=np.zeros(0), u=np.zeros(0)),
    ]
    for qp in cases:
        sol = solve_tight(qp)
        assert int(sol.status) == Status.SOLVED
        np.testing.assert_allclose(sol.x, x_unc, atol=1e-9)
        assert np.all(np.asarray(sol.z_box) == 0.0)


def test_one_variable_and_bounds_only():
    sol = solve_tight(QP(P=np.array([[2.0]]), q=np.array([-10.0]), lb=np.array([-1.0]), ub=np.array([3.0])))
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, [3.0], atol=1e-9)
    # stationarity 2·3 − 10 + z_box = 0 → z_box = +4 (upper bound active: positive)
    np.testing.assert_allclose(sol.z_box, [4.0], atol=1e-8)
    sol = solve_tight(QP(q=np.array([1.0, -1.0]), lb=np.array([-2.0, -2.0]), ub=np.array([2.0, 5.0])))
    np.testing.assert_allclose(sol.x, [-2.0, 5.0], atol=1e-8)
    np.testing.assert_allclose(sol.z_box, [-1.0, 1.0], atol=1e-8)


def test_equality_only():
    rng = np.random.default_rng(15)
    n, m = 7, 3
    M = rng.standard_normal((n, n))
    P = M @ M.T + np.eye(n)
    q, A, b = rng.standard_normal(n), rng.standard_normal((m, n)), rng.standard_normal(m)
    K = np.block([[P, A.T], [A, np.zeros((m, m))]])
    ref = np.linalg.solve(K, np.concatenate([-q, b]))
    sol = solve_tight(QP(P=P, q=q, A=A, b=b))
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, ref[:n], atol=1e-9)
    np.testing.assert_allclose(sol.y, ref[n:], atol=1e-8)


def test_no_strict_interior():
    # fixed variables (lb = ub) and two-sided rows with l = u: no strictly feasible point exists
    rng = np.random.default_rng(16)
    n = 6
    M = rng.standard_normal((n, n))
    P = M @ M.T + np.eye(n)
    q = rng.standard_normal(n)
    C = rng.standard_normal((2, n))
    lb, ub = -np.ones(n), np.ones(n)
    lb[0] = ub[0] = 0.3
    qp = QP(P=P, q=q, C=C, l=np.array([0.1, -np.inf]), u=np.array([0.1, 0.5]), lb=lb, ub=ub)
    sol, x_ref = _check_against_clarabel(qp)
    np.testing.assert_allclose(sol.x[0], 0.3, atol=1e-8)
    np.testing.assert_allclose(C[0] @ np.asarray(sol.x), 0.1, atol=1e-8)


@pytest.mark.parametrize("eta, c2", [(1e-5, 5.0), (1e-6, 25.0), (1e-3, 10.0), (1e-3, 20.0)])
def test_nearly_dependent_bands_with_huge_duals(eta, c2):
    """Two thin bands on rows that differ by η (pins of a hierarchy level on nearly dependent task rows):
    |x₁| ≤ ε and |x₁ + η x₂| ≤ ε cap x₂ at 2ε/η, and the pull toward x₂ = c₂ needs duals ≈ (c₂ − 2ε/η)/η,
    3e5 and 5e6 in the first two cases. At δ_min = 1e-8 the duals grew by only r_p/δ per iteration:
    MAX_ITER with both bands violated. The stall test lowers δ's floor (interior_point.DELTA_STALL_F64).
    In the last two (duals 1e4 and 2e4) both slacks of each band fell to the floor with x at the bands'
    centre: MAX_ITER with the gap stuck at 0.2 and 0.4, until such slacks were lifted to the row's values
    (interior_point `consistent_slacks`)."""
    eps = 1e-5
    qp = QP(P=np.eye(3), q=-np.array([0.0, c2, 1.0]), A=np.array([[0.0, 0.0, 1.0]]), b=np.array([0.5]),
            C=np.array([[1.0, 0.0, 0.0], [1.0, eta, 0.0]]), l=np.full(2, -eps), u=np.full(2, eps))
    sol = solve_qp(qp, solver=InteriorPoint(tol=1e-8, max_iter=200))
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, [-eps, 2 * eps / eta, 0.5], atol=1e-7)
    x_ref, _, _ = clarabel_solve(qp)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-6)
    expect = (c2 - 2 * eps / eta) / eta  # stationarity in x₂: c₂ − x₂ = η z₂
    np.testing.assert_allclose(sol.z, [-expect, expect], rtol=1e-6)


def test_failed_factor_at_a_lowered_delta_floor_goes_back():
    """A hierarchy level with `Pinning.EQUALITY` and a task row repeated exactly (the embedded humanoid's
    level 2, single support, tests/data): 36 equality rows of rank 18, consistent to 7e-14 (lstsq). The
    primal residual stalls near 4.5e-8, the stall rule drops δ's floor to 1e-12, and the factor there loses
    P (a non-finite step). That ended the lane NUMERICAL_ERROR, and the hierarchy threw the level away; now
    the lane goes back to δ_min at its last finite iterate and goes on (MAX_ITER here, accepted by the
    hierarchy). PIQP ends this problem at its iteration cap too; Clarabel solves it."""
    data = np.load(os.path.join(os.path.dirname(__file__), "data", "equality_pins_duplicate_row_level.npz"))
    qp = QP(**{k: jnp.asarray(data[k]) for k in data.files})
    sol = jax.jit(lambda q: solve_qp(q, solver=InteriorPoint(max_iter=100)))(qp)
    assert int(sol.status) in (Status.SOLVED, Status.MAX_ITER), Status(int(sol.status))
    assert np.all(np.isfinite(np.asarray(sol.x)))
    assert float(sol.primal_residual) < 1e-7
    _, obj_ref, _ = clarabel_solve(qp, tol=1e-10)
    assert abs(float(objective(qp, sol.x)) - obj_ref) <= 1e-6 * max(1.0, abs(obj_ref))


def test_linear_tail_on_nearly_dependent_pins_lowers_the_delta_floor():
    """The quadruped's posture level with two diagonal feet down (tests/data; 46 variables, 9 pinned
    equality rows): at δ_min = 1e-8 full steps (α = 1, μ at 1e-20) cut the primal residual and the gap
    only ×0.56 each, the proximal method's linear rate along nearly dependent pins, and the level took 53
    iterations (MAX_ITER at the hierarchy's 50). Such steps now count as a stall, the floor drops to 1e-12
    and it solves in about 20."""
    data = np.load(os.path.join(os.path.dirname(__file__), "data", "quadruped_posture_diagonal_feet.npz"))
    qp = QP(**{k: jnp.asarray(data[k]) for k in data.files})
    cfg = InteriorPoint(max_iter=50, cost_ratio=float("inf"), augment=0.0)  # as Stack.resolve sets it
    sol = jax.jit(lambda q: solve_qp(q, solver=cfg))(qp)
    assert int(sol.status) == Status.SOLVED, Status(int(sol.status))
    assert int(sol.iterations) <= 30, int(sol.iterations)
    _, obj_ref, _ = clarabel_solve(qp, tol=1e-10)
    assert abs(float(objective(qp, sol.x)) - obj_ref) <= 1e-7 * max(1.0, abs(obj_ref))


def test_huge_duals_are_not_an_infeasibility_certificate():
    """The same bands with the optimum at ‖x‖₁ ≈ 100 and duals ≈ 1e8: the dual steps grow along a near-
    certificate whose support value is only xᵀ(Aᵀdy − Jᵀdz), which passed the relative test alone
    (PRIMAL_INFEASIBLE at iteration 3; the Gymnasium humanoid's posture level in the closed loop too).
    The certificate must also rule out feasible points of the iterate's size (kkt.CERT_RADIUS)."""
    eps, eta, c2 = 1e-5, 1e-6, 100.0
    qp = QP(P=np.eye(3), q=-np.array([0.0, c2, 1.0]), A=np.array([[0.0, 0.0, 1.0]]), b=np.array([100.0]),
            C=np.array([[1.0, 0.0, 0.0], [1.0, eta, 0.0]]), l=np.full(2, -eps), u=np.full(2, eps))
    sol = solve_qp(qp, solver=InteriorPoint(max_iter=200))
    assert int(sol.status) == Status.SOLVED
    x_ref, _, _ = clarabel_solve(qp)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-6)


def _status_family():
    """Same-shape QPs (n=2, 1 row): healthy, primal infeasible, unbounded, NaN data."""
    P = np.diag([1.0, 1.0])
    healthy = QP(P=P, q=np.array([1.0, -2.0]), C=np.array([[1.0, 1.0]]), l=np.array([-1.0]), u=np.array([1.0]),
                 lb=np.array([-3.0, -3.0]), ub=np.array([3.0, 3.0]))
    # x1 + x2 >= 2 but both x <= 0.5
    infeasible = QP(P=P, q=np.array([0.0, 0.0]), C=np.array([[1.0, 1.0]]), l=np.array([2.0]), u=np.array([np.inf]),
                    lb=np.array([-3.0, -3.0]), ub=np.array([0.5, 0.5]))
    # P = diag(1, 0), q₂ < 0 and x₂ unbounded above
    unbounded = QP(P=np.diag([1.0, 0.0]), q=np.array([0.0, -1.0]), C=np.array([[1.0, 0.0]]), l=np.array([-1.0]),
                   u=np.array([1.0]), lb=np.array([-3.0, -np.inf]), ub=np.array([3.0, np.inf]))
    healthy2 = healthy.replace(q=np.array([-0.5, 0.2]))
    return [healthy, infeasible, unbounded, healthy2]


def test_infeasible_and_unbounded_statuses():
    healthy, infeasible, unbounded, _ = _status_family()
    assert int(solve_default(healthy).status) == Status.SOLVED
    s_inf = solve_default(infeasible)
    assert int(s_inf.status) == Status.PRIMAL_INFEASIBLE
    assert np.all(np.isfinite(np.asarray(s_inf.x)))
    s_unb = solve_default(unbounded)
    assert int(s_unb.status) == Status.DUAL_INFEASIBLE
    assert np.all(np.isfinite(np.asarray(s_unb.x)))


def test_certificate_step_keeps_each_rows_net_dual():
    """`kkt.net_split` (the dual step the infeasibility certificate is checked on) is nonnegative and has
    the step's Jᵀ: a row's two group duals enter Jᵀ only through their difference."""
    from wbqp_jax.qp import kkt

    rng = np.random.default_rng(0)
    qp, _ = planted(rng, 7, 2, 5)
    d = kkt.canonicalize(qp)
    v = jnp.asarray(rng.standard_normal(2 * 5 + 2 * 7))
    w = kkt.net_split(v, 5, 7, jnp.ones_like(v))
    assert np.all(np.asarray(w) >= 0)
    np.testing.assert_allclose(kkt.JT_apply(d, w), kkt.JT_apply(d, v), atol=1e-12)
    # where a side is infinite (mask 0) its part is dropped, never kept with the wrong sign
    mask = jnp.ones_like(v).at[5:10].set(0.0)  # no upper side on the general rows
    assert np.all(np.asarray(kkt.net_split(v, 5, 7, mask))[5:10] == 0)


def test_bad_lanes_do_not_poison_batch():
    fam = _status_family()
    batch = stack(fam)
    # a traced NaN in lane 3 (not concrete inside vmap): NUMERICAL_ERROR, never an exception
    q = batch.q.copy()
    nan_lane = batch.replace(q=np.concatenate([q, np.array([[np.nan, 0.0]])]))
    nan_lane = nan_lane.replace(**{k: np.concatenate([getattr(batch, k), getattr(batch, k)[:1]])
                                   for k in ("P", "C", "l", "u", "lb", "ub")})
    sols = jax.jit(jax.vmap(solve_qp))(jax.tree_util.tree_map(jnp.asarray, nan_lane))
    status = np.asarray(sols.status)
    assert list(status) == [Status.SOLVED, Status.PRIMAL_INFEASIBLE, Status.DUAL_INFEASIBLE, Status.SOLVED,
                            Status.NUMERICAL_ERROR]
    assert np.all(np.isfinite(np.asarray(sols.x)))
    for i in (0, 3):
        single = solve_default(fam[i])
        np.testing.assert_allclose(sols.x[i], single.x, atol=1e-12)
    # no lane is SOLVED with a non-finite value
    assert np.all(np.isfinite(np.asarray(sols.x)[status == Status.SOLVED]))


@pytest.mark.parametrize("solver", ["ipm", "admm"])
def test_traced_indefinite_P_is_numerical_error_with_finite_output(solver):
    """An indefinite P that is traced (so the API-edge check cannot see it) fails the first factor: the
    lane ends NUMERICAL_ERROR and every output field is finite (the interior point used to return x = NaN)."""
    from wbqp_jax.qp import ADMM

    cfg = InteriorPoint() if solver == "ipm" else ADMM()
    P = jnp.diag(jnp.array([1.0, -1.0, 2.0]))
    box = dict(lb=-jnp.ones(3), ub=jnp.ones(3))
    # the last one is bounded: its step matrices factor (the barriers outweigh −1), and the iteration
    # stopped at the saddle x = 0 as SOLVED (objective 0; x = (0, ±1, 0) gives −½) until check_convexity
    qps = [QP(P=P, q=jnp.ones(3)), QP(P=P, q=jnp.ones(3), A=jnp.ones((1, 3)), b=jnp.zeros(1)),
           QP(P=P, q=jnp.zeros(3), **box)]
    for qp in qps:
        sol = jax.jit(lambda p: solve_qp(p, cfg))(qp)
        assert int(sol.status) == Status.NUMERICAL_ERROR
        for leaf in jax.tree_util.tree_leaves(sol):
            assert np.all(np.isfinite(np.asarray(leaf))), sol
        np.testing.assert_array_equal(sol.x, 0.0)
    if solver == "ipm":  # (ADMM's x-update matrix P + (σ + ρ)I does not factor with this P: NUMERICAL_ERROR)
        unchecked = jax.jit(lambda p: solve_qp(p, dataclasses.replace(cfg, check_convexity=False)))(qps[-1])
        assert int(unchecked.status) == Status.SOLVED and float(jnp.max(jnp.abs(unchecked.x))) < 1e-3  # saddle
    # a PSD (singular) traced P next to the indefinite one in a batch solves: the check is per lane
    v = jnp.array([1.0, 2.0, -1.0])
    pair = jax.tree_util.tree_map(lambda *a: jnp.stack(a), QP(P=jnp.outer(v, v), q=jnp.ones(3), **box), qps[-1])
    sols = jax.jit(jax.vmap(lambda p: solve_qp(p, cfg)))(pair)
    assert list(np.asarray(sols.status)) == [Status.SOLVED, Status.NUMERICAL_ERROR]


def test_diverging_float32_lane_returns_zeros_not_inf():
    """A float32 ADMM lane on an unbounded QP (P = MMᵀ of rank 2) overflowed in the final unscaling: x held
    ±inf next to NUMERICAL_ERROR. The lane's outputs are now zero, with the residuals of that point."""
    from wbqp_jax.qp import ADMM

    rng = np.random.default_rng(0)
    M = rng.normal(size=(5, 2))
    qp = QP(P=jnp.asarray(M @ M.T, jnp.float32), q=jnp.asarray(rng.normal(size=5), jnp.float32))
    sol = solve_qp(qp, ADMM())
    assert int(sol.status) in (Status.NUMERICAL_ERROR, Status.DUAL_INFEASIBLE)
    for leaf in jax.tree_util.tree_leaves(sol):
        assert np.all(np.isfinite(np.asarray(leaf))), sol
    if int(sol.status) == Status.NUMERICAL_ERROR:
        np.testing.assert_array_equal(sol.x, 0.0)
        np.testing.assert_allclose(float(sol.dual_residual), float(jnp.max(jnp.abs(qp.q))), rtol=1e-6)


@pytest.mark.parametrize("solver", ["ipm", "admm", "admm_fixed"])
def test_traced_impossible_bounds_are_primal_infeasible(solver):
    """Concrete crossed bounds raise at the API edge; traced ones (inside jit/vmap) get a status, lane by lane.
    ADMM's fixed-iteration mode keeps the up-front status (its blocks ran on and ended the lanes MAX_ITER)."""
    from wbqp_jax.qp import ADMM

    cfg = {"ipm": InteriorPoint(), "admm": ADMM(), "admm_fixed": ADMM(max_iter=100, fixed_iterations=True)}[solver]
    inf = np.inf
    lb = np.array([[-1.0, -1.0], [1.0, -1.0], [inf, -1.0], [-1.0, -1.0], [-1.0, -1.0]])
    ub = np.array([[1.0, 1.0], [0.0, 1.0], [inf, 1.0], [1.0, 1.0], [1.0, -inf]])
    l = np.array([[-inf], [-inf], [-inf], [2.0], [-inf]])
    u = np.array([[inf], [inf], [inf], [1.0], [inf]])
    qp = QP(P=np.broadcast_to(np.eye(2), (5, 2, 2)), q=np.tile([2.0, -2.0], (5, 1)),
            C=np.ones((5, 1, 2)), l=l, u=u, lb=lb, ub=ub)
    sols = jax.jit(jax.vmap(lambda p: solve_qp(p, cfg)))(jax.tree_util.tree_map(jnp.asarray, qp))
    assert list(np.asarray(sols.status)) == [Status.SOLVED] + [Status.PRIMAL_INFEASIBLE] * 4
    assert np.all(np.isfinite(np.asarray(sols.x)))
    np.testing.assert_allclose(sols.x[0], [-1.0, 1.0], atol=1e-5)  # the good lane: both bounds active


def test_max_iter_status():
    qp, _ = planted(np.random.default_rng(17), 20, 5, 8)
    sol = jax.jit(lambda qp: solve_qp(qp, InteriorPoint(max_iter=2)))(qp)
    assert int(sol.status) == Status.MAX_ITER
    assert int(sol.iterations) == 2


# -- API-edge validation ------------------------------------------------------------------------

def test_validation_messages():
    P = np.eye(3)
    q = np.zeros(3)
    with pytest.raises(ValueError, match="Inconsistent number of variables"):
        solve_qp(QP(P=P, q=np.zeros(4)))
    with pytest.raises(ValueError, match="square"):
        solve_qp(QP(P=np.zeros((3, 4))))
    with pytest.raises(ValueError, match="Cannot infer"):
        solve_qp(QP())
    with pytest.raises(ValueError, match="A and QP.b come together"):
        solve_qp(QP(P=P, A=np.ones((1, 3))))
    with pytest.raises(ValueError, match="rows but QP.b"):
        solve_qp(QP(P=P, A=np.ones((2, 3)), b=np.ones(3)))
    with pytest.raises(ValueError, match="batch axis"):
        solve_qp(QP(P=np.stack([P, P]), q=np.stack([q, q])))
    with pytest.raises(ValueError, match=r"jnp.full\(size, 0.0\)"):
        solve_qp(QP(P=P, lb=0.0))
    with pytest.raises(ValueError, match="lower bounds must not exceed"):
        solve_qp(QP(P=P, lb=np.ones(3), ub=np.zeros(3)))
    with pytest.raises(ValueError, match=r"QP.l\[1\]"):
        solve_qp(QP(P=P, C=np.eye(3), l=np.array([0.0, 2.0, 0.0]), u=np.ones(3)))
    with pytest.raises(ValueError, match="NaN"):
        solve_qp(QP(P=P, q=np.array([0.0, np.nan, 0.0])))
    with pytest.raises(ValueError, match="only the bounds"):
        solve_qp(QP(P=P, q=np.array([0.0, np.inf, 0.0])))
    with pytest.raises(ValueError, match="QP.lb holds object values, not numbers"):  # not numpy's isnan TypeError
        solve_qp(QP(P=P, lb=np.array([None, 0.0, None], dtype=object)))
    with pytest.raises(ValueError, match="QP.q holds <U1 values"):
        solve_qp(QP(P=P, q=["a", "b", "c"]))
    with pytest.raises(ValueError, match="QP.q is complex"):
        solve_qp(QP(P=P, q=np.array([1j, 0.0, 0.0])))
    with pytest.raises(ValueError, match="give C as well"):
        solve_qp(QP(P=P, l=np.zeros(3)))
    with pytest.raises(ValueError, match="not symmetric"):
        solve_qp(QP(P=np.triu(np.ones((3, 3)))))
    with pytest.raises(ValueError, match="not positive semidefinite"):
        solve_qp(QP(P=np.diag([1.0, -1.0, 0.0]), lb=-np.ones(3), ub=np.ones(3)))
    M = np.random.default_rng(0).normal(size=(2, 30))  # rank 2: eigenvalues ~ -1e-15 are round-off, accepted
    assert int(solve_qp(QP(P=M.T @ M, q=np.ones(30), lb=-np.ones(30), ub=np.ones(30))).status) == Status.SOLVED
    with pytest.raises(TypeError, match="InteriorPoint"):
        solve_qp(QP(P=P), solver="ipm")
    with pytest.raises(ValueError, match="max_iter"):
        InteriorPoint(max_iter=0)
    with pytest.raises(ValueError, match="cost_ratio"):
        InteriorPoint(cost_ratio=0.0)
    with pytest.raises(ValueError, match="augment"):
        InteriorPoint(augment=-1.0)
    with pytest.raises(ValueError, match=r"float16.*astype\(jnp.float32\)"):
        solve_qp(QP(P=jnp.eye(3, dtype=jnp.float16), q=jnp.ones(3, jnp.float16)))


def test_scipy_sparse_matrices_are_taken_dense():
    """QP test sets (Maros–Meszaros converters, qpbenchmark) ship P, A and C as scipy.sparse matrices;
    they gave an obscure TypeError from np.isnan."""
    import scipy.sparse as sp

    qp, star = planted(np.random.default_rng(3), 6, 2, 3)
    sparse = qp.replace(P=sp.csc_matrix(qp.P), A=sp.csr_matrix(qp.A), C=sp.coo_matrix(qp.C))
    sol = solve_qp(sparse)
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, solve_qp(qp).x, rtol=0, atol=1e-12)


def test_a_problem_too_large_for_memory_is_refused_before_anything_is_allocated(monkeypatch):
    """The solvers are dense: a test set's large sparse problem (Maros–Meszaros has n up to 90 000) would
    be expanded to dense matrices and the process killed out of memory mid-solve. It is refused up front,
    before a scipy.sparse matrix is expanded, in proportion to the dtype's size."""
    import scipy.sparse as sp

    from wbqp_jax.qp import kkt

    monkeypatch.setattr(kkt, "_memory_limit", lambda: (2**30, "the test's 1 GiB"))
    n = 20_000  # 4 × 8 B × n (n + 1) = 12 GiB at least
    big = QP(P=sp.identity(n, format="csc"), q=np.zeros(n), A=sp.csr_matrix(np.ones((1, n))), b=np.ones(1))
    with pytest.raises(ValueError, match=r"n=20000, m_eq=1, m_in=0\) needs at least 12 GiB.*1 GiB of the test's.*sparse solver"):
        solve_qp(big)
    with pytest.raises(ValueError, match="needs at least"):  # traced too: shapes are static
        jax.jit(solve_qp)(QP(q=jnp.zeros(n), lb=jnp.zeros(n)))
    fits = QP(P=sp.identity(3, format="csc"), q=np.ones(3), lb=np.zeros(3))
    assert int(solve_qp(fits).status) == Status.SOLVED
    C = np.random.default_rng(0).standard_normal((12_000, 4))  # tall: memory grows as n (n + m), not (n + m)²
    tall = QP(P=np.eye(4), q=np.ones(4), C=C, l=-np.ones(12_000), u=np.ones(12_000))
    assert int(solve_qp(tall).status) == Status.SOLVED


def test_float64_numpy_input_without_x64_runs_in_float32_without_a_warning():
    """NumPy / list input is float64; without jax_enable_x64 it runs in float32 as jnp.asarray would.
    jnp.result_type of the float64 dtypes warned ("Explicitly requested dtype float64 ...") on every call."""
    import warnings

    with jax.enable_x64(False), warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = solve_qp(QP(P=[[2.0, 0.0], [0.0, 2.0]], q=[2.0, -4.0], lb=np.zeros(2), ub=np.ones(2)))
    assert sol.x.dtype == jnp.float32 and int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, [0.0, 1.0], atol=1e-4)
