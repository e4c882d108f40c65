"""Shared KKT machinery: the canonical dense problem, API-edge validation, residuals, linear algebra.

The canonical problem `Dense` has every block present (absent blocks become zero-row arrays, missing
bounds ±inf), so the solvers see one fixed structure::

    min ½ xᵀPx + qᵀx   s.t.   A x = b,   l ≤ C x ≤ u,   lb ≤ x ≤ ub

Inequalities are handled as four groups of one-sided constraints ``c_k(x) = J_k x − h_k ≥ 0``::

    Cx − l ≥ 0,   u − Cx ≥ 0,   x − lb ≥ 0,   ub − x ≥ 0

stacked in that order into one vector of length 2 m_in + 2 n. An infinite bound is masked out: its
dual is held at 0, its slack at 1, and it contributes nothing to any sum, so ±inf never enters the
arithmetic. With nonnegative duals z_k of the groups, the contract duals are
``z = z_u − z_l`` and ``z_box = z_ub − z_lb`` (DESIGN.md §2 sign convention).
"""

from __future__ import annotations

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.qp import cholesky
from wbqp_jax.qp.problem import QP, Solution, Status

HIGHEST = jax.lax.Precision.HIGHEST


def mm(a, b):
    """Matrix product at full float32 precision (TF32, the GPU default, breaks interior points)."""
    return jnp.matmul(a, b, precision=HIGHEST)


def inf_norm(v):
    """‖v‖∞, 0 for an empty vector."""
    if v.size == 0:
        return jnp.zeros((), v.dtype)
    return jnp.max(jnp.abs(v))


@pytree_dataclass
class Dense:
    """The canonical problem: every field an array (see the module docstring)."""

    P: jax.Array
    q: jax.Array
    A: jax.Array
    b: jax.Array
    C: jax.Array
    l: jax.Array
    u: jax.Array
    lb: jax.Array
    ub: jax.Array

    @property
    def n(self) -> int:
        return self.q.shape[-1]

    @property
    def m_eq(self) -> int:
        return self.b.shape[-1]

    @property
    def m_in(self) -> int:
        return self.l.shape[-1]


# ----------------------------------------------------------------------------------------------
# API edge: validation and canonicalization (Python level, before tracing where shapes are known).


_FIELDS = ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")
_NDIM = {"P": 2, "q": 1, "A": 2, "b": 1, "C": 2, "l": 1, "u": 1, "lb": 1, "ub": 1}


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


INF_BOUND = 1e20
"""An upper bound ≥ INF_BOUND or a lower bound ≤ −INF_BOUND means "no bound", as ±inf does. QP formats and
solvers spell infinity as a large number (QPS files and Clarabel's presolve 1e20, OSQP and PIQP 1e30);
kept finite, such a bound pulled the interior point's initial point out to 1e20 and no lane solved
(benchmarks/RESULTS.md "Robustness sweep")."""


def _no_bound(v, upper: bool):
    """Bounds beyond ±INF_BOUND in their no-bound direction → ±inf."""
    if upper:
        return jnp.where(v >= INF_BOUND, jnp.inf, v)
    return jnp.where(v <= -INF_BOUND, -jnp.inf, v)


@dataclasses.dataclass(frozen=True)
class Shape:
    """The static part of a validated `QP`: its sizes and working dtype."""

    n: int
    m_eq: int
    m_in: int
    dtype: np.dtype


def canonicalize(qp: QP) -> Dense:
    """Validate `qp` and fill absent blocks: `build(*validate(qp))`."""
    return build(*validate(qp))


