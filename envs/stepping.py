"""Capture steps: a policy-triggered single step of one foot, as part of the QP action layer.

The standing targets can only move the centre of pressure inside the feet (ankle strategy) and spin the
upper body (hip strategy); a push whose capture point leaves the feet needs a step. This primitive lets a
policy take one: per support i, a trigger a_trig_i and a landing offset a_land_i (2-D), all in [-1, 1].

    trigger   support i lifts when a_trig_i > TRIGGER (0.5), no step is under way (the larger trigger
              wins if both fire) and the capture point is more than `gate` m from the COM reference
              (a push is under way); a = 0 never steps, so the zero action stays the scripted
              standing controller.
    landing   p_land = p_i + clip‖·‖(k_step (ξ − c_ref) + s_land a_land_i, r_max), p_i the foot's
              reference before the step, ξ = c + ċ/ω the measured capture point (DCM) and c_ref the COM
              reference, all horizontal; k_step > 1 because the capture point keeps running away during
              the swing (measured: `benchmarks/RESULTS.md`, "Capture steps"). It is re-evaluated every
              tick of the first `retarget` fraction of the swing, then frozen: a step lifted while the
              push is still accelerating the robot lands where the capture point ends up, not where it
              was at lift.
    swing     `step_time` s of a min-jerk path from p_i to p_land with a vertical bump of `step_height` m
              (the walking reference's profile); support i is unloaded meanwhile. The COM reference moves
              to the new feet's midpoint (plus the standing COM offset) at lift, so the capture-point
              `Balance` law drives the COM over the new support polygon.
    after     the foot's reference stays at p_land and the support is loaded again; another step may
              follow.

`StepState` is the carried pytree; `advance` is pure and jittable (vmap it with the env).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.control.references import Reference, StandingGeometry, min_jerk, swing_bump

TRIGGER = 0.5
"""A support lifts when its trigger action exceeds this (exploration noise of std ≈ 0.2 crosses it on
about 1 % of the ticks: steps are tried, quiet standing is not disturbed)."""


@pytree_dataclass
class StepState:
    """Feet references (N_S, 2) xy; the swinging support (−1: none); lift time (s); swing start and
    landing xy (2,)."""

    feet_xy: jax.Array
    swing: jax.Array
    t_lift: jax.Array
    start: jax.Array
    land: jax.Array


def init_state(geo: StandingGeometry, dtype) -> StepState:
    feet = jnp.asarray(geo.feet[:, :2], dtype)
    return StepState(feet_xy=feet, swing=jnp.asarray(-1, jnp.int32), t_lift=jnp.zeros((), dtype),
                     start=jnp.zeros(2, dtype), land=jnp.zeros(2, dtype))


def _clip_norm(v: jax.Array, r: float) -> jax.Array:
    n = jnp.linalg.norm(v)
    return v * jnp.minimum(1.0, r / jnp.maximum(n, 1e-9))


def com_offset(geo: StandingGeometry) -> np.ndarray:
    """Standing COM xy relative to the feet's midpoint."""
    return geo.com[:2] - geo.feet[:, :2].mean(0)


def advance(state: StepState, t: jax.Array, xi: jax.Array, trigger: jax.Array, land_action: jax.Array, *,
            geo: StandingGeometry, step_time: float, gain: float, land_scale: float, max_step: float,
            gate: float = 0.0, retarget: float = 0.0) -> StepState:
    """The step state for the tick at time `t`: land a finished swing, then start one if triggered.

    `xi` (2,) the measured capture point; `trigger` (N_S,) and `land_action` (N_S, 2) the actions.
    """
    dt = state.feet_xy.dtype
    t = jnp.asarray(t, dt)
    swinging = state.swing >= 0
    landed = swinging & (t - state.t_lift >= step_time)
    idx = jnp.arange(state.feet_xy.shape[0])
    feet = jnp.where(landed & (idx == state.swing)[:, None], state.land[None, :], state.feet_xy)
    swing = jnp.where(landed, -1, state.swing)
    c_ref = feet.mean(0) + jnp.asarray(com_offset(geo), dt)  # during a swing: the reference before the step
    error = xi.astype(dt) - c_ref

    def landing(i):
        return feet[i] + _clip_norm(gain * error + land_scale * land_action[i].astype(dt), max_step)

    # start a step, or follow the capture point early in one
    i = jnp.argmax(trigger)
    fire = (swing < 0) & (trigger[i] > TRIGGER) & (jnp.linalg.norm(error) > gate)
    follow = (swing >= 0) & (t - state.t_lift < retarget * step_time)
    # (fire needs no swing, follow one: at most one holds, and one landing serves both)
    land = jnp.where(fire | follow, landing(jnp.where(fire, i, jnp.maximum(swing, 0))), state.land)
    return StepState(
        feet_xy=feet,
        swing=jnp.where(fire, i, swing).astype(jnp.int32),
        t_lift=jnp.where(fire, t, state.t_lift),
        start=jnp.where(fire, feet[i], state.start),
        land=land,
    )


def reference(state: StepState, t: jax.Array, ref0: Reference, *, geo: StandingGeometry, step_time: float,
              height: float) -> Reference:
    """The standing reference `ref0` (one tick) with the feet, contacts and COM of `state` at time `t`."""
    dt = state.feet_xy.dtype
    swinging = state.swing >= 0
    idx = jnp.arange(state.feet_xy.shape[0])
    is_swing = swinging & (idx == state.swing)  # (N_S,)
    tau = jnp.clip((jnp.asarray(t, dt) - state.t_lift) / step_time, 0.0, 1.0)
    s, ds, dds = min_jerk(tau, xp=jnp)
    ds, dds = ds / step_time, dds / step_time**2
    delta = state.land - state.start
    bump, dbump, ddbump = swing_bump(tau, xp=jnp)
    dbump, ddbump = dbump / step_time, ddbump / step_time**2
    z0 = jnp.asarray(geo.feet[:, 2], dt)
    swing_pos = jnp.concatenate([state.start + s * delta, jnp.zeros(1, dt)])
    swing_vel = jnp.concatenate([ds * delta, height * dbump[None]])
    swing_acc = jnp.concatenate([dds * delta, height * ddbump[None]])
    w = is_swing[:, None]
    feet = jnp.concatenate([state.feet_xy, z0[:, None]], axis=1)
    feet = jnp.where(w, feet.at[:, :2].set(swing_pos[None, :2]).at[:, 2].add(height * bump), feet)
    feet_vel = jnp.where(w, swing_vel[None, :], 0.0)
    feet_acc = jnp.where(w, swing_acc[None, :], 0.0)
    # the COM goes over the support polygon the step makes
    target_feet = jnp.where(w, state.land[None, :], state.feet_xy)
    com_xy = target_feet.mean(0) + jnp.asarray(com_offset(geo), dt)
    com = jnp.asarray(ref0.com, dt).at[:2].set(com_xy)
    contact = jnp.where(is_swing, 0.0, jnp.asarray(ref0.contact, dt))
    return ref0.replace(com=com, com_vel=jnp.zeros(3, dt), com_acc=jnp.zeros(3, dt), feet=feet,
                        feet_vel=feet_vel, feet_acc=feet_acc, contact=contact,
                        sense_contact=jnp.zeros_like(contact))
