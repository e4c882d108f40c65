"""Cholesky factors of the small dense step matrices, and solves with them.

Three methods, the same contract (`factor(M, method)` then `solve(F, r)`, F a `Factor`):

- ``"xla"``: `jnp.linalg.cholesky` and triangular solves. On the CPU that is LAPACK, the fastest
  there is at batch 1. Under `vmap` on a GPU it lowers to cuSOLVER's batched potrf and cuBLAS'
  batched trsm, which run a 68-square factor per lane far below the card's bandwidth.
- ``"fused"``: one Pallas (Triton) kernel per matrix that keeps the whole matrix in registers,
  factors it right-looking (one rank-1 update per column) and builds W = L⁻¹ in the same sweep,
  returning W. A solve is x = Wᵀ (W r): a second small kernel for a vector (W read once, on chip),
  two batched matrix products for a matrix. Under `vmap` each kernel's grid gets one program per lane.
  Triton blocks are powers of two, so M is padded with an identity block to the next one (68 → 128).
  Off the GPU the kernel runs in Pallas' interpreter (slow; it exists so the CPU tests can check it).
- ``"triton"``: the factor of ``"xla"``; on a CUDA GPU each triangular solve with a vector is one
  Pallas (Triton) kernel per lane that sweeps the rows of L, reading each row once as it needs it
  (cuBLAS' batched trsm ran the cascade's vector solves at about a third of the card's bandwidth,
  benchmarks/RESULTS.md "GPU profile"), and L⁻¹R for a matrix R (the Schur step's Y = L⁻¹Aᵀ) is a
  grid of such sweeps, one per block of columns. Other matrix solves, and every solve off a CUDA GPU,
  are those of ``"xla"`` (chosen when the program is lowered, `lax.platform_dependent`), so on a CPU
  the two methods are the same program.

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

METHODS = ("xla", "fused", "triton")
HIGHEST = lax.Precision.HIGHEST


@pytree_dataclass
class Factor:
    """A factor of an n-square SPD matrix M: its lower Cholesky factor L ("xla", "triton"), or W = L⁻¹
    padded to the kernel's power-of-two size with an identity block ("fused")."""

    T: jax.Array
    method: str = static_field()
    n: int = static_field()

    @property
    def inverse(self) -> jax.Array:
        """L⁻¹ (n × n) of a fused factor."""
        return self.T[: self.n, : self.n]


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"unknown Cholesky method {method!r}; use one of {METHODS}")
    return method


def factor(M: jax.Array, method: str = "xla") -> Factor:
    """Factor the symmetric positive definite M (only its lower triangle is read)."""
    check_method(method)
    n = M.shape[-1]
    if method != "fused" or n == 0:
        return Factor(jnp.linalg.cholesky(M, symmetrize_input=False), "xla" if n == 0 else method, n)
    return Factor(_fused_inverse(M), "fused", n)


def solve(F: Factor, r: jax.Array) -> jax.Array:
    """M⁻¹ r for a vector or a matrix r.

    Fused factors solve a vector in a second kernel (Wᵀ(W r) with W read once, on chip) and a matrix
    by two batched products (its columns share W)."""
    if F.method == "xla" or (F.method == "triton" and r.ndim > 1):
        return jax.scipy.linalg.cho_solve((F.T, True), r)
    if F.method == "triton":
        return backward(F, forward(F, r))
    if r.ndim == 1:
        return _fused_solve(F.T, _pad(r, F.T.shape[-1]))[: F.n]
    return product_solve(F, r)


def forward(F: Factor, r: jax.Array) -> jax.Array:
    """L⁻¹ r (vector or matrix r): half of a solve, M⁻¹ r = L⁻ᵀ(L⁻¹ r)."""
    if F.method == "triton":
        return _sweep("forward", F.T, r)
    if F.method != "fused":
        return jax.scipy.linalg.solve_triangular(F.T, r, lower=True)
    return jnp.matmul(F.inverse, r, precision=HIGHEST)


