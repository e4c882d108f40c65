"""Batched, differentiable dense QP solvers (DESIGN.md §2).

    min ½ xᵀPx + qᵀx   s.t.   A x = b,   l ≤ C x ≤ u,   lb ≤ x ≤ ub

`solve_qp(qp, solver=InteriorPoint() | ADMM(), warm_start=None, diff=Implicit() | Relaxed(mu))`.
"""

from wbqp_jax.qp.problem import QP, Solution, Status
from wbqp_jax.qp.solve import solve_qp
from wbqp_jax.qp.solvers import ADMM, Implicit, InteriorPoint, Relaxed

__all__ = ["QP", "Solution", "Status", "solve_qp", "InteriorPoint", "ADMM", "Implicit", "Relaxed"]