def validate(qp: QP) -> tuple[dict, Shape]:
    """Check `qp` at the API edge; returns its given fields and its `Shape`. Raises `ValueError` with a
    fix-it message.

    Shapes are always checked (they are static even under `jit`/`vmap`); value checks (NaN, l > u,
    lb > ub, asymmetric or indefinite P) run only on concrete inputs, since traced values are unknown at
    trace time. Only NumPy runs here, so a concrete problem compiles nothing before `build`.
    A traced NaN makes the solver return `Status.NUMERICAL_ERROR` instead.
    """
    if not isinstance(qp, QP):
        raise TypeError(f"solve_qp expects a wbqp_jax.QP, got {type(qp).__name__}; build one with QP(P=..., q=..., ...).")
    given = {}
    for name in _FIELDS:
        value = getattr(qp, name)
        if value is None:
            continue
        if not hasattr(value, "shape"):
            value = np.asarray(value)
        if value.ndim != _NDIM[name]:
            hint = " (a leading batch axis is not part of the QP: batch with jax.vmap)" if value.ndim == _NDIM[name] + 1 else ""
            if value.ndim == 0 and _NDIM[name] == 1:
                v = repr(np.asarray(value).item()) if _is_concrete(value) else "value"
                hint = f" (one value for every entry: jnp.full(size, {v}), size that of its block)"
            raise ValueError(f"QP.{name} must have {_NDIM[name]} dimensions, got shape {tuple(value.shape)}{hint}.")
        given[name] = value

    # n from every field that carries it; all must agree.
    n_sources = {}
    for name, axis in (("P", 0), ("P", 1), ("q", 0), ("A", 1), ("C", 1), ("lb", 0), ("ub", 0)):
        if name in given:
            n_sources.setdefault(name, given[name].shape[axis])
            if given[name].shape[axis] != n_sources[name]:
                raise ValueError(f"QP.P must be square (n, n), got shape {tuple(given['P'].shape)}.")
    if not n_sources:
        raise ValueError("Cannot infer the number of variables n: give at least one of P, q, A, C, lb, ub.")
    ns = set(n_sources.values())
    if len(ns) != 1:
        listing = ", ".join(f"{k} says n={v}" for k, v in n_sources.items())
        raise ValueError(f"Inconsistent number of variables: {listing}. Every block must have n columns.")
    n = ns.pop()

    if ("A" in given) != ("b" in given):
        raise ValueError("QP.A and QP.b come together: give both (A x = b) or neither.")
    if "A" in given and given["A"].shape[0] != given["b"].shape[0]:
        raise ValueError(f"QP.A has {given['A'].shape[0]} rows but QP.b has {given['b'].shape[0]} entries.")
    if "C" not in given and ("l" in given or "u" in given):
        raise ValueError("QP.l / QP.u bound C x: give C as well (or use lb / ub for bounds on x).")
    if "C" in given:
        m_in = given["C"].shape[0]
        if "l" not in given and "u" not in given:
            raise ValueError("QP.C is given without l or u: give at least one side of l <= C x <= u.")
        for side in ("l", "u"):
            if side in given and given[side].shape[0] != m_in:
                raise ValueError(f"QP.C has {m_in} rows but QP.{side} has {given[side].shape[0]} entries.")

    # NumPy float64 input without jax_enable_x64 runs in float32, as jnp.asarray would (canonicalized
    # first: jnp.result_type warns on a float64 it cannot have)
    floats = [jax.dtypes.canonicalize_dtype(v.dtype) for v in given.values() if jnp.issubdtype(v.dtype, jnp.floating)]
    dtype = jnp.result_type(*floats) if floats else jnp.result_type(float)
    if not jnp.issubdtype(dtype, jnp.floating) or jnp.issubdtype(dtype, jnp.complexfloating):
        raise ValueError(f"QP fields must be real floating point, got {dtype}.")
    m_eq = given["A"].shape[0] if "A" in given else 0
    m_in = given["C"].shape[0] if "C" in given else 0
    _check_fits(n, m_eq, m_in, jnp.dtype(dtype).itemsize)
    # scipy.sparse, as QP test sets and converters ship P, A and C: the solvers are dense
    given = {k: v.toarray() if _is_sparse(v) else v for k, v in given.items()}
    for name, value in given.items():
        if jnp.issubdtype(value.dtype, jnp.complexfloating):
            raise ValueError(f"QP.{name} is complex; the QP must be real.")
        if not (jnp.issubdtype(value.dtype, jnp.number) or jnp.issubdtype(value.dtype, jnp.bool_)):
            # object arrays (e.g. of None) and strings; jnp.issubdtype would send them to numpy's isnan
            raise ValueError(f"QP.{name} holds {value.dtype} values, not numbers: give a float array (np.inf "
                             "for a missing bound, 0 for a missing coefficient).")
    if jnp.dtype(dtype).itemsize < 4:
        raise ValueError(f"QP fields are {jnp.dtype(dtype).name}; the solvers run in float32 or float64 (the "
                         "factorizations have no half-precision kernels): cast with .astype(jnp.float32).")

    _check_values(given)
    return given, Shape(n=n, m_eq=m_eq, m_in=m_in, dtype=np.dtype(dtype))


def _is_sparse(value) -> bool:
    return hasattr(value, "toarray") and hasattr(value, "nnz")


WORKING_SET = 4.0
"""A lower bound on one solve's XLA buffers, in multiples of an n × (n + m_eq + m_in) matrix: measured 4.3–7.0
for both solvers, square and tall problems alike (`jax.jit(solve_qp).lower(qp).compile().memory_analysis()`,
benchmarks/RESULTS.md)."""


@functools.lru_cache(maxsize=None)
def _memory_limit() -> tuple[int, str] | None:
    """(bytes, where) of the default device's memory: a GPU's allocator limit, else the host's RAM."""
    device = jax.devices()[0]
    stats = device.memory_stats() or {}
    if stats.get("bytes_limit"):
        return int(stats["bytes_limit"]), f"{device.device_kind}'s memory"
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine's RAM"
    except (ValueError, OSError, AttributeError):
        return None


def _check_fits(n: int, m_eq: int, m_in: int, itemsize: int) -> None:
    """Refuse a problem whose dense solve cannot fit in memory: otherwise the process would be killed
    mid-solve (out of memory) rather than told."""
    limit = _memory_limit()
    need = WORKING_SET * itemsize * n * (n + m_eq + m_in)
    if limit is None or need <= limit[0]:
        return
    raise ValueError(
        f"This QP (n={n}, m_eq={m_eq}, m_in={m_in}) needs at least {need / 2**30:.0f} GiB as dense matrices, "
        f"more than the {limit[0] / 2**30:.0f} GiB of {limit[1]}: the solvers are dense (every iteration "
        "factors an n-square matrix and multiplies n × (n + m) ones), built for many small QPs. Solve a "
        "problem this large with a sparse solver (OSQP, Clarabel, PIQP's sparse interface)."
    )


