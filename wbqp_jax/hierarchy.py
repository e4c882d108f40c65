"""The strict-priority hierarchy: K level QPs solved in priority order (DESIGN.md §1, "The hierarchy").

Level k (k = 0 … K−1, 0 the highest) solves the level QP of `wbqp_jax.formulation`::

    min  ½ Σ_{r ∈ level k} w_r (J_r qdd − b_r)²  +  ½ ρ_k (tau, qdd, λ regularization)
    s.t. dynamics, contact wrenches, torque and friction bounds,
         |J_r qdd − b*_r| ≤ ε   for every row r of every higher level c < k,

where `b*_r = J_r qdd*_c` is the acceleration **achieved** at level c (not the one requested).

Pinning tolerance. Pins are two-sided bands (`Pinning.BAND`, general rows `l ≤ C x ≤ u`) of half-width
`Stack.pin_tol` (ε, task units: m/s², rad/s²), not equalities: a higher level's solution satisfies the
dynamics and bounds only to the solver tolerance, and stacked pins of several levels are often linearly
dependent (a redundant equality makes an interior point's KKT system singular and an inconsistent one makes
the level infeasible). A band of width ε > solver tolerance always contains the higher level's own solution,
so no level becomes infeasible through round-off, and redundant band rows are harmless. The achieved
acceleration of a higher level moves by at most ε at any lower level (each pin keeps its own level's `b*`,
so the drift does not accumulate). A generic lower-level objective presses against the band, so the band is
active and acts as an equality for the derivatives as well (d(J_c qdd)/d b*_c = I). `Pinning.EQUALITY`
gives the seed's exact equality rows instead.

Nearly dependent pins. When a level's rows are nearly dependent (a straight, ankle-less leg cannot move its
foot sideways without rolling it: singular values 2e-6 and 3e-16 next to O(1) among the 12 foot rows), the
band pins of those rows fence a direction only through their small difference, and a lower level pressing on
it needs duals ~1/σ (1e7): the interior point then ends at `MAX_ITER` (accepted, but slow and inexact).
`Stack.orthogonal_pins=True` pins each level's rows through their SVD, `|Uᵀ(J_c qdd − b*_c)| ≤ ε/√m_c`
(orthogonal rows σ_i v_iᵀ, which still keep every original row within ε), and releases the directions below
numerical rank, as the hierarchical QP solvers of Escande et al. do with a complete orthogonal decomposition.
The rotated band is the box inscribed in the ε-ball, tighter than the row band, so lower levels keep a little
less freedom. Measured (benchmarks/RESULTS.md, "Orthogonal pins"): on a COM task repeated with its Jacobian
moved by 1e-4 the last level took 22 iterations against 34; on the plain cascade it changed nothing that
matters, in the closed loops it did not help the Gymnasium humanoid and left the quadruped's posture level at
the iteration cap on 7 of 25 ticks against 3, and in float32 one of 8 perturbed lanes needed 91 iterations at
level 1 against 9. It is off by default for those reasons.

Regularization. Every level adds `Stack.reg` (small, keeps each level strictly convex so that the solution
and its implicit derivative are defined); the last level adds `Stack.reg_final` on top, which makes the final
`tau, qdd, F_s, λ` unique (minimum weighted norm among the lexicographic optima).

Work reuse. All K level QPs are built with identical shapes (every task row of the stack appears in every
level: as objective rows with weight 0 outside its level, as pin rows released with ±inf bounds until its
level is solved; the last level's rows are never pinned and get no pin rows), so the levels run in one
`lax.scan` (one compiled solver, not K). Each level can be warm started from the previous level's
primal-dual solution (`Stack.warm_start`, off by default: measured slower on the humanoid, see `Stack.resolve`);
level 0 has none to start from, so warm starts solve it outside the scan (a second compiled solver).
Across control ticks the work is reused by `solve_hierarchy(..., warm_start=last.levels)`: level k starts from
level k's own solution at the last tick (`HierarchySolution.levels`), which is close when the state moved
little, so it reaches the tolerance in fewer iterations; `cold_start` gives the shape-fixed "nothing to
start from" for a first tick. Measured on the 4-level humanoid cascade (CPU, 64 states moved by one
tick's worth, benchmarks/RESULTS.md "Warm start across ticks"): float32 iterations per level 7.7 / 6.4 /
8.7 / 8.4 cold against 3.6 / 4.2 / 6.6 / 6.8 warm; float64 gains less (pins 1e-5 wide move by more than
their width between ticks, so the lower levels restart their pinned rows). `WholeBodyController` warm
starts across ticks by default.

Precision. `Stack`'s `None` defaults (pin band, regularization, the interior point's δ floor) resolve per
dtype when the stack is solved (`Stack.resolve`): float32 needs a wider band; the regularization is the same.

Scaling. Each level QP is handed to the solver row-equilibrated (`formulation.scale_rows`: every row of
`A` and `C` divided by its infinity norm) and in scaled variables `x̃ = x / D` (`formulation.scale_variables`,
D from the supported weight and the torque limits: λ ~ m g / (N_S N_P), F_s ~ m g / N_S, tau ~ τ_max / 10).
Both are exact reformulations (same minimizer); without them the interior point lost accuracy on the
humanoid's levels (masses ~50, λ ~ 70 N next to O(1) accelerations) and failed with NUMERICAL_ERROR.

Failure. A level is accepted when its solve returns finite `x` and status `SOLVED` (or `MAX_ITER` with primal
residual ≤ ε, i.e. a feasible, possibly suboptimal point). Otherwise the level is flagged (`fallback`) and
**the previous level's solution is kept** and this level's rows are not pinned; before level 0 the previous
solution is the zero-torque, contact-free point `tau = 0, λ = 0, qdd = H⁻¹(−bias)` (dynamically consistent).
A level whose tasks cannot be met still returns its least-squares best; `met` flags levels whose weighted
task error exceeds `Stack.task_tol`. A task row holding NaN/inf is zeroed and its level reported as
`NUMERICAL_ERROR` + fallback (the other levels are solved normally). Non-finite robot terms give zero
`tau, qdd, F_s, λ` with status `NUMERICAL_ERROR`, never NaN.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax import _eager
from wbqp_jax._pytree import coerce_enums, pytree_dataclass
from wbqp_jax.formulation import (
    Layout,
    Objective,
    Pinning,
    Pins,
    Regularization,
    Variables,
    full_level_qp,
    full_variables,
    recover,
    reduce_terms,
    reduced_level_qp,
    residuals,
    scale_rows,
    scale_variables,
)
from wbqp_jax.qp.problem import QP, Solution, Status
from wbqp_jax.qp.solve import solve_qp
from wbqp_jax.qp.solvers import ADMM, Implicit, InteriorPoint, Relaxed, _default_refine

__all__ = [
    "Formulation",
    "Stack",
    "HierarchySolution",
    "solve_hierarchy",
    "solve_weighted",
    "level_problem",
    "level_variables",
]


class Formulation(enum.Enum):
    """Which encoding of the level QP is solved (both give the same `tau, qdd, F_s, λ`)."""

    REDUCED = "reduced"
    """x = (qdd, λ): N_J + 6 + N_S N_P N_F variables (68 nominally). The default: smaller, faster."""
    FULL = "full"
    """x = (tau, qdd, F_s, λ) in the seed's order (110 nominally)."""