def backward(F: Factor, r: jax.Array) -> jax.Array:
    """L⁻ᵀ r (vector or matrix r), the other half."""
    if F.method == "triton" and r.ndim == 1:
        return _sweep("backward", F.T, r)
    if F.method != "fused":
        return jax.scipy.linalg.solve_triangular(F.T, r, lower=True, trans="T")
    return jnp.matmul(F.inverse.T, r, precision=HIGHEST)


def product_solve(F: Factor, r: jax.Array) -> jax.Array:
    """M⁻¹ r = Wᵀ(W r) of a fused factor by two XLA matrix products."""
    return backward(F, forward(F, r))


# ----------------------------------------------------------------------------------------------
# The fused kernel.


def _interpret() -> bool:
    """Off a GPU the kernels run in Pallas' interpreter (Triton compiles for GPUs only)."""
    return jax.default_backend() != "gpu"


def _padded(n: int) -> int:
    return max(16, 1 << (n - 1).bit_length())


def _pad(r: jax.Array, N: int) -> jax.Array:
    """The vector r with zeros up to length N (a kernel's power-of-two block)."""
    return jnp.zeros(N, r.dtype).at[: r.shape[0]].set(r) if N != r.shape[0] else r


def _warps(N: int) -> int:
    # Two N-square blocks (A and W) live in registers: at N = 128 that is 128 float32 registers a
    # thread with 8 warps (of 255), 64 with 16. Untuned: benchmarks/cholesky.py sweeps num_warps.
    return 4 if N <= 32 else (8 if N <= 128 else 16)


def _kernel(m_ref, w_ref, *, n: int):
    """W = L⁻¹ in one sweep: L = L_1 ⋯ L_n, where L_k is the identity with column k replaced by
    column k of L, so W = L_n⁻¹ ⋯ L_1⁻¹ is built by applying each L_k⁻¹ to the rows of W as soon as
    the right-looking factorization produces that column (n dependent steps, not 2n). The padding
    block is the identity and never touched, so the sweep stops at the true size n."""
    A = m_ref[...]
    N = A.shape[0]
    zero = jnp.zeros((), A.dtype)
    row = lax.broadcasted_iota(jnp.int32, (N, N), 0)
    col = lax.broadcasted_iota(jnp.int32, (N, N), 1)
    idx = lax.broadcasted_iota(jnp.int32, (N,), 0)

    # Registers cannot be indexed by a traced k, so column k of A and row k of W are read by masked
    # reductions (N² work, the order of the rank-1 updates they feed).
    def step(k, AW):
        A, W = AW
        a = jnp.sum(jnp.where(col == k, A, zero), axis=1)           # A[:, k]
        w = jnp.sum(jnp.where(row == k, W, zero), axis=0)           # W[k, :]
        pivot = jnp.sum(jnp.where(idx == k, a, zero))
        inv_d = lax.rsqrt(pivot)
        t = jnp.where(idx > k, a * inv_d, zero)                     # L[k+1:, k]
        A = A - t[:, None] * t[None, :]
        wk = w * inv_d                                              # row k of L_k⁻¹ W
        W = jnp.where(row == k, wk[None, :], W - t[:, None] * wk[None, :])
        return A, W

    W0 = jnp.where(row == col, jnp.ones((), A.dtype), zero)
    w_ref[...] = lax.fori_loop(0, n, step, (A, W0))[1]


def _solve_kernel(w_ref, r_ref, x_ref):
    # Elementwise products and reductions only: a Triton dot would round float32 to TF32.
    W = w_ref[...]
    y = jnp.sum(W * r_ref[...][None, :], axis=1)          # W r
    x_ref[...] = jnp.sum(W * y[:, None], axis=0)          # Wᵀ y


# Pallas calls have no transpose (and no batched JVP): like the row sweeps, the fused kernels carry
# their own derivative rules, by XLA products, so jax.hessian through a solver works with them too.


