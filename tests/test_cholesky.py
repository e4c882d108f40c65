"""The step-matrix factorizations (`wbqp_jax.qp.cholesky`): the fused kernel against NumPy and LAPACK.

On this CPU the Pallas kernel runs in its interpreter: the same program (padding, masked column reads,
forward substitution), so these tests check its arithmetic; its speed is a GPU matter
(benchmarks/cholesky.py, benchmarks/hierarchy.py --cholesky fused).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _qp_fixtures import wbc_batch
from wbqp_jax import Status
from wbqp_jax.qp import InteriorPoint, cholesky, solve_qp


def _spd(rng, batch, n, cond):
    Q, _ = np.linalg.qr(rng.standard_normal((batch, n, n)))
    return (Q * np.logspace(0, np.log10(cond), n)) @ Q.transpose(0, 2, 1)


@pytest.mark.parametrize("n", [1, 5, 16, 17, 40])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fused_solves_match_numpy(n, dtype):
    rng = np.random.default_rng(n)
    M = _spd(rng, 3, n, 1e3)
    R = rng.standard_normal((3, n, 4))
    ref = np.linalg.solve(M, R)
    # only the lower triangle is read: garbage above the diagonal must not matter
    M_in = (np.tril(M) + np.triu(np.full((n, n), 7.0), 1)).astype(dtype)
    f = jax.jit(jax.vmap(lambda M, R: (cholesky.solve(cholesky.factor(M, "fused"), R),
                                       cholesky.solve(cholesky.factor(M, "fused"), R[:, 0]))))
    X, x = f(jnp.asarray(M_in), jnp.asarray(R, dtype))
    tol = 1e-11 if dtype == np.float64 else 2e-3
    scale = np.max(np.abs(ref))
    assert np.max(np.abs(np.asarray(X, np.float64) - ref)) <= tol * scale
    assert np.max(np.abs(np.asarray(x, np.float64) - ref[..., 0])) <= tol * scale


@pytest.mark.parametrize("method", cholesky.METHODS)
def test_forward_and_backward_halves_are_the_triangular_solves(method):
    # The Schur step uses L⁻¹ and L⁻ᵀ separately (Y = L⁻¹Aᵀ, dx = L⁻ᵀ(L⁻¹f − Y dy)).
    rng = np.random.default_rng(3)
    M = _spd(rng, 1, 9, 1e2)[0]
    L = np.linalg.cholesky(M)
    R = rng.standard_normal((9, 3))
    F = cholesky.factor(jnp.asarray(M), method)
    for r in (R, R[:, 0]):
        fwd = np.asarray(cholesky.forward(F, jnp.asarray(r)))
        bwd = np.asarray(cholesky.backward(F, jnp.asarray(r)))
        np.testing.assert_allclose(fwd, np.linalg.solve(L, r), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(bwd, np.linalg.solve(L.T, r), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.asarray(cholesky.backward(F, jnp.asarray(fwd))),
                                   np.linalg.solve(M, r), rtol=1e-9, atol=1e-11)


def test_fused_factor_is_the_inverse_cholesky_factor():
    M = _spd(np.random.default_rng(0), 1, 12, 1e2)[0]
    F = cholesky.factor(jnp.asarray(M), "fused")
    assert F.method == "fused"
    np.testing.assert_allclose(np.asarray(F.inverse), np.linalg.inv(np.linalg.cholesky(M)), atol=1e-12)


def test_not_positive_definite_gives_nan_not_garbage():
    M = jnp.asarray(np.diag([1.0, 2.0, -1.0, 3.0]))
    for method in cholesky.METHODS:
        x = cholesky.solve(cholesky.factor(M, method), jnp.ones(4))
        assert np.isnan(np.asarray(x)).any(), method


def test_empty_matrix_and_unknown_method():
    F = cholesky.factor(jnp.zeros((0, 0)), "fused")
    assert cholesky.solve(F, jnp.zeros((0,))).shape == (0,)
    with pytest.raises(ValueError, match="unknown Cholesky method"):
        cholesky.factor(jnp.eye(2), "cusolver")
    with pytest.raises(ValueError, match="cholesky='lapack'"):
        InteriorPoint(cholesky="lapack")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_interior_point_with_fused_factor_matches_xla(dtype):
    """The same WBC levels with either factorization: every lane SOLVED, the same iterations up to
    one, and the same solution to the solver's tolerance."""
    qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), wbc_batch(5, 8, "reduced"))
    sols = {m: jax.jit(jax.vmap(lambda p, m=m: solve_qp(p, InteriorPoint(cholesky=m))))(qp)
            for m in cholesky.METHODS}
    a, b = sols["xla"], sols["fused"]
    assert np.all(np.asarray(a.status) == Status.SOLVED) and np.all(np.asarray(b.status) == Status.SOLVED)
    assert np.max(np.abs(np.asarray(a.iterations) - np.asarray(b.iterations))) <= 1
    rel = np.max(np.abs(np.asarray(a.x) - np.asarray(b.x))) / np.max(np.abs(np.asarray(a.x)))
    assert rel <= (1e-5 if dtype == np.float64 else 2e-2)


def test_gradients_with_fused_factor_match_xla():
    qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a[0]), wbc_batch(6, 1, "reduced"))
    w = jnp.asarray(np.random.default_rng(1).standard_normal(qp.q.shape))

    def loss(q, m):
        return jnp.dot(w, solve_qp(qp.replace(q=q), InteriorPoint(tol=1e-10, cholesky=m)).x)

    g = {m: np.asarray(jax.jit(jax.grad(loss), static_argnums=1)(qp.q, m)) for m in cholesky.METHODS}
    np.testing.assert_allclose(g["fused"], g["xla"], rtol=1e-5, atol=1e-8 * np.max(np.abs(g["xla"])))
