"""Tiny env configs shared by the env and training tests (equal configs share compiled functions).

Episodes are 12 policy steps (0.12 s) with a push early in each, so a test crosses an episode end
and a push in a few steps; MJX + QP compiles dominate, and `envs.factory.compiled` caches per config.
"""

from __future__ import annotations

from envs.config import ActionKind, EnvConfig, PushConfig, Task

TINY_PUSH = PushConfig(impulse=(5.0, 15.0), first_push=(0.02, 0.04), interval=(0.05, 0.08), duration=0.02)

TINY_PD = EnvConfig(task=Task.BALANCE, action=ActionKind.JOINT_PD, episode_length=12, push=TINY_PUSH)
TINY_QP = EnvConfig(task=Task.BALANCE, action=ActionKind.QP, episode_length=12, push=TINY_PUSH)
TINY_WALK_PD = EnvConfig(task=Task.WALK, action=ActionKind.JOINT_PD, episode_length=12, push=PushConfig(enabled=False))
