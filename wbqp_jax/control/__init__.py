"""Closed-loop control over MJX: simulation loop, controllers, reference generators, behaviours."""

from wbqp_jax.control.baseline import JointPD
from wbqp_jax.control.references import Reference, StandingGeometry, standing_geometry
from wbqp_jax.control.sim import Push, TickLog, initial_data, simulate

__all__ = ["JointPD", "Push", "Reference", "StandingGeometry", "TickLog", "initial_data", "simulate", "standing_geometry"]
