"""wbqp_jax: strict-priority whole-body-control QPs in JAX over MuJoCo MJX.

This module only re-exports the public API; see DESIGN.md for the contracts.
"""

from wbqp_jax.qp import ADMM, QP, Implicit, InteriorPoint, Relaxed, Solution, Status, solve_qp
from wbqp_jax.robots import BoxCorners, Robot, Support, load_humanoid, load_robot
from wbqp_jax.dynamics import WholeBodyTerms, forward_terms, whole_body_terms
from wbqp_jax.tasks import (
    AngularMomentumTask,
    ComTask,
    FrameOrientationTask,
    FramePositionTask,
    FrameTask,
    PostureTask,
    TaskTerms,
)
from wbqp_jax.formulation import Layout, Pinning, Regularization
from wbqp_jax.hierarchy import Formulation, HierarchySolution, Stack, solve_hierarchy, solve_weighted
from wbqp_jax.control import JointPD, Targets, WholeBodyController, controller_step

__all__ = [
    "BoxCorners", "Robot", "Support", "load_humanoid", "load_robot",
    "WholeBodyTerms", "forward_terms", "whole_body_terms",
    "TaskTerms", "ComTask", "AngularMomentumTask", "FramePositionTask", "FrameOrientationTask", "FrameTask",
    "PostureTask",
    "Layout", "Pinning", "Regularization",
    "Formulation", "HierarchySolution", "Stack", "solve_hierarchy", "solve_weighted",
    "QP", "Solution", "Status", "solve_qp", "InteriorPoint", "ADMM", "Implicit", "Relaxed",
    "WholeBodyController", "Targets", "controller_step", "JointPD"]
