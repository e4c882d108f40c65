"""The level QP of one prioritized whole-body-control level (DESIGN.md §1): full and reduced forms.

One level minimizes its tasks' error subject to the rigid-body dynamics, the contact wrench model and the
pinned accelerations of all higher levels::

    min  ½ ‖W^½ (J_t qdd − b_t)‖²  +  ½ (ρ_τ ‖tau‖² + ρ_q ‖qdd‖² + ρ_λ ‖λ‖²)
    s.t. H qdd + bias = Sᵀ tau + Σ_i J_siᵀ F_si                (dynamics, nv rows)
         F_si = Σ_j X_ij V λ_ij                                (contact wrenches, 6 per support)
         J_c qdd = b_c*        (or |J_c qdd − b_c*| ≤ ε)        (higher-priority tasks, N_hpt rows)
         tau_min ≤ tau ≤ tau_max,   0 ≤ λ ≤ λ_max               (λ_max = 0 on an inactive support)

`W = diag(w)` holds traced row weights (0 removes a row). The small regularization ρ makes the level strictly
convex (unique `x`, well-defined implicit derivatives); `Regularization` documents the defaults.

Two equivalent encodings of this problem are built here:

* **full** (`full_level_qp`): the seed's variables `x = (tau, qdd, F_s, λ)` in exactly the seed's order and
  its rows in the seed's order (dynamics, wrenches, pinned tasks). `Layout` gives the seed's index ranges;
  nominally 110 variables and 48 + N_hpt equality rows.
* **reduced** (`reduced_level_qp`): `F_s = W_λ λ` and the actuated dynamics rows
  `tau = D⁻ᵀ (H qdd + bias − G_λ λ)_act` (with `D = S[:, act]`) are substituted, leaving `x = (qdd, λ)`
  (68 nominally) with the unactuated (floating-base) dynamics rows and the pins as equalities (or pins as
  bands), the torque bounds as general rows `tau_min − t0 ≤ [M_q M_λ] x ≤ tau_max − t0`, and λ's bounds as
  box bounds. `recover` returns the same `tau, qdd, F_s, λ` as the full form.

Frames (docs/architecture.md): `J_si` is the 6×nv spatial Jacobian of support i at its origin `o_i`,
world-aligned, rows [angular; linear]; `F_si` is [moment about o_i; force], world-aligned, exerted by the
environment on the robot; `X_ij` (6×3) maps a world-frame point force at `p_ij` to `F_si`; `V` (3×N_F) holds
the world-frame unit edges of the friction pyramid, so the point force is `V λ_ij`.

Inactive supports keep their columns: their λ are bounded above by 0. In the reduced form, so that a solver
that leaves them at round-off level cannot move the robot, their columns in the dynamics are also multiplied
by `active` and `recover` returns `λ · active` (exactly 0); the full form is the seed's, unmasked.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.qp.problem import QP

__all__ = [
    "Layout",
    "Objective",
    "Pins",
    "Pinning",
    "Regularization",
    "Variables",
    "ReducedTerms",
    "full_level_qp",
    "full_variables",
    "reduce_terms",
    "reduced_level_qp",
    "recover",
    "contact_force_map",
    "residuals",
    "scale_rows",
    "scale_variables",
]


def _concrete(x) -> np.ndarray | None:
    """`x` as a numpy array, or None when it is a tracer (under `jit` / `vmap`)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