def build(given: dict, shape: Shape) -> Dense:
    """The canonical `Dense` of validated fields (traceable: `solve_qp` runs it inside its compiled
    program). Upper bounds ≥ `INF_BOUND` (1e20) and lower bounds ≤ −1e20 become ±inf (no bound)."""
    n, m_in, dtype = shape.n, shape.m_in, shape.dtype

    def get(name, default):
        return jnp.asarray(given[name], dtype) if name in given else default

    inf = jnp.asarray(jnp.inf, dtype)
    P = get("P", jnp.zeros((n, n), dtype))
    return Dense(
        P=0.5 * (P + P.T),
        q=get("q", jnp.zeros((n,), dtype)),
        A=get("A", jnp.zeros((0, n), dtype)),
        b=get("b", jnp.zeros((0,), dtype)),
        C=get("C", jnp.zeros((m_in, n), dtype)),
        l=_no_bound(get("l", jnp.full((m_in,), -inf)), upper=False),
        u=_no_bound(get("u", jnp.full((m_in,), inf)), upper=True),
        lb=_no_bound(get("lb", jnp.full((n,), -inf)), upper=False),
        ub=_no_bound(get("ub", jnp.full((n,), inf)), upper=True),
    )


def _check_values(given):
    """Value checks on concrete inputs (skipped for tracers)."""
    conc = {k: np.asarray(v) for k, v in given.items() if _is_concrete(v)}
    for name, v in conc.items():
        if np.isnan(v).any():
            idx = tuple(int(i) for i in np.argwhere(np.isnan(v))[0])
            raise ValueError(f"QP.{name} contains NaN (first at index {idx}); NaN is never a valid bound or coefficient.")
        if name in ("P", "q", "A", "b", "C") and np.isinf(v).any():
            raise ValueError(f"QP.{name} contains ±inf; only the bounds l, u, lb, ub may be infinite (meaning 'no bound').")
    for lo, hi in (("l", "u"), ("lb", "ub")):
        if lo in conc:
            if np.any(conc[lo] == np.inf):
                raise ValueError(f"QP.{lo} contains +inf: a lower bound of +inf can never be met.")
        if hi in conc:
            if np.any(conc[hi] == -np.inf):
                raise ValueError(f"QP.{hi} contains -inf: an upper bound of -inf can never be met.")
        if lo in conc and hi in conc:
            bad = np.argwhere(conc[lo] > conc[hi])
            if bad.size:
                i = int(bad[0][0])
                raise ValueError(
                    f"QP.{lo}[{i}] = {conc[lo][i]} > QP.{hi}[{i}] = {conc[hi][i]}: lower bounds must not exceed upper bounds."
                )
    if "P" in conc:
        P = conc["P"].astype(np.float64)
        scale = max(1.0, float(np.max(np.abs(P)))) if P.size else 1.0
        asym = np.max(np.abs(P - P.T)) if P.size else 0.0
        if asym > 1e-5 * scale:
            raise ValueError(
                f"QP.P is not symmetric (max |P - Pᵀ| = {asym:.3g}); pass ½(P + Pᵀ) — the objective only sees the symmetric part."
            )
        if P.size:
            # convexity: the solvers' step matrices assume P ⪰ 0, and on an indefinite P they return
            # NaN (no bounds) or a KKT point that may not be the minimum, marked SOLVED (bounds)
            Ps = 0.5 * (P + P.T)
            dt = conc["P"].dtype
            eps = float(np.finfo(dt).eps) if np.issubdtype(dt, np.floating) else float(np.finfo(np.float64).eps)
            slack = psd_slack(P.shape[0], eps, scale)
            try:  # a Cholesky of P + slack·I is ~25x cheaper than the eigenvalues
                np.linalg.cholesky(Ps + slack * np.eye(P.shape[0]))
            except np.linalg.LinAlgError:
                lam = float(np.linalg.eigvalsh(Ps)[0])
                raise ValueError(
                    f"QP.P is not positive semidefinite (smallest eigenvalue {lam:.3g}); the solvers need a convex "
                    "QP. Check the sign of P, or drop the concave part."
                ) from None


def psd_slack(n: int, eps, scale):
    """Shift that P + shift·I needs to factor when P ⪰ 0 up to round-off (eigenvalues ≥ −n·eps·‖P‖)."""
    return 100 * n * eps * scale


def convex(d: Dense) -> jax.Array:
    """True when P ⪰ 0 up to round-off: the traced-input twin of validation's convexity check.

    On an indefinite P the step matrices can still factor (bound barriers dominate P), so both solvers
    would converge to a KKT point that need not be the minimum, a saddle marked SOLVED. One n-square
    Cholesky of P + `psd_slack`·I per solve tells the two apart (`InteriorPoint.check_convexity`).
    """
    P = jax.lax.stop_gradient(d.P)
    if d.n == 0:
        return jnp.ones((), bool)
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(P)))
    shift = psd_slack(d.n, jnp.finfo(P.dtype).eps, scale)
    L = jnp.linalg.cholesky(P + shift * jnp.eye(d.n, dtype=P.dtype), symmetrize_input=False)
    return jnp.all(jnp.isfinite(L))


