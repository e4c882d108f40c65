"""Joint-space PD baseline: gravity compensation plus PD to a standing pose, torque-clipped.

    tau = clip( tau_g(q, qd) + Kp (q_ref − q_j) − Kd qd_j ,  tau_min, tau_max )

`tau_g` is floating-base gravity compensation in double support: the support wrenches `F` that
balance the floating-base rows of the bias with no acceleration, split by minimum norm,

    F = argmin ‖F‖²  s.t.  Σ_i J_si,baseᵀ F_i = bias_base,        tau_g = bias_j − Σ_i J_si,jᵀ F_i

(`bias = qfrc_bias − qfrc_passive`; `J_si` the [angular; linear] Jacobian of support i at its
origin). Without that term a floating-base robot's stance legs would carry none of the body weight. The
baseline has no model of contact limits or of the centre of mass: it is the comparison point for the
push sweep.

Gains scale with each joint's torque limit, `Kp = tau_max / theta_sat` (the PD alone saturates at an
error of `theta_sat` rad) and `Kd = t_d Kp`. With the torque held for a 10 ms control period the loop
is only stable for small `Kd / I` on the light wrist links, hence the defaults (0.5 rad, 0.02 s),
found by a sweep on the embedded humanoid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from wbqp_jax._pytree import pytree_dataclass, static_field
from wbqp_jax.robots import Robot


def support_jacobian(m: mjx.Model, d: mjx.Data, body: int) -> jax.Array:
    """6×nv Jacobian `[angular; linear]` of a body's frame origin, world-aligned (architecture.md)."""
    jacp, jacr = mjx._src.support.jac(m, d, d.xpos[body], body)
    return jnp.concatenate([jacr.T, jacp.T], axis=0)


@pytree_dataclass
class JointPD:
    """Gains and limits of the joint-PD baseline (arrays traced; addresses and bodies static)."""

    q_ref: jax.Array  # (nu,) standing pose of the actuated joints
    kp: jax.Array  # (nu,) N·m/rad
    kd: jax.Array  # (nu,) N·m·s/rad
    tau_min: jax.Array  # (nu,)
    tau_max: jax.Array  # (nu,)
    qpos_adr: tuple[int, ...] = static_field()
    dof_adr: tuple[int, ...] = static_field()
    support_bodies: tuple[int, ...] = static_field()

    @staticmethod
    def from_robot(robot: Robot, q_ref_full: np.ndarray | None = None, *, theta_sat: float = 0.5,
                   t_d: float = 0.02) -> "JointPD":
        """Gains `Kp = tau_max / theta_sat`, `Kd = t_d Kp`; limits from `robot`; pose default: keyframe 0."""
        q_ref_full = robot.keyframe_qpos() if q_ref_full is None else np.asarray(q_ref_full, dtype=float)
        if q_ref_full.shape != (robot.nq,):
            raise ValueError(f"q_ref_full must be a full qpos of shape ({robot.nq},), got {q_ref_full.shape}")
        if not (theta_sat > 0 and t_d >= 0):
            raise ValueError(f"need theta_sat > 0 and t_d >= 0, got {theta_sat}, {t_d}")
        kp = np.maximum(np.abs(robot.tau_min), np.abs(robot.tau_max)) / theta_sat
        f = lambda v: jnp.asarray(np.asarray(v, float))  # noqa: E731
        return JointPD(q_ref=f(q_ref_full[list(robot.actuated_qpos)]), kp=f(kp), kd=f(t_d * kp),
                       tau_min=f(robot.tau_min), tau_max=f(robot.tau_max), qpos_adr=tuple(robot.actuated_qpos),
                       dof_adr=tuple(robot.actuated_dofs), support_bodies=tuple(robot.support_body_ids))

    def gravity_compensation(self, m: mjx.Model, d: mjx.Data) -> jax.Array:
        """`tau_g` of the module docstring (double support, minimum-norm wrench split)."""
        va = np.asarray(self.dof_adr)
        bias = d.qfrc_bias - d.qfrc_passive
        J = jnp.concatenate([support_jacobian(m, d, b) for b in self.support_bodies], axis=0)  # (6 N_S, nv)
        A = J[:, :6].T  # floating-base rows of Jᵀ: (6, 6 N_S)
        F = A.T @ jnp.linalg.solve(A @ A.T + 1e-9 * jnp.eye(6, dtype=A.dtype), bias[:6])
        return bias[va] - J[:, va].T @ F

    def torque(self, m: mjx.Model, d: mjx.Data) -> jax.Array:
        qa, va = np.asarray(self.qpos_adr), np.asarray(self.dof_adr)
        tau = self.gravity_compensation(m, d) + self.kp * (self.q_ref - d.qpos[qa]) - self.kd * d.qvel[va]
        return jnp.clip(tau, self.tau_min, self.tau_max)

    def policy(self, m: mjx.Model):
        """A `simulate` policy `(state, d, x) -> (state, tau, info)`: stateless, ignores `x`."""

        def step(state, d, x):
            del x
            return state, self.torque(m, d), {"qp_failed": jnp.zeros((), bool)}

        return step
