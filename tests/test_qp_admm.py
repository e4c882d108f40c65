"""ADMM (OSQP-style): agreement with Clarabel, statuses under vmap, fixed-iteration mode, warm start, grad."""

import jax
import jax.numpy as jnp
import numpy as np

from _qp_fixtures import clarabel_solve, kkt_residuals, mpc, objective, planted, stack, wbc_level
from test_qp_solve import _status_family
from wbqp_jax import QP, Status
from wbqp_jax.qp import ADMM, InteriorPoint, solve_qp

CFG = ADMM(tol=1e-8, max_iter=20000)
solve = jax.jit(lambda qp, ws=None: solve_qp(qp, CFG, warm_start=ws))


def test_planted_and_wbc_against_clarabel():
    rng = np.random.default_rng(21)
    qp, star = planted(rng, 20, 5, 8)
    sol = solve(qp)
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, star["x"], atol=1e-7)
    np.testing.assert_allclose(sol.z_box, star["z_box"], atol=1e-6)
    for form in ("full", "reduced"):
        qp = wbc_level(rng, form)
        sol = solve(qp)
        assert int(sol.status) == Status.SOLVED
        _, obj_ref, st = clarabel_solve(qp)
        assert st == "Solved"
        assert abs(objective(qp, sol.x) - obj_ref) <= 1e-7 * max(1.0, abs(obj_ref))
        prim, dual = kkt_residuals(qp, sol)
        assert prim <= 1e-8 and dual <= 1e-8


def test_float32_with_equality_rows():
    """float32, default ADMM, a vmapped batch of 6 planted problems (10 equality rows each) and one of 3
    linear-MPC problems: every one SOLVED, objective within 1e-3 of the float64 reference. With OSQP's
    ρ multiplier of 1e3 on equality rows, ρ_eq times float32's round-off of A x̃ entered y every
    iteration and the residuals stalled near 5e-4 (MAX_ITER); float32 uses 10 (`RHO_EQ_SCALE_F32`)."""
    rng = np.random.default_rng(5)
    f32 = jax.jit(jax.vmap(lambda p: solve_qp(p, ADMM())))
    for qps in ([planted(rng, 40, 10, 30)[0] for _ in range(6)], [mpc(rng, nx=4, T=6) for _ in range(3)]):
        sol = f32(jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), stack(qps)))
        assert np.all(np.asarray(sol.status) == Status.SOLVED), (np.asarray(sol.status), np.asarray(sol.iterations))
        for i, q in enumerate(qps):
            _, f_ref, st = clarabel_solve(q, tol=1e-10)
            assert st == "Solved"
            assert abs(objective(q, np.asarray(sol.x[i], np.float64)) - f_ref) <= 1e-3 * max(1.0, abs(f_ref)), i


def test_statuses_under_vmap():
    fam = _status_family()
    sols = jax.jit(jax.vmap(lambda qp: solve_qp(qp, ADMM(max_iter=5000))))(jax.tree_util.tree_map(jnp.asarray, stack(fam)))
    assert list(np.asarray(sols.status)) == [Status.SOLVED, Status.PRIMAL_INFEASIBLE, Status.DUAL_INFEASIBLE, Status.SOLVED]
    assert np.all(np.isfinite(np.asarray(sols.x)))
    ref = solve_qp(fam[3], InteriorPoint())
    np.testing.assert_allclose(sols.x[3], ref.x, atol=1e-6)


def test_fixed_iterations_mode():
    qp, star = planted(np.random.default_rng(22), 20, 5, 8)
    f = jax.jit(lambda qp: solve_qp(qp, ADMM(max_iter=400, check_every=25, fixed_iterations=True)))
    sol = f(qp)
    assert int(sol.iterations) == 400
    assert int(sol.status) in (Status.SOLVED, Status.MAX_ITER)
    assert np.abs(np.asarray(sol.x) - star["x"]).max() < 1e-4
    short = jax.jit(lambda qp: solve_qp(qp, ADMM(max_iter=50, check_every=25, fixed_iterations=True,
                                                 polish=False)))(qp)
    assert int(short.iterations) == 50
    assert int(short.status) == Status.MAX_ITER


def test_polish_ends_the_linear_tail():
    """50 iterations leave ADMM at MAX_ITER; the polish (active rows guessed from that iterate, one exact
    equality-constrained solve) turns the same iterate into the planted optimum, SOLVED, at float64's
    tolerance. Without it the same lane stays MAX_ITER, with the same iteration count."""
    qp, star = planted(np.random.default_rng(22), 20, 5, 8)
    run = {p: jax.jit(lambda qp, p=p: solve_qp(qp, ADMM(max_iter=50, polish=p)))(qp) for p in (False, True)}
    assert int(run[False].status) == Status.MAX_ITER
    assert int(run[True].status) == Status.SOLVED
    assert int(run[True].iterations) == int(run[False].iterations) == 50
    np.testing.assert_allclose(run[True].x, star["x"], atol=1e-7)
    assert max(float(run[True].primal_residual), float(run[True].dual_residual), float(run[True].gap)) <= 1e-8
    # the duals keep the contract's sign convention
    np.testing.assert_allclose(run[True].z_box, star["z_box"], atol=1e-6)


def test_warm_start_cuts_iterations():
    rng = np.random.default_rng(23)
    qp = wbc_level(rng, "reduced")
    sol = solve(qp)
    assert int(sol.status) == Status.SOLVED
    perturbed = qp.replace(q=qp.q * (1 + 1e-3 * rng.standard_normal(qp.q.shape)))
    cold = solve(perturbed)
    warm = solve(perturbed, sol)
    assert int(cold.status) == Status.SOLVED and int(warm.status) == Status.SOLVED
    assert int(warm.iterations) < int(cold.iterations)
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-5 * max(1.0, np.abs(np.asarray(cold.x)).max()))


def test_admm_gradient_matches_interior_point():
    qp, _ = planted(np.random.default_rng(24), 6, 2, 4, n_active_in=2, n_active_box=2)
    w = np.random.default_rng(0).standard_normal(6)

    def loss(q, solver):
        return jnp.dot(w, solve_qp(qp.replace(q=q), solver).x)

    g_admm = jax.grad(loss)(jnp.asarray(qp.q), ADMM(tol=1e-10, max_iter=20000))
    g_ipm = jax.grad(loss)(jnp.asarray(qp.q), InteriorPoint(tol=1e-12))
    np.testing.assert_allclose(g_admm, g_ipm, atol=1e-5)


def test_equality_only_and_one_variable():
    sol = solve(QP(P=np.array([[2.0]]), q=np.array([-10.0]), lb=np.array([-1.0]), ub=np.array([3.0])))
    np.testing.assert_allclose(sol.x, [3.0], atol=1e-7)
    np.testing.assert_allclose(sol.z_box, [4.0], atol=1e-6)
    rng = np.random.default_rng(25)
    n, m = 5, 2
    M = rng.standard_normal((n, n))
    P, q, A, b = M @ M.T + np.eye(n), rng.standard_normal(n), rng.standard_normal((m, n)), rng.standard_normal(m)
    ref = np.linalg.solve(np.block([[P, A.T], [A, np.zeros((m, m))]]), np.concatenate([-q, b]))
    sol = solve(QP(P=P, q=q, A=A, b=b))
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, ref[:n], atol=1e-7)