def finite_inputs(d: Dense) -> jax.Array:
    """True when no coefficient is non-finite and no bound is NaN (traced-input check, one reduction)."""
    coef = [getattr(d, k).ravel() for k in ("P", "q", "A", "b", "C")]
    bnds = [jnp.where(jnp.isinf(getattr(d, k)), 0.0, getattr(d, k)) for k in ("l", "u", "lb", "ub")]
    return jnp.all(jnp.isfinite(jnp.concatenate(coef + bnds)))


def impossible_bounds(d: Dense) -> jax.Array:
    """True when some bound can never be met: crossed (l > u, lb > ub) or a lower bound of +inf / upper
    bound of −inf. Only reachable for traced inputs (concrete ones raise in validation); both solvers
    report PRIMAL_INFEASIBLE up front, since their iterations treat infinite bounds as absent."""
    lo = jnp.concatenate([d.l, d.lb])
    hi = jnp.concatenate([d.u, d.ub])
    return jnp.any(lo > hi) | jnp.any(lo == jnp.inf) | jnp.any(hi == -jnp.inf)


def sanitize(d: Dense) -> Dense:
    """Replace NaN/inf coefficients by 0 and NaN bounds by 'no bound', so a bad lane cannot poison the loop."""
    def clean(v):
        return jnp.where(jnp.isfinite(v), v, 0.0)

    def clean_bound(v, fill):
        return jnp.where(jnp.isnan(v), fill, v)

    return Dense(
        P=clean(d.P), q=clean(d.q), A=clean(d.A), b=clean(d.b), C=clean(d.C),
        l=clean_bound(d.l, -jnp.inf), u=clean_bound(d.u, jnp.inf),
        lb=clean_bound(d.lb, -jnp.inf), ub=clean_bound(d.ub, jnp.inf),
    )


def warm_point(ws: Solution, dtype):
    """(x, y, z, z_box) of a warm start in `dtype`, every non-finite entry (also one that overflows in
    the cast) replaced by 0. `nan_to_num` turned ±inf into ±max float, which overflowed the first
    products: a solvable problem ended NUMERICAL_ERROR."""
    def clean(v):
        v = jnp.asarray(v).astype(dtype)
        return jnp.where(jnp.isfinite(v), v, 0.0)

    return clean(ws.x), clean(ws.y), clean(ws.z), clean(ws.z_box)


def warm_usable(ws: Solution):
    """Whether a warm start may be used at all: a lane whose `status` is `NUMERICAL_ERROR` starts cold.

    The point of a failed solve is no start, and the same mark says "nothing to start from" where a
    warm start must have a fixed shape although there is no previous solve (the first control tick of a
    controller that warm starts across ticks, `wbqp_jax.hierarchy.cold_start`).
    """
    return jnp.asarray(ws.status) != Status.NUMERICAL_ERROR


def warm_plausible(d: Dense, r_warm: Residuals):
    """Whether a warm point (residuals `r_warm`) is worth starting from: its primal and dual residuals
    at most 1/√eps times those of x = y = z = 0 (or the tolerance scale 1).

    A finite but absurd warm start (|x| ~ 1e6 in float32, 1e12 in float64) kept the iterates at a
    magnitude where each step's round-off exceeds the tolerance: the interior point and ADMM ended
    at MAX_ITER from a problem they solve cold in 5 iterations (float32 1e15: NUMERICAL_ERROR with the
    warm x returned). A warm start from a nearby problem sits orders of magnitude below the threshold.
    """
    zeros = jnp.zeros_like
    r0 = residuals(d, zeros(d.q), zeros(d.b), zeros(d.l), zeros(d.q))
    k = float(1.0 / np.sqrt(np.finfo(d.q.dtype).eps))
    return ((r_warm.primal <= k * jnp.maximum(r0.primal, 1.0))
            & (r_warm.dual <= k * jnp.maximum(r0.dual, 1.0)))


# ----------------------------------------------------------------------------------------------
# One-sided constraint groups.


@pytree_dataclass
class Bounds:
    """Finite-masked bounds: `h` holds the offsets of c(x) = J x − h (0 where masked), `mask` 1/0."""

    h: jax.Array      # (2 m_in + 2 n,) = [l, −u, lb, −ub] with infinite entries replaced by 0
    mask: jax.Array   # (2 m_in + 2 n,) 1.0 where the bound is finite


def bounds(d: Dense) -> Bounds:
    def fin(v):
        return jnp.isfinite(v)

    mask = jnp.concatenate([fin(d.l), fin(d.u), fin(d.lb), fin(d.ub)]).astype(d.q.dtype)
    h = jnp.concatenate([d.l, -d.u, d.lb, -d.ub])
    return Bounds(h=jnp.where(mask > 0, h, 0.0), mask=mask)


def J_apply(dx, Cdx):
    """J dx for the stacked groups, given C dx."""
    return jnp.concatenate([Cdx, -Cdx, dx, -dx])