@jax.custom_jvp
def _fused_inverse(M: jax.Array) -> jax.Array:
    return _inverse_factor(M)


@_fused_inverse.defjvp
def _fused_inverse_jvp(primals, tangents):
    # L = W⁻¹ and dL = L Φ(W dM Wᵀ) (Φ: lower triangle, half the diagonal; jnp.linalg.cholesky's
    # rule), so dW = −W dL W = −Φ(W dM Wᵀ) W.
    (M,), (dM,) = primals, tangents
    Wp = _fused_inverse(M)
    n = M.shape[-1]
    W = Wp[:n, :n]
    X = jnp.matmul(jnp.matmul(W, dM, precision=HIGHEST), W.T, precision=HIGHEST)
    phi = jnp.tril(X) - 0.5 * jnp.diag(jnp.diag(X))
    return Wp, jnp.zeros_like(Wp).at[:n, :n].set(-jnp.matmul(phi, W, precision=HIGHEST))


@jax.custom_jvp
def _fused_solve(Wp: jax.Array, rp: jax.Array) -> jax.Array:
    return _pallas_solve(Wp.shape[-1], Wp.dtype, _interpret())(Wp, rp)


@_fused_solve.defjvp
def _fused_solve_jvp(primals, tangents):
    # x = Wᵀ(W r): dx = dWᵀ(W r) + Wᵀ(dW r + W dr)
    (Wp, rp), (dWp, drp) = primals, tangents
    mv = functools.partial(jnp.matmul, precision=HIGHEST)
    return _fused_solve(Wp, rp), mv(dWp.T, mv(Wp, rp)) + mv(Wp.T, mv(dWp, rp) + mv(Wp, drp))


def _inverse_factor(M: jax.Array, num_warps: int | None = None) -> jax.Array:
    """W = L⁻¹ of M padded to the next power of two with an identity block (N × N)."""
    n = M.shape[-1]
    N = _padded(n)
    Mp = jnp.eye(N, dtype=M.dtype).at[:n, :n].set(M) if N != n else M
    return _pallas(n, N, M.dtype, _interpret(), num_warps or _warps(N))(Mp)


def _call(kernel, out_shape: tuple, dtype, interpret: bool, num_warps: int, **grid_specs):
    from jax.experimental import pallas as pl

    params = dict(grid_specs)
    if not interpret:
        from jax.experimental.pallas import triton as plt

        params["compiler_params"] = plt.CompilerParams(num_warps=num_warps)
    return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct(out_shape, dtype), interpret=interpret, **params)


@functools.lru_cache(maxsize=None)
def _pallas(n: int, N: int, dtype, interpret: bool, num_warps: int):
    return _call(functools.partial(_kernel, n=n), (N, N), dtype, interpret, num_warps)


@functools.lru_cache(maxsize=None)
def _pallas_solve(N: int, dtype, interpret: bool):
    return _call(_solve_kernel, (N,), dtype, interpret, _warps(N))


# ----------------------------------------------------------------------------------------------
# The row-sweep triangular solves ("triton").

SWEEP_BLOCK = 8
"""Rows of L a sweep kernel loads at once: their loads do not depend on the solution, so issuing a
block of them together hides the memory latency behind the previous block's arithmetic."""

SWEEP_WARPS = 1
"""One warp per lane: each step is a reduction over one row, cheapest within a warp."""


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _sweep(kind: str, L: jax.Array, r: jax.Array) -> jax.Array:
    """L⁻¹ r ("forward") or L⁻ᵀ r ("backward") for a vector r, or L⁻¹R for a matrix R ("forward"
    only: the Schur step's Y = L⁻¹Aᵀ): the Triton kernels on a CUDA GPU, XLA's triangular solve
    elsewhere."""
    kernel = functools.partial(sweep_kernel, kind) if r.ndim == 1 else sweep_columns_kernel
    return lax.platform_dependent(L, r, cuda=kernel, default=functools.partial(_xla_triangular, kind))


