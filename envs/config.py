"""Typed, frozen configuration of the humanoid environments (defaults live here and only here).

Units: seconds, newton-seconds (impulses), metres per second, radians. A config is hashable, so it
keys the cache of compiled step functions (`envs.core.compiled`): two shells built from equal
configs share one compiled program.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from wbqp_jax._pytree import coerce_enums


class Task(enum.Enum):
    """What the robot is asked to do."""

    BALANCE = "balance"
    """Stand still under random horizontal pushes of the torso (command is zero)."""
    WALK = "walk"
    """Track a commanded planar base velocity (vx, vy, yaw rate) sampled per episode."""


class ActionKind(enum.Enum):
    """What the policy's action means (both in [-1, 1]; see `envs.action_layers`)."""

    QP = "qp"
    """Offsets of the task targets b_t of the hierarchical whole-body QP (the QP action layer)."""
    JOINT_PD = "joint_pd"
    """Offsets of joint position targets tracked by a joint-space PD law (the baseline)."""


@dataclasses.dataclass(frozen=True)
class PushConfig:
    """Random horizontal pushes of the torso: a constant force `impulse / duration` for `duration` s.

    The first push comes `first_push` seconds into the episode (uniform in the range), the next ones
    every `interval` seconds (uniform in the range). Direction is uniform in the horizontal plane,
    the impulse magnitude uniform in `impulse`.
    """

    impulse: tuple[float, float] = (0.0, 40.0)
    first_push: tuple[float, float] = (0.5, 1.5)
    interval: tuple[float, float] = (1.5, 3.0)
    duration: float = 0.1
    enabled: bool = True

    def __post_init__(self) -> None:
        # every construction path (registered ids, the trainers' flags, user code) is checked here
        for field in ("impulse", "first_push", "interval"):
            lo, hi = (float(v) for v in getattr(self, field))
            if not (0.0 <= lo <= hi and math.isfinite(hi)):
                raise ValueError(f"push {field} range must be finite with 0 <= lo <= hi, got {getattr(self, field)}")
        if self.interval[0] <= 0.0:
            raise ValueError(f"push interval must be > 0 s, got {self.interval}")
        if not (0.0 < self.duration and math.isfinite(self.duration)):
            raise ValueError(f"push duration must be a finite number of seconds > 0, got {self.duration}")