def split(v, m_in, n):
    return v[:m_in], v[m_in:2 * m_in], v[2 * m_in:2 * m_in + n], v[2 * m_in + n:]


def net_split(v, m_in: int, n: int, mask):
    """The nonnegative group vector with v's net value per row: Jᵀ of it is Jᵀv wherever v's net push
    falls on a finite side.

    Jᵀ sees a row's two group entries only through their difference (lower minus upper), so a dual
    step that shrinks one side's dual is as good a Farkas direction as one that grows the other's.
    Clipping each entry at 0 instead dropped the shrinking ones and left |Aᵀdy − Jᵀdz| at ~1e-3 of
    the step in float32, above the certificate's tolerance (benchmarks/RESULTS.md "Robustness sweep").
    """
    vl, vu, vlb, vub = split(v, m_in, n)
    net_c, net_b = vl - vu, vlb - vub
    pos = jnp.concatenate([jnp.maximum(net_c, 0.0), jnp.maximum(-net_c, 0.0),
                           jnp.maximum(net_b, 0.0), jnp.maximum(-net_b, 0.0)])
    return mask * pos


def JT_apply(d: Dense, v):
    """Jᵀ v = Cᵀ(v_l − v_u) + v_lb − v_ub."""
    vl, vu, vlb, vub = split(v, d.m_in, d.n)
    return mm(d.C.T, vl - vu) + vlb - vub


def JT_D_J(d: Dense, w):
    """Jᵀ diag(w) J = Cᵀ diag(w_l + w_u) C + diag(w_lb + w_ub), box kept diagonal."""
    wl, wu, wlb, wub = split(w, d.m_in, d.n)
    return mm(d.C.T * (wl + wu)[None, :], d.C) + jnp.diag(wlb + wub)


def contract_duals(d: Dense, zk):
    """(z, z_box) of the contract from the nonnegative group duals."""
    zl, zu, zlb, zub = split(zk, d.m_in, d.n)
    return zu - zl, zub - zlb


def group_duals(d: Dense, z, z_box):
    """Nonnegative group duals from contract duals (z₋ on lower sides, z₊ on upper sides)."""
    return jnp.concatenate([jnp.maximum(-z, 0), jnp.maximum(z, 0), jnp.maximum(-z_box, 0), jnp.maximum(z_box, 0)])


# ----------------------------------------------------------------------------------------------
# Residuals of the contract (in the problem's units).


@pytree_dataclass
class Residuals:
    primal: jax.Array
    dual: jax.Array
    gap: jax.Array
    primal_scale: jax.Array
    dual_scale: jax.Array
    gap_scale: jax.Array


@pytree_dataclass
class Products:
    """The matrix-vector products of one point (x, y, z, z_box) that the residuals need."""

    Px: jax.Array
    Ax: jax.Array
    Cx: jax.Array
    ATy: jax.Array
    CTz: jax.Array


def products(d: Dense, x, y, z) -> Products:
    return Products(Px=mm(d.P, x), Ax=mm(d.A, x), Cx=mm(d.C, x), ATy=mm(d.A.T, y), CTz=mm(d.C.T, z))


def seg_max(vs):
    """(max v₀, max v₁, …) of nonnegative vectors in one reduction (0 for an empty one).

    On XLA:CPU every reduction is a separate kernel launch (a small vector reduces in a few µs of
    overhead and almost no arithmetic), so the residual norms of one iteration are padded into one
    array and reduced together.
    """
    L = max([v.shape[0] for v in vs] + [1])
    return jnp.max(jnp.stack([jnp.pad(v, (0, L - v.shape[0])) for v in vs]), axis=1)


def seg_sum(vs):
    """(Σ v₀, Σ v₁, …) in one reduction (see `seg_max`)."""
    L = max([v.shape[0] for v in vs] + [1])
    return jnp.sum(jnp.stack([jnp.pad(v, (0, L - v.shape[0])) for v in vs]), axis=1)


