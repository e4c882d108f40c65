"""The pure, jittable environment core (the Brax/Playground pattern).

    state = env.reset(key)            # key: a jax PRNG key
    state = env.step(state, action)   # action ∈ [-1, 1]^A; both are pure functions of their inputs

`State` is an immutable pytree; `jax.vmap` over both functions gives a batch of independent robots,
and `autoreset_step` resets the lanes that finished inside the same jitted call (see its docstring).
The thin Python shells (`envs.gym_env`, `envs.vector_env`, `envs.sb3`) hold a State and nothing else.

One policy step: sanitize the action (clip to [-1, 1], NaN → 0, both flagged in `info`), start or
continue a push, run the action layer (joint PD at every physics substep, or the QP cascade once with
τ held), advance MJX `sim_substeps` times, then compute observation, named reward terms,
termination (fall, or non-finite or blown-up physics: `QVEL_BLOWUP`) and truncation (time limit).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
from mujoco import mjx

from envs.action_layers import ActionLayer, LayerOutput
from envs.config import REWARD_TERMS, EnvConfig, Task
from envs.robot import EnvRobot
from wbqp_jax import Status
from wbqp_jax._pytree import pytree_dataclass

OBS_BOUND = 100.0
"""Observations are clipped to [-OBS_BOUND, OBS_BOUND] (a blow-up never reaches the policy as inf)."""

QVEL_BLOWUP = 100.0
"""A generalized velocity above this (rad/s or m/s; 16 turns a second) is a simulation blow-up, treated
like non-finite physics: the episode ends with the termination penalty and no other reward. Before it, a
finite blow-up paid −ω² through `ang_vel_xy`: in one 4096-env PPO iteration the term's mean went from
−0.38 to −1.83 (≈ 350 rad/s of base rotation over one env's rollout), the mean reward from 1.45 to 0.01
and the value loss from 7 to 9 359 (benchmarks/RESULTS.md, GPU 2026-12-20)."""

EPISODE_SALT = 0x5EED
"""`next_episode_key(state)` folds this into the state's rng: the key of the episode that follows."""


@pytree_dataclass
class State:
    """One environment's state (add a leading batch axis with vmap).

    `done` = terminated or truncated (float 0/1); `truncation` = 1 only when the time limit ended an
    episode in which the robot did not fall (so `terminated = done − truncation`). `metrics` holds the
    weighted reward terms (they sum to `reward`); `info` holds the rng, the step counter, the command,
    the push schedule, the per-env QP status and the validity flags.
    """

    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    truncation: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]

    @property
    def terminated(self) -> jax.Array:
        return self.done - self.truncation


