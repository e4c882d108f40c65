"""The QP action layer: policy actions → offsets of task targets b_t → the strict-priority whole-body QP
→ τ. The controller is the closed-loop behaviours' own, `wbqp_jax.control.behaviours.default_controller`
(feet > COM with capture-point `Balance` > pelvis orientation > torso orientation + posture, loaded feet
damped to rest), so a = 0 is exactly the scripted controller that the push-recovery sweeps of the
closed-loop demo measure, and a policy is compared against that.

Each policy step, the scripted targets of the closed-loop controller are built (`targets_from_reference`
on the *standing* reference for balance: COM and feet held at the standing pose, pelvis and torso upright),
and the action a ∈ [-1, 1]^A is added to the desired task accelerations of the controlled tasks::

    b_t ← b_t + s_t · a_t        (Targets.delta_b; s_com in m/s², s_pelvis and s_torso in rad/s²)

so a = 0 reproduces the scripted controller exactly and a policy can only start from it. The QP runs once
per policy step and τ is held over the `sim_substeps` physics steps (the controller's zero-order hold).

Action layout (documented order; `QPActionConfig` gives the scales):
  balance:  [com (3), pelvis (3), torso (3)]                                             A = 9
  balance with `stepping` (wbqp/HumanoidBalanceStep-v0):
            [com (3), pelvis (3), torso (3), trigger (2), landing_0 (2), landing_1 (2)]   A = 15
  walk:     [com (3), pelvis (3), torso (3), foot_0 (6), foot_1 (6), contact (2)]         A = 23
For walking the scripted COM reference moves at the commanded planar velocity (c_ref = c_0 + v_cmd t,
ċ_ref = v_cmd), the feet references follow the COM at their standing offsets, and the last two actions
choose the contact state: support i is loaded when a_contact_i > −0.5 (so a = 0 keeps both feet down),
otherwise it swings with its 6-D target offset `s_foot · a_foot_i` (m/s² and rad/s², rows [angular; linear]).
With `stepping`, the trigger and landing actions drive `envs.stepping` (a trigger above 0.5 lifts that foot
for one capture step toward the measured capture point plus the landing offset, while a push has moved that
point more than `step_gate` from the COM reference), whose feet, contacts and
COM replace the standing reference's; a = 0 still never steps.

`qp_status` is the largest `Status` code over the levels (0: every level solved); `qp_failed` is the
controller's own verdict (a fallback at any level, or a non-finite torque — then the previous torque is held).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from envs import stepping
from envs.action_layers import LayerOutput
from envs.config import QPActionConfig, Task
from envs.robot import EnvRobot
from wbqp_jax import dynamics as dyn
from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.control.behaviours import default_controller
from wbqp_jax.control.controller import ControllerState, controller_step, targets_from_reference
from wbqp_jax.control.references import standing, standing_geometry

BALANCE_TASKS = ("com", "pelvis", "torso")


@pytree_dataclass
class SteppingCarry:
    """The carry of a stepping layer: the controller's state and the capture step's."""

    ctrl: ControllerState
    step: stepping.StepState


class QPLayer:
    """Task-target offsets through the whole-body QP (see the module docstring)."""

    per_substep = False

    def __init__(self, robot: EnvRobot, config: QPActionConfig, task: Task = Task.BALANCE):
        self.config = config
        self.task = task
        self.ctrl = dataclasses.replace(default_controller(robot.robot), warm_start=config.warm_start)
        self.geo = standing_geometry(robot.robot, robot.q_nominal)
        self.ref0 = standing(self.geo, robot.dt, robot.dt).at(0)
        dims = self.ctrl.task_dims()
        self.foot_names = tuple(f.name for f in self.ctrl.feet)
        scales = {"com": config.com_scale, "pelvis": config.torso_scale, "torso": config.torso_scale}
        controlled = list(BALANCE_TASKS)
        if task is Task.WALK:
            controlled += list(self.foot_names)
            scales.update({n: config.foot_scale for n in self.foot_names})
        self.controlled = tuple(controlled)
        self.slices: dict[str, slice] = {}
        start = 0
        for name in self.controlled:
            self.slices[name] = slice(start, start + dims[name])
            start += dims[name]
        self.scales = scales
        self.n_contact = len(self.foot_names) if task is Task.WALK else 0
        self.stepping = bool(config.stepping)
        if self.stepping and task is not Task.BALANCE:
            raise ValueError("QPActionConfig.stepping is for the balance task; walking has its own foot actions")
        n_s = len(self.foot_names)
        if self.stepping:
            self.slices["trigger"] = slice(start, start + n_s)
            self.slices["landing"] = slice(start + n_s, start + 3 * n_s)
            start += 3 * n_s
        self.action_size = start + self.n_contact
        self.feet_offset = self.geo.feet - self.geo.com[None, :]  # standing feet relative to the COM

    def init(self, robot: EnvRobot, d: mjx.Data) -> ControllerState | SteppingCarry:
        if self.stepping:
            return SteppingCarry(ctrl=self.ctrl.init(d), step=stepping.init_state(self.geo, d.qpos.dtype))
        return self.ctrl.init(d)

    def _capture_point(self, d: mjx.Data) -> jax.Array:
        """ξ = c + ċ/ω (horizontal) of the current state."""
        robot = self.ctrl.robot
        c = dyn.centroidal(robot, robot.m, dyn.forward_terms(robot.m, d))
        return c.com[:2] + (c.J_com @ d.qvel)[:2] / self.ctrl.omega

    def _step_reference(self, d: mjx.Data, state: stepping.StepState, action: jax.Array):
        cfg, n_s = self.config, len(self.foot_names)
        state = stepping.advance(state, d.time, self._capture_point(d), action[self.slices["trigger"]],
                                 action[self.slices["landing"]].reshape(n_s, 2), geo=self.geo,
                                 step_time=cfg.step_time, gain=cfg.step_gain, land_scale=cfg.step_land_scale,
                                 max_step=cfg.step_max, gate=cfg.step_gate,
                                 retarget=cfg.step_retarget)
        ref = stepping.reference(state, d.time, self.ref0, geo=self.geo, step_time=cfg.step_time,
                                 height=cfg.step_height)
        return state, ref

    def _reference(self, d: mjx.Data, action: jax.Array, command: jax.Array):
        ref = self.ref0
        if self.task is not Task.WALK:
            return ref
        dt = d.qpos.dtype
        v = jnp.concatenate([command[:2], jnp.zeros(1)]).astype(dt)
        com = jnp.asarray(self.geo.com, dt) + v * d.time
        feet_xy = com[None, :2] + jnp.asarray(self.feet_offset[:, :2], dt)
        feet = jnp.concatenate([feet_xy, jnp.asarray(self.geo.feet[:, 2:], dt)], axis=1)
        contact = (action[self.action_size - self.n_contact :] > -0.5).astype(dt)
        return ref.replace(
            com=com,
            com_vel=v,
            feet=feet,
            feet_vel=jnp.broadcast_to(v, feet.shape),
            contact=contact,
            sense_contact=jnp.zeros_like(contact),
        )

    def apply(
        self, robot: EnvRobot, d: mjx.Data, carry: ControllerState, action: jax.Array, command: jax.Array
    ) -> LayerOutput:
        if self.stepping:
            step, ref = self._step_reference(d, carry.step, action)
            ctrl_state = carry.ctrl
        else:
            ref, ctrl_state = self._reference(d, action, command), carry
        targets = targets_from_reference(self.ctrl, ref, d)
        delta_b = dict(targets.delta_b)
        for name in self.controlled:
            delta_b[name] = delta_b[name] + self.scales[name] * action[self.slices[name]].astype(d.qpos.dtype)
        targets = targets.replace(delta_b=delta_b)
        ctrl_state, tau, info = controller_step(self.ctrl, ctrl_state, d, targets)
        return LayerOutput(
            tau=tau,
            carry=SteppingCarry(ctrl=ctrl_state, step=step) if self.stepping else ctrl_state,
            qp_status=jnp.max(info.status).astype(jnp.int32),
            qp_failed=info.qp_failed,
        )

    def describe(self) -> dict[str, tuple[int, int, float]]:
        """Action layout: task name → (first index, size, scale)."""
        def entry(name: str, scale: float) -> tuple[int, int, float]:
            sl = self.slices[name]
            return sl.start, sl.stop - sl.start, float(scale)

        out = {n: entry(n, self.scales[n]) for n in self.controlled}
        if self.stepping:
            out.update(trigger=entry("trigger", np.nan), landing=entry("landing", self.config.step_land_scale))
        if self.n_contact:
            out["contact"] = (self.action_size - self.n_contact, self.n_contact, float(np.nan))
        return out
