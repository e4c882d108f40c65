"""Batched, differentiable dense QP solvers."""

from wbqp_jax.qp.problem import QP, Solution, Status

__all__ = ["QP", "Solution", "Status"]
