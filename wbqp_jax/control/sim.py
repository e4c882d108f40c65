"""Closed-loop MJX simulation: a controller at a fixed rate over MuJoCo MJX physics.

One **control tick** evaluates the controller once on the current MJX state and then advances the
physics `control_every` steps with the torque held (zero-order hold)::

    tau_k = policy(state_k, x_k)                       # once per tick
    d_{n+1} = mjx.step(m, d_n | ctrl = tau_k / gear,   # control_every times
                       xfrc_applied[push_body] = F_push(t_n))

Torques reach the robot through its motor actuators (`ctrl = tau / gear`; the embedded humanoid has
gear 1, so `ctrl = tau`). MuJoCo clamps `ctrl` to `ctrlrange`, so the *commanded* torque is logged
separately from the applied one: the torque-limit metric measures the commanded torque.

A push is an impulse `J` (N·s, world frame) delivered as a constant force `J / duration` at the pelvis
centre of mass over `[t_start, t_start + duration)` through `xfrc_applied` (force rows 0..2, world frame).

Everything here is a pure function of arrays; `simulate` is jittable and vmappable (batch the initial
state, the reference `xs` and the push together with `jax.vmap`).
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from mujoco import mjx

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.robots import Robot

Policy = Callable[[Any, mjx.Data, Any], tuple[Any, jax.Array, Any]]
"""`policy(policy_state, d, x) -> (policy_state, tau, info)`: the controller evaluated once per tick."""


@pytree_dataclass
class Push:
    """An impulse at one body, applied as a constant force over a short window.

    `impulse` (3,) N·s in the world frame, `t_start` and `duration` in seconds. The force is
    `impulse / duration` while `t_start <= t < t_start + duration`, zero otherwise.
    """

    impulse: jax.Array
    t_start: jax.Array
    duration: jax.Array

    def force(self, t: jax.Array) -> jax.Array:
        on = (t >= self.t_start) & (t < self.t_start + self.duration)
        return jnp.where(on, self.impulse / self.duration, jnp.zeros_like(self.impulse))

    @staticmethod
    def none(dtype=None) -> "Push":
        """A push that never acts (zero impulse)."""
        dtype = dtype or jnp.zeros(()).dtype
        return Push(impulse=jnp.zeros(3, dtype), t_start=jnp.asarray(0.0, dtype), duration=jnp.asarray(0.1, dtype))

    @staticmethod
    def make(impulse, t_start: float = 0.5, duration: float = 0.1) -> "Push":
        """A push of `impulse` N·s (3-vector, or a scalar along +x) starting at `t_start` for `duration` s."""
        impulse = jnp.asarray(impulse, dtype=jnp.zeros(()).dtype)
        if impulse.ndim == 0:
            impulse = impulse * jnp.array([1.0, 0.0, 0.0], impulse.dtype)
        if impulse.shape[-1] != 3:
            raise ValueError(f"Push impulse must be a scalar or a 3-vector (N·s, world frame), got shape {impulse.shape}")
        if not duration > 0:
            raise ValueError(f"Push duration must be positive, got {duration}")
        return Push(impulse=impulse, t_start=jnp.asarray(t_start, impulse.dtype), duration=jnp.asarray(duration, impulse.dtype))


@pytree_dataclass
class TickLog:
    """What is recorded once per control tick (leading axis: tick). Sampled *before* the tick's steps.

    `tau_cmd` is the controller's torque; `tau_applied` the actuator force MuJoCo applied (clamped).
    `friction_ratio` is the largest `‖F_xy‖ / F_z` of a support's net contact force (supports
    carrying more than 20 N) during the tick's physics steps: the friction-cone usage of the foot,
    to compare with μ (0 when nothing touches). `normal_force` is the total normal force (N) and
    `n_contacts` the number of loaded supports, both at the tick's last step.
    """

    t: jax.Array
    qpos: jax.Array
    qvel: jax.Array
    com: jax.Array
    tau_cmd: jax.Array
    tau_applied: jax.Array
    friction_ratio: jax.Array
    normal_force: jax.Array
    n_contacts: jax.Array


def support_forces(robot: Robot, d: mjx.Data) -> jax.Array:
    """Net world-frame contact force (N_S, 3) on each support body, from MuJoCo's contact forces.

    Every contact slot's force (decoded by MJX's `contact_force`, pyramidal or elliptic cone) is
    rotated to the world frame and summed over the slots whose geom belongs to that support. The
    sign is that of the force exerted by the environment on the robot.
    """
    m = robot.m
    ncon = d._impl.contact.efc_address.shape[0]
    if ncon == 0:
        return jnp.zeros((robot.N_S, 3), d.qpos.dtype)
    # contact_force indexes efc rows with static addresses: a Python loop over the fixed slots.
    f = jnp.stack([mjx._src.support.contact_force(m, d, i, to_world_frame=True)[:3] for i in range(ncon)])
    geom_body = jnp.asarray(robot.mj_model.geom_bodyid)
    b1, b2 = geom_body[d._impl.contact.geom[:, 0]], geom_body[d._impl.contact.geom[:, 1]]
    out = []
    for body in robot.support_body_ids:
        # MuJoCo's contact force acts on geom 2 from geom 1 along +normal; flip for the robot's side
        sign = jnp.where(b2 == body, 1.0, 0.0) - jnp.where(b1 == body, 1.0, 0.0)
        out.append(jnp.sum(sign[:, None] * f, axis=0))
    return jnp.stack(out)


def _contact_stats(robot: Robot, d: mjx.Data) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(largest ‖F_xy‖ / F_z over loaded supports, total normal force, number of loaded supports)."""
    F = support_forces(robot, d)
    f_n = F[:, 2]
    f_t = jnp.sqrt(F[:, 0] ** 2 + F[:, 1] ** 2)
    loaded = f_n > 20.0  # a barely touching foot (< 4 % of body weight) has a meaningless ratio
    ratio = jnp.where(loaded, f_t / jnp.where(loaded, f_n, 1.0), 0.0).max()
    return ratio, jnp.maximum(f_n, 0.0).sum(), loaded.sum().astype(jnp.int32)