@dataclasses.dataclass(frozen=True)
class CommandConfig:
    """Ranges of the walking command (uniform per episode); balance uses a zero command."""

    vx: tuple[float, float] = (-0.3, 0.6)
    vy: tuple[float, float] = (-0.2, 0.2)
    yaw_rate: tuple[float, float] = (-0.4, 0.4)


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms; reward = Σ weight_i · term_i (every term is logged).

    Terms (per policy step):
      alive          1 while not fallen
      upright        z-component of the torso's up axis (1 upright, 0 horizontal)
      base_height    −(z_base − z_nominal)²
      lin_vel        exp(−‖v_xy − cmd_xy‖² / σ²), v in the heading frame
      yaw_rate       exp(−(ω_z − cmd_yaw)² / σ²)
      ang_vel_xy     −‖ω_xy‖²  (roll/pitch rates)
      torque         −mean((τ / τ_max)²)
      action_rate    −mean((a − a_prev)²)
      qp_failure     −1 when any level of the QP cascade did not solve (0 for joint-PD)
      termination    −1 on the step the robot falls (or the physics turns non-finite or blows up:
                     a velocity above `envs.core.QVEL_BLOWUP`; then it is the only term)
    """

    alive: float = 1.0
    upright: float = 0.5
    base_height: float = 5.0
    lin_vel: float = 0.5
    yaw_rate: float = 0.25
    ang_vel_xy: float = 0.05
    torque: float = 0.1
    action_rate: float = 0.05
    qp_failure: float = 1.0
    termination: float = 50.0
    tracking_sigma: float = 0.5

    def weights(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in REWARD_TERMS}


REWARD_TERMS = (
    "alive",
    "upright",
    "base_height",
    "lin_vel",
    "yaw_rate",
    "ang_vel_xy",
    "torque",
    "action_rate",
    "qp_failure",
    "termination",
)


@dataclasses.dataclass(frozen=True)
class PDConfig:
    """The joint-PD baseline (`wbqp_jax.control.baseline.JointPD` with a moving reference):
    q_ref = q_nominal + action_scale · a (rad);  τ = clip(τ_g + Kp (q_ref − q) − Kd q̇), with per-joint
    Kp = τ_max / theta_sat and Kd = t_d · Kp (the library's defaults)."""

    action_scale: float = 0.3
    theta_sat: float = 0.5
    t_d: float = 0.02


@dataclasses.dataclass(frozen=True)
class QPActionConfig:
    """The QP action layer: b_t = b_t^ref + scale_t · a_t for the controlled tasks (see action_layers).

    Scales are in task-acceleration units: m/s² for the COM, rad/s² for the pelvis and torso
    orientations; `foot_scale` (m/s², rad/s²) for the swing-foot offsets of the walking task.
    """

    com_scale: float = 2.0
    torso_scale: float = 4.0
    foot_scale: float = 5.0
    stepping: bool = False
    """Balance only: add capture-step actions (`envs.stepping`): per support a trigger and a 2-D landing
    offset, so a policy can step out of a push the feet alone cannot hold."""
    step_time: float = 0.3
    """Swing duration of a capture step, s."""
    step_height: float = 0.05
    """Swing-foot lift at mid-swing, m."""
    step_gain: float = 1.6
    """Default landing: the foot moves by this multiple of the capture point's offset from the COM
    reference at lift (1.0 recovers 35 N·s forward pushes, but not backward ones; 1.6 both)."""
    step_land_scale: float = 0.15
    """Landing offset per unit landing action, m."""
    step_max: float = 0.45
    """Largest horizontal step, m."""
    step_retarget: float = 0.5
    """The landing follows the capture point (and the landing action) for this fraction of the swing,
    then is frozen (0: frozen at lift). Measured: with landings frozen at lift, a step rule that lifted
    as soon as the base moved at 0.3 m/s, mid-push, did no better than the standing targets."""
    step_gate: float = 0.05
    """A step can only start while the capture point is farther than this from the COM reference, m
    (a 20 N·s push moves it ≈ 0.12 m): exploration noise on the triggers then tries steps after pushes,
    where they matter, instead of tripping a quietly standing robot (measured: with no gate, noise of
    σ = 0.22 kept ≈ 40 % of 128 envs in a swing and felled them without any push)."""

    warm_start: bool = False
    """Start each step's level solves from the last step's (`WholeBodyController.warm_start`, on by default
    for scripted control). Off here: a policy's targets jump from step to step while it explores, and the last
    step's solution is then a worse start than the cold one (CPU, 64 envs, random actions: 172 against 154 ms
    per batched step; under random target offsets 34.9 against 25.0 iterations per tick; benchmarks/RESULTS.md
    "Warm start across control ticks"). Turn it on for a trained, smooth policy."""

    def __post_init__(self) -> None:
        if self.stepping and not (self.step_time > 0 and self.step_height >= 0 and self.step_max > 0
                                  and self.step_land_scale >= 0 and self.step_gate >= 0
                                  and 0 <= self.step_retarget <= 1):
            raise ValueError("stepping needs step_time > 0, step_height >= 0, step_max > 0, step_land_scale >= 0, "
                             f"step_gate >= 0, 0 <= step_retarget <= 1, got {self.step_time}, {self.step_height}, "
                             f"{self.step_max}, {self.step_land_scale}, {self.step_gate}, {self.step_retarget}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """One environment. `episode_length` counts policy steps; the policy period is `sim_substeps`
    physics steps of the model's timestep."""

    task: Task = Task.BALANCE
    action: ActionKind = ActionKind.QP
    episode_length: int = 300
    sim_substeps: int = 5
    reset_noise: float = 0.02
    push: PushConfig = PushConfig()
    command: CommandConfig = CommandConfig()
    reward: RewardConfig = RewardConfig()
    pd: PDConfig = PDConfig()
    qp: QPActionConfig = QPActionConfig()
    fall_height: float = 0.55
    """Fallen when the base is lower than this fraction of its nominal height ..."""
    fall_tilt: float = 1.0
    """... or the torso's up axis is tilted more than this (rad) from vertical."""

    def __post_init__(self) -> None:
        # "balance" / "qp" spell the enums too; the env compares them by identity, so coerce them here (a
        # string used to match neither task: a balance action layout under walking commands and rewards)
        coerce_enums(self, task=Task, action=ActionKind)
        if self.episode_length < 1 or self.sim_substeps < 1:
            raise ValueError("episode_length and sim_substeps must be positive integers")
        lo, hi = self.push.impulse
        if not 0.0 <= lo <= hi:
            raise ValueError(f"push.impulse must satisfy 0 <= lo <= hi, got {self.push.impulse}")
        if self.push.duration <= 0.0:
            raise ValueError("push.duration must be positive")
