"""The dense QP of the solver contract (DESIGN.md §2) and its solution.

    min ½ xᵀPx + qᵀx   s.t.   A x = b,   l ≤ C x ≤ u,   lb ≤ x ≤ ub

Every block has a fixed shape, so one compiled program serves a whole batch; `±inf` entries mean
"no bound" and a block may be `None` (absent) or have zero rows.

Dual sign convention (at an optimum)::

    P x + q + Aᵀ y + Cᵀ z + z_box = 0

with `z`, `z_box` positive where an upper bound is active and negative where a lower bound is active.
"""

from __future__ import annotations

import enum

import jax

from wbqp_jax._pytree import pytree_dataclass


class Status(enum.IntEnum):
    """Outcome of a solve, stored per lane in `Solution.status` (int32). Never raised."""

    SOLVED = 0
    """All of primal residual, dual residual and gap are below `tol`."""
    MAX_ITER = 1
    """The iteration cap was reached first: raise `max_iter`, loosen `tol`, or warm start."""
    PRIMAL_INFEASIBLE = 2
    """No x satisfies the constraints; `x` is the last iterate, a certificate is in `y, z, z_box`."""
    DUAL_INFEASIBLE = 3
    """The objective is unbounded below on the feasible set (P singular along a free direction)."""
    NUMERICAL_ERROR = 4
    """A non-finite value appeared, or a traced P is not positive semidefinite (`check_convexity`); the
    returned `x` is the last finite iterate (or zeros)."""

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.SOLVED: "solved to tolerance",
    Status.MAX_ITER: "iteration cap reached: raise max_iter, loosen tol, or warm start",
    Status.PRIMAL_INFEASIBLE: "primal infeasible: the constraints admit no solution; check bounds and equalities",
    Status.DUAL_INFEASIBLE: "dual infeasible: the objective is unbounded below; regularize P or add bounds",
    Status.NUMERICAL_ERROR: ("numerical error: non-finite values or a P that is not positive semidefinite; check "
                             "the inputs (NaN, inf, sign of P), use float64 or a looser tol"),
}


@pytree_dataclass
class QP:
    """A dense convex QP. Construct with keywords; omitted blocks are `None`.

    Shapes (n variables, m_eq equalities, m_in general inequalities)::

        P (n, n) symmetric PSD    q (n,)
        A (m_eq, n)               b (m_eq,)
        C (m_in, n)               l (m_in,)   u (m_in,)
        lb (n,)                   ub (n,)

    A leading batch axis is not part of the contract: batch with `jax.vmap`.
    """

    P: jax.Array | None = None
    q: jax.Array | None = None
    A: jax.Array | None = None
    b: jax.Array | None = None
    C: jax.Array | None = None
    l: jax.Array | None = None
    u: jax.Array | None = None
    lb: jax.Array | None = None
    ub: jax.Array | None = None


@pytree_dataclass
class Solution:
    """The result of `solve_qp`. All fields are arrays, so a `Solution` vmaps and jits like data.

    `status` holds a `Status` code; `primal_residual`, `dual_residual` and `gap` are absolute
    (infinity-norm) values at return, in the units of the problem.
    """

    x: jax.Array
    y: jax.Array
    z: jax.Array
    z_box: jax.Array
    status: jax.Array
    iterations: jax.Array
    primal_residual: jax.Array
    dual_residual: jax.Array
    gap: jax.Array

    @property
    def solved(self) -> jax.Array:
        return self.status == Status.SOLVED
