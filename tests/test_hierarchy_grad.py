"""Gradients through the cascade (vs central finite differences) on a small synthetic robot."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _hierarchy_fixtures import synthetic_terms
from wbqp_jax.hierarchy import Stack, solve_hierarchy
from wbqp_jax.qp.problem import Status
from wbqp_jax.qp.solvers import InteriorPoint
from wbqp_jax.tasks import TaskTerms

N_J = 10
LEVELS = (("contact_0",), ("com",), ("posture",))  # support 1 is active but carries no task


def _setup(**stack_options):
    t = synthetic_terms(21, n_j=N_J, mu=0.5)
    # tight torque limits so that some are active at the solution
    t = t.replace(tau_min=t.tau_min * 0.3, tau_max=t.tau_max * 0.3)
    rng = np.random.default_rng(3)
    nv = N_J + 6
    J_com = np.zeros((3, nv))
    J_com[:, 6:] = rng.standard_normal((3, N_J))
    tasks = {
        "contact_0": TaskTerms(J=t.J_s[0], b=jnp.zeros(6)),
        "com": TaskTerms(J=jnp.asarray(J_com), b=jnp.asarray([0.5, -0.3, 1.0])),
        "posture": TaskTerms(J=jnp.eye(nv)[6:], b=jnp.asarray(rng.standard_normal(N_J) * 2.0)),
    }
    stack = Stack(LEVELS, solver=InteriorPoint(tol=1e-9, max_iter=200), pin_tol=1e-5, **stack_options)
    c = jnp.asarray(rng.standard_normal(N_J))

    def loss(bs, terms):
        tt = {k: v.replace(b=bs[k]) for k, v in tasks.items()}
        s = solve_hierarchy(stack, terms, tt)
        return jnp.dot(c, s.tau) + 0.1 * jnp.sum(s.lam**2) * 1e-3, s

    f = jax.jit(lambda bs, terms: loss(bs, terms)[0])
    g = jax.jit(jax.grad(lambda bs, terms: loss(bs, terms)[0]))
    sol = jax.jit(lambda bs, terms: loss(bs, terms)[1])
    bs = {k: v.b for k, v in tasks.items()}
    return t, bs, f, g, sol


@pytest.fixture(scope="module")
def setup():
    return _setup()


def test_active_sets_are_exercised(setup):
    t, bs, f, g, sol = setup
    s = sol(bs, t)
    assert np.all(np.asarray(s.status) == Status.SOLVED)
    at_bound = np.minimum(np.abs(s.tau - t.tau_max), np.abs(s.tau - t.tau_min)) < 1e-6
    assert at_bound.sum() >= 1, "no torque bound active: the test would not exercise them"
    lam = np.asarray(s.lam).ravel()
    assert np.sum(lam < 1e-6) >= 1 and np.sum(lam > 1e-3) >= 1, "no friction bound active"
    # the com level is met (so its target reaches tau through its pins), posture is not (limits)
    assert float(s.task_error[1]) < 1e-3 and float(s.task_error[2]) > 1e-1


def _check_against_finite_differences(setup, steps=(1e-6,)):
    """Every target entry's gradient vs a central difference with the first of `steps` that agrees (a
    further step only guards against the ± solves stopping at different iterations, a jump of ~1e-8)."""
    t, bs, f, g, sol = setup
    grad = g(bs, t)

    def fd(name, i, h):
        e = jnp.zeros_like(bs[name]).at[i].set(h)
        return float((f({**bs, name: bs[name] + e}, t) - f({**bs, name: bs[name] - e}, t)) / (2 * h))

    for name in ("contact_0", "com", "posture"):
        for i in range(bs[name].shape[0]):
            an = float(grad[name][i])
            fds = []
            for h in steps:
                fds.append(fd(name, i, h))
                if abs(an - fds[-1]) <= 1e-4 * max(1.0, abs(fds[-1])):
                    break
            else:
                raise AssertionError((name, i, an, fds))
    # the upper levels' targets reach tau only through the pinned b* of lower levels: nonzero gradients
    assert float(jnp.max(jnp.abs(grad["com"]))) > 1e-3
    assert float(jnp.max(jnp.abs(grad["contact_0"]))) > 1e-3


def test_gradient_matches_finite_differences(setup):
    _check_against_finite_differences(setup)


def test_orthogonal_pins_gradient_matches_finite_differences():
    """`Stack.orthogonal_pins`: the rotation U is held constant (stop_gradient), the pins' J_c and b*
    carry the derivative; at this solution's active set the result is the exact derivative."""
    setup = _setup(orthogonal_pins=True)
    assert np.all(np.asarray(setup[4](setup[1], setup[0]).status) == Status.SOLVED)
    _check_against_finite_differences(setup, steps=(1e-6, 1e-7))


def test_gradient_with_respect_to_terms_is_finite(setup):
    t, bs, f, g, sol = setup
    gt = jax.jit(jax.grad(lambda terms: f(bs, terms)))(t)
    for name in ("H", "bias", "J_s", "X"):
        assert np.all(np.isfinite(np.asarray(getattr(gt, name))))
    # directional check on the bias (gravity) direction
    d = jnp.asarray(np.random.default_rng(5).standard_normal(t.bias.shape))
    h = 1e-6
    fd = (f(bs, t.replace(bias=t.bias + h * d)) - f(bs, t.replace(bias=t.bias - h * d))) / (2 * h)
    assert abs(float(jnp.dot(gt.bias, d) - fd)) <= 1e-4 * max(1.0, abs(float(fd)))


def test_forward_mode_equals_reverse_mode(setup):
    """jax.jacfwd through the whole cascade (the QP's tangent rule at every level) equals jax.jacrev."""
    t, bs, f, g, sol = setup

    def tau(com_target):
        return sol({**bs, "com": com_target}, t).tau

    fwd = jax.jit(jax.jacfwd(tau))(bs["com"])
    rev = jax.jit(jax.jacrev(tau))(bs["com"])
    assert float(jnp.max(jnp.abs(rev))) > 1e-3
    np.testing.assert_allclose(fwd, rev, rtol=1e-8, atol=1e-10)
