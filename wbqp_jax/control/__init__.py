"""Closed-loop control over MJX: simulation loop, the whole-body QP controller, joint-PD baseline,
reference generators, scripted behaviours (see `behaviours`), push sweep, plots and video."""

from wbqp_jax.control.baseline import JointPD
from wbqp_jax.control.controller import (
    Balance,
    ControllerState,
    Gains,
    StepInfo,
    Targets,
    WholeBodyController,
    controller_step,
    reference_policy,
    targets_from_reference,
)
from wbqp_jax.control.references import Reference, StandingGeometry, standing_geometry
from wbqp_jax.control.sim import Push, TickLog, initial_data, simulate, support_forces

__all__ = [
    "Balance", "ControllerState", "Gains", "JointPD", "Push", "Reference", "StandingGeometry", "StepInfo", "Targets", "TickLog",
    "WholeBodyController", "controller_step", "initial_data", "reference_policy", "simulate", "standing_geometry",
    "support_forces", "targets_from_reference",
]