def residuals(d: Dense, x, y, z, z_box, pr: Products | None = None) -> Residuals:
    """Absolute primal / dual residuals and duality gap (solvers.py docstring), with their scales.

    `pr` holds the products P x, A x, C x, Aᵀy, Cᵀz when the caller has them already.
    """
    pr = products(d, x, y, z) if pr is None else pr
    Px, Ax, Cx, ATy, CTz = pr.Px, pr.Ax, pr.Cx, pr.ATy, pr.CTz
    viol_c = jnp.maximum(jnp.maximum(d.l - Cx, Cx - d.u), 0.0)
    viol_x = jnp.maximum(jnp.maximum(d.lb - x, x - d.ub), 0.0)

    def support(lo, hi, w):
        # Σ hi w₊ − Σ lo w₋; a dual on an infinite side is not a valid dual point (the gap is +inf).
        hi_f = jnp.where(jnp.isfinite(hi), hi, 0.0)
        lo_f = jnp.where(jnp.isfinite(lo), lo, 0.0)
        wp, wm = jnp.maximum(w, 0.0), jnp.maximum(-w, 0.0)
        return hi_f * wp - lo_f * wm, jnp.abs(hi_f * wp) + jnp.abs(lo_f * wm)

    s_c, a_c = support(d.l, d.u, z)
    s_x, a_x = support(d.lb, d.ub, z_box)
    mx = seg_max([jnp.abs(Ax - d.b), viol_c, viol_x, jnp.abs(Px + d.q + ATy + CTz + z_box),
                  jnp.abs(Ax), jnp.abs(d.b), jnp.abs(Cx), jnp.abs(x),
                  jnp.abs(Px), jnp.abs(d.q), jnp.abs(ATy), jnp.abs(CTz), jnp.abs(z_box)])
    sm = seg_sum([x * Px, d.q * x, d.b * y, jnp.concatenate([s_c, s_x]), jnp.concatenate([a_c, a_x])])
    xPx, qx, by = sm[0], sm[1], sm[2]
    return Residuals(
        primal=jnp.max(mx[0:3]),
        dual=mx[3],
        gap=jnp.abs(xPx + qx + by + sm[3]),
        primal_scale=jnp.max(mx[4:8]),
        dual_scale=jnp.max(mx[8:13]),
        gap_scale=jnp.abs(xPx) + jnp.abs(qx) + jnp.abs(by) + sm[4],
    )


ROUNDOFF = 10.0
"""A residual within ROUNDOFF · eps · scale is at the floor of its own round-off: a tolerance below that
cannot be met in the dtype, so it counts as met (`converged`). The interior point's Newton steps reach
it (50 stopped CVXQP3_M at a gap of 3.7e-8 that they take below 1e-8)."""
ROUNDOFF_FIRST_ORDER = 50.0
"""The same for ADMM, whose first-order iterates stall higher: its gap stalled near 30 eps of its terms
and ended MAX_ITER with the floor at 10. Both stay below float32's default rtol (1e-5 > 50 · 1.2e-7)."""


def converged(r: Residuals, tol, rtol, roundoff: float = ROUNDOFF):
    """Each residual ≤ max(tol + rtol · scale, roundoff · eps · scale).

    The floor matters only where a residual's terms are so large that its round-off exceeds `tol`: in
    float64 with the default 1e-8, terms beyond ~5e6 for the interior point (a QP scaled by 1e8 stalled
    at a dual residual of 1.5e-8 and a gap of 6e-8 and ended MAX_ITER after 100 iterations at the right
    x). It never binds on the WBC levels, nor in float32 with its default rtol of 1e-5.
    """
    floor = roundoff * jnp.finfo(r.primal.dtype).eps

    def ok(res, scale):
        return res <= jnp.maximum(tol + rtol * scale, floor * scale)

    return ok(r.primal, r.primal_scale) & ok(r.dual, r.dual_scale) & ok(r.gap, r.gap_scale)


# ----------------------------------------------------------------------------------------------
# Dense factorizations.


def chol_factor(M, method: str = "triton") -> cholesky.Factor:
    # "triton" is "xla" off a CUDA GPU; on one, ADMM's and the rank check's vector solves use the
    # row-sweep kernel as the interior point's do.
    return cholesky.factor(M, method)


def chol_solve(F: cholesky.Factor, r):
    return cholesky.solve(F, r)


def chol_forward(F: cholesky.Factor, r):
    return cholesky.forward(F, r)


def chol_backward(F: cholesky.Factor, r):
    return cholesky.backward(F, r)


# ----------------------------------------------------------------------------------------------
# Ruiz equilibration (shared by both solvers).


@pytree_dataclass
class Scaling:
    D: jax.Array      # (n,) variable scaling: x = D x̂
    E_eq: jax.Array   # (m_eq,)
    E_in: jax.Array   # (m_in,)
    c: jax.Array      # cost scaling


def ruiz(d: Dense, iters: int = 10, cost_ratio: float = 1.0):
    """Modified Ruiz equilibration of [P Ãᵀ; Ã 0] (OSQP §5.1). Returns (scaled Dense, Scaling).

    The cost scaling is c = 1 / max(p, ‖q‖∞ / cost_ratio), p the mean column norm of the scaled P
    (‖q‖∞ alone when P = 0): `cost_ratio=1` is OSQP's rule; a larger ratio keeps the scaled P near
    unit size next to the interior point's regularization unless q dominates it by more than that,
    and `inf` scales by P alone.
    """
    dtype = d.q.dtype
    n, me = d.n, d.m_eq
    D = jnp.ones(n, dtype)
    E = jnp.ones(me + d.m_in, dtype)   # row scaling of [A; C]

    def safe(v):
        # rows/columns that are all zero are left unscaled
        v = jnp.where(v < 1e-4, 1.0, v)
        return 1.0 / jnp.sqrt(jnp.minimum(v, 1e4))

    # One stacked |[P; A; C]| and the scaling vectors only: two reductions per sweep (column norms
    # of the whole stack, row norms of its [A; C] part) and the matrices are scaled once at the end.
    K = jnp.abs(jnp.concatenate([d.P, d.A, d.C]))
    for _ in range(iters):
        # the box rows are identity in the scaled variables, so they do not enter the column norms
        S = K * jnp.concatenate([D, E])[:, None] * D[None, :]
        dcol = safe(jnp.max(S, axis=0, initial=0.0))
        drow = safe(jnp.max(S[n:], axis=1, initial=0.0))
        D, E = D * dcol, E * drow
    E_eq, E_in = E[:me], E[me:]
    P = D[:, None] * d.P * D[None, :]
    A = E_eq[:, None] * d.A * D[None, :]
    C = E_in[:, None] * d.C * D[None, :]

    q = D * d.q
    # mean column norm of the symmetric P, as row norms (XLA:CPU reduced P's columns ~10× slower)
    p_norm = jnp.mean(jnp.max(jnp.abs(P), axis=1)) if d.n else jnp.ones((), dtype)
    q_norm = inf_norm(q)
    cost = jnp.where(p_norm < 1e-4, q_norm, jnp.maximum(p_norm, q_norm / cost_ratio))
    c = 1.0 / jnp.clip(jnp.where(cost < 1e-4, 1.0, cost), 1e-4, 1e4)
    scaled = Dense(
        P=c * P, q=c * q, A=A, b=E_eq * d.b, C=C, l=_scale_bound(d.l, E_in), u=_scale_bound(d.u, E_in),
        lb=_scale_bound(d.lb, 1.0 / D), ub=_scale_bound(d.ub, 1.0 / D),
    )
    return scaled, Scaling(D=D, E_eq=E_eq, E_in=E_in, c=c)