def _quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrix (body → world) of a unit quaternion [w, x, y, z]."""
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class HumanoidEnv:
    """Balance-under-pushes or velocity-tracking humanoid over an action layer (see module docstring).

    Observation (policy input, `obs_size` entries), in this order:
      base height − nominal (1); gravity in the base frame (3); base linear velocity in the base frame (3);
      base angular velocity, base frame (3, ×0.25); joint positions − nominal (nu); joint velocities
      (nu, ×0.1); previous action (A); command [vx, vy, yaw rate] (3). Clipped to ±`OBS_BOUND`.
    """

    def __init__(self, config: EnvConfig, robot: EnvRobot, layer: ActionLayer):
        self.config = config
        self.robot = robot
        self.layer = layer
        self.action_size = int(layer.action_size)
        self.obs_size = 1 + 3 + 3 + 3 + 2 * robot.nu + self.action_size + 3
        self.policy_dt = robot.dt * config.sim_substeps
        push = config.push
        self._push_steps = max(1, round(push.duration / self.policy_dt))
        # exact impulse: force · (push steps · policy period) = J
        self._push_time = self._push_steps * self.policy_dt

    # ------------------------------------------------------------------ helpers
    def _sample_push_gap(self, key: jax.Array, window: tuple[float, float]) -> jax.Array:
        lo, hi = window
        t = jax.random.uniform(key, (), minval=lo, maxval=hi)
        return jnp.maximum(1, jnp.round(t / self.policy_dt)).astype(jnp.int32)

    def _sample_command(self, key: jax.Array) -> jax.Array:
        if self.config.task is Task.BALANCE:
            return jnp.zeros(3)
        c = self.config.command
        lo = jnp.array([c.vx[0], c.vy[0], c.yaw_rate[0]])
        hi = jnp.array([c.vx[1], c.vy[1], c.yaw_rate[1]])
        return jax.random.uniform(key, (3,), minval=lo, maxval=hi)

    def _observe(self, d: mjx.Data, prev_action: jax.Array, command: jax.Array) -> jax.Array:
        r = self.robot
        R = _quat_to_mat(d.qpos[3:7])
        gravity = R.T @ jnp.array([0.0, 0.0, -1.0])
        v_body = R.T @ d.qvel[0:3]
        obs = jnp.concatenate(
            [
                jnp.atleast_1d(d.qpos[2] - r.base_height),
                gravity,
                v_body,
                0.25 * d.qvel[3:6],
                d.qpos[r.act_qpos] - jnp.asarray(r.q_nominal_act),
                0.1 * d.qvel[r.act_dof],
                prev_action,
                command,
            ]
        )
        return jnp.clip(obs, -OBS_BOUND, OBS_BOUND)

    def _fallen(self, d: mjx.Data) -> jax.Array:
        R = _quat_to_mat(d.qpos[3:7])
        low = d.qpos[2] < self.config.fall_height * self.robot.base_height
        tilted = R[2, 2] < math.cos(self.config.fall_tilt)
        return low | tilted

    # ------------------------------------------------------------------ API
    def reset(self, key: jax.Array) -> State:
        """A new episode: nominal pose with uniform noise of ±`reset_noise` on joints and velocities."""
        r, cfg = self.robot, self.config
        key, k_q, k_v, k_cmd, k_push = jax.random.split(key, 5)
        m = r.mjx_model
        d = mjx.make_data(m)
        q = jnp.asarray(r.q_nominal)
        noise_q = jax.random.uniform(k_q, (r.nu,), minval=-cfg.reset_noise, maxval=cfg.reset_noise)
        q = q.at[r.act_qpos].add(noise_q)
        qd = jax.random.uniform(k_v, (r.nv,), minval=-cfg.reset_noise, maxval=cfg.reset_noise)
        d = d.replace(qpos=q.astype(d.qpos.dtype), qvel=qd.astype(d.qvel.dtype))
        d = mjx.forward(m, d)
        command = self._sample_command(k_cmd)
        prev_action = jnp.zeros(self.action_size)
        zero = jnp.zeros(())
        info = {
            "rng": key,
            "step": jnp.zeros((), jnp.int32),
            "command": command,
            "prev_action": prev_action,
            "push_force": jnp.zeros(3),
            "push_left": jnp.zeros((), jnp.int32),
            "next_push": self._sample_push_gap(k_push, cfg.push.first_push),
            "push_impulse": zero,
            "qp_status": jnp.asarray(Status.SOLVED, jnp.int32),
            "qp_failed": zero,
            "action_invalid": zero,
            "action_clipped": zero,
            "physics_nan": zero,
            "fell": zero,
            "layer": self.layer.init(r, d),
        }
        metrics = {name: zero for name in REWARD_TERMS}
        return State(
            data=d,
            obs=self._observe(d, prev_action, command),
            reward=zero,
            done=zero,
            truncation=zero,
            metrics=metrics,
            info=info,
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One policy step (see the module docstring). Never raises on bad data: it clips and flags."""
        r, cfg = self.robot, self.config
        info = state.info
        m = r.mjx_model
        action = jnp.asarray(action).reshape(self.action_size)
        invalid = ~jnp.isfinite(action)
        clipped = jnp.abs(action) > 1.0
        action = jnp.clip(jnp.where(invalid, 0.0, action), -1.0, 1.0)

        # pushes: a constant horizontal force on `push_body` for `_push_steps` policy steps
        rng, k_dir, k_mag, k_gap = jax.random.split(info["rng"], 4)
        step_i = info["step"]
        start = jnp.asarray(cfg.push.enabled) & (step_i == info["next_push"])
        theta = jax.random.uniform(k_dir, (), minval=0.0, maxval=2.0 * jnp.pi)
        impulse = jax.random.uniform(k_mag, (), minval=cfg.push.impulse[0], maxval=cfg.push.impulse[1])
        new_force = (impulse / self._push_time) * jnp.array([jnp.cos(theta), jnp.sin(theta), 0.0])
        push_left = jnp.where(start, self._push_steps, info["push_left"])
        force = jnp.where(start, new_force, info["push_force"]) * (push_left > 0)
        next_push = jnp.where(start, step_i + self._sample_push_gap(k_gap, cfg.push.interval), info["next_push"])
        d = state.data
        d = d.replace(xfrc_applied=d.xfrc_applied.at[r.push_body, 0:3].set(force.astype(d.xfrc_applied.dtype)))

        command = info["command"]
        ctrl_per_tau = jnp.asarray(r.ctrl_per_tau)

        def physics(d: mjx.Data, tau: jax.Array) -> mjx.Data:
            tau = jnp.where(jnp.isfinite(tau), tau, 0.0)  # a failed solve must never poison MJX
            return mjx.step(m, d.replace(ctrl=(tau * ctrl_per_tau).astype(d.ctrl.dtype)))

        if self.layer.per_substep:

            def substep(carry, _):
                d, layer_carry = carry
                out = self.layer.apply(r, d, layer_carry, action, command)
                return (physics(d, out.tau), out.carry), (out.tau, out.qp_status, out.qp_failed)

            (d, layer_carry), (taus, statuses, fails) = jax.lax.scan(
                substep, (d, info["layer"]), None, length=cfg.sim_substeps
            )
            tau, qp_status, qp_failed = taus[-1], jnp.max(statuses), jnp.any(fails)
        else:
            out: LayerOutput = self.layer.apply(r, d, info["layer"], action, command)
            tau, layer_carry, qp_status, qp_failed = out.tau, out.carry, out.qp_status, out.qp_failed
            d = jax.lax.fori_loop(0, cfg.sim_substeps, lambda _, d: physics(d, tau), d)

        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        finite &= jnp.max(jnp.abs(d.qvel)) < QVEL_BLOWUP  # a finite blow-up counts as non-finite
        fell = self._fallen(d) | ~finite
        qp_failed = (qp_failed | ~jnp.all(jnp.isfinite(tau))).astype(jnp.float32)

        # named reward terms (unweighted), then weighted into metrics
        R = _quat_to_mat(d.qpos[3:7])
        yaw = jnp.arctan2(R[1, 0], R[0, 0])
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        v_heading = jnp.array([c * d.qvel[0] + s * d.qvel[1], -s * d.qvel[0] + c * d.qvel[1]])
        w_world = R @ d.qvel[3:6]
        sigma2 = cfg.reward.tracking_sigma**2
        tau_max = jnp.asarray(r.tau_max)
        terms = {
            "alive": 1.0 - fell,
            "upright": R[2, 2],
            "base_height": -((d.qpos[2] - r.base_height) ** 2),
            "lin_vel": jnp.exp(-jnp.sum((v_heading - command[:2]) ** 2) / sigma2),
            "yaw_rate": jnp.exp(-((w_world[2] - command[2]) ** 2) / sigma2),
            "ang_vel_xy": -jnp.sum(w_world[:2] ** 2),
            "torque": -jnp.mean((tau / tau_max) ** 2),
            "action_rate": -jnp.mean((action - info["prev_action"]) ** 2),
            "qp_failure": -qp_failed,
            "termination": -fell.astype(jnp.float32),
        }
        weights = cfg.reward.weights()
        metrics = {}
        for name in REWARD_TERMS:
            value = jnp.where(finite, jnp.asarray(terms[name], dtype=state.reward.dtype), 0.0)
            metrics[name] = weights[name] * value
        metrics["termination"] = jnp.where(finite, metrics["termination"], -weights["termination"])
        reward = sum(metrics[name] for name in REWARD_TERMS)

        new_step = step_i + 1
        fell_f = fell.astype(state.done.dtype)
        truncation = (new_step >= cfg.episode_length).astype(state.done.dtype) * (1.0 - fell_f)
        done = jnp.maximum(fell_f, truncation)
        obs = self._observe(d, action, command)
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        zero_push = (push_left - 1) <= 0
        new_info = {
            "rng": rng,
            "step": new_step,
            "command": command,
            "prev_action": action,
            "push_force": jnp.where(zero_push, 0.0, force),
            "push_left": jnp.maximum(push_left - 1, 0).astype(jnp.int32),
            "next_push": next_push.astype(jnp.int32),
            "push_impulse": jnp.where(start, impulse, info["push_impulse"]).astype(state.reward.dtype),
            "qp_status": qp_status.astype(jnp.int32),
            "qp_failed": qp_failed.astype(state.reward.dtype),
            "action_invalid": jnp.any(invalid).astype(state.reward.dtype),
            "action_clipped": jnp.any(clipped).astype(state.reward.dtype),
            "physics_nan": (~finite).astype(state.reward.dtype),
            "fell": fell_f,
            "layer": layer_carry,
        }
        d = d.replace(xfrc_applied=jnp.zeros_like(d.xfrc_applied))
        return State(
            data=d,
            obs=obs.astype(state.obs.dtype),
            reward=reward.astype(state.reward.dtype),
            done=done,
            truncation=truncation,
            metrics=metrics,
            info=new_info,
        )


