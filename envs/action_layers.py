"""Action layers: what turns a policy action a ∈ [-1, 1]^A into joint torques τ inside `step`.

An action layer is a small object with static structure and two pure functions::

    carry = layer.init(robot, d)                               # at reset
    out   = layer.apply(robot, d, carry, a, command)           # every control tick
    out.tau (nu,)   out.carry (same structure)   out.qp_status (int32, a wbqp_jax.Status code)
    out.qp_failed (bool: the solve is not usable; the env penalizes it and never crashes)

`per_substep` says whether `apply` runs at every physics substep (cheap laws such as joint PD) or
once per policy step with τ held over the substeps (the QP cascade, "at the policy rate").

`JointPDLayer` (the baseline) lives here. The QP action layer wraps the closed-loop controller of
`wbqp_jax.control` (see `envs.qp_layer`).
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
from mujoco import mjx

from envs.config import PDConfig
from envs.robot import EnvRobot
from wbqp_jax import Status
from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.control.baseline import JointPD


@pytree_dataclass
class LayerOutput:
    """Torques for the next physics substeps, the layer's new carry, its solver status (a `Status`
    code) and whether the solve counts as failed (penalized by the env's `qp_failure` term)."""

    tau: jax.Array
    carry: Any
    qp_status: jax.Array
    qp_failed: jax.Array


class ActionLayer(Protocol):
    """The protocol every action layer follows (structural; see the module docstring)."""

    action_size: int
    per_substep: bool

    def init(self, robot: EnvRobot, d: mjx.Data) -> Any: ...

    def apply(
        self, robot: EnvRobot, d: mjx.Data, carry: Any, action: jax.Array, command: jax.Array
    ) -> LayerOutput: ...


class JointPDLayer:
    """Joint-position actions (the baseline), over `wbqp_jax.control.baseline.JointPD`:

        q_ref = q_nom + s·a,   τ = clip(τ_g(q, q̇) + Kp (q_ref − q) − Kd q̇,  τ_min, τ_max)

    (double-support gravity compensation plus PD with Kp = τ_max / θ_sat, Kd = t_d Kp, torque-clipped). Runs at every physics substep,
    as a PD servo would. `qp_status` is always SOLVED.
    """

    per_substep = True

    def __init__(self, robot: EnvRobot, config: PDConfig):
        self.config = config
        self.action_size = robot.nu
        self.pd = JointPD.from_robot(robot.robot, robot.q_nominal, theta_sat=config.theta_sat, t_d=config.t_d)

    def init(self, robot: EnvRobot, d: mjx.Data) -> jax.Array:
        return jnp.zeros((), dtype=jnp.int32)  # stateless; one leaf keeps the carry a valid pytree

    def apply(
        self, robot: EnvRobot, d: mjx.Data, carry: jax.Array, action: jax.Array, command: jax.Array
    ) -> LayerOutput:
        pd = self.pd.replace(q_ref=self.pd.q_ref + self.config.action_scale * action)
        tau = pd.torque(robot.mjx_model, d)
        return LayerOutput(tau=tau, carry=carry, qp_status=jnp.asarray(Status.SOLVED, dtype=jnp.int32),
                           qp_failed=jnp.zeros((), bool))
