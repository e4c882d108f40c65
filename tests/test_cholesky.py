"""The step-matrix factorizations (`wbqp_jax.qp.cholesky`): the Pallas kernels against NumPy and LAPACK.

On this CPU the Pallas kernels (the fused factor, the row sweeps of "triton") run in their interpreter:
the same programs (padding, masked row and column reads, the substitutions), so these tests check their
arithmetic; their speed is a GPU matter (benchmarks/cholesky.py, benchmarks/hierarchy.py --cholesky).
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
            for m in ("xla", "fused")}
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

    g = {m: np.asarray(jax.jit(jax.grad(loss), static_argnums=1)(qp.q, m)) for m in ("xla", "fused")}
    np.testing.assert_allclose(g["fused"], g["xla"], rtol=1e-5, atol=1e-8 * np.max(np.abs(g["xla"])))


def _lower_with_garbage(rng, batch, n, dtype):
    """Cholesky factors of SPD matrices, with junk above the diagonal (the sweeps must not read it)."""
    L = np.linalg.cholesky(_spd(rng, batch, n, 1e3))
    return L, (L + np.triu(np.full((n, n), 7.0), 1)).astype(dtype)


@pytest.mark.parametrize("n,block", [(1, 8), (7, 8), (8, 8), (9, 4), (16, 1), (33, 8)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_row_sweep_kernels_match_numpy(n, block, dtype):
    # sizes below, at and past a power of two and past a whole block: padded vectors, a partial last block
    rng = np.random.default_rng(10 * n + block)
    L, L_in = _lower_with_garbage(rng, 3, n, dtype)
    r = rng.standard_normal((3, n))
    sweep = jax.jit(jax.vmap(lambda L, r: tuple(
        cholesky.sweep_kernel(kind, L, r, block=block, interpret=True) for kind in ("forward", "backward"))))
    fwd, bwd = (np.asarray(v, np.float64) for v in sweep(jnp.asarray(L_in), jnp.asarray(r, dtype)))
    ref_f = np.linalg.solve(L, r[..., None])[..., 0]
    ref_b = np.linalg.solve(L.transpose(0, 2, 1), r[..., None])[..., 0]
    tol = 1e-12 if dtype == np.float64 else 1e-5
    np.testing.assert_allclose(fwd, ref_f, rtol=0, atol=tol * np.max(np.abs(ref_f)))
    np.testing.assert_allclose(bwd, ref_b, rtol=0, atol=tol * np.max(np.abs(ref_b)))


@pytest.mark.parametrize("n,m,columns", [(1, 1, 8), (9, 3, 8), (17, 6, 8), (20, 19, 8), (33, 48, 16)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_column_sweep_kernel_matches_numpy(n, m, columns, dtype):
    # Y = L⁻¹Aᵀ of the Schur step: one column block, several, a partial last one, more columns than rows
    rng = np.random.default_rng(100 * n + m)
    L, L_in = _lower_with_garbage(rng, 2, n, dtype)
    R = rng.standard_normal((2, n, m))
    X = jax.jit(jax.vmap(lambda L, R: cholesky.sweep_columns_kernel(L, R, columns=columns, interpret=True)))(
        jnp.asarray(L_in), jnp.asarray(R, dtype))
    ref = np.linalg.solve(L, R)
    tol = 1e-12 if dtype == np.float64 else 1e-5
    assert X.shape == R.shape and X.dtype == dtype
    np.testing.assert_allclose(np.asarray(X, np.float64), ref, rtol=0, atol=tol * np.max(np.abs(ref)))


def test_row_sweep_of_a_failed_factor_is_nan():
    # A failed Cholesky leaves NaN in L: the sweep must carry it (the interior point reads NaN as a
    # failed step), never turn it into a finite solution.
    L = np.linalg.cholesky(_spd(np.random.default_rng(2), 1, 12, 1e2)[0])
    L[5, 5] = np.nan
    for kind in ("forward", "backward"):
        x = cholesky.sweep_kernel(kind, jnp.asarray(L), jnp.ones(12), interpret=True)
        assert np.isnan(np.asarray(x)).any(), kind
    X = cholesky.sweep_columns_kernel(jnp.asarray(L), jnp.ones((12, 3)), interpret=True)
    assert np.isnan(np.asarray(X)).any(axis=0).all()


def test_triton_is_the_xla_program_off_a_gpu():
    # On this CPU "triton" must lower to XLA's triangular solves only (no Pallas call) and give
    # bit-identical solves.
    rng = np.random.default_rng(4)
    M = jnp.asarray(_spd(rng, 4, 10, 1e2))
    r = jnp.asarray(rng.standard_normal((4, 10)))
    run = {m: jax.jit(jax.vmap(lambda M, r, m=m: (cholesky.solve(cholesky.factor(M, m), r),
                                                  cholesky.forward(cholesky.factor(M, m), jnp.outer(r, r)[:, :3]))))
           for m in ("xla", "triton")}
    calls = [ln for ln in run["triton"].lower(M, r).compile().as_text().splitlines() if "custom-call(" in ln]
    assert not [ln for ln in calls if "triton" in ln.split("metadata=")[0].lower()]
    for a, b in zip(run["triton"](M, r), run["xla"](M, r)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_default_interior_point_is_triton_and_equals_xla_here():
    assert InteriorPoint().cholesky == "triton"
    qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a[0]), wbc_batch(7, 1, "reduced"))
    a, b = (jax.jit(lambda p, m=m: solve_qp(p, InteriorPoint(cholesky=m)))(qp) for m in ("xla", "triton"))
    assert int(a.status) == int(b.status) == Status.SOLVED and int(a.iterations) == int(b.iterations)
    np.testing.assert_array_equal(np.asarray(a.x), np.asarray(b.x))


@pytest.mark.parametrize("method", ["triton", "fused"])
@pytest.mark.parametrize("order", ["grad", "jacfwd", "hessian"])
def test_derivatives_through_pallas_solves_equal_xla(order, method):
    # Pallas calls have no transpose or batched JVP: the kernels carry their own derivative rules (by
    # XLA's solves and products), which second-order derivatives of the solvers reach (test_qp_grad.py).
    rng = np.random.default_rng(8)
    M, r, R = jnp.asarray(_spd(rng, 1, 6, 1e2)[0]), jnp.asarray(rng.standard_normal(6)), jnp.asarray(rng.standard_normal((6, 2)))

    def f(p, m):
        F = cholesky.factor(M + jnp.diag(p), m)
        return (jnp.sum(jnp.sin(cholesky.forward(F, R))) + jnp.sum(jnp.cos(cholesky.solve(F, r)))
                + jnp.sum(jnp.sin(cholesky.backward(F, r))))

    op = {"grad": jax.grad, "jacfwd": jax.jacfwd, "hessian": jax.hessian}[order]
    d = {m: np.asarray(jax.jit(op(lambda p, m=m: f(p, m)))(jnp.full(6, 0.1))) for m in ("xla", method)}
    np.testing.assert_allclose(d[method], d["xla"], rtol=1e-9, atol=1e-12 * np.max(np.abs(d["xla"])))