@_sweep.defjvp
def _sweep_jvp(kind, primals, tangents):
    # Pallas calls have no transpose (and no batched JVP), so derivatives never go through the
    # kernel: from L x = r (or Lᵀx = r), dx = L⁻¹(dr − dL x) (or L⁻ᵀ(dr − dLᵀx)) by XLA's solve,
    # linear in (dL, dr) and differentiable to any order. Only second-order derivatives of the
    # solvers reach this (their first order is the implicit rule of `wbqp_jax.qp.diff`).
    L, r = primals
    dL, dr = tangents
    x = _sweep(kind, L, r)
    dLx = jnp.matmul(dL if kind == "forward" else dL.T, x, precision=HIGHEST)
    return x, _xla_triangular(kind, L, dr - dLx)


def _xla_triangular(kind: str, L, r):
    return jax.scipy.linalg.solve_triangular(L, r, lower=True, trans="T" if kind == "backward" else 0)


def sweep_kernel(kind: str, L: jax.Array, r: jax.Array, *, block: int = SWEEP_BLOCK,
                 num_warps: int = SWEEP_WARPS, interpret: bool = False) -> jax.Array:
    """The row-sweep kernel itself (`interpret=True` runs it in Pallas' interpreter, for tests).

    L is read flat (row i at offset i·n) so that no padded copy of it is made; r and the result are
    padded to the next power of two, Triton's block size."""
    n = L.shape[-1]
    call = _sweep_call(kind, n, L.dtype, block, interpret, num_warps)
    return call(L.reshape(n * n), _pad(r, _padded(n)))[:n]


SWEEP_COLUMNS = 16
"""Right-hand sides one program of the column-block kernel carries (an N × 16 block: 64 registers a
thread of one warp at N = 128). Wider blocks read L fewer times but fit fewer resident programs; on an
H200 at batch 4096, 48 columns took 0.99 ms with 16 against 1.38 with 8 and 1.34 with cuBLAS' trsm
(n = 110; benchmarks/cholesky.py --forward-columns)."""


def sweep_columns_kernel(L: jax.Array, R: jax.Array, *, block: int = SWEEP_BLOCK, columns: int = SWEEP_COLUMNS,
                         num_warps: int = SWEEP_WARPS, interpret: bool = False) -> jax.Array:
    """L⁻¹R for an n × m matrix R: a grid of one program per block of `columns` columns (per lane under
    `vmap`), each sweeping the rows of L once for all its columns. R is padded to N × (blocks · columns)."""
    n, m = R.shape
    if m == 0:
        return R
    N = _padded(n)
    c = min(columns, max(2, 1 << (m - 1).bit_length()))
    nb = _cdiv(m, c)
    Rp = jnp.zeros((N, nb * c), R.dtype).at[:n, :m].set(R)
    call = _columns_call(n, N, c, nb, L.dtype, block, interpret, num_warps)
    return call(L.reshape(n * n), Rp)[:n, :m]


def _rows(l_ref, k, *, n, N, B):
    """Rows kB … kB + B − 1 of L, each masked to its lower triangle (rows past n load nothing)."""
    idx = lax.broadcasted_iota(jnp.int32, (N,), 0)
    zero = jnp.zeros((), l_ref.dtype)
    rows = []
    for j in range(B):
        i = k * B + j
        start = jnp.minimum(i, n - 1) * n
        rows.append(_load(l_ref.at[_ds(start, N)], (idx <= i) & (i < n), zero))
    return rows


