"""Friction pyramid V, wrench maps X, the contact map and support masks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import nnls

from wbqp_jax import contact


@pytest.mark.parametrize("n_faces", [3, 4, 5, 8])
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_pyramid_edges_on_the_cone(n_faces, mu):
    V = np.asarray(contact.friction_pyramid(mu, n_faces))
    assert V.shape == (3, n_faces)
    np.testing.assert_allclose(np.linalg.norm(V, axis=0), 1.0, atol=1e-14)
    # every edge lies on the Coulomb cone ‖f_t‖ = μ f_n, evenly spread around the normal
    np.testing.assert_allclose(np.linalg.norm(V[:2], axis=0), mu * V[2], atol=1e-14)
    np.testing.assert_allclose(V[:2].sum(axis=1), 0.0, atol=1e-14)
    ang = np.sort(np.mod(np.arctan2(V[1], V[0]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / n_faces, atol=1e-12)


def test_four_faces_are_diagonals():
    V = np.asarray(contact.friction_pyramid(0.5, 4))
    t = V[:2] / V[2]
    np.testing.assert_allclose(np.abs(t), 0.5 / np.sqrt(2), atol=1e-14)
    assert {tuple(np.sign(c)) for c in t.T} == {(1, 1), (-1, 1), (-1, -1), (1, -1)}


@pytest.mark.parametrize("n_faces", [3, 4, 6])
def test_pyramid_is_an_inner_approximation(n_faces):
    """V λ (λ ≥ 0) stays inside ‖f_t‖ ≤ μ f_n and covers the inscribed cone of radius μ cos(π/N_F)."""
    mu = 0.8
    V = np.asarray(contact.friction_pyramid(mu, n_faces))
    rng = np.random.default_rng(0)
    f = V @ rng.uniform(0, 1, size=(n_faces, 200))
    assert np.all(np.linalg.norm(f[:2], axis=0) <= mu * f[2] + 1e-12)
    r = mu * np.cos(np.pi / n_faces) * 0.999
    for th in np.linspace(0, 2 * np.pi, 17):
        target = np.array([r * np.cos(th), r * np.sin(th), 1.0])
        lam, res = nnls(V, target)
        assert res < 1e-9, (th, res)
    outside = np.array([mu * 1.01, 0.0, 1.0])  # just outside the cone: not representable
    assert nnls(V, outside)[1] > 1e-4


def test_pyramid_custom_normal_and_traced_mu():
    n = np.array([0.3, -0.2, 1.0])
    n = n / np.linalg.norm(n)
    V = np.asarray(contact.friction_pyramid(0.6, 5, normal=n))
    np.testing.assert_allclose(V.T @ n, 1 / np.sqrt(1 + 0.6**2), atol=1e-14)
    # mu is traced: differentiable and no retrace
    g = jax.grad(lambda mu: contact.friction_pyramid(mu, 4)[0, 0])(0.5)
    assert np.isfinite(g) and g != 0
    with pytest.raises(ValueError, match="n_faces >= 3"):
        contact.friction_pyramid(0.5, 2)


def test_wrench_maps():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(2, 4, 3))
    o = rng.normal(size=(2, 3))
    f = rng.normal(size=(2, 4, 3))
    X = np.asarray(contact.wrench_maps(jnp.asarray(p), jnp.asarray(o)))
    assert X.shape == (2, 4, 6, 3)
    for i in range(2):
        for j in range(4):
            w = X[i, j] @ f[i, j]
            np.testing.assert_allclose(w[:3], np.cross(p[i, j] - o[i], f[i, j]), atol=1e-14)
            np.testing.assert_allclose(w[3:], f[i, j], atol=1e-14)


def test_support_wrenches_and_contact_map():
    rng = np.random.default_rng(2)
    n_s, n_p, n_f = 2, 4, 4
    X = contact.wrench_maps(jnp.asarray(rng.normal(size=(n_s, n_p, 3))), jnp.asarray(rng.normal(size=(n_s, 3))))
    V = contact.friction_pyramid(0.7, n_f)
    lam = jnp.asarray(rng.uniform(size=(n_s, n_p, n_f)))
    F = np.asarray(contact.support_wrenches(X, V, lam))
    ref = np.stack([sum(np.asarray(X[i, j]) @ (np.asarray(V) @ np.asarray(lam[i, j])) for j in range(n_p)) for i in range(n_s)])
    np.testing.assert_allclose(F, ref, atol=1e-13)
    W = np.asarray(contact.contact_map(X, V))
    assert W.shape == (6 * n_s, n_s * n_p * n_f)
    np.testing.assert_allclose(W @ np.asarray(lam).ravel(), F.ravel(), atol=1e-13)
    # block-diagonal: support 0's λ never reaches support 1's wrench rows
    assert np.all(W[6:, : n_p * n_f] == 0) and np.all(W[:6, n_p * n_f :] == 0)


def test_lambda_upper_bound_masks_inactive_supports():
    ub = np.asarray(contact.lambda_upper_bound(jnp.array([1.0, 0.0]), 4, 4))
    assert ub.shape == (32,)
    assert np.all(np.isinf(ub[:16])) and np.all(ub[16:] == 0)
    traced = jax.jit(lambda a: contact.lambda_upper_bound(a, 4, 4))
    np.testing.assert_array_equal(traced(jnp.array([0.0, 1.0])), ub[::-1])
