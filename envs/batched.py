"""The host side of a batch of envs: device-resident states, one packed device-to-host transfer per step.

`BatchedRunner` is shared by the Gymnasium `VectorEnv` (`envs.vector_env`) and the Stable-Baselines3
`VecEnv` adapter (`envs.sb3`). The states never leave the device; each `step` runs one jitted
`vmap(step)` with same-step autoreset and packs everything the host needs (observations, rewards,
flags, final observations, QP status, named reward terms, push impulses) into **one** float32
array of shape (num_envs, width), fetched with a single `np.asarray` — one transfer, one sync.

Seeding follows Gymnasium's `SyncVectorEnv` and SB3's `VecEnv.seed`: an int seed s gives lane i the
key `PRNGKey(s + i)`, so lane i of a batch equals a single env reset with seed s + i.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from envs.config import REWARD_TERMS, EnvConfig
from envs.core import AutoresetOutput, State, autoreset_step
from envs.factory import compiled


def check_actions(actions: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Reject bad actions at the Python edge with a message that says what to do (inside jit they are clipped and flagged)."""
    if np.iscomplexobj(actions):
        raise ValueError("action is complex; actions are real values in [-1, 1]")
    a = np.asarray(actions, dtype=np.float64)
    if a.shape != shape:
        # only size-1 axes may differ ((1, n) for (n,)): a reshape of any array of the right size would
        # accept, say, the transpose of a (num_envs, action_size) batch and hand each env another's actions
        if np.squeeze(a).shape != tuple(d for d in shape if d != 1):
            raise ValueError(f"action has shape {np.shape(actions)}, expected {shape}"
                             + (" (one row per env: shape (num_envs, action_size))" if len(shape) == 2 else ""))
        a = a.reshape(shape)
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[:5].tolist()
        raise ValueError(f"action contains NaN or inf at indices {bad}; actions must be finite values in [-1, 1]")
    worst = float(np.max(np.abs(a))) if a.size else 0.0
    if worst > 1.0 + 1e-6:
        raise ValueError(
            f"action out of range: max |a| = {worst:.4g} > 1; actions are normalized to [-1, 1] "
            "(clip them, e.g. np.clip(a, -1, 1), or use a squashing policy)"
        )
    return np.clip(a, -1.0, 1.0)


def lane_keys(seeds: Sequence[int]) -> jax.Array:
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


@dataclasses.dataclass(frozen=True)
class PackLayout:
    """Column slices of the packed host array (see the module docstring)."""

    obs_size: int

    @property
    def columns(self) -> dict[str, slice]:
        n = self.obs_size
        cols, start = {}, 0
        for name, width in (
            ("obs", n),
            ("reward", 1),
            ("terminated", 1),
            ("truncated", 1),
            ("final_obs", n),
            ("qp_status", 1),
            ("qp_failed", 1),
            ("push_impulse", 1),
            ("terms", len(REWARD_TERMS)),
        ):
            cols[name] = slice(start, start + width)
            start += width
        return cols

    @property
    def width(self) -> int:
        return 2 * self.obs_size + 6 + len(REWARD_TERMS)


def _pack(states: State, out: AutoresetOutput) -> jax.Array:
    f = lambda x: jnp.asarray(x, jnp.float32).reshape(x.shape[0], -1)  # noqa: E731
    terms = jnp.stack([out.metrics[name] for name in REWARD_TERMS], axis=-1)
    return jnp.concatenate(
        [
            f(states.obs),
            f(out.reward),
            f(out.terminated),
            f(out.truncated),
            f(out.final_obs),
            f(out.qp_status),
            f(out.qp_failed),
            f(out.push_impulse),
            f(terms),
        ],
        axis=1,
    )


@functools.lru_cache(maxsize=16)
def _packed_step(config: EnvConfig):
    env = compiled(config).env

    def step(states, actions):
        new_states, out = autoreset_step(env, states, actions)
        return new_states, _pack(new_states, out)

    return jax.jit(step)


@dataclasses.dataclass(frozen=True)
class HostStep:
    """One batched step as numpy arrays (leading axis: env)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray
    qp_status: np.ndarray
    qp_failed: np.ndarray
    push_impulse: np.ndarray
    reward_terms: dict[str, np.ndarray]


class BatchedRunner:
    """`num_envs` envs of one config on the device; `reset(seeds)`, `step(actions) -> HostStep`."""

    def __init__(self, config: EnvConfig, num_envs: int):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.config = config
        self.num_envs = int(num_envs)
        self.fns = compiled(config)
        self.env = self.fns.env
        self.layout = PackLayout(self.env.obs_size)
        self._step = _packed_step(config)
        self.states: State | None = None

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        if len(seeds) != self.num_envs:
            raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
        self.states = self.fns.vreset(lane_keys(seeds))
        return np.asarray(self.states.obs, dtype=np.float32)

    def step(self, actions: np.ndarray) -> HostStep:
        if self.states is None:
            raise RuntimeError("call reset() before step()")
        a = check_actions(actions, (self.num_envs, self.env.action_size))
        self.states, packed = self._step(self.states, jnp.asarray(a, dtype=self.states.obs.dtype))
        host = np.array(packed)  # the one device-to-host transfer of this step (a writable copy: SB3 edits rewards)
        c = self.layout.columns
        terms = host[:, c["terms"]]
        return HostStep(
            obs=host[:, c["obs"]],
            reward=host[:, c["reward"]][:, 0],
            terminated=host[:, c["terminated"]][:, 0] > 0.5,
            truncated=host[:, c["truncated"]][:, 0] > 0.5,
            final_obs=host[:, c["final_obs"]],
            qp_status=host[:, c["qp_status"]][:, 0].astype(np.int32),
            qp_failed=host[:, c["qp_failed"]][:, 0] > 0.5,
            push_impulse=host[:, c["push_impulse"]][:, 0],
            reward_terms={name: terms[:, i] for i, name in enumerate(REWARD_TERMS)},
        )

    def lane_state(self, i: int) -> State:
        """Lane i's state (for rendering): a device-side slice."""
        if self.states is None:
            raise RuntimeError("call reset() first")
        return jax.tree.map(lambda x: x[i], self.states)