DEFAULT_REG = Regularization(tau=1e-5, qdd=1e-5, lam=1e-5)
"""`Stack.reg` when unset, in both precisions (weights of ½‖τ‖², ½‖q̈‖², ½‖λ‖² in physical units)."""
DEFAULT_REG_FINAL = Regularization(tau=1e-4, qdd=1e-4, lam=1e-4)
"""`Stack.reg_final` when unset: added on top at the last level."""


@dataclasses.dataclass(frozen=True)
class Stack:
    """A static priority stack: `levels[k]` is a tuple of task names (or task specs with a `name`).

    Attributes:
      levels: K ≥ 1 levels, highest priority first; every name appears once.
      pin_tol: ε, the half-width of the band that pins higher levels' achieved accelerations (task units).
        Must exceed the solver's primal tolerance. `None`: 1e-5 in float64, 1e-2 in float32.
      reg: regularization added at every level. `None`: 1e-5 (`DEFAULT_REG`, both precisions: it is in
        physical units, and a larger one trades task accuracy for small torques, docs/float32.md).
      reg_final: added at the last level only (makes the final solution unique). `None`: 1e-4.
      solver: `InteriorPoint(...)` or `ADMM(...)` settings for every level. In float32 an `InteriorPoint`
        whose `delta_min` is unset gets 1e-5 (see `resolve`).
      formulation: `Formulation.REDUCED` (default) or `Formulation.FULL`.
      pinning: `Pinning.BAND` (default) or `Pinning.EQUALITY`.
      warm_start: warm start level k from level k−1's solution (default off, see `resolve`).
      orthogonal_pins: pin each level's rows through an orthonormal basis of their span (half-width
        ε / √m_c, rank-deficient directions released) instead of row by row (default off; see the module
        doc, "Nearly dependent pins").
      task_tol: a level whose weighted RMS task error exceeds this is reported as not `met`.
      diff: how each level solve is differentiated (`Implicit()` default, or `Relaxed(mu)`).

    `None` fields take dtype-dependent values when the stack is solved (`Stack.resolve(dtype)` shows them):
    float64 resolution (1e-16) lets the pins and the regularization be tight, float32 (6e-8 relative, P
    ~ 1e2 on the humanoid's levels) does not.
    """

    levels: tuple[tuple[Any, ...], ...]
    pin_tol: float | None = None
    reg: Regularization | None = None
    reg_final: Regularization | None = None
    # WBC levels converge in ≤ 16 iterations; a cap of 50 bounds what a failing lane costs the batch
    solver: InteriorPoint | ADMM = InteriorPoint(max_iter=50)
    formulation: Formulation = Formulation.REDUCED
    pinning: Pinning = Pinning.BAND
    warm_start: bool = False
    orthogonal_pins: bool = False
    task_tol: float = 1e-2
    diff: Implicit | Relaxed | None = None

    def __post_init__(self) -> None:
        levels = tuple(tuple(level) if isinstance(level, (tuple, list)) else (level,) for level in self.levels)
        object.__setattr__(self, "levels", levels)
        # "full" / "band" spell the enums too: compared by identity below, so coerce them here
        coerce_enums(self, formulation=Formulation, pinning=Pinning)
        if not self.task_tol > 0.0:
            raise ValueError(f"Stack.task_tol must be > 0, got {self.task_tol}")
        if not levels or any(len(level) == 0 for level in levels):
            raise ValueError(f"Stack needs at least one level and no empty level, got {levels!r}")
        names = self.names
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"Stack: task names must be unique, repeated: {dup}")
        if self.pin_tol is not None:
            if not self.pin_tol >= 0.0:
                raise ValueError(f"Stack.pin_tol must be >= 0, got {self.pin_tol}")
            if self.pinning is Pinning.BAND and self.pin_tol == 0.0:
                raise ValueError("Stack: Pinning.BAND needs pin_tol > 0 (use Pinning.EQUALITY for exact pins)")
        for field in ("reg", "reg_final"):
            if getattr(self, field) is not None and not isinstance(getattr(self, field), Regularization):
                raise TypeError(f"Stack.{field} must be a Regularization(tau, qdd, lam) or None, got "
                                f"{getattr(self, field)!r}")
        if not isinstance(self.solver, (InteriorPoint, ADMM)):
            raise TypeError(f"Stack.solver must be InteriorPoint(...) or ADMM(...), got {self.solver!r}")

    def resolve(self, dtype) -> "Stack":
        """This stack with every `None` field set for `dtype` (what `solve_hierarchy` actually runs).

        float64: pin_tol 1e-5, reg 1e-5, reg_final 1e-4, the solver as given except that an
        `InteriorPoint.cost_ratio` left unset becomes `inf` (both dtypes): the level QPs are row- and
        variable-scaled here, and every closed-loop behaviour was validated with the cost scaled by P alone;
        likewise an unset `InteriorPoint.augment` becomes 0 (the level QPs' P carries `reg`, so K_p is
        never singular; on 3 × 64 benchmark states in float32 the augmentation changed no lane's status
        and moved level 1's mean iterations by −0.1 to +0.6), and an unset `InteriorPoint.refine_predictor`
        becomes the solver's `refine` (the predictor refined like the corrector, as the stack was validated;
        unrefined, level 0 took more iterations on 128 float32 states, benchmarks/RESULTS.md "Refinement steps").
        float32: pin_tol 1e-2, the same reg 1e-5 / reg_final 1e-4, and `InteriorPoint.delta_min` 1e-5
        unless set (since 2026-12-20 also the solver's own float32 default in the Schur form; set here
        for either form). Why (H100 and CPU runs, benchmarks/RESULTS.md): with the former float32 floor
        δ_min = 1e-3 the pinned lower levels of the humanoid's 4-level stack stalled at MAX_ITER in 42 % of
        float32 lanes (complementarity stuck: the δ-regularized step cannot drive the slacks of active pins
        to zero); the level QPs here are row- and variable-scaled, so δ_min = 1e-5 is safe. The
        regularization is in physical units (N·m, N, m/s²), so it stays float64's: until 2026-12-17 float32
        took 1e-3 / 1e-2, which moved the torques by 45 % (median) against float64 on perturbed states and
        made the float32 controller fall to 15 N·s pushes; it had been needed only because the float32
        factor's diagonal boost (1e-5 then, `interior_point.FLOAT32_BOOST` = 1e-6 now) stalled the pinned
        levels at the smaller value. Now every lane solves in 7 / 6 / 8 / 8 iterations (mean; max 12) with
        torques within 2 % of float64's. Warm starts (`warm_start`,
        off by default in both precisions): a start from the previous level (duals of other objective
        rows, slacks at other pins) stalled level 1 in 17 % of float32 lanes; in float64 it costs the
        last level most (benchmark states: 7, 7, 13, 20 iterations warm vs 7, 8, 14, 15 cold; the
        closed-loop push sweep, 16 lanes × 150 ticks: 36.6 vs 26.7 iterations per tick, 8.5 vs 1.2 % of
        last-level solves at the cap, QP failures 2.6 vs 0.6 %, benchmarks/RESULTS.md).
        """
        is64 = np.dtype(dtype) == np.float64
        solver = self.solver
        if not is64 and isinstance(solver, InteriorPoint) and solver.delta_min is None:
            solver = dataclasses.replace(solver, delta_min=1e-5)
        if isinstance(solver, InteriorPoint) and solver.cost_ratio is None:
            solver = dataclasses.replace(solver, cost_ratio=math.inf)
        if isinstance(solver, InteriorPoint) and solver.augment is None:
            solver = dataclasses.replace(solver, augment=0.0)
        if isinstance(solver, InteriorPoint) and solver.refine_predictor is None:
            # refined like the corrector: unrefined, the cascade's level 0 took more iterations (RESULTS.md,
            # "Refinement steps"; the solver's own default is 0)
            solver = dataclasses.replace(solver, refine_predictor=_default_refine(dtype, solver.refine))
        pick = lambda v, a, b: v if v is not None else (a if is64 else b)  # noqa: E731
        return dataclasses.replace(
            self,
            pin_tol=pick(self.pin_tol, 1e-5, 1e-2),
            reg=self.reg if self.reg is not None else DEFAULT_REG,
            reg_final=self.reg_final if self.reg_final is not None else DEFAULT_REG_FINAL,
            solver=solver,
        )

    @property
    def names(self) -> list[str]:
        return [_task_name(t) for level in self.levels for t in level]

    @property
    def n_levels(self) -> int:
        return len(self.levels)