def _scale_bound(v, f):
    """f ∘ v with the infinite entries of v left as they are: their derivative is 0, not ∞ · df = NaN
    (the scaling depends on P, A, C, so forward mode through ADMM's clip to [l̃, ũ] gave NaN tangents,
    and with them jax.hessian with respect to P)."""
    fin = jnp.isfinite(v)
    return jnp.where(fin, jnp.where(fin, v, 0.0) * f, v)


def no_scaling(d: Dense) -> Scaling:
    dtype = d.q.dtype
    return Scaling(D=jnp.ones(d.n, dtype), E_eq=jnp.ones(d.m_eq, dtype), E_in=jnp.ones(d.m_in, dtype),
                   c=jnp.ones((), dtype))


def unscale_duals(sc: Scaling, y, z, z_box):
    """Contract duals of the original problem from those of the scaled one."""
    return y * sc.E_eq / sc.c, z * sc.E_in / sc.c, z_box / (sc.D * sc.c)


def scale_duals(sc: Scaling, y, z, z_box):
    return y * sc.c / sc.E_eq, z * sc.c / sc.E_in, z_box * sc.c * sc.D


# ----------------------------------------------------------------------------------------------
# Infeasibility certificates.


CERT_RADIUS = 10.0
"""An infeasibility certificate must rule out feasible points (primal) or bounded optima (dual) up to
this many times the size of the current iterate (`primal_infeasible`, `dual_infeasible`)."""


def primal_infeasible(d: Dense, mask, h, dy, dz, eps, ATdy_JTdz=None, x=None):
    """Farkas certificate on the dual step (dy, dz ≥ 0): Aᵀdy − Jᵀdz ≈ 0 and bᵀdy − hᵀdz < 0.

    If x satisfied Ax = b, Jx ≥ h then bᵀdy − hᵀdz = xᵀ(Aᵀdy − Jᵀdz) + (Jx − h)ᵀdz ≥ −‖x‖₁‖Aᵀdy − Jᵀdz‖∞,
    so a (dy, dz) with bᵀdy − hᵀdz < −R‖Aᵀdy − Jᵀdz‖∞ proves that no x with ‖x‖₁ ≤ R does (cf. OSQP
    §3.4, here for one-sided groups). The relative test alone (both ≤ −eps·‖(dy, dz)‖) is not enough:
    on a feasible problem whose optimum needs huge duals (nearly dependent pin bands of a WBC level) the
    dual steps grow along a near-certificate whose support value is xᵀ(Aᵀdy − Jᵀdz), and it passed. With
    the iterate `x` given, the certificate must also rule out every point up to `CERT_RADIUS` times its
    size. `ATdy_JTdz` is Aᵀdy − Jᵀdz when the caller has it.
    """
    res = mm(d.A.T, dy) - JT_apply(d, dz) if ATdy_JTdz is None else ATdy_JTdz
    mx = seg_max([jnp.abs(dy), jnp.abs(dz), jnp.abs(res)])
    scale = jnp.maximum(mx[0], mx[1])
    supp = jnp.sum(jnp.concatenate([d.b * dy, -h * mask * dz]))
    ok = (scale > 0) & (mx[2] <= eps * scale) & (supp <= -eps * scale)
    if x is not None:
        radius = CERT_RADIUS * jnp.maximum(jnp.sum(jnp.abs(x)), 1.0)
        ok &= supp < -radius * mx[2]
    return ok