# ----------------------------------------------------------------------------------------------------------
# Static structure: sizes and the seed's index layout
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Layout:
    """Sizes and the seed's index layout of one level QP (static, hashable).

    `n_j` actuated joints (= nu, length of tau), `n_v` generalized velocities, `n_s` supports, `n_p` contact
    points per support, `n_f` friction-pyramid faces. `actuated` are the dof indices (columns of `S`) that the
    actuators act on; the remaining dofs (`unactuated`, the floating base) give the reduced formulation's
    equality rows. `diagonal_S` records that `S[:, actuated]` is diagonal (a gear per joint), which lets the
    reduced form divide instead of solving a linear system.
    """

    n_j: int
    n_v: int
    n_s: int
    n_p: int
    n_f: int
    actuated: tuple[int, ...]
    diagonal_S: bool = True

    def __post_init__(self) -> None:
        for name in ("n_j", "n_v", "n_s", "n_p", "n_f"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"Layout.{name} must be a non-negative int, got {v!r}")
        if len(self.actuated) != self.n_j:
            raise ValueError(
                f"Layout: {len(self.actuated)} actuated dofs given for n_j={self.n_j} actuators; the reduced "
                "formulation needs one actuated dof per actuator (S[:, actuated] square and invertible)"
            )
        if len(set(self.actuated)) != self.n_j or any(not 0 <= a < self.n_v for a in self.actuated):
            raise ValueError(f"Layout.actuated must be distinct dof indices in [0, {self.n_v}), got {self.actuated}")

    # -- construction ------------------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        n_j: int,
        n_s: int,
        n_p: int,
        n_f: int,
        n_v: int | None = None,
        actuated: tuple[int, ...] | None = None,
        diagonal_S: bool = True,
    ) -> Layout:
        """A layout from sizes. Defaults: `n_v = n_j + 6` and MuJoCo's convention that the free joint's
        six dofs come first, so the actuated dofs are `6 .. n_v-1`."""
        n_v = n_j + 6 if n_v is None else n_v
        if actuated is None:
            actuated = tuple(range(n_v - n_j, n_v))
        return cls(int(n_j), int(n_v), int(n_s), int(n_p), int(n_f), tuple(int(a) for a in actuated), diagonal_S)

    @classmethod
    def from_terms(cls, terms: Any) -> Layout:
        """The layout of `terms` (a `WholeBodyTerms`). Sizes come from the shapes.

        The actuated dofs come from `terms.actuated_dofs` (static structure that `whole_body_terms` sets, so
        this holds under `jit` and `vmap` too); for hand-built terms without it, from `terms.S` when S is
        concrete (the columns of S that are not identically zero, structure checked). Hand-built terms under
        `jit` fall back to the free-joint-first convention of `Layout.create`; `solve_hierarchy` checks that
        against the traced S and reports a mismatch as `NUMERICAL_ERROR` on every level.
        """
        if len(terms.S.shape) != 2:
            raise ValueError(f"Layout.from_terms: S must be (nu, nv); got shape {terms.S.shape} (unbatched terms "
                             "only: jax.vmap the solve over a batch)")
        nu, nv = terms.S.shape
        n_s, n_p = terms.X.shape[0], terms.X.shape[1]
        n_f = terms.V.shape[-1]
        dofs = getattr(terms, "actuated_dofs", None)
        S = _concrete(terms.S)
        if dofs is not None:
            return cls._from_dofs(tuple(int(i) for i in dofs), nu, nv, n_s, n_p, n_f, S)
        if S is None:
            return cls.create(nu, n_s, n_p, n_f, n_v=nv)
        actuated = tuple(int(c) for c in np.flatnonzero(np.any(S != 0.0, axis=0)))
        if len(actuated) != nu:
            raise ValueError(
                f"Layout.from_terms: S acts on {len(actuated)} dofs but has {nu} actuators; the reduced "
                "formulation needs S[:, actuated] square and invertible (use the full formulation otherwise)"
            )
        D = S[:, list(actuated)]
        if abs(np.linalg.det(D)) < 1e-12 * max(1.0, np.abs(D).max()) ** nu:
            raise ValueError("Layout.from_terms: S[:, actuated] is singular; actuators are not independent")
        diagonal = bool(np.all(D == np.diag(np.diag(D))))
        return cls(nu, nv, n_s, n_p, n_f, actuated, diagonal)

    @classmethod
    def _from_dofs(cls, dofs, nu, nv, n_s, n_p, n_f, S) -> Layout:
        """From the dof of each actuator (actuator order): S is the 0/1 selection S[a, dofs[a]] = 1, so
        S[:, sorted(dofs)] is a permutation, diagonal exactly when the actuators come in dof order."""
        if len(dofs) != nu or len(set(dofs)) != nu or any(not 0 <= a < nv for a in dofs):
            raise ValueError(
                f"terms.actuated_dofs = {dofs} must name {nu} distinct dofs in [0, {nv}), one per row of S"
            )
        if S is not None:
            expected = np.zeros((nu, nv))
            expected[np.arange(nu), list(dofs)] = 1.0
            if not np.array_equal(S != 0.0, expected != 0.0):
                raise ValueError("terms.actuated_dofs does not match the nonzeros of terms.S (one per row, at "
                                 "the actuator's dof); build terms with whole_body_terms or drop actuated_dofs")
        actuated = tuple(sorted(dofs))
        return cls(nu, nv, n_s, n_p, n_f, actuated, list(dofs) == list(actuated))

    def s_mismatch(self, S: jax.Array) -> jax.Array:
        """Traced check that S has this layout's structure: True where the reduced form would be wrong
        (S acts on a dof outside `actuated`, or S[:, actuated] is not diagonal though `diagonal_S` says so)."""
        un = np.asarray(self.unactuated, dtype=int)
        bad = jnp.any(S[..., un] != 0.0) if un.size else jnp.zeros((), bool)
        if self.diagonal_S:
            D = S[..., np.asarray(self.actuated, dtype=int)]
            off = ~np.eye(self.n_j, dtype=bool)
            bad = bad | jnp.any(jnp.where(off, D, 0.0) != 0.0) | jnp.any(jnp.diagonal(D, axis1=-2, axis2=-1) == 0.0)
        return bad

    # -- sizes ------------------------------------------------------------------------------------------

    @property
    def unactuated(self) -> tuple[int, ...]:
        act = set(self.actuated)
        return tuple(i for i in range(self.n_v) if i not in act)

    @property
    def n_tau(self) -> int:
        return self.n_j

    @property
    def n_qdd(self) -> int:
        return self.n_v

    @property
    def n_F(self) -> int:
        return 6 * self.n_s

    @property
    def n_lam(self) -> int:
        return self.n_s * self.n_p * self.n_f

    @property
    def n_var(self) -> int:
        """Full formulation: `2 N_J + 6 + 6 N_S + N_S N_P N_F` (110 nominally)."""
        return self.n_tau + self.n_qdd + self.n_F + self.n_lam

    @property
    def n_var_reduced(self) -> int:
        """Reduced formulation: `N_J + 6 + N_S N_P N_F` (68 nominally)."""
        return self.n_qdd + self.n_lam

    @property
    def n_dyn_rows(self) -> int:
        return self.n_v

    @property
    def n_wrench_rows(self) -> int:
        return 6 * self.n_s

    def n_eq(self, n_hpt: int = 0) -> int:
        """Full formulation equality rows with pins as equalities: `N_J + 6 + 6 N_S + N_hpt` (48 + N_hpt)."""
        return self.n_dyn_rows + self.n_wrench_rows + n_hpt

    # -- variable index ranges (0-based, half-open slices) -------------------------------------------

    @property
    def tau(self) -> slice:
        return slice(0, self.n_j)

    @property
    def qdd(self) -> slice:
        return slice(self.n_j, self.n_j + self.n_v)

    @property
    def F_s(self) -> slice:
        o = self.n_j + self.n_v
        return slice(o, o + self.n_F)

    @property
    def lam(self) -> slice:
        o = self.n_j + self.n_v + self.n_F
        return slice(o, o + self.n_lam)

    def F_s_i(self, i: int) -> slice:
        """Support i's wrench: `2N_J+6+6i .. 2N_J+11+6i` (inclusive) in the seed's notation."""
        self._check_support(i)
        o = self.F_s.start + 6 * i
        return slice(o, o + 6)

    def lam_i(self, i: int) -> slice:
        self._check_support(i)
        o = self.lam.start + i * self.n_p * self.n_f
        return slice(o, o + self.n_p * self.n_f)

    def lam_ij(self, i: int, j: int) -> slice:
        """Support i, point j: `2N_J+6+6N_S + i N_P N_F + j N_F` (+N_F, half-open)."""
        self._check_support(i)
        if not 0 <= j < self.n_p:
            raise IndexError(f"contact point {j} out of range [0, {self.n_p})")
        o = self.lam.start + i * self.n_p * self.n_f + j * self.n_f
        return slice(o, o + self.n_f)

    # -- row index ranges of the full formulation ------------------------------------------------------

    @property
    def dyn_rows(self) -> slice:
        return slice(0, self.n_v)

    @property
    def wrench_rows(self) -> slice:
        return slice(self.n_v, self.n_v + 6 * self.n_s)

    def hpt_rows(self, n_hpt: int) -> slice:
        """Pinned-task rows of the full formulation's `A` (when pins are equalities)."""
        o = self.n_v + 6 * self.n_s
        return slice(o, o + n_hpt)

    # -- reduced formulation variables ---------------------------------------------------------------

    @property
    def r_qdd(self) -> slice:
        return slice(0, self.n_v)

    @property
    def r_lam(self) -> slice:
        return slice(self.n_v, self.n_v + self.n_lam)

    def seed_ranges(self, n_hpt: int = 0) -> dict[str, tuple[int, int]]:
        """The seed's index table: name → (first, last), 0-based and **inclusive** as the seed writes them."""

        def incl(s: slice) -> tuple[int, int]:
            return (s.start, s.stop - 1)

        out = {"tau": incl(self.tau), "qdd": incl(self.qdd), "F_s": incl(self.F_s), "lambda": incl(self.lam)}
        for i in range(self.n_s):
            out[f"F_s[{i}]"] = incl(self.F_s_i(i))
            out[f"lambda[{i}]"] = incl(self.lam_i(i))
            for j in range(self.n_p):
                out[f"lambda[{i},{j}]"] = incl(self.lam_ij(i, j))
        out["rows:dynamics"] = incl(self.dyn_rows)
        out["rows:contact_forces"] = incl(self.wrench_rows)
        out["rows:higher_priority_tasks"] = incl(self.hpt_rows(n_hpt))
        return out

    def _check_support(self, i: int) -> None:
        if not 0 <= i < self.n_s:
            raise IndexError(f"support {i} out of range [0, {self.n_s})")


