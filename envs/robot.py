"""What the environments need to know about a floating-base robot: a thin view over `wbqp_jax.robots.Robot`.

`EnvRobot` adds to the library's `Robot` only what the envs use and it does not hold: numpy index maps
of the actuated joints, the nominal standing configuration and its base height. Everything is static
structure (numpy arrays, Python ints); the MJX model `robot.m` is closed over by the jitted step, as
Brax/Playground do with their `sys`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from wbqp_jax.robots import Robot


class EnvRobot:
    """Static description of a humanoid for the envs.

    Conventions (MuJoCo's): qpos = [base position (3), base quaternion wxyz (4), joints];
    qvel = [base linear velocity (world, 3), base angular velocity (local, 3), joints].
    Torques reach MJX through the motor actuators: ctrl = τ · ctrl_per_tau.
    """

    def __init__(self, robot: Robot, *, keyframe: str | None = None, push_body: str | None = None):
        m = robot.mj_model
        if m.njnt == 0 or m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError("EnvRobot needs a floating-base model whose first joint is a free joint")
        self.robot = robot
        self.mj_model = m
        self.mjx_model = robot.m
        self.nq, self.nv, self.nu = robot.nq, robot.nv, robot.nu
        self.dt = robot.dt
        self.act_qpos = np.asarray(robot.actuated_qpos, dtype=np.int32)
        self.act_dof = np.asarray(robot.actuated_dofs, dtype=np.int32)
        self.ctrl_per_tau = np.asarray(robot.ctrl_per_tau, dtype=np.float64)
        self.tau_max = np.minimum(np.abs(robot.tau_min), np.abs(robot.tau_max)).astype(np.float64)
        if not np.all(np.isfinite(self.tau_max)) or np.any(self.tau_max <= 0):
            raise ValueError("every actuator needs finite, positive torque limits")
        self.q_nominal = robot.keyframe_qpos(keyframe)
        self.q_nominal_act = self.q_nominal[self.act_qpos]
        self.base_body = int(robot.root_body_id)
        self.push_body = self.base_body if push_body is None else robot.body_id(push_body)

        d = mujoco.MjData(m)
        d.qpos[:] = self.q_nominal
        mujoco.mj_forward(m, d)
        self.base_height = float(d.qpos[2])
        self.total_mass = float(m.body_subtreemass[self.base_body])

    def __repr__(self) -> str:
        return f"EnvRobot({self.robot.name!r}, nq={self.nq}, nv={self.nv}, nu={self.nu}, dt={self.dt})"