def next_episode_key(state: State) -> jax.Array:
    """The key of the episode that follows `state` (same rule in every shell, so lanes match)."""
    return jax.random.fold_in(state.info["rng"], EPISODE_SALT)


@pytree_dataclass
class AutoresetOutput:
    """What `autoreset_step` returns besides the new state: the finished episode's last observation
    and flags, taken before the reset (SB3's `terminal_observation`, Gymnasium's `final_obs`)."""

    final_obs: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    metrics: dict[str, jax.Array]
    qp_status: jax.Array
    qp_failed: jax.Array
    push_impulse: jax.Array


def autoreset_step(env: HumanoidEnv, states: State, actions: jax.Array) -> tuple[State, AutoresetOutput]:
    """Batched step with same-step autoreset (Gymnasium `AutoresetMode.SAME_STEP`, SB3's convention).

    `states` and `actions` carry a leading batch axis. Every lane is stepped; a lane whose episode ended
    (fell or hit the time limit) is replaced in the same call by `env.reset(next_episode_key(state))`,
    so the returned observation is the first of the new episode and `out.final_obs` is the last of the
    old one. Reward, terminated and truncated in `out` belong to the finished step.
    """
    stepped = jax.vmap(env.step)(states, actions)
    fresh = jax.vmap(env.reset)(jax.vmap(next_episode_key)(stepped))
    done = stepped.done > 0
    new_states = jax.tree.map(
        lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b), fresh, stepped
    )
    out = AutoresetOutput(
        final_obs=stepped.obs,
        reward=stepped.reward,
        terminated=stepped.terminated,
        truncated=stepped.truncation,
        metrics=stepped.metrics,
        qp_status=stepped.info["qp_status"],
        qp_failed=stepped.info["qp_failed"],
        push_impulse=stepped.info["push_impulse"],
    )
    return new_states, out