# ----------------------------------------------------------------------------------------------------------
# Traced inputs and outputs
# ----------------------------------------------------------------------------------------------------------


@pytree_dataclass
class Objective:
    """A level's stacked tasks: minimize ½ Σ_r w_r (J_r qdd − b_r)². Shapes `J (m, nv)`, `b (m,)`, `w (m,)`."""

    J: jax.Array
    b: jax.Array
    w: jax.Array


@pytree_dataclass
class Pins:
    """Higher-priority rows pinned at their achieved values: `|J qdd − b| ≤ tol` row-wise.

    Shapes `J (n_hpt, nv)`, `b (n_hpt,)`, `tol (n_hpt,)`; `tol = +inf` releases a row (a masked task row).
    With `Pinning.EQUALITY` the finite-tol rows are equalities `J qdd = b` instead (tol only selects rows).
    """

    J: jax.Array
    b: jax.Array
    tol: jax.Array


class Pinning(enum.Enum):
    """How pinned higher-priority rows enter a level QP."""

    BAND = "band"
    """Two-sided general rows `b − tol ≤ J qdd ≤ b + tol` (default): never infeasible through round-off,
    redundant pins harmless."""
    EQUALITY = "equality"
    """The seed's equality rows `J qdd = b` (exact, but redundant or round-off-inconsistent pins can make
    the KKT system singular or the level infeasible)."""


