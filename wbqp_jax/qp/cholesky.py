"""Cholesky factors of the small dense step matrices, and solves with them.

Two methods, the same contract (`factor(M, method)` then `solve(F, r)`, F a `Factor`):

- ``"xla"``: `jnp.linalg.cholesky` and triangular solves. On the CPU that is LAPACK, the fastest
  there is at batch 1. Under `vmap` on a GPU it lowers to cuSOLVER's batched potrf and cuBLAS'
  batched trsm, which run a 68-square factor per lane far below the card's bandwidth.
- ``"fused"``: one Pallas (Triton) kernel per matrix that keeps the whole matrix in registers,
  factors it right-looking (one rank-1 update per column) and inverts the factor by forward
  substitution in the same kernel, returning W = L⁻¹. A solve is then two matrix products,
  x = Wᵀ (W r), which batch well on a GPU. Under `vmap` the kernel's grid gets one program per lane.
  Triton blocks are powers of two, so M is padded with an identity block to the next one (68 → 128).
  Off the GPU the kernel runs in Pallas' interpreter (slow; it exists so the CPU tests can check it).

Forming L⁻¹ costs no accuracy that matters here: the forward error of Wᵀ W r and of two triangular
solves are both O(κ(M) ε), and the float32 interior point refines every Newton solve against the
unboosted matrix anyway. A pivot ≤ 0 (M not positive definite) gives NaN in both methods, which the
interior point reports as NUMERICAL_ERROR.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from wbqp_jax._pytree import pytree_dataclass, static_field

METHODS = ("xla", "fused")
HIGHEST = lax.Precision.HIGHEST


@pytree_dataclass
class Factor:
    """A factor of an SPD matrix M: its lower Cholesky factor L ("xla") or W = L⁻¹ ("fused")."""

    T: jax.Array
    method: str = static_field()


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"unknown Cholesky method {method!r}; use one of {METHODS}")
    return method


def factor(M: jax.Array, method: str = "xla") -> Factor:
    """Factor the symmetric positive definite M (only its lower triangle is read)."""
    check_method(method)
    if method == "xla" or M.shape[-1] == 0:
        return Factor(jnp.linalg.cholesky(M, symmetrize_input=False), "xla")
    return Factor(_inverse_factor(M), "fused")


def solve(F: Factor, r: jax.Array) -> jax.Array:
    """M⁻¹ r for a vector or a matrix r."""
    if F.method == "xla":
        return jax.scipy.linalg.cho_solve((F.T, True), r)
    W = F.T
    return jnp.matmul(W.T, jnp.matmul(W, r, precision=HIGHEST), precision=HIGHEST)


# ----------------------------------------------------------------------------------------------
# The fused kernel.


def _padded(n: int) -> int:
    return max(16, 1 << (n - 1).bit_length())


def _warps(N: int) -> int:
    # Two N-square float32 blocks live in registers; 8 warps give ≤ 64 registers a thread at N = 128.
    return 4 if N <= 32 else (8 if N <= 128 else 16)


def _kernel(m_ref, w_ref):
    A = m_ref[...]
    N = A.shape[0]
    zero = jnp.zeros((), A.dtype)
    row = lax.broadcasted_iota(jnp.int32, (N, N), 0)
    col = lax.broadcasted_iota(jnp.int32, (N, N), 1)
    idx = lax.broadcasted_iota(jnp.int32, (N,), 0)

    # Registers cannot be indexed by a traced k, so column k is read by a masked reduction (N² work,
    # the same order as the rank-1 update it feeds).
    def chol_step(k, A):
        a = jnp.sum(jnp.where(col == k, A, zero), axis=1)           # A[:, k]
        pivot = jnp.sum(jnp.where(idx == k, a, zero))
        lk = jnp.where(idx >= k, a * lax.rsqrt(pivot), zero)         # L[:, k]
        t = jnp.where(idx > k, lk, zero)
        A = A - t[:, None] * t[None, :]
        return jnp.where(col == k, lk[:, None], A)

    A = lax.fori_loop(0, N, chol_step, A)
    L = jnp.where(col <= row, A, zero)

    # Rows of W = L⁻¹ by forward substitution: W[k] = (e_k − Σ_{j<k} L[k, j] W[j]) / L[k, k].
    def inv_step(k, W):
        lrow = jnp.sum(jnp.where(row == k, L, zero), axis=0)        # L[k, :]
        lkk = jnp.sum(jnp.where(idx == k, lrow, zero))
        lower = jnp.where(idx < k, lrow, zero)
        acc = jnp.sum(lower[:, None] * W, axis=0)
        wk = (jnp.where(idx == k, 1.0, 0.0).astype(A.dtype) - acc) / lkk
        return jnp.where(row == k, wk[None, :], W)

    w_ref[...] = lax.fori_loop(0, N, inv_step, jnp.zeros_like(L))


def _inverse_factor(M: jax.Array, num_warps: int | None = None) -> jax.Array:
    n = M.shape[-1]
    N = _padded(n)
    Mp = jnp.eye(N, dtype=M.dtype).at[:n, :n].set(M) if N != n else M
    W = _pallas(N, M.dtype, jax.default_backend() != "gpu", num_warps or _warps(N))(Mp)
    return W[:n, :n]


@functools.lru_cache(maxsize=None)
def _pallas(N: int, dtype, interpret: bool, num_warps: int):
    from jax.experimental import pallas as pl

    params = {}
    if not interpret:
        from jax.experimental.pallas import triton as plt

        params["compiler_params"] = plt.CompilerParams(num_warps=num_warps)
    return pl.pallas_call(
        _kernel, out_shape=jax.ShapeDtypeStruct((N, N), dtype), interpret=interpret, **params
    )
