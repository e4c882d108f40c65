"""A natively vectorized Gymnasium env: one jitted `vmap(step)` for all envs, autoreset inside it.

Autoreset mode: `gymnasium.vector.AutoresetMode.SAME_STEP` (in `metadata["autoreset_mode"]`). When a
lane terminates or truncates, the same `step` call resets it: the returned observation is the first
of the new episode, while `infos["final_obs"]` (an object array, `None` where the lane did not end;
mask `infos["_final_obs"]`) holds the last observation of the finished one and `infos["final_info"]`
its info. Rewards, terminations and truncations belong to the finished step. This is the contract
of `SyncVectorEnv(..., autoreset_mode=SAME_STEP)`, without a per-env Python loop.

Every step `infos` holds per-env arrays `qp_status`, `qp_failed`, `push_impulse` and a dict
`reward_terms` of the weighted named terms (each with its `_key` mask, all True).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from envs.batched import BatchedRunner
from envs.config import EnvConfig
from envs.gym_env import spaces_for


class HumanoidVectorEnv(gym.vector.VectorEnv):
    """`num_envs` humanoids of one `EnvConfig`, stepped together on the device."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int = 8, config: EnvConfig | None = None, render_mode: str | None = None):
        self.config = EnvConfig() if config is None else config
        self.runner = BatchedRunner(self.config, num_envs)
        self.num_envs = self.runner.num_envs
        self.render_mode = render_mode
        core = self.runner.env
        self.single_observation_space, self.single_action_space = spaces_for(core.obs_size, core.action_size)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / core.policy_dt)))
        self._renderer = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if seed is None:
            rng = np.random.default_rng()
            seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=self.num_envs)]
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = [int(s) for s in seed]
        self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seeds[0])
        obs = self.runner.reset(seeds)
        return obs, {}

    def step(self, actions):
        h = self.runner.step(actions)
        n = self.num_envs
        ones = np.ones(n, dtype=bool)
        infos: dict[str, Any] = {
            "qp_status": h.qp_status,
            "_qp_status": ones,
            "qp_failed": h.qp_failed,
            "_qp_failed": ones,
            "push_impulse": h.push_impulse,
            "_push_impulse": ones,
            "reward_terms": dict(h.reward_terms, **{f"_{k}": ones for k in h.reward_terms}),
            "_reward_terms": ones,
        }
        done = h.terminated | h.truncated
        if done.any():
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = h.final_obs[i]
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = {
                "qp_status": np.where(done, h.qp_status, 0),
                "_qp_status": done.copy(),
                "push_impulse": np.where(done, h.push_impulse, 0.0),
                "_push_impulse": done.copy(),
            }
            infos["_final_info"] = done.copy()
        return h.obs, h.reward, h.terminated, h.truncated, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from envs.render import StateRenderer

            robot = self.runner.env.robot
            self._renderer = StateRenderer(robot.mj_model, robot.base_body)
        return [self._renderer.render(np.asarray(self.runner.states.data.qpos[i])) for i in range(self.num_envs)]

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
