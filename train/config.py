"""Typed, frozen training configs (defaults here only); the CLIs parse flags and compose these."""

from __future__ import annotations

import argparse
import dataclasses

from envs.config import EnvConfig


def add_push_arguments(ap: argparse.ArgumentParser) -> None:
    """The push-schedule flags both trainers take (`train.ppo.env_config` checks the ranges)."""
    ap.add_argument("--push-impulse", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="train on pushes uniform in [LO, HI] N·s instead of the env's range")
    ap.add_argument("--push-first", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="time of the first push, uniform in [LO, HI] s")
    ap.add_argument("--push-interval", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="time between pushes, uniform in [LO, HI] s (e.g. 1e6 1e6: one push per episode)")


def push_ranges(a: argparse.Namespace) -> dict:
    """`push_impulse`, `push_first`, `push_interval` of parsed flags (tuples or None), for `env_config`."""
    return {k: None if getattr(a, k) is None else tuple(getattr(a, k))
            for k in ("push_impulse", "push_first", "push_interval")}


@dataclasses.dataclass(frozen=True)
class SB3PPOConfig:
    """Stable-Baselines3 PPO hyper-parameters (SB3's names). `n_steps` is per env."""

    n_steps: int = 64
    batch_size: int = 256
    n_epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -1.0
    """Initial log std of the Gaussian policy: small, so exploration starts near a = 0 (the scripted targets)."""
    net_arch: tuple[int, ...] = (128, 128)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One SB3 training run: env id, budget, parallel envs, seed, output folder, checkpoint period."""

    env_id: str = "wbqp/HumanoidBalance-v0"
    timesteps: int = 20_000
    num_envs: int = 8
    seed: int = 0
    out_dir: str = "runs/ppo"
    checkpoint_every: int = 5_000
    """Env steps (all envs together) between checkpoints."""
    episode_length: int | None = None
    """Override the registered config's episode length (policy steps), e.g. for quick runs."""
    push_impulse: tuple[float, float] | None = None
    """Override the registered config's push-impulse range (N·s), e.g. to train on harder pushes."""
    push_first: tuple[float, float] | None = None
    """Override the range of the first push's time (s)."""
    push_interval: tuple[float, float] | None = None
    """Override the range of the time between pushes (s); (1e6, 1e6) gives one push per episode."""
    env: EnvConfig | None = None
    """Use this env config instead of the registered one of `env_id` (tests, custom sweeps)."""
    ppo: SB3PPOConfig = SB3PPOConfig()
