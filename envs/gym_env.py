"""A single Gymnasium 1.x environment: a thin stateful shell over the pure core (`envs.core`).

The shell holds one device-resident `State` and the compiled functions of its config (shared with
every other shell of an equal config). Per step it validates the action on the host (NaN/inf or
|a| > 1 raise `ValueError`), runs the jitted core step and fetches what it returns in one
`jax.device_get`.

Seeding: `reset(seed=s)` starts from `PRNGKey(s)`; `reset()` without a seed continues the current
key sequence (`envs.core.next_episode_key`), exactly as the vector env's autoreset does, so a single
env seeded s + i replays lane i of a vector env seeded s, across episodes.

`info` of `step`: `reward_terms` (the weighted named terms, summing to the reward), `qp_status`
(a `wbqp_jax.Status` code), `qp_failed`, `push_impulse` (N·s of the last push), `fell`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from envs.batched import check_actions
from envs.config import REWARD_TERMS, EnvConfig
from envs.core import OBS_BOUND, State, next_episode_key
from envs.factory import compiled


def spaces_for(obs_size: int, action_size: int) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    obs_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(obs_size,), dtype=np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, shape=(action_size,), dtype=np.float32)
    return obs_space, act_space


class HumanoidGymEnv(gym.Env):
    """One humanoid over the QP action layer (or joint PD), per `EnvConfig`.

    Observation: `envs.core.HumanoidEnv` (float32). Action: Box([-1, 1]^A) (see `envs.action_layers`).
    Terminates on a fall, truncates at `episode_length` policy steps.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None):
        self.config = EnvConfig() if config is None else config
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.fns = compiled(self.config)
        self.core = self.fns.env
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.core.policy_dt)))
        self.observation_space, self.action_space = spaces_for(self.core.obs_size, self.core.action_size)
        self._state: State | None = None
        self._needs_reset = True
        self._renderer = None

    @property
    def state(self) -> State:
        """The current device-resident core state (read-only)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, np.integer):
            seed = int(seed)  # Gymnasium's seeding takes Python ints only; numpy's (rng.integers) are common
        super().reset(seed=seed)
        if seed is not None:
            key = jax.random.PRNGKey(int(seed))
        elif self._state is not None:
            key = next_episode_key(self._state)
        else:
            key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        self._state = self.fns.reset(key)
        self._needs_reset = False
        obs = np.asarray(self._state.obs, dtype=np.float32)
        return obs, {"command": np.asarray(self._state.info["command"])}

    def step(self, action):
        if self._needs_reset or self._state is None:
            raise RuntimeError("the episode has ended (or never started): call reset() before step()")
        a = check_actions(action, (self.core.action_size,))
        self._state = self.fns.step(self._state, jnp.asarray(a, dtype=self._state.obs.dtype))
        s = self._state
        host = jax.device_get(
            (s.obs, s.reward, s.terminated, s.truncation, s.metrics, s.info["qp_status"], s.info["qp_failed"],
             s.info["push_impulse"])
        )
        obs, reward, terminated, truncated, metrics, qp_status, qp_failed, push_impulse = host
        terminated, truncated = bool(terminated > 0.5), bool(truncated > 0.5)
        self._needs_reset = terminated or truncated
        info = {
            "reward_terms": {name: float(metrics[name]) for name in REWARD_TERMS},
            "qp_status": int(qp_status),
            "qp_failed": bool(qp_failed > 0.5),
            "push_impulse": float(push_impulse),
            "fell": terminated,
        }
        return np.asarray(obs, dtype=np.float32), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from envs.render import StateRenderer

            self._renderer = StateRenderer(self.core.robot.mj_model, self.core.robot.base_body)
        return self._renderer.render(np.asarray(self.state.data.qpos))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