def _forward_kernel(l_ref, b_ref, x_ref, *, n: int, B: int):
    """x_i = (b_i − Σ_{j<i} L_ij x_j) / L_ii, row by row."""
    b = b_ref[...]
    N = b.shape[0]
    idx = lax.broadcasted_iota(jnp.int32, (N,), 0)
    zero = jnp.zeros((), b.dtype)

    def block(k, x):
        rows = _rows(l_ref, k, n=n, N=N, B=B)
        for j in range(B):
            i = k * B + j
            num = jnp.sum(jnp.where(idx < i, -rows[j] * x, jnp.where(idx == i, b, zero)))
            x = jnp.where((idx == i) & (i < n), num / jnp.sum(jnp.where(idx == i, rows[j], zero)), x)
        return x

    x_ref[...] = lax.fori_loop(0, _cdiv(n, B), block, jnp.zeros_like(b))


def _backward_kernel(l_ref, y_ref, x_ref, *, n: int, B: int):
    """Lᵀx = y from the last row up: x_i = y_i / L_ii, then y_j −= L_ij x_i for j < i (row i of L
    is column i of Lᵀ), so the sweep reads L by rows too."""
    y = y_ref[...]
    N = y.shape[0]
    idx = lax.broadcasted_iota(jnp.int32, (N,), 0)
    zero = jnp.zeros((), y.dtype)
    nb = _cdiv(n, B)

    def block(kk, y):
        k = nb - 1 - kk
        rows = _rows(l_ref, k, n=n, N=N, B=B)
        for j in reversed(range(B)):
            i = k * B + j
            xi = jnp.sum(jnp.where(idx == i, y, zero)) / jnp.sum(jnp.where(idx == i, rows[j], zero))
            # a row past n (the last block's tail) is all zeros: 0/0 must not reach y
            y = jnp.where(i < n, jnp.where(idx == i, xi, jnp.where(idx < i, y - xi * rows[j], y)), y)
        return y

    x_ref[...] = lax.fori_loop(0, nb, block, y)


def _forward_columns_kernel(l_ref, b_ref, x_ref, *, n: int, B: int):
    """X_i = (B_i − L_i,<i X_<i) / L_ii for a block of columns at once. X is zero from row i down when
    row i is solved, so the product needs no mask past the row's own triangle."""
    N, c = b_ref.shape
    idx = lax.broadcasted_iota(jnp.int32, (N,), 0)
    ridx = lax.broadcasted_iota(jnp.int32, (N, c), 0)
    zero = jnp.zeros((), b_ref.dtype)

    def block(k, X):
        rows = _rows(l_ref, k, n=n, N=N, B=B)
        for j in range(B):
            i = k * B + j
            t = jnp.sum(rows[j][:, None] * X, axis=0, keepdims=True)
            d = jnp.sum(jnp.where(idx == i, rows[j], zero))
            X = jnp.where((ridx == i) & (i < n), (b_ref[_ds(i, 1), :] - t) / d, X)
        return X

    x_ref[...] = lax.fori_loop(0, _cdiv(n, B), block, jnp.zeros((N, c), b_ref.dtype))


@functools.lru_cache(maxsize=None)
def _columns_call(n: int, N: int, c: int, nb: int, dtype, block: int, interpret: bool, num_warps: int):
    from jax.experimental import pallas as pl

    cols = pl.BlockSpec((N, c), lambda j: (0, j))
    return _call(functools.partial(_forward_columns_kernel, n=n, B=block), (N, nb * c), dtype, interpret, num_warps,
                 grid=(nb,), in_specs=[pl.no_block_spec, cols], out_specs=cols)


def _cdiv(a: int, b: int) -> int:
    return -(-a // b)


def _ds(start, size: int):
    from jax.experimental import pallas as pl

    return pl.ds(start, size)


def _load(ref, mask, other):
    from jax.experimental.pallas import triton as plt

    return plt.load(ref, mask=mask, other=other)


@functools.lru_cache(maxsize=None)
def _sweep_call(kind: str, n: int, dtype, block: int, interpret: bool, num_warps: int):
    kernel = _forward_kernel if kind == "forward" else _backward_kernel
    return _call(functools.partial(kernel, n=n, B=block), (_padded(n),), dtype, interpret, num_warps)