@dataclasses.dataclass(frozen=True)
class Regularization:
    """Weights ρ of `½ (ρ_τ ‖tau‖² + ρ_q ‖qdd‖² + ρ_λ ‖λ‖²)` added to a level's objective (static)."""

    tau: float = 0.0
    qdd: float = 0.0
    lam: float = 0.0


@pytree_dataclass
class Variables:
    """The seed's decision variables of one level: `tau (N_J,)`, `qdd (nv,)`, `F_s (N_S, 6)`, `lam (N_S, N_P, N_F)`."""

    tau: jax.Array
    qdd: jax.Array
    F_s: jax.Array
    lam: jax.Array


@pytree_dataclass
class ReducedTerms:
    """The level-independent pieces of the reduced formulation, computed once per state (`reduce_terms`).

    `tau = M_q qdd + M_lam λ + t0`; `F_s = W_lam λ`; floating-base rows `A_fb x = b_fb`; λ bounds
    `[0, lam_ub]`; torque limits `tau_min, tau_max`.
    """

    M_q: jax.Array  # (nu, nv)
    M_lam: jax.Array  # (nu, n_lam)
    t0: jax.Array  # (nu,)
    W_lam: jax.Array  # (6 N_S, n_lam)
    A_fb: jax.Array  # (nv - nu, nv + n_lam)
    b_fb: jax.Array  # (nv - nu,)
    lam_ub: jax.Array  # (n_lam,)
    mask: jax.Array  # (n_lam,) 1 on active supports, 0 on inactive
    tau_min: jax.Array
    tau_max: jax.Array


# ----------------------------------------------------------------------------------------------------------
# Shared pieces
# ----------------------------------------------------------------------------------------------------------


def _pyramid(terms: Any, layout: Layout) -> jax.Array:
    """V per support, shape (N_S, 3, N_F) (a single V is shared by all supports)."""
    V = jnp.asarray(terms.V)
    if V.ndim == 2:
        V = jnp.broadcast_to(V, (layout.n_s, 3, layout.n_f))
    return V


