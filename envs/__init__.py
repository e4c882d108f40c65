"""Gymnasium environments over the QP action layer (and a joint-PD baseline) on the embedded humanoid.

Registered ids (importing `envs` registers them)::

    wbqp/HumanoidBalance-v0     balance under random pushes, actions = QP task-target offsets
    wbqp/HumanoidBalancePD-v0   balance under random pushes, actions = joint-position offsets (PD)
    wbqp/HumanoidBalanceStep-v0 balance under random pushes, QP actions plus capture steps (envs.stepping)
    wbqp/HumanoidWalk-v0        track a commanded base velocity, QP actions
    wbqp/HumanoidWalkPD-v0      track a commanded base velocity, joint-PD actions

    env  = gymnasium.make("wbqp/HumanoidBalance-v0")                       # HumanoidGymEnv
    venv = gymnasium.make_vec("wbqp/HumanoidBalance-v0", num_envs=64,
                              vectorization_mode="vector_entry_point")     # HumanoidVectorEnv (SAME_STEP)
    sb3  = envs.JaxVecEnv(64, envs.ENV_CONFIGS["wbqp/HumanoidBalance-v0"])  # SB3 VecEnv

Pass `config=EnvConfig(...)` to `make`/`make_vec` to override the registered config. The pure core
(`HumanoidEnv.reset(key)`, `.step(state, action)`) is `envs.make_env(config)`; `envs.compiled(config)`
gives its shared jitted entry points. The time limit is part of the core (`EnvConfig.episode_length`),
so no `TimeLimit` wrapper is added.
"""

from __future__ import annotations

import gymnasium as gym

from envs.config import (
    REWARD_TERMS,
    ActionKind,
    CommandConfig,
    EnvConfig,
    PDConfig,
    PushConfig,
    QPActionConfig,
    RewardConfig,
    Task,
)

ENV_CONFIGS: dict[str, EnvConfig] = {
    "wbqp/HumanoidBalance-v0": EnvConfig(task=Task.BALANCE, action=ActionKind.QP),
    "wbqp/HumanoidBalancePD-v0": EnvConfig(task=Task.BALANCE, action=ActionKind.JOINT_PD),
    "wbqp/HumanoidBalanceStep-v0": EnvConfig(task=Task.BALANCE, action=ActionKind.QP,
                                             qp=QPActionConfig(stepping=True)),
    "wbqp/HumanoidWalk-v0": EnvConfig(task=Task.WALK, action=ActionKind.QP, push=PushConfig(enabled=False)),
    "wbqp/HumanoidWalkPD-v0": EnvConfig(task=Task.WALK, action=ActionKind.JOINT_PD, push=PushConfig(enabled=False)),
}


def _register() -> None:
    for env_id, config in ENV_CONFIGS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="envs.gym_env:HumanoidGymEnv",
            vector_entry_point="envs.vector_env:HumanoidVectorEnv",
            kwargs={"config": config},
            disable_env_checker=False,
        )


_register()


def __getattr__(name: str):
    # the shells import jax and MJX: load them on first use, so `import envs` (registration) stays cheap
    lazy = {
        "HumanoidGymEnv": ("envs.gym_env", "HumanoidGymEnv"),
        "HumanoidVectorEnv": ("envs.vector_env", "HumanoidVectorEnv"),
        "JaxVecEnv": ("envs.sb3", "JaxVecEnv"),
        "HumanoidEnv": ("envs.core", "HumanoidEnv"),
        "State": ("envs.core", "State"),
        "make_env": ("envs.factory", "make_env"),
        "compiled": ("envs.factory", "compiled"),
    }
    if name in lazy:
        import importlib

        module, attr = lazy[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


__all__ = [
    "ENV_CONFIGS",
    "REWARD_TERMS",
    "ActionKind",
    "CommandConfig",
    "EnvConfig",
    "PDConfig",
    "PushConfig",
    "QPActionConfig",
    "RewardConfig",
    "Task",
    "HumanoidGymEnv",
    "HumanoidVectorEnv",
    "JaxVecEnv",
    "HumanoidEnv",
    "State",
    "make_env",
    "compiled",
]
