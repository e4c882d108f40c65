"""Robot models: the embedded 30-joint humanoid and a loader for any floating-base MJCF."""

from wbqp_jax.robots.robot import HUMANOID30_XML, BoxCorners, Robot, Support, load_humanoid, load_robot

__all__ = ["HUMANOID30_XML", "BoxCorners", "Robot", "Support", "load_humanoid", "load_robot"]