@pytree_dataclass
class HierarchySolution:
    """The result of `solve_hierarchy` / `solve_weighted` (all arrays; per-level fields have a leading K).

    tau (N_J,), qdd (nv,), F_s (N_S, 6), lam (N_S, N_P, N_F): the final, physically consistent solution.
    achieved: tuple of K arrays, `J_k qdd` of each level's stacked tasks at the final solution.
    pinned: tuple of K arrays, `b*_k = J_k qdd*_k` at level k's own solution (what lower levels pin).
    task_error (K,): weighted RMS task error `sqrt(Σ w (J qdd_k − b)² / Σ w)` at level k's own solution.
    met (K,): task_error ≤ task_tol.   fallback (K,): the level's solve was rejected (see module doc).
    status, iterations, primal_residual, dual_residual (K,): the level solves' own reports.
    dynamics_residual: ‖H qdd + bias − Sᵀ tau − Σ J_siᵀ F_si‖∞ of the final solution.
    levels: the K level solves' own `Solution`s (leading K; x in the formulation's variables, duals of
      the solver's row-scaled level QPs): what `solve_hierarchy(..., warm_start=...)` starts the next
      control tick's levels from. `solve_weighted` gives its one QP's solution (leading 1).
    """

    tau: jax.Array
    qdd: jax.Array
    F_s: jax.Array
    lam: jax.Array
    achieved: tuple[jax.Array, ...]
    pinned: tuple[jax.Array, ...]
    task_error: jax.Array
    met: jax.Array
    fallback: jax.Array
    status: jax.Array
    iterations: jax.Array
    primal_residual: jax.Array
    dual_residual: jax.Array
    dynamics_residual: jax.Array
    levels: Solution

    @property
    def ok(self) -> jax.Array:
        """Every level solved (no fallback)."""
        return ~jnp.any(self.fallback, axis=-1)


# ----------------------------------------------------------------------------------------------------------
# Gathering task terms
# ----------------------------------------------------------------------------------------------------------


def _task_name(t: Any) -> str:
    if isinstance(t, str):
        return t
    name = getattr(t, "name", None)
    if not isinstance(name, str):
        raise TypeError(f"a Stack level entry must be a task name (str) or a task spec with a `name`, got {t!r}")
    return name


