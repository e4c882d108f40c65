"""A Stable-Baselines3 `VecEnv` over the batched JAX env (no per-env Python env objects).

SB3's contract, met here: `step_wait` returns `(obs, rewards, dones, infos)` with `dones =
terminated | truncated`; a finished lane is already reset (same-step autoreset inside the jitted
step), and its info holds `terminal_observation` (the last observation of the finished episode)
and `TimeLimit.truncated` (True iff it ended by the time limit without a fall). Seeds set with
`seed(s)` apply at the next `reset()`, lane i getting s + i (SB3's own rule). One packed
device-to-host transfer per step (`envs.batched`).

Per-env infos also hold `qp_status` and `qp_failed`; the weighted named reward terms of the last
step are in `last_reward_terms` (arrays), which `train.callbacks` logs to TensorBoard.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from envs.batched import BatchedRunner, HostStep
from envs.config import EnvConfig
from envs.gym_env import spaces_for


class JaxVecEnv(VecEnv):
    """`num_envs` humanoids of one `EnvConfig` as an SB3 VecEnv."""

    def __init__(self, num_envs: int, config: EnvConfig | None = None, *, seed: int | None = None):
        self.config = EnvConfig() if config is None else config
        self.runner = BatchedRunner(self.config, num_envs)
        self.render_mode = None
        core = self.runner.env
        obs_space, act_space = spaces_for(core.obs_size, core.action_size)
        super().__init__(num_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self.last_step: HostStep | None = None
        if seed is not None:
            self.seed(seed)

    @property
    def last_reward_terms(self) -> dict[str, np.ndarray]:
        return {} if self.last_step is None else self.last_step.reward_terms

    def reset(self):
        rng = np.random.default_rng()
        seeds = [int(s) if s is not None else int(rng.integers(0, 2**31 - 1)) for s in self._seeds]
        obs = self.runner.reset(seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        h = self.runner.step(self._actions)
        self._actions = None
        self.last_step = h
        dones = h.terminated | h.truncated
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            info: dict[str, Any] = {"qp_status": int(h.qp_status[i]), "qp_failed": bool(h.qp_failed[i])}
            if dones[i]:
                info["terminal_observation"] = h.final_obs[i].copy()
                info["TimeLimit.truncated"] = bool(h.truncated[i] and not h.terminated[i])
                info["push_impulse"] = float(h.push_impulse[i])
            infos.append(info)
        return h.obs, h.reward, dones, infos

    def close(self) -> None:
        pass

    # --- the attribute protocol: every lane is the same env, so attributes are the shell's ---------
    def _shell_attr(self, attr_name: str) -> Any:
        if attr_name in ("render_mode", "config", "observation_space", "action_space"):
            return getattr(self, attr_name)
        if attr_name == "policy_dt":
            return self.runner.env.policy_dt
        raise AttributeError(f"JaxVecEnv lanes have no attribute {attr_name!r}")

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [self._shell_attr(attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("JaxVecEnv lanes share one compiled env; build a new JaxVecEnv to change its config")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"JaxVecEnv has no per-lane env objects to call {method_name!r} on")

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