def simulate(
    robot: Robot,
    d0: mjx.Data,
    policy: Policy,
    policy_state0: Any,
    xs: Any,
    *,
    n_ticks: int,
    control_every: int,
    push: Push | None = None,
    push_body: int | None = None,
) -> tuple[mjx.Data, Any, TickLog, Any]:
    """Run `n_ticks` control ticks of `control_every` physics steps each.

    Args:
      robot: the robot (static); its `m` is the MJX model.
      d0: initial MJX data (from `initial_data`, so contact arrays have their steady dtypes).
      policy: `policy(policy_state, d, x) -> (policy_state, tau, info)`.
      xs: the reference, a pytree whose leaves have leading axis `n_ticks` (tick k gets `x_k`), or
        `None`.
      push: an optional `Push` at body `push_body` (static body id; default the floating base).
    Returns:
      `(d_final, policy_state, log, infos)`; `log` is a `TickLog`, `infos` the stacked policy infos.
    """
    if control_every < 1 or n_ticks < 1:
        raise ValueError(f"need control_every >= 1 and n_ticks >= 1, got {control_every}, {n_ticks}")
    m = robot.m
    ctrl_per_tau = jnp.asarray(robot.ctrl_per_tau, d0.qpos.dtype)
    push_body = robot.root_body_id if push_body is None else int(push_body)
    push = push if push is not None else Push.none(d0.qpos.dtype)
    if xs is None:
        xs = jnp.zeros((n_ticks,), d0.qpos.dtype)

    def physics(carry, _):
        d, ratio = carry
        f = push.force(d.time)
        xfrc = d.xfrc_applied.at[push_body, 0:3].set(f)
        d = mjx.step(m, d.replace(xfrc_applied=xfrc))
        e, _, _ = _contact_stats(robot, d)
        return (d, jnp.maximum(ratio, e)), None

    def tick(carry, x):
        d, ps = carry
        ps, tau, info = policy(ps, d, x)
        d_in = d.replace(ctrl=tau * ctrl_per_tau)
        (d_out, ratio), _ = jax.lax.scan(physics, (d_in, jnp.zeros((), d.qpos.dtype)), None, length=control_every)
        _, f_n, n_on = _contact_stats(robot, d_out)
        log = TickLog(
            t=d.time,
            qpos=d.qpos,
            qvel=d.qvel,
            com=d.subtree_com[0],
            tau_cmd=tau,
            tau_applied=d_out.actuator_force,
            friction_ratio=ratio,
            normal_force=f_n,
            n_contacts=n_on,
        )
        return (d_out, ps), (log, info)

    (d_final, ps_final), (log, infos) = jax.lax.scan(tick, (d0, policy_state0), xs, length=n_ticks)
    return d_final, ps_final, log, infos


def initial_data(robot: Robot, qpos=None, qvel=None) -> mjx.Data:
    """MJX data at `qpos` (default: the first keyframe), forward-evaluated so it can start a scan."""
    qpos = robot.keyframe_qpos() if qpos is None else qpos
    d = mjx.make_data(robot.m)
    d = d.replace(qpos=jnp.asarray(qpos, d.qpos.dtype))
    if qvel is not None:
        d = d.replace(qvel=jnp.asarray(qvel, d.qvel.dtype))
    return mjx.forward(robot.m, d)