def _gather(stack: Stack, tasks: Any, weights: Mapping[str, Any] | None, n_v: int):
    """Stack every task row: `(J (M, nv), b (M,), w (M,), row_level (M,) static, sizes per level)`."""
    names = stack.names
    if isinstance(tasks, Mapping):
        missing = [n for n in names if n not in tasks]
        if missing:
            raise KeyError(f"solve_hierarchy: no TaskTerms for {missing}; given: {sorted(tasks)}")
        flat = [tasks[n] for n in names]
    else:
        if not isinstance(tasks, Sequence) or len(tasks) != stack.n_levels:
            raise ValueError(
                f"tasks must be a mapping name → TaskTerms or a tuple of {stack.n_levels} per-level tuples"
            )
        flat = []
        for k, (level, given) in enumerate(zip(stack.levels, tasks)):
            given = tuple(given) if isinstance(given, (tuple, list)) else (given,)
            if len(given) != len(level):
                raise ValueError(f"tasks[{k}] has {len(given)} TaskTerms, Stack level {k} has {len(level)} tasks")
            flat.extend(given)
    if weights is not None:
        unknown = sorted(set(weights) - set(names))
        if unknown:
            raise KeyError(f"weights for unknown tasks {unknown}; stack tasks: {names}")
    Js, bs, ws, row_level, sizes = [], [], [], [], [0] * stack.n_levels
    i = 0
    for k, level in enumerate(stack.levels):
        for _ in level:
            t, name = flat[i], names[i]
            i += 1
            J, b = jnp.asarray(t.J), jnp.asarray(t.b)
            if J.ndim != 2 or J.shape[1] != n_v or b.shape != J.shape[:1]:
                raise ValueError(f"task {name!r}: J must be (m, {n_v}) and b (m,), got J {J.shape}, b {b.shape}")
            m = J.shape[0]
            w = jnp.ones((m,), J.dtype) if weights is None or name not in weights else weights[name]
            _check_weight(name, w)
            w = jnp.broadcast_to(jnp.asarray(w, J.dtype), (m,))
            Js.append(J)
            bs.append(b)
            ws.append(w)
            row_level += [k] * m
            sizes[k] += m
    return jnp.concatenate(Js), jnp.concatenate(bs), jnp.concatenate(ws), np.asarray(row_level), tuple(sizes)


def _check_weight(name: str, w) -> None:
    """Concrete row weights must be finite and ≥ 0 (a negative one makes the level's P indefinite; traced ones
    reach the level solve, whose convexity check ends it NUMERICAL_ERROR and falls back)."""
    if isinstance(w, jax.core.Tracer):
        return
    v = np.asarray(w)
    if v.size and not (np.all(np.isfinite(v)) and np.all(v >= 0)):
        raise ValueError(f"weights[{name!r}] must be finite and >= 0 (0 removes a row), got {v}")


# ----------------------------------------------------------------------------------------------------------
# The cascade
# ----------------------------------------------------------------------------------------------------------


@pytree_dataclass
class _Carry:
    sol: Solution  # previous level's solution (warm start and fallback)
    b_star: jax.Array  # (M,) achieved accelerations of the rows pinned so far
    pinned: jax.Array  # (M,) bool: row is pinned


def _free_fall(layout: Layout, terms: Any, formulation: Formulation) -> jax.Array:
    """The fallback point before level 0: tau = 0, λ = 0, F_s = 0, qdd = H⁻¹(−bias)."""
    qdd = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(terms.H), -terms.bias)
    if formulation is Formulation.REDUCED:
        return jnp.concatenate([qdd, jnp.zeros((layout.n_lam,), qdd.dtype)])
    return jnp.concatenate([jnp.zeros((layout.n_j,), qdd.dtype), qdd, jnp.zeros((layout.n_F + layout.n_lam,), qdd.dtype)])


def _level_qp(stack, layout, terms, rterms, objective, pins, reg):
    if stack.formulation is Formulation.REDUCED:
        return reduced_level_qp(layout, rterms, objective, pins, reg, stack.pinning)
    return full_level_qp(layout, terms, objective, pins, reg, stack.pinning)


def _variables(stack, layout, rterms, x) -> Variables:
    if stack.formulation is Formulation.REDUCED:
        return recover(layout, rterms, x)
    return full_variables(layout, x)


def _add_reg(a: Regularization, b: Regularization) -> Regularization:
    return Regularization(tau=a.tau + b.tau, qdd=a.qdd + b.qdd, lam=a.lam + b.lam)


def _accept(sol: Solution, pin_tol: float) -> jax.Array:
    finite = jnp.all(jnp.isfinite(sol.x))
    usable = (sol.status == Status.SOLVED) | ((sol.status == Status.MAX_ITER) & (sol.primal_residual <= pin_tol))
    return finite & usable


def _select(pred: jax.Array, a: Any, b: Any) -> Any:
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


def _dims(qp) -> tuple[int, int, int]:
    """(n, m_eq, m_in) of a level QP (or of its `jax.eval_shape`)."""
    return qp.q.shape[0], 0 if qp.A is None else qp.A.shape[0], 0 if qp.C is None else qp.C.shape[0]


def _zero_solution(qp, x: jax.Array) -> Solution:
    _, m_eq, m_in = _dims(qp)
    z = jnp.zeros((), x.dtype)
    return Solution(
        x=x,
        y=jnp.zeros((m_eq,), x.dtype),
        z=jnp.zeros((m_in,), x.dtype),
        z_box=jnp.zeros_like(x),
        status=jnp.asarray(Status.SOLVED, jnp.int32),
        iterations=jnp.zeros((), jnp.int32),
        primal_residual=z,
        dual_residual=z,
        gap=z,
    )