def contact_force_map(layout: Layout, terms: Any) -> tuple[jax.Array, jax.Array]:
    """`(W_lam, mask)`: `F_s = W_lam λ` (6 N_S × N_S N_P N_F, block-diagonal, `W_lam[i] = [X_i1 V … X_iNp V]`)
    and the per-λ activity mask (1 where the support is active)."""
    V = _pyramid(terms, layout)
    # XV[i, j] = X_ij V_i : (6, N_F), the wrench per unit λ_ij.
    XV = jnp.einsum("ijab,ibf->ijaf", terms.X, V)
    blocks = jnp.transpose(XV, (0, 2, 1, 3)).reshape(layout.n_s, 6, layout.n_p * layout.n_f)
    eye = jnp.eye(layout.n_s, dtype=blocks.dtype)
    # Block-diagonal (N_S*6, N_S*N_P*N_F): support i's wrench depends only on its own λ.
    W_lam = jnp.einsum("ik,iam->iakm", eye, blocks).reshape(6 * layout.n_s, layout.n_lam)
    active = jnp.asarray(terms.active, dtype=blocks.dtype)
    mask = jnp.repeat(active, layout.n_p * layout.n_f)
    return W_lam, mask


def _lam_upper(mask: jax.Array) -> jax.Array:
    return jnp.where(mask > 0.5, jnp.inf, 0.0).astype(mask.dtype)


def _check_terms(layout: Layout, terms: Any) -> None:
    """Shape checks at the API edge (shapes are static, so this runs at trace time)."""
    nv, nu, ns, npnt, nf = layout.n_v, layout.n_j, layout.n_s, layout.n_p, layout.n_f
    expected = {
        "H": (nv, nv),
        "bias": (nv,),
        "S": (nu, nv),
        "J_s": (ns, 6, nv),
        "X": (ns, npnt, 6, 3),
        "active": (ns,),
        "tau_min": (nu,),
        "tau_max": (nu,),
    }
    for name, shape in expected.items():
        got = tuple(jnp.shape(getattr(terms, name)))
        if got != shape:
            raise ValueError(f"terms.{name} has shape {got}, expected {shape} for {layout}")
    vshape = tuple(jnp.shape(terms.V))
    if vshape not in ((3, nf), (ns, 3, nf)):
        raise ValueError(f"terms.V has shape {vshape}, expected (3, {nf}) or ({ns}, 3, {nf})")


def _check_level(layout: Layout, objective: Objective, pins: Pins | None) -> None:
    m = jnp.shape(objective.b)
    if jnp.ndim(objective.J) != 2 or jnp.shape(objective.J)[1] != layout.n_v or jnp.shape(objective.J)[:1] != m:
        raise ValueError(
            f"Objective.J must be (m, {layout.n_v}) with b (m,): got J {jnp.shape(objective.J)}, b {m}"
        )
    if jnp.shape(objective.w) != m:
        raise ValueError(f"Objective.w must have shape {m}, got {jnp.shape(objective.w)}")
    if pins is not None:
        k = jnp.shape(pins.b)
        if jnp.shape(pins.J) != (k[0], layout.n_v) or jnp.shape(pins.tol) != k:
            raise ValueError(
                f"Pins must be J (n_hpt, {layout.n_v}), b (n_hpt,), tol (n_hpt,): got "
                f"{jnp.shape(pins.J)}, {k}, {jnp.shape(pins.tol)}"
            )


def _task_blocks(objective: Objective, reg: Regularization) -> tuple[jax.Array, jax.Array]:
    """`(P_qq, q_q)` of the qdd block: `Jᵀ W J + ρ_q I`, `−Jᵀ W b`."""
    Jw = objective.J * objective.w[:, None]
    P_qq = objective.J.T @ Jw + reg.qdd * jnp.eye(objective.J.shape[1], dtype=Jw.dtype)
    q_q = -(Jw.T @ objective.b)
    return P_qq, q_q


