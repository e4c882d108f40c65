"""Derivatives of solve_qp: every field vs central finite differences (float64), vmap∘grad, forward mode."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _qp_fixtures import planted, stack
from wbqp_jax import QP, Status
from wbqp_jax.qp import Implicit, InteriorPoint, Relaxed, solve_qp

FIELDS = ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")
SOLVER = InteriorPoint(tol=1e-12, max_iter=80)


def _problem(seed=0):
    qp, _ = planted(np.random.default_rng(seed), 6, 2, 4, n_active_in=2, n_active_box=2)
    return qp


def _weights(qp, seed=1):
    rng = np.random.default_rng(seed)
    n, me, mi = qp.q.shape[0], qp.b.shape[0], qp.l.shape[0]
    return dict(x=rng.standard_normal(n), y=rng.standard_normal(me), z=rng.standard_normal(mi),
                z_box=rng.standard_normal(n))


def _loss_fn(diff=None):
    def loss(qp, w):
        sol = solve_qp(qp, SOLVER, diff=diff)
        return (jnp.dot(w["x"], sol.x) + jnp.dot(w["y"], sol.y) + jnp.dot(w["z"], sol.z)
                + jnp.dot(w["z_box"], sol.z_box))
    return loss


loss = jax.jit(_loss_fn())
grad = jax.jit(jax.grad(_loss_fn()))


def _direction(rng, name, value):
    d = rng.standard_normal(value.shape)
    if name == "P":
        d = d + d.T
    if name in ("l", "u", "lb", "ub"):
        d = np.where(np.isfinite(value), d, 0.0)
    return d


@pytest.mark.parametrize("field", FIELDS)
def test_gradient_matches_central_differences(field):
    qp = _problem()
    w = _weights(qp)
    g = grad(qp, w)
    gf = np.asarray(getattr(g, field))
    assert np.all(np.isfinite(gf))
    rng = np.random.default_rng(hash(field) % 2**32)
    base = getattr(qp, field)
    eps = 1e-6
    for _ in range(3):
        d = _direction(rng, field, base)
        plus = float(loss(qp.replace(**{field: base + eps * d}), w))
        minus = float(loss(qp.replace(**{field: base - eps * d}), w))
        fd = (plus - minus) / (2 * eps)
        an = float(np.sum(np.where(np.isfinite(base), gf * d, 0.0)))
        assert abs(fd - an) <= 1e-5 * max(1.0, abs(fd)), (field, fd, an)
    if field in ("l", "u", "lb", "ub"):
        # infinite bounds carry no gradient
        assert np.all(gf[~np.isfinite(base)] == 0.0)


def test_active_bound_gradients_are_the_active_set_derivative():
    # min ½‖x − a‖² s.t. x ≤ ub: x = min(a, ub) -> dx/da = 1 where inactive, dx/dub = 1 where active
    a = np.array([0.5, 2.0, -1.0])
    ub = np.array([1.0, 1.0, 1.0])

    def f(q, ub):
        return solve_qp(QP(P=np.eye(3), q=q, ub=ub), SOLVER).x

    Jq = jax.jit(jax.jacrev(f, argnums=0))(-a, ub)
    Ju = jax.jit(jax.jacrev(f, argnums=1))(-a, ub)
    np.testing.assert_allclose(Jq, -np.diag([1.0, 0.0, 1.0]), atol=1e-8)
    np.testing.assert_allclose(Ju, np.diag([0.0, 1.0, 0.0]), atol=1e-8)


def test_relaxed_gradients_informative_and_consistent():
    a = np.array([0.5, 2.0, -1.0])
    ub = np.array([1.0, 1.0, 1.0])

    def f(q, diff):
        return solve_qp(QP(P=np.eye(3), q=q, ub=ub), SOLVER, diff=diff).x[1]

    exact = jax.grad(f)(-a, Implicit())
    relaxed = jax.grad(f)(-a, Relaxed(mu=1e-1))
    tiny = jax.grad(f)(-a, Relaxed(mu=1e-12))
    # exact: x₁ is pinned at its bound, no gradient w.r.t. q₁; relaxed: informative (negative: q₁↑ → x₁↓)
    assert abs(float(exact[1])) < 1e-8
    assert float(relaxed[1]) < -1e-3
    assert np.all(np.isfinite(np.asarray(relaxed)))
    np.testing.assert_allclose(tiny, exact, atol=1e-5)


def test_vmap_of_grad_matches_per_problem():
    qps = [_problem(s) for s in range(3)]
    w = _weights(qps[0])
    batched = jax.jit(jax.vmap(jax.grad(_loss_fn()), in_axes=(0, None)))(stack(qps), w)
    for i, qp in enumerate(qps):
        single = grad(qp, w)
        for name in FIELDS:
            np.testing.assert_allclose(getattr(batched, name)[i], getattr(single, name), atol=1e-9, rtol=1e-7)


def test_grad_of_failed_lane_is_zero_and_finite():
    # primal infeasible: x1 + x2 >= 2 with x <= 0.5
    qp = QP(P=np.eye(2), q=np.array([0.3, 0.1]), C=np.array([[1.0, 1.0]]), l=np.array([2.0]), u=np.array([np.inf]),
            ub=np.array([0.5, 0.5]))
    sol = solve_qp(qp)
    assert int(sol.status) == Status.PRIMAL_INFEASIBLE
    g = jax.grad(lambda q: solve_qp(qp.replace(q=q)).x.sum())(jnp.asarray(qp.q))
    np.testing.assert_array_equal(np.asarray(g), 0.0)


def _tangent(rng, qp):
    return qp.replace(**{name: _direction(rng, name, getattr(qp, name)) for name in FIELDS})


jvp_loss = jax.jit(lambda qp, t, w: jax.jvp(lambda p: _loss_fn()(p, w), (qp,), (t,)))


def test_jvp_matches_central_differences_and_the_gradient():
    # one tangent in every field at once: forward mode vs a central difference, and the dot-product
    # identity <grad, t> = jvp(t) against the reverse mode checked field by field above
    qp = _problem()
    w = _weights(qp)
    t = _tangent(np.random.default_rng(11), qp)
    value, tangent = jvp_loss(qp, t, w)
    np.testing.assert_allclose(value, loss(qp, w), rtol=1e-12)
    eps = 1e-6

    def moved(sign):
        return qp.replace(**{k: getattr(qp, k) + sign * eps * getattr(t, k) for k in FIELDS})

    fd = (float(loss(moved(1.0), w)) - float(loss(moved(-1.0), w))) / (2 * eps)
    assert abs(fd - float(tangent)) <= 1e-5 * max(1.0, abs(fd)), (fd, float(tangent))
    g = grad(qp, w)
    dot = sum(float(np.sum(np.where(np.isfinite(getattr(qp, k)), np.asarray(getattr(g, k)) * getattr(t, k), 0.0)))
              for k in FIELDS)
    np.testing.assert_allclose(float(tangent), dot, rtol=1e-9, atol=1e-12)


def test_jacfwd_equals_jacrev_at_active_bounds():
    a = np.array([0.5, 2.0, -1.0])
    ub = np.array([1.0, 1.0, 1.0])

    def f(q, ub):
        sol = solve_qp(QP(P=np.eye(3), q=q, ub=ub), SOLVER)
        return jnp.concatenate([sol.x, sol.z_box])

    for argnum in (0, 1):
        fwd = jax.jit(jax.jacfwd(f, argnums=argnum))(-a, ub)
        rev = jax.jit(jax.jacrev(f, argnums=argnum))(-a, ub)
        np.testing.assert_allclose(fwd, rev, atol=1e-10)
    np.testing.assert_allclose(jax.jit(jax.jacfwd(f))(-a, ub)[:3], -np.diag([1.0, 0.0, 1.0]), atol=1e-8)


def test_vmap_of_jvp_matches_per_problem():
    qps = [_problem(s) for s in range(3)]
    w = _weights(qps[0])
    rng = np.random.default_rng(12)
    ts = [_tangent(rng, qp) for qp in qps]
    _, batched = jax.jit(jax.vmap(lambda qp, t: jax.jvp(lambda p: _loss_fn()(p, w), (qp,), (t,))))(stack(qps), stack(ts))
    for i, (qp, t) in enumerate(zip(qps, ts)):
        np.testing.assert_allclose(batched[i], jvp_loss(qp, t, w)[1], rtol=1e-9, atol=1e-12)


def test_jvp_of_failed_lane_is_zero_and_finite():
    qp = QP(P=np.eye(2), q=np.array([0.3, 0.1]), C=np.array([[1.0, 1.0]]), l=np.array([2.0]), u=np.array([np.inf]),
            ub=np.array([0.5, 0.5]))
    _, dx = jax.jvp(lambda q: solve_qp(qp.replace(q=q)).x, (jnp.asarray(qp.q),), (jnp.ones(2),))
    np.testing.assert_array_equal(np.asarray(dx), 0.0)


def test_hessian_matches_differences_of_the_gradient():
    # second order (forward over reverse) through a QP with one active and one inactive inequality
    rng = np.random.default_rng(0)
    L = rng.standard_normal((4, 4))
    P, C = L @ L.T + np.eye(4), rng.standard_normal((2, 4))
    l, u = np.array([0.5, -np.inf]), np.array([np.inf, 0.2])
    q = rng.standard_normal(4)

    def solution(q):
        return solve_qp(QP(P=P, q=q, C=C, l=l, u=u), SOLVER)

    sol = solution(q)
    assert abs(float(sol.z[0])) > 1e-3 and abs(float(sol.z[1])) < 1e-9, "one row active, one inactive"

    def f(q):
        return jnp.sum(jnp.sin(solution(q).x))

    H = jax.jit(jax.hessian(f))(q)
    g, eps = jax.jit(jax.grad(f)), 1e-5
    H_fd = np.stack([(g(q + eps * e) - g(q - eps * e)) / (2 * eps) for e in np.eye(4)])
    np.testing.assert_allclose(H, H_fd, atol=1e-7)
    np.testing.assert_allclose(H, H.T, atol=1e-9)


@pytest.mark.parametrize("solver", ["ipm", "admm"])
def test_hessian_with_respect_to_P_next_to_infinite_bounds(solver):
    """Second order runs forward mode through the solver's loop, where the Ruiz scaling depends on P: an
    infinite bound scaled by it had the tangent ∞ · dD = NaN, and ADMM's clip to [l̃, ũ] passed it on
    (jax.hessian with respect to P all NaN, silently)."""
    from wbqp_jax.qp import ADMM

    qp, _ = planted(np.random.default_rng(0), 5, 1, 3, n_active_in=1, n_active_box=1)
    assert not np.all(np.isfinite(qp.lb))
    cfg = SOLVER if solver == "ipm" else ADMM(tol=1e-10, max_iter=20000)
    w = np.random.default_rng(1).standard_normal(5)

    def f(p):
        return jnp.dot(w, solve_qp(qp.replace(P=jnp.asarray(qp.P) + jnp.diag(p)), cfg).x)

    p0 = jnp.zeros(5)
    H = jax.jit(jax.hessian(f))(p0)
    g, eps = jax.jit(jax.grad(f)), 1e-5
    H_fd = np.stack([(g(p0 + eps * e) - g(p0 - eps * e)) / (2 * eps) for e in np.eye(5)])
    assert np.all(np.isfinite(np.asarray(H)))
    np.testing.assert_allclose(H, H_fd, atol=1e-6)


def test_derivatives_of_an_empty_problem_are_empty():
    # a QP without variables or rows: nothing to factor, both modes return empty derivatives
    qp = QP(P=np.zeros((0, 0)), q=np.zeros(0))
    g = jax.grad(lambda q: solve_qp(qp.replace(q=q)).gap)(jnp.asarray(qp.q))
    _, dx = jax.jvp(lambda q: solve_qp(qp.replace(q=q)).x, (jnp.asarray(qp.q),), (jnp.zeros(0),))
    assert g.shape == (0,) and dx.shape == (0,)
