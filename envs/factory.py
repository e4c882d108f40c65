"""Build env cores from configs, and share their compiled step functions.

`compiled(config)` returns a `Compiled` bundle (core + jitted reset/step, single and batched) cached
per config, so every shell made from an equal config (tests, the single env, the vector env, the SB3
adapter, evaluation) reuses one set of XLA programs — MJX + QP compiles are slow.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import jax

from envs.action_layers import ActionLayer, JointPDLayer
from envs.config import ActionKind, EnvConfig
from envs.core import HumanoidEnv, autoreset_step
from envs.robot import EnvRobot
from wbqp_jax.robots import load_humanoid

@functools.lru_cache(maxsize=None)
def humanoid_robot() -> EnvRobot:
    """The embedded 30-joint humanoid (`wbqp_jax.robots.load_humanoid()`), standing keyframe."""
    return EnvRobot(load_humanoid(), keyframe="stand")


def make_layer(config: EnvConfig, robot: EnvRobot) -> ActionLayer:
    if config.action is ActionKind.JOINT_PD:
        return JointPDLayer(robot, config.pd)
    if config.action is ActionKind.QP:
        from envs.qp_layer import QPLayer  # imported lazily: it pulls in the whole QP stack

        return QPLayer(robot, config.qp, config.task)
    raise ValueError(f"unknown action kind {config.action!r}; use one of {[a.value for a in ActionKind]}")


def replicated_robot(mesh: jax.sharding.Mesh) -> EnvRobot:
    """The embedded humanoid with its MJX model replicated over `mesh` (for sharded programs: a model
    committed to one device cannot be closed over by a computation that spans the mesh)."""
    base = humanoid_robot().robot
    m = jax.device_put(base.m, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
    return EnvRobot(dataclasses.replace(base, m=m), keyframe="stand")


def make_env(config: EnvConfig, robot: EnvRobot | None = None) -> HumanoidEnv:
    """A fresh (uncompiled) pure env core for `config` on the embedded humanoid (or on `robot`)."""
    robot = humanoid_robot() if robot is None else robot
    return HumanoidEnv(config, robot, make_layer(config, robot))


@dataclasses.dataclass(frozen=True)
class Compiled:
    """An env core and its jitted entry points (shapes of the batch decide recompiles, nothing else).

    reset(key) / step(state, a)                      one env
    vreset(keys) / vstep(states, actions)            vmapped, no reset
    vstep_autoreset(states, actions) -> (states, AutoresetOutput)   same-step autoreset
    """

    env: HumanoidEnv
    reset: Callable
    step: Callable
    vreset: Callable
    vstep: Callable
    vstep_autoreset: Callable


@functools.lru_cache(maxsize=16)
def compiled(config: EnvConfig) -> Compiled:
    env = make_env(config)
    return Compiled(
        env=env,
        reset=jax.jit(env.reset),
        step=jax.jit(env.step),
        vreset=jax.jit(jax.vmap(env.reset)),
        vstep=jax.jit(jax.vmap(env.step)),
        vstep_autoreset=jax.jit(functools.partial(autoreset_step, env)),
    )