def _reg_terms(stack: Stack, layout: Layout, rterms: Any, reg_w: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """`(P, q)` of `½(ρ_τ‖tau‖² + ρ_q‖qdd‖² + ρ_λ‖λ‖²)` with traced weights `reg_w = (ρ_τ, ρ_q, ρ_λ)`."""
    L = layout
    if stack.formulation is Formulation.REDUCED:
        d = jnp.concatenate([jnp.full((L.n_v,), reg_w[1], dtype), jnp.full((L.n_lam,), reg_w[2], dtype)])
        M = jnp.concatenate([rterms.M_q, rterms.M_lam], axis=1)
        return jnp.diag(d) + reg_w[0] * (M.T @ M), reg_w[0] * (M.T @ rterms.t0)
    d = jnp.concatenate(
        [
            jnp.full((L.n_j,), reg_w[0], dtype),
            jnp.full((L.n_v,), reg_w[1], dtype),
            jnp.zeros((L.n_F,), dtype),
            jnp.full((L.n_lam,), reg_w[2], dtype),
        ]
    )
    return jnp.diag(d), jnp.zeros((L.n_var,), dtype)


def _highest_precision(fn):
    """Run `fn` with float32 matmuls at full precision: on GPUs they default to TF32, too coarse for
    these KKT systems (ENVIRONMENT.md)."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return fn(*args, **kwargs)

    return wrapped


@_highest_precision
def solve_hierarchy(
    stack: Stack,
    terms: Any,
    tasks: Any,
    weights: Mapping[str, Any] | None = None,
    layout: Layout | None = None,
    warm_start: Solution | None = None,
) -> HierarchySolution:
    """Solve the strict-priority stack for one robot state (jit / vmap / grad friendly).

    Args:
      stack: the static `Stack`.
      terms: `WholeBodyTerms` of the state (H, bias, S, J_s, X, V, active, tau_min, tau_max).
      tasks: a mapping task name → `TaskTerms(J (m, nv), b (m,))`, or a tuple with one tuple of TaskTerms
        per level in the stack's order.
      weights: optional mapping task name → row weight (scalar or (m,), traced, ≥ 0) inside its level;
        weight 0 removes a row and releases its pin (e.g. the contact task of a support in flight).
      layout: the static `Layout`; default `Layout.from_terms(terms)` (from `terms.actuated_dofs`).
      warm_start: `HierarchySolution.levels` of an earlier solve of the same stack and robot (the last
        control tick): level k starts from level k's solution there, so a tick close to the last one
        takes fewer iterations (module doc, "Work reuse"). A level whose entry has status
        `NUMERICAL_ERROR` starts cold (`cold_start` marks every level so, for a first tick). The answer
        does not depend on it beyond the solver's tolerance; it receives no derivative. `None`: every
        level cold (or from the level above, `Stack.warm_start`).

    Returns:
      `HierarchySolution`. Differentiable in forward and reverse mode (`jax.jvp`/`jacfwd`, `jax.grad`/
      `jacrev`) with respect to every array of `terms`, `tasks` and `weights`, including the paths
      through the pinned `b*` of higher levels.

    A concrete call (outside `jit`) runs one compiled program per (stack, layout, shapes), cached, as
    `solve_qp` does (wbqp_jax/_eager.py).
    """
    if _eager.concrete((terms, tasks, weights, warm_start)) and _eager.hashable(stack, layout):
        # One compiled program per (stack, layout, shapes); the checks of concrete values run first.
        layout = Layout.from_terms(terms) if layout is None else layout
        for name, w in (weights or {}).items():
            _check_weight(name, w)
        return _eager.run(_hierarchy_program, stack, terms, tasks, weights, layout, warm_start)
    return _solve_hierarchy(stack, terms, tasks, weights, layout, warm_start)


def _solve_hierarchy(stack, terms, tasks, weights, layout, warm_start) -> HierarchySolution:
    p = _prepare(stack, terms, tasks, weights, layout)
    stack = p.stack
    layout, J, b, w, rterms, dtype, D = p.layout, p.J, p.b, p.w, p.rterms, p.dtype, p.D
    K, M = stack.n_levels, J.shape[0]
    build, level_rows, reg_arr = p.build, p.level_rows, p.reg_arr

    def level(carry: _Carry, inputs, warm: bool):
        rows, reg_w, bad, last = inputs
        qp = build(rows, carry.pinned, carry.b_star, reg_w)
        start = _to_solver(last, D) if last is not None else (carry.sol if warm else None)
        sol = solve_qp(qp, solver=stack.solver, warm_start=start, diff=stack.diff)
        sol = sol.replace(status=jnp.where(bad, jnp.int32(Status.NUMERICAL_ERROR), sol.status))
        ok = _accept(sol, stack.pin_tol) & ~bad
        # A rejected level keeps the previous solution (x and duals) and pins nothing new. The carried
        # solution is in the solver's scaled variables x̃ = x / D (warm starts stay consistent).
        kept = _select(ok, sol.replace(x=jnp.nan_to_num(sol.x)), carry.sol)
        achieved = J @ _variables(stack, layout, rterms, D * kept.x).qdd
        new_rows = (rows > 0) & (w > 0) & ok
        r = achieved - b
        task_error = jnp.sqrt(jnp.sum(rows * w * r * r) / jnp.maximum(jnp.sum(rows * w), jnp.finfo(dtype).tiny))
        out = dict(
            status=sol.status,
            iterations=sol.iterations,
            primal_residual=sol.primal_residual,
            dual_residual=sol.dual_residual,
            fallback=~ok,
            task_error=task_error,
            b_star=jnp.where(rows > 0, achieved, 0.0),
            levels=_from_solver(sol, D),
        )
        carry = _Carry(sol=kept, b_star=jnp.where(new_rows, achieved, carry.b_star), pinned=carry.pinned | new_rows)
        return carry, out

    # Level 0 is solved cold (nothing to reuse yet); its "previous solution" is the free-fall fallback.
    qp0 = build(level_rows[0], jnp.zeros((M,), bool), jnp.zeros((M,), dtype), reg_arr[0])
    carry = _Carry(
        sol=_zero_solution(qp0, _free_fall(layout, terms, stack.formulation) / D),
        b_star=jnp.zeros((M,), dtype),
        pinned=jnp.zeros((M,), bool),
    )
    if warm_start is not None:
        _check_levels(warm_start, K, qp0)
    xs = (level_rows, reg_arr, p.level_bad, warm_start)
    if stack.warm_start and K > 1 and warm_start is None:
        # Level 0 has no solution to start from: solved cold outside the scan, levels 1.. warm in it
        # (two compiled solvers).
        carry, out0 = level(carry, jax.tree_util.tree_map(lambda a: a[0], xs), warm=False)
        carry, rest = jax.lax.scan(lambda c, x: level(c, x, warm=True), carry,
                                   jax.tree_util.tree_map(lambda a: a[1:], xs))
        outs = jax.tree_util.tree_map(lambda a, r: jnp.concatenate([a[None], r]), out0, rest)
    else:
        # Every level cold: one scan over all K, so one compiled solver (half the compile time).
        carry, outs = jax.lax.scan(lambda c, x: level(c, x, warm=False), carry, xs)
    return _finish(stack, layout, terms, rterms, D * carry.sol.x, J, p.row_level, p.sizes, outs)


_hierarchy_program = jax.jit(_highest_precision(_solve_hierarchy), static_argnums=(0, 4))


def cold_start(
    stack: Stack,
    terms: Any,
    tasks: Any,
    weights: Mapping[str, Any] | None = None,
    layout: Layout | None = None,
) -> Solution:
    """A `warm_start` for `solve_hierarchy` that starts every level cold: the shape of
    `HierarchySolution.levels`, every status `NUMERICAL_ERROR`, zeros elsewhere.

    For a carry that must have its shape before the first solve (a controller's state, an RL env's
    reset). Only shapes are traced (`jax.eval_shape`), nothing is computed.
    """
    def first_qp(terms, tasks, weights):
        p = _prepare(stack, terms, tasks, weights, layout)
        M = p.J.shape[0]
        return p.build(p.level_rows[0], jnp.zeros((M,), bool), jnp.zeros((M,), p.dtype), p.reg_arr[0])

    qp = jax.eval_shape(first_qp, terms, tasks, weights)
    dtype = qp.q.dtype
    n, m_eq, m_in = _dims(qp)
    K = stack.n_levels
    zeros = lambda *shape: jnp.zeros((K, *shape), dtype)  # noqa: E731
    return Solution(x=zeros(n), y=zeros(m_eq), z=zeros(m_in), z_box=zeros(n),
                    # int(): jnp.full of an IntEnum is weakly typed, and a carry whose types change after the
                    # first solve recompiles every jitted loop over it (an RL env's scan of steps)
                    status=jnp.full((K,), int(Status.NUMERICAL_ERROR), jnp.int32), iterations=jnp.zeros((K,), jnp.int32),
                    primal_residual=zeros(), dual_residual=zeros(), gap=zeros())


def _check_levels(ws: Any, K: int, qp) -> None:
    if not isinstance(ws, Solution):
        raise TypeError("solve_hierarchy(warm_start=...) takes the `levels` of an earlier HierarchySolution "
                        f"(or `cold_start(...)`), got {type(ws).__name__}.")
    n, m_eq, m_in = _dims(qp)
    expect = {"x": (K, n), "y": (K, m_eq), "z": (K, m_in), "z_box": (K, n), "status": (K,)}
    for name, shape in expect.items():
        got = tuple(jnp.shape(getattr(ws, name)))
        if got != shape:
            raise ValueError(f"solve_hierarchy: warm_start.{name} has shape {got}, this stack's levels need "
                             f"{shape}: pass the `levels` of a solve of the same stack, robot and tasks "
                             "(or `cold_start(...)`).")


def _to_solver(sol: Solution, D: jax.Array) -> Solution:
    """A level solution in the formulation's variables x → the solver's x̃ = x / D (z̃_box = D z_box)."""
    return sol.replace(x=sol.x / D, z_box=sol.z_box * D)


def _from_solver(sol: Solution, D: jax.Array) -> Solution:
    """Inverse of `_to_solver`: D changes with the state (the supported weight), so a warm start for the
    next tick is kept in the formulation's own units."""
    return sol.replace(x=D * sol.x, z_box=sol.z_box / D)


@dataclasses.dataclass(frozen=True)
class _Prepared:
    stack: Stack  # resolved for the problem's dtype (`Stack.resolve`)
    layout: Layout
    J: jax.Array
    b: jax.Array
    w: jax.Array
    row_level: np.ndarray
    sizes: tuple[int, ...]
    rterms: Any
    dtype: Any
    level_rows: jax.Array  # (K, M) 1 on the objective rows of level k
    reg_arr: jax.Array  # (K, 3) (ρ_τ, ρ_q, ρ_λ) of level k
    level_bad: jax.Array  # (K,) bool: the level's task terms hold non-finite values
    D: jax.Array  # (n,) variable scaling x = D x̃ of the solved problems
    build_x: Any  # (rows, pinned, b_star, reg_w) -> row-scaled QP in x
    build: Any  # (rows, pinned, b_star, reg_w) -> row- and variable-scaled QP in x̃


def _prepare(stack, terms, tasks, weights, layout) -> _Prepared:
    layout = Layout.from_terms(terms) if layout is None else layout
    J, b, w, row_level, sizes = _gather(stack, tasks, weights, layout.n_v)
    dtype = jnp.result_type(terms.H, J)
    stack = stack.resolve(dtype)
    K = stack.n_levels
    # Non-finite task rows would poison every level (all rows appear in every level's QP with weight 0
    # outside their own): zero them and flag their level instead.
    row_ok = jnp.isfinite(b) & jnp.all(jnp.isfinite(J), axis=1) & jnp.isfinite(w)
    J = jnp.where(row_ok[:, None], J, 0.0)
    b, w = jnp.where(row_ok, b, 0.0), jnp.where(row_ok, w, 0.0)
    level_bad = jnp.stack([jnp.any(~row_ok[row_level == k]) for k in range(K)])
    rterms = None
    if stack.formulation is Formulation.REDUCED:
        rterms = reduce_terms(layout, terms)
        # The reduced form trusts the layout's actuated dofs; hand-built terms under jit only have the
        # free-joint-first guess (`Layout.from_terms`), so a traced S that disagrees fails every level.
        level_bad = level_bad | layout.s_mismatch(terms.S)
    eps = jnp.asarray(stack.pin_tol, dtype)
    D = _variable_scale(stack, layout, terms, dtype)
    # Per-level structure as constant arrays, so that levels 1..K-1 share one compiled solve in a scan:
    # the objective rows of level k and its regularization weights (ρ_τ, ρ_q, ρ_λ).
    level_rows = jnp.asarray(row_level[None, :] == np.arange(K)[:, None], dtype)
    regs = [stack.reg] * (K - 1) + [_add_reg(stack.reg, stack.reg_final)]
    reg_arr = jnp.asarray([[r.tau, r.qdd, r.lam] for r in regs], dtype)

    # Rows of the last level are never pinned: only the rows of levels 0..K-2 get pin rows.
    pin_idx = np.flatnonzero(row_level < K - 1)
    pin_rows = _orthogonal_pins(J, w, row_level, pin_idx, eps) if stack.orthogonal_pins else None

    def build_x(rows, pinned, b_star, reg_w):
        if pin_rows is None:
            pinned, b_star = pinned[pin_idx], b_star[pin_idx]
            pins = Pins(J=J[pin_idx], b=jnp.where(pinned, b_star, 0.0), tol=jnp.where(pinned, eps, jnp.inf))
        else:
            pins = pin_rows(pinned, b_star)
        qp = _level_qp(stack, layout, terms, rterms, Objective(J=J, b=b, w=rows * w), pins, Regularization())
        P_reg, q_reg = _reg_terms(stack, layout, rterms, reg_w, dtype)
        return scale_rows(qp.replace(P=qp.P + P_reg, q=qp.q + q_reg))

    def build(rows, pinned, b_star, reg_w):
        return scale_rows(scale_variables(build_x(rows, pinned, b_star, reg_w), D))

    return _Prepared(stack, layout, J, b, w, row_level, sizes, rterms, dtype, level_rows, reg_arr, level_bad, D,
                     build_x, build)


def _orthogonal_pins(J, w, row_level, pin_idx, eps):
    """`Stack.orthogonal_pins`: each level's pins through an orthonormal basis of its rows' span.

    Level c's live rows (w > 0) `J_c = U Σ Vᵀ` are pinned as `Uᵀ J_c qdd` (rows σ_i v_iᵀ, mutually
    orthogonal) within ε / √m_c of `Uᵀ b*_c`: since ‖U d‖∞ ≤ ‖d‖₂ ≤ √m_c ‖d‖∞, every original row stays
    within ε of its b*, and the level's own solution stays feasible. Directions with σ_i below numerical
    rank are released: they are round-off after the row scaling, and pinning them is what needed duals of
    ~1e7 (nearly dependent rows, benchmarks/RESULTS.md). U carries no gradient (the SVD's derivative is
    undefined at repeated σ); the pin's J_c and b* do. Returns `(pinned (M,), b_star (M,)) -> Pins`.
    """
    dtype = J.dtype
    live = (w > 0)[:, None]
    levels = row_level[pin_idx]
    blocks, keep, tol = [], [], []
    for c in np.unique(levels):
        rows = pin_idx[levels == c]
        Jc = jax.lax.stop_gradient(jnp.where(live[rows], J[rows], 0.0))
        m = rows.size
        U, s, _ = jnp.linalg.svd(Jc, full_matrices=True)
        s = jnp.concatenate([s, jnp.zeros((m - s.size,), dtype)]) if s.size < m else s
        # numpy's matrix_rank threshold, ×10: σ_max · max(m, n) · eps
        keep.append(s > 10.0 * jnp.max(s, initial=0.0) * max(Jc.shape) * jnp.finfo(dtype).eps)
        blocks.append(U.T)
        tol.append(jnp.full((m,), eps / math.sqrt(m), dtype))
    Q = jax.scipy.linalg.block_diag(*blocks) if blocks else jnp.zeros((0, 0), dtype)
    keep = jnp.concatenate(keep) if keep else jnp.zeros((0,), bool)
    tol = jnp.concatenate(tol) if tol else jnp.zeros((0,), dtype)
    Jp = Q @ jnp.where(live[pin_idx], J[pin_idx], 0.0)

    def pins(pinned, b_star):
        pinned = pinned[pin_idx]
        b = jnp.where(pinned & live[pin_idx, 0], b_star[pin_idx], 0.0)
        # a level is pinned as a whole (its rows are mixed by U) once any of its rows is
        on = jax.ops.segment_max(pinned.astype(jnp.int32), jnp.asarray(levels), num_segments=int(row_level.max()) + 1)
        on = (on[levels] > 0) & keep
        return Pins(J=Jp, b=jnp.where(on, Q @ b, 0.0), tol=jnp.where(on, tol, jnp.inf))

    return pins


def _variable_scale(stack: Stack, layout: Layout, terms: Any, dtype) -> jax.Array:
    """Typical magnitudes D of the variables, so the solver works on x̃ = x / D of order one.

    Forces scale with the weight the supports carry, ‖bias‖∞ over the unactuated rows (≈ m g standing):
    F_s ~ that / N_S, λ ~ that / (N_S N_P); torques with ‖tau_max‖∞ / 10; accelerations are O(1). The
    minimizer does not depend on D (an exact change of variables), so D carries no gradient.
    """
    L = layout
    un = np.asarray(L.unactuated, dtype=int)
    load = jnp.maximum(jnp.max(jnp.abs(terms.bias[un]), initial=0.0), 1.0) if un.size else jnp.ones((), dtype)
    s_F = jnp.maximum(load / max(L.n_s, 1), 1.0)
    s_lam = jnp.maximum(s_F / max(L.n_p, 1), 1.0)
    lim = jnp.where(jnp.isfinite(terms.tau_max), jnp.abs(terms.tau_max), 0.0)
    s_tau = jnp.maximum(jnp.max(lim, initial=0.0) / 10.0, 1.0)
    parts = [jnp.ones((L.n_v,), dtype), jnp.full((L.n_lam,), s_lam, dtype)]
    if stack.formulation is Formulation.FULL:
        parts = [jnp.full((L.n_j,), s_tau, dtype), parts[0], jnp.full((L.n_F,), s_F, dtype), parts[1]]
    D = jnp.concatenate(parts).astype(dtype)
    # A non-finite state (NaN terms) must not turn the scaling itself into NaN.
    return jax.lax.stop_gradient(jnp.where(jnp.isfinite(D), D, 1.0))


def level_problem(
    stack: Stack,
    terms: Any,
    tasks: Any,
    k: int,
    pinned: Sequence[jax.Array],
    weights: Mapping[str, Any] | None = None,
    layout: Layout | None = None,
) -> QP:
    """The QP that `solve_hierarchy` solves at level `k` (row-scaled, in `stack.formulation`'s variables),
    given the achieved accelerations `pinned[c] = b*_c` of the higher levels c < k (e.g.
    `HierarchySolution.pinned[:k]`). For independent re-solves (tests, CPU reference solvers)."""
    p = _prepare(stack, terms, tasks, weights, layout)
    stack = p.stack
    if not 0 <= k < stack.n_levels or len(pinned) < k:
        raise ValueError(f"level_problem: need 0 <= k < {stack.n_levels} and b* of the {k} higher levels")
    M = p.J.shape[0]
    b_star = jnp.concatenate([jnp.asarray(pinned[c], p.dtype) for c in range(k)] + [jnp.zeros((M - sum(p.sizes[:k]),), p.dtype)])
    is_pinned = jnp.asarray(p.row_level < k) & (p.w > 0)
    return p.build_x(p.level_rows[k], is_pinned, b_star, p.reg_arr[k])


def level_variables(stack: Stack, terms: Any, x: jax.Array, layout: Layout | None = None) -> Variables:
    """`tau, qdd, F_s, λ` of a solution `x` of `level_problem` (either formulation)."""
    layout = Layout.from_terms(terms) if layout is None else layout
    rterms = reduce_terms(layout, terms) if stack.formulation is Formulation.REDUCED else None
    return _variables(stack, layout, rterms, x)


def _finish(stack, layout, terms, rterms, x, J, row_level, sizes, outs) -> HierarchySolution:
    v = _variables(stack, layout, rterms, x)
    finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(v.tau))
    # Non-finite inputs (NaN terms) can make even the fallback non-finite: return zeros, flagged.
    v = jax.tree_util.tree_map(lambda a: jnp.where(finite, a, 0.0), v)
    dyn, wrench = residuals(layout, terms, v)
    dyn_res = jnp.maximum(jnp.max(jnp.abs(dyn)), jnp.max(jnp.abs(wrench), initial=0.0))
    status = jnp.where(finite, outs["status"], jnp.int32(Status.NUMERICAL_ERROR)).astype(jnp.int32)
    achieved_all = J @ v.qdd
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    achieved = tuple(achieved_all[offsets[k] : offsets[k + 1]] for k in range(len(sizes)))
    pinned = tuple(outs["b_star"][k, offsets[k] : offsets[k + 1]] for k in range(len(sizes)))
    return HierarchySolution(
        tau=v.tau,
        qdd=v.qdd,
        F_s=v.F_s,
        lam=v.lam,
        achieved=achieved,
        pinned=pinned,
        task_error=outs["task_error"],
        met=outs["task_error"] <= stack.task_tol,
        fallback=outs["fallback"] | ~finite,
        status=status,
        iterations=outs["iterations"],
        primal_residual=outs["primal_residual"],
        dual_residual=outs["dual_residual"],
        dynamics_residual=jnp.where(finite, dyn_res, jnp.inf),
        levels=outs["levels"],
    )