def _pin_rows(
    pins: Pins | None, n_var: int, qdd: slice, mode: Pinning, dtype: Any
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Pins as rows over the full variable vector: `(Jx, b, lo, hi)` with `lo, hi = b ∓ tol` (±inf if released)."""
    if pins is None:
        z = jnp.zeros((0,), dtype)
        return jnp.zeros((0, n_var), dtype), z, z, z
    k = pins.b.shape[0]
    Jx = jnp.zeros((k, n_var), dtype).at[:, qdd].set(pins.J)
    released = ~jnp.isfinite(pins.tol)
    tol = jnp.where(released, 0.0, pins.tol) if mode is Pinning.EQUALITY else pins.tol
    lo = jnp.where(released, -jnp.inf, pins.b - tol)
    hi = jnp.where(released, jnp.inf, pins.b + tol)
    return Jx, pins.b, lo, hi


def _equality_pins(Jx: jax.Array, b: jax.Array, tol: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Equality pins with released rows zeroed (`0 = 0`) so shapes stay fixed."""
    keep = jnp.isfinite(tol)
    return jnp.where(keep[:, None], Jx, 0.0), jnp.where(keep, b, 0.0)


# ----------------------------------------------------------------------------------------------------------
# Full formulation (the seed's layout)
# ----------------------------------------------------------------------------------------------------------


def full_level_qp(
    layout: Layout,
    terms: Any,
    objective: Objective,
    pins: Pins | None = None,
    reg: Regularization = Regularization(),
    pinning: Pinning = Pinning.BAND,
) -> QP:
    """The level QP over `x = (tau, qdd, F_s, λ)` in the seed's variable and row order.

    Equality rows `A x = b` (in order):
      1. dynamics (nv):        `−Sᵀ tau + H qdd − Σ_i J_siᵀ F_si = −bias`
      2. wrenches (6 N_S):     `F_si − Σ_j X_ij V λ_ij = 0`
      3. pins (N_hpt) if `pinning` is EQUALITY: `J_c qdd = b_c*` (released rows become `0 = 0`).
    With BAND pins they are general rows `b_c* − ε ≤ J_c qdd ≤ b_c* + ε` in `C`.
    Bounds: `tau_min ≤ tau ≤ tau_max`, `0 ≤ λ ≤ λ_max` (0 on inactive supports), qdd and F_s free.
    """
    _check_terms(layout, terms)
    _check_level(layout, objective, pins)
    L = layout
    dtype = jnp.result_type(terms.H, objective.J)
    n = L.n_var
    W_lam, mask = contact_force_map(L, terms)

    A_dyn = jnp.concatenate(
        [-terms.S.T, terms.H, -jnp.transpose(terms.J_s, (2, 0, 1)).reshape(L.n_v, L.n_F), jnp.zeros((L.n_v, L.n_lam), dtype)],
        axis=1,
    )
    A_wr = jnp.concatenate(
        [jnp.zeros((L.n_F, L.n_j + L.n_v), dtype), jnp.eye(L.n_F, dtype=dtype), -W_lam], axis=1
    )
    Jx, b_pin, lo, hi = _pin_rows(pins, n, L.qdd, pinning, dtype)
    A = jnp.concatenate([A_dyn, A_wr], axis=0)
    b = jnp.concatenate([-terms.bias, jnp.zeros((L.n_F,), dtype)])
    if pinning is Pinning.EQUALITY and pins is not None:
        Jp, bp = _equality_pins(Jx, b_pin, pins.tol)
        A, b = jnp.concatenate([A, Jp], axis=0), jnp.concatenate([b, bp])
        C = l = u = None
    else:
        C, l, u = Jx, lo, hi

    P_qq, q_q = _task_blocks(objective, reg)
    P = jnp.zeros((n, n), dtype)
    P = P.at[L.tau, L.tau].set(reg.tau * jnp.eye(L.n_j, dtype=dtype))
    P = P.at[L.qdd, L.qdd].set(P_qq)
    P = P.at[L.lam, L.lam].set(reg.lam * jnp.eye(L.n_lam, dtype=dtype))
    q = jnp.zeros((n,), dtype).at[L.qdd].set(q_q)

    inf = jnp.full((L.n_v + L.n_F,), jnp.inf, dtype)
    lb = jnp.concatenate([terms.tau_min.astype(dtype), -inf, jnp.zeros((L.n_lam,), dtype)])
    ub = jnp.concatenate([terms.tau_max.astype(dtype), inf, _lam_upper(mask)])
    return QP(P=P, q=q, A=A, b=b, C=C, l=l, u=u, lb=lb, ub=ub)


def full_variables(layout: Layout, x: jax.Array) -> Variables:
    """Split a full-formulation solution `x` into `tau, qdd, F_s (N_S, 6), λ (N_S, N_P, N_F)`."""
    L = layout
    return Variables(
        tau=x[L.tau],
        qdd=x[L.qdd],
        F_s=x[L.F_s].reshape(L.n_s, 6),
        lam=x[L.lam].reshape(L.n_s, L.n_p, L.n_f),
    )


# ----------------------------------------------------------------------------------------------------------
# Reduced formulation: x = (qdd, λ)
# ----------------------------------------------------------------------------------------------------------


def reduce_terms(layout: Layout, terms: Any) -> ReducedTerms:
    """Eliminate `tau` and `F_s` (once per state; shared by every level).

    With `r(x) = H qdd + bias − G_λ λ`, `G_λ = Σ_i J_siᵀ W_λ,i (masked)`, the dynamics read `Sᵀ tau = r`.
    The actuated rows give `tau = D⁻ᵀ r_act` (`D = S[:, act]`); the unactuated rows are `r_un = 0`.
    This requires `S[:, unactuated] = 0` (true for a floating base driven by joint actuators).
    """
    _check_terms(layout, terms)
    L = layout
    act, un = np.asarray(L.actuated, dtype=int), np.asarray(L.unactuated, dtype=int)
    W_lam, mask = contact_force_map(L, terms)
    J_s = jnp.transpose(terms.J_s, (2, 0, 1)).reshape(L.n_v, L.n_F)  # Σ_i J_siᵀ F_si = J_s F_s (F_s stacked)
    G_lam = (J_s @ W_lam) * mask[None, :]
    D = terms.S[:, act]
    rhs = jnp.concatenate([terms.H[act], -G_lam[act], terms.bias[act][:, None]], axis=1)
    if L.diagonal_S:
        sol = rhs / jnp.diagonal(D)[:, None]
    else:
        sol = jnp.linalg.solve(D.T, rhs)
    M_q, M_lam, t0 = sol[:, : L.n_v], sol[:, L.n_v : L.n_v + L.n_lam], sol[:, -1]
    A_fb = jnp.concatenate([terms.H[un], -G_lam[un]], axis=1)
    b_fb = -terms.bias[un]
    return ReducedTerms(
        M_q=M_q,
        M_lam=M_lam,
        t0=t0,
        W_lam=W_lam,
        A_fb=A_fb,
        b_fb=b_fb,
        lam_ub=_lam_upper(mask),
        mask=mask,
        tau_min=jnp.asarray(terms.tau_min, M_q.dtype),
        tau_max=jnp.asarray(terms.tau_max, M_q.dtype),
    )


def reduced_level_qp(
    layout: Layout,
    rterms: ReducedTerms,
    objective: Objective,
    pins: Pins | None = None,
    reg: Regularization = Regularization(),
    pinning: Pinning = Pinning.BAND,
) -> QP:
    """The same level QP over `x = (qdd, λ)` (N_J + 6 + N_S N_P N_F variables).

    Objective: `½‖W^½(J qdd − b)‖² + ½ρ_q‖qdd‖² + ½ρ_λ‖λ‖² + ½ρ_τ‖M x + t0‖²` (tau's regularization through
    `tau = M x + t0`, M = [M_q M_λ], so the minimizer equals the full form's).
    Equalities: floating-base rows `A_fb x = b_fb`, then (EQUALITY pinning) `J_c qdd = b_c*`.
    General rows: `tau_min − t0 ≤ M x ≤ tau_max − t0`, then (BAND pinning) `b_c* − ε ≤ J_c qdd ≤ b_c* + ε`.
    Box: qdd free, `0 ≤ λ ≤ λ_max`.
    """
    _check_level(layout, objective, pins)
    L = layout
    n = L.n_var_reduced
    dtype = jnp.result_type(rterms.M_q, objective.J)
    M = jnp.concatenate([rterms.M_q, rterms.M_lam], axis=1)

    P_qq, q_q = _task_blocks(objective, reg)
    P = jnp.zeros((n, n), dtype)
    P = P.at[L.r_qdd, L.r_qdd].set(P_qq)
    P = P.at[L.r_lam, L.r_lam].set(reg.lam * jnp.eye(L.n_lam, dtype=dtype))
    q = jnp.zeros((n,), dtype).at[L.r_qdd].set(q_q)
    if reg.tau != 0.0:
        P = P + reg.tau * (M.T @ M)
        q = q + reg.tau * (M.T @ rterms.t0)

    Jx, b_pin, lo, hi = _pin_rows(pins, n, L.r_qdd, pinning, dtype)
    A, b = rterms.A_fb, rterms.b_fb
    C, l, u = M, rterms.tau_min - rterms.t0, rterms.tau_max - rterms.t0
    if pins is not None:
        if pinning is Pinning.EQUALITY:
            Jp, bp = _equality_pins(Jx, b_pin, pins.tol)
            A, b = jnp.concatenate([A, Jp], axis=0), jnp.concatenate([b, bp])
        else:
            C, l, u = jnp.concatenate([C, Jx], axis=0), jnp.concatenate([l, lo]), jnp.concatenate([u, hi])

    lb = jnp.concatenate([jnp.full((L.n_v,), -jnp.inf, dtype), jnp.zeros((L.n_lam,), dtype)])
    ub = jnp.concatenate([jnp.full((L.n_v,), jnp.inf, dtype), rterms.lam_ub.astype(dtype)])
    return QP(P=P, q=q, A=A, b=b, C=C, l=l, u=u, lb=lb, ub=ub)


def recover(layout: Layout, rterms: ReducedTerms, x: jax.Array) -> Variables:
    """`tau, qdd, F_s, λ` from a reduced solution `x = (qdd, λ)`: `tau = M x + t0`, `F_s = W_λ λ`.

    λ of inactive supports is returned as exactly 0 (their columns are masked out of the dynamics)."""
    L = layout
    qdd = x[L.r_qdd]
    lam = x[L.r_lam] * rterms.mask
    tau = rterms.M_q @ qdd + rterms.M_lam @ lam + rterms.t0
    F_s = rterms.W_lam @ lam
    return Variables(tau=tau, qdd=qdd, F_s=F_s.reshape(L.n_s, 6), lam=lam.reshape(L.n_s, L.n_p, L.n_f))


def residuals(layout: Layout, terms: Any, v: Variables) -> tuple[jax.Array, jax.Array]:
    """`(dynamics, wrench)` residuals of `v`: `H qdd + bias − Sᵀ tau − Σ J_siᵀ F_si` (nv,) and
    `F_si − Σ_j X_ij V λ_ij` (N_S, 6)."""
    L = layout
    dyn = terms.H @ v.qdd + terms.bias - terms.S.T @ v.tau - jnp.einsum("iav,ia->v", terms.J_s, v.F_s)
    V = _pyramid(terms, L)
    wrench = v.F_s - jnp.einsum("ijab,ibf,ijf->ia", terms.X, V, v.lam)
    return dyn, wrench


def scale_rows(qp: QP) -> QP:
    """The same problem with every row of `A` and `C` divided by its infinity norm (bounds with it).

    An exact reformulation (same minimizer `x`; duals scale by the row norms) that equilibrates the level
    QP: dynamics rows carry masses (~10¹–10²) and λ-columns, task and pin rows are O(1). Interior-point
    steps on the unscaled rows lose accuracy in `AᵀA/δ`. Note that a solver's primal tolerance then
    applies to the scaled rows (a floating-base row residual is ≤ tol · ‖row‖∞ in newtons).
    """

    def norms(M):
        n = jnp.max(jnp.abs(M), axis=1)
        return jnp.where(n > 0, n, 1.0)

    out = {}
    if qp.A is not None and qp.A.shape[0] > 0:
        s = norms(qp.A)
        out.update(A=qp.A / s[:, None], b=qp.b / s)
    if qp.C is not None and qp.C.shape[0] > 0:
        s = norms(qp.C)
        out.update(C=qp.C / s[:, None], l=qp.l / s, u=qp.u / s)
    return qp.replace(**out)


def scale_variables(qp: QP, D: jax.Array) -> QP:
    """The same problem in `x̃ = x / D` (D > 0, elementwise): `P̃ = D P D`, `q̃ = D q`, `Ã = A D`, `C̃ = C D`,
    `l̃b = lb / D`, `ũb = ub / D`. A solution maps back by `x = D x̃`."""
    out = dict(P=qp.P * D[:, None] * D[None, :], q=qp.q * D)
    if qp.A is not None:
        out["A"] = qp.A * D[None, :]
    if qp.C is not None:
        out["C"] = qp.C * D[None, :]
    if qp.lb is not None:
        out.update(lb=qp.lb / D, ub=qp.ub / D)
    return qp.replace(**out)
