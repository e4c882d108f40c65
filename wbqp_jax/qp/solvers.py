"""Solver and differentiation settings: frozen, hashable, static (never traced).

A settings object holds hyper-parameters only. It is passed to `solve_qp` and becomes part of the
compiled program's structure, so two different settings compile two programs and changing data never
retraces.

Tolerances. `tol` bounds the absolute (infinity-norm) primal residual, dual residual and duality gap at
return::

    primal = max(‖Ax − b‖∞, ‖(l − Cx)₊, (Cx − u)₊‖∞, ‖(lb − x)₊, (x − ub)₊‖∞)
    dual   = ‖P x + q + Aᵀy + Cᵀz + z_box‖∞
    gap    = |xᵀPx + qᵀx + bᵀy + Σ u z₊ − Σ l z₋ + Σ ub z_box₊ − Σ lb z_box₋|

A lane is `SOLVED` when each is ≤ `tol + rtol · scale`, where `scale` is the infinity norm of the
terms that make up the residual (e.g. ‖Px‖, ‖q‖, ‖Aᵀy‖, … for the dual residual). `tol=None` and
`rtol=None` pick dtype-dependent defaults:

    float64: tol = 1e-8, rtol = 0      (purely absolute, as DESIGN.md §2 states)
    float32: tol = 1e-4, rtol = 1e-5   (float32 rounds ‖Px‖ to ~1e-7 relative, so a purely absolute
                                        1e-4 is out of reach on problems with large entries)

Below round-off no tolerance can be met: a residual within 10 eps · scale (`kkt.ROUNDOFF`; ADMM's
first-order iterates 50 eps, `kkt.ROUNDOFF_FIRST_ORDER`) counts as met whatever `tol` says. It binds
only on data so large that this exceeds `tol` (float64 at 1e-8: terms beyond ~5e6 for the interior
point, ~1e6 for ADMM, where such problems had ended `MAX_ITER` at the right answer).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from wbqp_jax.qp import cholesky


def _default_tol(dtype, tol, rtol):
    """The (tol, rtol) pair actually used for `dtype` (see the module docstring)."""
    is64 = np.dtype(dtype) == np.float64
    if tol is None:
        tol = 1e-8 if is64 else 1e-4
    if rtol is None:
        rtol = 0.0 if is64 else 1e-5
    return float(tol), float(rtol)


def _default_refine(dtype, refine):
    """The refinement steps per Newton solve actually used for `dtype` (`InteriorPoint.refine`)."""
    return int(refine) if refine is not None else (0 if np.dtype(dtype) == np.float64 else 2)


@dataclasses.dataclass(frozen=True)
class InteriorPoint:
    """Proximal primal-dual interior point method (the default solver), in the manner of PIQP.

    Schwan, Jiang, Kuhn, Jones, "PIQP: A Proximal Interior-Point Quadratic Programming Solver" (2023):
    a proximal method of multipliers whose inner problems are solved by one Mehrotra predictor-corrector
    interior point step each. With the proximal centres moved to the current iterate every iteration,
    the regularization ρ (primal) and δ (dual) only changes the Newton step, never the fixed point, and
    keeps the step's linear system positive definite for redundant equalities, singular PSD `P` and
    problems without a strict interior.

    Box bounds enter the step as diagonal terms; general rows `C` as `Cᵀ W⁻¹ C`. The equality block
    is factored in one of two forms (`kkt`): the normal form adds `AᵀA/δ` to that matrix (one
    Cholesky, the float64 default); the Schur form factors K_p = P + ρI + Jᵀ W⁻¹ J alone and then
    the m_eq-square S = A K_p⁻¹ Aᵀ + δI (the float32 default). In float32 δ cannot go below ~1e-3,
    and K_p + AᵀA/δ then loses every direction of null(A) in which P is small (the WBC levels:
    τ, F_s, λ carry only a 1e-4 regularization): the step stops reducing the dual residual and most
    lanes end at `MAX_ITER`. The Schur form keeps the two scales apart; on 64 WBC levels of either
    form every lane solves in float32 (tests/test_qp_float32.py).

    Attributes:
      tol, rtol: stopping tolerances (module docstring); `None` picks dtype defaults.
      max_iter: iteration cap (then status `MAX_ITER`). WBC levels take 5–16 iterations; badly scaled
        generic QPs (entries over 6 orders of magnitude) take 30 and more, hence 100.
      rho_init, delta_init: initial proximal weights; each shrinks by (1 − α) per step down to
        `rho_min`, `delta_min`.
      rho_min, delta_min: floors of the proximal weights. None → 1e-8 / 1e-8 in float64 and
        1e-6 / 1e-5 in float32 (1e-6 / 1e-3 with `kkt="normal"`, whose step matrix holds AᵀA/δ next to
        P + ρI: its float32 Cholesky factor loses P's small directions below that; the Schur form
        factors the equality block apart, and the proximal step converges only linearly, at rate
        ≈ δ/(δ + σ), along directions of curvature σ ~ δ, so its floor is lower). Float64 lowers δ's floor
        to 1e-12 once the primal residual has stalled for 3 iterations with δ at `delta_min` (it falls
        by less than 10 % each, or by less than half on a full step before convergence): the proximal
        step moves each dual by about r_p/δ per iteration, too little when the optimal duals are
        ~1e5–1e7 (thin bands on nearly dependent rows, as the pins of a hierarchy level on nearly
        singular tasks), and it converges only linearly along rows whose curvature is ~δ.
      refine: iterative-refinement steps per Newton solve (None → 0 in float64, 2 in float32, where
        the factor also gets a 1e-6 relative diagonal boost that refinement removes).
      refine_predictor: the same for the predictor's (affine-scaling) solve only; None → 0 (no
        refinement). The predictor only sets the centring σ and the second-order term, so it tolerates
        a rougher solve, and it is one of the iteration's two solves: in float32 on an H200 (batch 4096)
        the WBC levels took 7.3 / 4.9 µs/QP (full / reduced) against 8.3 / 5.6 with it refined, with the
        same iterations, and the float32 robustness sweep kept every status and iteration count
        (benchmarks/RESULTS.md "Refinement steps"). `Stack.resolve` sets it to `refine` for the stack's
        levels: on the 4-level cascade it cost level 0 iterations (7.7 → 8.0 mean, 128 states).
      infeasibility_tol: relative tolerance of the primal/dual infeasibility certificates. A certificate
        must also rule out solutions up to `kkt.CERT_RADIUS` (10) times the iterate's size, so the huge
        duals of a feasible problem with thin bands are not taken for infeasibility.
      scaling: iterate on the Ruiz-equilibrated problem (as OSQP does; residuals, tolerances and
        status always refer to the original problem). 4 Ruiz sweeps in float64 (on the WBC levels
        as few iterations as 10 sweeps, each sweep ~30 µs at batch 1 on a CPU), 10 in float32.
      cost_ratio: the largest ‖q‖∞ / ‖P‖ (P's mean column norm, after equilibration) that the scaled
        problem keeps; a larger ‖q‖∞ scales the cost down to that ratio. The optimal duals grow with
        q, and with them the relative weight of the δ-regularization and the distance from the
        initial point: with ‖q‖∞ / ‖P‖ ≈ 2·10⁴ unscaled, float64 took 47 iterations (PIQP: 12) and
        float32 stalled at MAX_ITER with the primal residual near 0.2; scaled to 100 / 10 they take
        16 / 9 (benchmarks/RESULTS.md). A small ratio scales P down next to ρ and the factor's
        boost, which costs the WBC levels iterations, hence not OSQP's 1. None → 100 in float64, 10
        in float32 (`inf` with kkt="normal", whose AᵀA/δ term needs P at full size); `inf` scales
        by P alone. `Stack.resolve` sets `inf`: its level QPs are scaled by the stack, and the
        controller was tuned with P's scale.
      eliminate_equalities: solve in the null space of `A` (x = x_p + Z w, computed once per problem
        by an LU with partial pivoting of Aᵀ), so each step factors an (n − m_eq)-square matrix
        instead of an n-square one and AᵀA/δ disappears from it; the bounds become general rows
        of Z. Fewer unknowns per step, but not faster on the WBC levels: on an H200 at batch 4096 in
        float32 it took 117 / 56 µs per QP against the default's 14 / 9 (full / reduced), and in
        float32 it ends about 2 % of the full levels NUMERICAL_ERROR or MAX_ITER that the default
        and float64 solve (benchmarks/RESULTS.md, "GPU, fifteenth session"). Requires `A` to have
        full row rank (a rank-deficient `A` returns `NUMERICAL_ERROR` with this option: use the
        default then; an `A` with more rows than columns is solved without elimination). The rows
        of `A` are scaled to unit norm first, so rows in different units are neither taken for
        dependent nor lose their duals' precision.
      kkt: `"normal"` or `"schur"` (see above); None → "normal" in float64, "schur" in float32.
        Both solve the same regularized Newton system, so the iterates agree up to rounding.
      augment: weight γ of the augmented-Lagrangian term of the Schur form, in units of A's largest
        column: K_p + γ̂ AᵀA is factored (γ̂ = augment / maxⱼ (AᵀA)ⱼⱼ of the scaled problem) and
        S = (1 − γ̂δ) A (K_p + γ̂AᵀA)⁻¹ Aᵀ + δI, which is the same Newton system rewritten (the
        equality block added γ̂ times to the first). Without it K_p is near singular wherever P is
        and no bound is active, only ρ holds those directions, and a problem whose equalities
        alone fix them (MPC: states with zero cost tied by the dynamics) stalled at MAX_ITER in
        float32 with its equality residual at 1e-4 (4 of 6 OSQP-benchmark control problems; Huber
        fitting took 42 iterations, now 8; benchmarks/RESULTS.md). The added term has A's own
        scale (unlike the normal form's AᵀA/δ), so P's small directions in null(A) keep their
        precision. None → 1; 0 turns it off (`Stack.resolve` does: its level QPs carry a
        regularization of P and were validated without it). Ignored by the normal form.
      cholesky: how the step matrices are factored (`wbqp_jax.qp.cholesky`). `"triton"` (the
        default): `jnp.linalg.cholesky` (LAPACK on the CPU, cuSOLVER's batched potrf on a GPU), and on
        a CUDA GPU each triangular solve with a vector is a Pallas row-sweep kernel per lane; elsewhere
        it is exactly `"xla"`. On an H200 (float32, batch 4096) it cut the cascade from 197 to 125 ms
        and the full level from 12.9 to 9.1 µs/QP (benchmarks/RESULTS.md, "sixteenth session").
        `"xla"`: XLA's triangular solves everywhere (cuBLAS' batched trsm on a GPU). `"fused"`: one
        Pallas kernel per lane that factors and inverts in registers (slower than both on an H200;
        interpreted, and slow, off the GPU). All three give the same iterates up to rounding.
      compaction: under `vmap`, once at most this fraction of the lanes is still iterating, the loop
        gathers them into a batch of that size and finishes there (recursively; `wbqp_jax.qp.batching`),
        instead of running the whole batch until its slowest lane stops. Each lane runs the same
        iterations (to round-off: the sub-batch is another compiled program); the finished lanes stop
        costing. 0 turns it off. Solves without `vmap`, and batches whose compacted size would be under
        `batching.MIN_LANES` (8) lanes, run the plain loop.
      check_convexity: factor P + shift·I once per solve (`kkt.convex`) and end a lane whose P is not
        positive semidefinite as `NUMERICAL_ERROR` (x = 0). Concrete inputs are checked at the API edge
        anyway (a `ValueError`); this catches traced ones, on which the step matrices can still factor
        (bound barriers outweigh P's negative curvature) and the iteration would stop at a saddle point
        reported `SOLVED`. One extra factorization against the 6–20 of a solve; turn it off only for a P
        that is PSD by construction.

    float32 guarantees (tests/test_qp_float32.py): every matrix product runs at HIGHEST precision
    (TF32 on GPUs breaks the step), slacks and duals are floored at 1e-18, a lane that has converged
    is frozen under `vmap` (the loop's per-lane predicate selects its old state), and a lane whose
    returned x, y, z or z_box is not finite is never `SOLVED` (it becomes `NUMERICAL_ERROR`).
    """

    tol: float | None = None
    rtol: float | None = None
    max_iter: int = 100
    rho_init: float = 1e-6
    delta_init: float = 1e-4
    rho_min: float | None = None
    delta_min: float | None = None
    refine: int | None = None
    refine_predictor: int | None = None
    infeasibility_tol: float = 1e-6
    scaling: bool = True
    cost_ratio: float | None = None
    eliminate_equalities: bool = False
    kkt: str | None = None
    cholesky: str = "triton"
    augment: float | None = None
    compaction: float = 0.125
    check_convexity: bool = True

    def __post_init__(self):
        _check_positive(self, "max_iter", "rho_init", "delta_init", "infeasibility_tol")
        if self.augment is not None and not (math.isfinite(self.augment) and self.augment >= 0):
            raise ValueError(f"InteriorPoint(augment={self.augment!r}) must be a finite number >= 0 "
                             "(0: no augmentation) or None (the default, 1).")
        _check_optional_positive(self, "tol", "rtol", "rho_min", "delta_min", "refine", "refine_predictor")
        if self.cost_ratio is not None and not self.cost_ratio > 0:
            raise ValueError(f"InteriorPoint(cost_ratio={self.cost_ratio!r}) must be > 0 (math.inf: no "
                             "scaling from q) or None (dtype default).")
        if self.kkt not in (None, "normal", "schur"):
            raise ValueError(f"InteriorPoint(kkt={self.kkt!r}) must be None, 'normal' or 'schur'.")
        if self.cholesky not in cholesky.METHODS:
            raise ValueError(f"InteriorPoint(cholesky={self.cholesky!r}) must be one of {cholesky.METHODS}.")
        _check_compaction(self)


@dataclasses.dataclass(frozen=True)
class ADMM:
    """Operator-splitting solver in the manner of OSQP (Stellato et al., 2020).

    Iterates on ``min ½xᵀPx + qᵀx  s.t.  l̃ ≤ Ãx ≤ ũ`` with Ã = [A; C; I] (equalities as l̃ = ũ = b;
    the identity rows are kept diagonal, never formed), with step-size ρ per row (ρ_eq = 1e3 ρ on
    equality rows) and the OSQP update of ρ from the ratio of scaled residuals every
    `check_every` iterations (one refactorization per update).

    Attributes:
      tol, rtol: stopping tolerances (see module docstring); `None` picks dtype defaults.
      max_iter: iteration cap, rounded up to a multiple of `check_every` (iterations run in blocks of
        that many between checks; `Solution.iterations` reports the count run).
      rho: initial step size ρ; sigma: primal proximal weight σ; alpha: over-relaxation α ∈ (0, 2).
      adaptive_rho: rescale ρ every `check_every` iterations by sqrt(‖r_prim‖/‖r_dual‖) (OSQP rule).
      check_every: iterations between termination checks / ρ updates (each block reuses one factor).
      fixed_iterations: run all of `max_iter` (rounded up as above) iterations: no early exit, constant
        cost, for RL loops; status is still computed at the end.
      infeasibility_tol: tolerance of OSQP's infeasibility certificates (with the same
        `kkt.CERT_RADIUS` condition as the interior point's).
      polish: when a lane ends at `max_iter`, guess its active rows from the last iterate and solve the
        equality-constrained QP they define (OSQP's polish); the result replaces the iterate, as
        `SOLVED`, only if it meets the tolerance. One n × n Cholesky per lane at the end (under `vmap`
        every lane pays it: ~5 % on WBC levels).
      compaction: as `InteriorPoint.compaction`, in blocks of `check_every` iterations (ignored with
        `fixed_iterations`, where every lane runs to the end).
      check_convexity: as `InteriorPoint.check_convexity` (the x-update's matrix P + σI + ρ Gᵀ G can
        factor on an indefinite P too).
    """

    tol: float | None = None
    rtol: float | None = None
    max_iter: int = 4000
    rho: float = 0.1
    sigma: float = 1e-6
    alpha: float = 1.6
    adaptive_rho: bool = True
    check_every: int = 25
    fixed_iterations: bool = False
    infeasibility_tol: float = 1e-5
    polish: bool = True
    compaction: float = 0.125
    check_convexity: bool = True

    def __post_init__(self):
        _check_positive(self, "max_iter", "rho", "sigma", "check_every", "infeasibility_tol")
        _check_optional_positive(self, "tol", "rtol")
        if not 0.0 < self.alpha < 2.0:
            raise ValueError(f"ADMM(alpha={self.alpha}): the over-relaxation must lie in (0, 2).")
        _check_compaction(self)


@dataclasses.dataclass(frozen=True)
class Implicit:
    """Differentiate by the implicit function theorem on the KKT conditions at the solution (default).

    With D = Z S⁻¹ (duals over slacks of each one-sided inequality at the returned point), the
    linearized KKT system is ``[P + JᵀDJ, Aᵀ; A, 0]``; its solution with the cotangent as right-hand
    side gives the vector-Jacobian product for every field of the QP (and its transpose the
    Jacobian-vector product of forward mode). At an exact solution this is the
    active-set derivative: zero for the inactive bounds, and no information flows through an active
    bound (the gradient of x with respect to q along it vanishes).

    Attributes:
      refine: iterative-refinement steps on the (singular-safe, regularized) backward system.
    """

    refine: int = 3

    def __post_init__(self):
        if self.refine < 0:
            raise ValueError(f"Implicit(refine={self.refine}) must be >= 0.")


@dataclasses.dataclass(frozen=True)
class Relaxed:
    """Differentiate a smoothed KKT system that keeps gradients informative at active constraints.

    Each complementarity pair (slack s ≥ 0, dual z ≥ 0) at the solution is replaced by the point of the
    smoothed complementarity ``s̃ z̃ = mu, s̃ − z̃ = s − z`` (Chen–Harker–Kanzow–Smale smoothing),
    and the implicit derivative is taken with D = z̃/s̃. An active bound then still passes a share of
    the gradient to the variables it blocks, and a nearly-active inactive one already feels it;
    `mu → 0` recovers `Implicit()`. `mu` is in the units of slack × dual.
    """

    mu: float = 1e-3
    refine: int = 3

    def __post_init__(self):
        if not self.mu > 0:
            raise ValueError(f"Relaxed(mu={self.mu}) must be > 0 (mu -> 0 is Implicit()).")
        if self.refine < 0:
            raise ValueError(f"Relaxed(refine={self.refine}) must be >= 0.")


def _check_positive(obj, *names):
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ValueError(f"{type(obj).__name__}({name}={value!r}) must be > 0.")


def _check_compaction(obj):
    if not (isinstance(obj.compaction, (int, float)) and 0.0 <= obj.compaction < 1.0):
        raise ValueError(f"{type(obj).__name__}(compaction={obj.compaction!r}) must be a fraction in [0, 1) "
                         "(0: no compaction).")


def _check_optional_positive(obj, *names):
    for name in names:
        value = getattr(obj, name)
        if value is not None and not value >= 0:
            raise ValueError(f"{type(obj).__name__}({name}={value!r}) must be >= 0 or None (dtype default).")