@_highest_precision
def solve_weighted(
    stack: Stack,
    terms: Any,
    tasks: Any,
    level_weights: Sequence[float] | jax.Array | None = None,
    weights: Mapping[str, Any] | None = None,
    layout: Layout | None = None,
) -> HierarchySolution:
    """The weighted-sum alternative over the same tasks: **one** QP with every level in the objective,

        min ½ Σ_k ω_k Σ_{r ∈ level k} w_r (J_r qdd − b_r)² + ½(reg + reg_final)   s.t. the same constraints,

    `ω_k = level_weights[k]` (default `100^(K−1−k)`: 1e6, 1e4, 1e2, 1 for four levels). No pins, so
    priorities leak: a lower level's target moves higher levels' achieved accelerations. Returns a
    `HierarchySolution` whose per-level fields all report the single solve.
    """
    p = _prepare(stack, terms, tasks, weights, layout)
    stack = p.stack
    layout, J, b, w, row_level, sizes, rterms, dtype = p.layout, p.J, p.b, p.w, p.row_level, p.sizes, p.rterms, p.dtype
    K = stack.n_levels
    omega = jnp.asarray([100.0 ** (K - 1 - k) for k in range(K)] if level_weights is None else level_weights, dtype)
    if omega.shape != (K,):
        raise ValueError(f"level_weights must have {K} entries, got shape {omega.shape}")
    reg = _add_reg(stack.reg, stack.reg_final)
    qp = scale_rows(_level_qp(stack, layout, terms, rterms, Objective(J=J, b=b, w=omega[row_level] * w), None, reg))
    sol = solve_qp(scale_rows(scale_variables(qp, p.D)), solver=stack.solver, diff=stack.diff)
    ok = _accept(sol, stack.pin_tol) & ~jnp.any(p.level_bad)
    x = jnp.where(ok, p.D * jnp.nan_to_num(sol.x), _free_fall(layout, terms, stack.formulation))
    achieved = J @ _variables(stack, layout, rterms, x).qdd
    r = achieved - b
    level_rows = jnp.asarray(row_level[None, :] == np.arange(K)[:, None], dtype)
    task_error = jnp.sqrt((level_rows * w) @ (r * r) / jnp.maximum(level_rows @ w, jnp.finfo(dtype).tiny))
    rep = lambda a: jnp.broadcast_to(a, (K,))  # noqa: E731
    outs = dict(
        status=rep(sol.status),
        iterations=rep(sol.iterations),
        primal_residual=rep(sol.primal_residual),
        dual_residual=rep(sol.dual_residual),
        fallback=rep(~ok),
        task_error=task_error,
        b_star=level_rows * achieved[None, :],
        levels=jax.tree_util.tree_map(lambda a: a[None], _from_solver(sol, p.D)),
    )
    return _finish(stack, layout, terms, rterms, x, J, row_level, sizes, outs)