def dual_infeasible(d: Dense, mask, dx, eps, Pdx=None, Adx=None, Cdx=None, iterate=None):
    """Unboundedness certificate on the primal step dx: P dx ≈ 0, qᵀdx < 0, A dx ≈ 0, J dx ≳ 0.

    The mirror of `primal_infeasible`: at an optimum (x, y, z ≥ 0), qᵀdx = −xᵀP dx − yᵀA dx + zᵀJ dx, so
    with `iterate = (x, y, z_groups)` given, qᵀdx must also be below −`CERT_RADIUS` times what an
    optimum of the iterate's size could make of the step's residuals (huge duals make a near-certificate
    of a bounded problem). `Pdx, Adx, Cdx` are the products when the caller has them.
    """
    Pdx = mm(d.P, dx) if Pdx is None else Pdx
    Adx = mm(d.A, dx) if Adx is None else Adx
    Cdx = mm(d.C, dx) if Cdx is None else Cdx
    Jdx = mask * J_apply(dx, Cdx)
    # max(−J dx, 0) ≤ eps·scale is min(J dx) ≥ −eps·scale, since eps·scale ≥ 0
    mx = seg_max([jnp.abs(dx), jnp.abs(Pdx), jnp.abs(Adx), jnp.maximum(-Jdx, 0.0)])
    scale = mx[0]
    qdx = jnp.sum(d.q * dx)
    ok = (mx[1] <= eps * scale) & (qdx <= -eps * scale)
    ok &= (mx[2] <= eps * scale) & (mx[3] <= eps * scale)
    if iterate is not None:
        x, y, zg = iterate
        sx, sy, sz = seg_sum([jnp.abs(x), jnp.abs(y), jnp.abs(zg)])
        ok &= qdx < -CERT_RADIUS * (jnp.maximum(sx, 1.0) * mx[1] + sy * mx[2] + sz * mx[3])
    return (scale > 0) & ok


def equilibrated_factor(M, n_pos, eps=1e-11, passes=6):
    """Factor the square M for `equilibrated_solve`: Ruiz equilibration and a regularized LU.

    Rows and columns are scaled to unit infinity norm (Ruiz), and the diagonal is shifted by +eps on
    the first `n_pos` unknowns and −eps on the rest (quasi-definite sign pattern, which keeps LU
    well-defined for singular systems such as redundant equalities). Returns (R, S, Ms, lu, ok) with
    `ok` false when the factor has a zero or non-finite pivot, so that its solves are not finite.
    """
    size = M.shape[0]
    R = jnp.ones(size, M.dtype)
    S = jnp.ones(size, M.dtype)
    Ms = M
    if size == 0:  # nothing to factor (a QP without variables or rows); `equilibrated_solve` returns r
        return R, S, Ms, None, jnp.ones((), bool)
    for _ in range(passes):
        rr = 1.0 / jnp.sqrt(jnp.maximum(jnp.max(jnp.abs(Ms), axis=1), 1e-30))
        ss = 1.0 / jnp.sqrt(jnp.maximum(jnp.max(jnp.abs(Ms), axis=0), 1e-30))
        Ms = rr[:, None] * Ms * ss[None, :]
        R, S = R * rr, S * ss
    sign = jnp.concatenate([jnp.ones(n_pos, M.dtype), -jnp.ones(size - n_pos, M.dtype)])
    lu = jax.scipy.linalg.lu_factor(Ms + jnp.diag(eps * sign))
    ok = jnp.all(jnp.isfinite(lu[0])) & jnp.all(jnp.diagonal(lu[0]) != 0)
    return R, S, Ms, lu, ok


def equilibrated_solve(factor, r, refine=3):
    """Solve M y = r with a factor of `equilibrated_factor` and `refine` steps of iterative
    refinement against the unshifted system. Linear in r (so it transposes for forward-mode AD)."""
    R, S, Ms, lu, _ = factor
    if Ms.shape[0] == 0:
        return r
    rs = R * r
    ys = jax.scipy.linalg.lu_solve(lu, rs)
    for _ in range(refine):
        ys = ys + jax.scipy.linalg.lu_solve(lu, rs - mm(Ms, ys))
    return S * ys


def solution_from(d: Dense, x, y, zk, status, iterations, pr: Products | None = None) -> Solution:
    """Assemble a `Solution` with contract residuals computed from the returned (x, y, z, z_box).

    A lane with a non-finite returned value (e.g. an overflow of a diverging float32 iterate in the final
    unscaling) becomes `NUMERICAL_ERROR` with x, y, z, z_box all zero and the residuals of that point,
    whichever solver produced it, so that no lane returns inf or NaN. `pr`: the products of (x, y, z) when
    the solver has them.
    """
    z, z_box = contract_duals(d, zk)
    finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(z))
    finite &= jnp.all(jnp.isfinite(z_box))
    x, y, z, z_box = (jnp.where(finite, v, 0.0) for v in (x, y, z, z_box))
    if pr is not None:  # the products of the zero point are zero
        pr = jax.tree_util.tree_map(lambda v: jnp.where(finite, v, 0.0), pr)
    r = residuals(d, x, y, z, z_box, pr)
    status = jnp.where(finite, status, Status.NUMERICAL_ERROR)
    return Solution(
        x=x, y=y, z=z, z_box=z_box,
        status=jnp.asarray(status, jnp.int32),
        iterations=jnp.asarray(iterations, jnp.int32),
        primal_residual=r.primal, dual_residual=r.dual, gap=r.gap,
    )
