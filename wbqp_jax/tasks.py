"""Task library: static task specs that turn traced targets into `TaskTerms(J, b)`.

Every task describes a task-space quantity `x(q)` with velocity `ẋ = J q̇` and acceleration
`ẍ = J qdd + J̇ q̇`, and asks for the desired acceleration

    b_t = a_ff + Kp e + Kd ė − J̇ q̇,        so that  J_t qdd = b_t  ⇔  ẍ = a_ff + Kp e + Kd ė,

with `e` the error to the reference and `ė` the velocity error. The spec (which frame, which rows,
the name) is static and hashable; the target (references, feed-forward, gains) is a traced pytree,
so new targets and gains never retrace. `rows` selects the rows of the task's natural coordinates
that enter `J_t, b_t` (the target arrays always have the full size).

Frames and errors (world-aligned throughout, see `wbqp_jax.dynamics`):

- positions: `e = p_ref − p`, `ė = v_ref − v`; rows (x, y, z).
- orientations: `e = log(R_ref Rᵀ)` (the world-frame rotation vector that takes R to R_ref),
  `ė = ω_ref − ω` with ω the world-frame angular velocity; rows (x, y, z).
- 6-D frame tasks: rows [angular (3); linear (3)], matching the frame Jacobian.
- COM: `G`, `J_com`; the linear-momentum variant uses `A_lin = M J_com` (N instead of m/s²).
- centroidal angular momentum `k_G`: `J = A_ang`, `b = k̇_ff + Kd (k_ref − k_G) − Ȧ_ang q̇` (no
  position-like error exists for momentum).
- posture: `e = q_ref − q` on actuated hinge/slide joints, `J` selects their dofs, `J̇ = 0`.

A contact (stance) foot is a `FrameTask` with zero gains and zero feed-forward (`b = −J̇ q̇`:
zero acceleration); a swing foot is the same task with tracking gains — one compiled program.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from wbqp_jax import dynamics as dyn
from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.robots.robot import Robot


@pytree_dataclass
class TaskTerms:
    """One task's rows: `J` (m, nv) task Jacobian J_t, `b` (m,) desired task acceleration b_t."""

    J: jax.Array
    b: jax.Array


# ------------------------------------------------------------------------------------------------
# targets (traced pytrees)


@pytree_dataclass
class PointTarget:
    """Target of a 3-D position-like quantity: reference `pos`, `vel`, feed-forward `acc`, gains."""

    pos: jax.Array
    vel: jax.Array
    acc: jax.Array
    kp: jax.Array
    kd: jax.Array


@pytree_dataclass
class OrientationTarget:
    """Reference rotation `R` (3, 3, world), angular velocity `omega`, feed-forward `alpha`, gains (3,)."""

    R: jax.Array
    omega: jax.Array
    alpha: jax.Array
    kp: jax.Array
    kd: jax.Array


@pytree_dataclass
class PoseTarget:
    """6-D frame target: `R` (3, 3), `pos` (3,), `vel` (6,) [ω; v], `acc` (6,) [α; a], `kp`, `kd` (6,)."""

    R: jax.Array
    pos: jax.Array
    vel: jax.Array
    acc: jax.Array
    kp: jax.Array
    kd: jax.Array


@pytree_dataclass
class MomentumTarget:
    """Centroidal angular momentum target: reference `h` (3,), feed-forward rate `rate` (3,), gain `kd` (3,)."""

    h: jax.Array
    rate: jax.Array
    kd: jax.Array


@pytree_dataclass
class JointTarget:
    """Posture target over the task's joints: `q`, `qd`, feed-forward `qdd`, gains `kp`, `kd` (n,)."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    kp: jax.Array
    kd: jax.Array


def _vec(x, n, dtype):
    return jnp.broadcast_to(jnp.asarray(x, dtype=dtype), (n,))


# ------------------------------------------------------------------------------------------------
# tasks (static specs)


class Task(abc.ABC):
    """A static task spec: `evaluate(robot, m, d, target) -> TaskTerms` with `dim` rows."""

    name: str
    rows: tuple[int, ...]
    coords: ClassVar[int] = 3  # rows of the task's natural coordinates, which `rows` selects from

    def __post_init__(self):
        object.__setattr__(self, "rows", _check_rows(self.rows, self.coords, self.name))

    @property
    def dim(self) -> int:
        return len(self.rows)

    @abc.abstractmethod
    def evaluate(self, robot: Robot, m: mjx.Model, d: mjx.Data, target: Any) -> TaskTerms:
        """J_t (dim, nv) and b_t (dim,) at the current state `d` (which must be current, see dynamics)."""

    @abc.abstractmethod
    def hold_target(self, robot: Robot, m: mjx.Model, d: mjx.Data, kp=0.0, kd=0.0) -> Any:
        """A target equal to the current value of the task quantity, zero velocity and feed-forward."""

    def _select(self, J, b) -> TaskTerms:
        idx = np.asarray(self.rows)
        return TaskTerms(J=J[idx], b=b[idx])


def _check_rows(rows, n, name):
    rows = tuple(int(r) for r in rows)
    if len(rows) == 0 or len(set(rows)) != len(rows) or not all(0 <= r < n for r in rows):
        raise ValueError(f"task {name!r}: rows must be distinct indices in [0, {n}), got {rows}")
    return rows


@dataclasses.dataclass(frozen=True)
class ComTask(Task):
    """COM acceleration: J = J_com[rows], b = a_ff + Kp (G_ref − G) + Kd (v_ref − Ġ) − J̇_com q̇ (m/s²).

    With `momentum=True` the rows are the linear momentum rate instead (J = M J_com, b scaled by M, N):
    the same constraint, better scaled against force-like tasks.
    """

    name: str = "com"
    rows: tuple[int, ...] = (0, 1, 2)
    momentum: bool = False

    def evaluate(self, robot, m, d, target: PointTarget) -> TaskTerms:
        c = dyn.centroidal(robot, m, d)
        e = target.pos - c.com
        de = target.vel - c.J_com @ d.qvel
        b = target.acc + target.kp * e + target.kd * de - c.dJ_com_qd
        scale = c.mass if self.momentum else 1.0
        return self._select(scale * c.J_com, scale * b)

    def hold_target(self, robot, m, d, kp=0.0, kd=0.0) -> PointTarget:
        dt = d.qpos.dtype
        c = dyn.centroidal(robot, m, d)
        z = jnp.zeros(3, dt)
        return PointTarget(pos=c.com, vel=z, acc=z, kp=_vec(kp, 3, dt), kd=_vec(kd, 3, dt))


@dataclasses.dataclass(frozen=True)
class AngularMomentumTask(Task):
    """Centroidal angular momentum rate: J = A_ang[rows], b = k̇_ff + Kd (k_ref − k_G) − Ȧ_ang q̇ (N m)."""

    name: str = "angular_momentum"
    rows: tuple[int, ...] = (0, 1, 2)

    def evaluate(self, robot, m, d, target: MomentumTarget) -> TaskTerms:
        c = dyn.centroidal(robot, m, d)
        b = target.rate + target.kd * (target.h - c.h[:3]) - c.dA_qd[:3]
        return self._select(c.A[:3], b)

    def hold_target(self, robot, m, d, kp=0.0, kd=0.0) -> MomentumTarget:
        dt = d.qpos.dtype
        z = jnp.zeros(3, dt)
        return MomentumTarget(h=z, rate=z, kd=_vec(kd, 3, dt))


@dataclasses.dataclass(frozen=True)
class _FrameBound(Task):
    """Base of the tasks on one frame: the default name is `<frame>_<suffix>`."""

    frame: dyn.Frame
    name: str = ""
    suffix: ClassVar[str] = ""

    def __post_init__(self):
        if not self.name:
            object.__setattr__(self, "name", f"{self.frame.name}_{self.suffix}")
        super().__post_init__()


@dataclasses.dataclass(frozen=True)
class FramePositionTask(_FrameBound):
    """Position of a frame origin: J = Jv[rows], b = a_ff + Kp (p_ref − p) + Kd (v_ref − v) − J̇_v q̇."""

    rows: tuple[int, ...] = (0, 1, 2)
    suffix: ClassVar[str] = "position"

    def evaluate(self, robot, m, d, target: PointTarget) -> TaskTerms:
        fk = dyn.frame_kinematics(robot, m, d, self.frame)
        b = target.acc + target.kp * (target.pos - fk.pos) + target.kd * (target.vel - fk.vel[3:]) - fk.dJ_qd[3:]
        return self._select(fk.J[3:], b)

    def hold_target(self, robot, m, d, kp=0.0, kd=0.0) -> PointTarget:
        dt = d.qpos.dtype
        fk = dyn.frame_kinematics(robot, m, d, self.frame)
        z = jnp.zeros(3, dt)
        return PointTarget(pos=fk.pos, vel=z, acc=z, kp=_vec(kp, 3, dt), kd=_vec(kd, 3, dt))

    def contact_target(self, dtype=None) -> PointTarget:
        """Zero-acceleration target of a point contact (a point foot): gains and feed-forward 0, b = −J̇_v q̇."""
        dt = dtype or jnp.result_type(float)
        z = jnp.zeros(3, dt)
        return PointTarget(pos=z, vel=z, acc=z, kp=z, kd=z)


@dataclasses.dataclass(frozen=True)
class FrameOrientationTask(_FrameBound):
    """Orientation of a frame: J = Jω[rows], b = α_ff + Kp log(R_ref Rᵀ) + Kd (ω_ref − ω) − J̇_ω q̇."""

    rows: tuple[int, ...] = (0, 1, 2)
    suffix: ClassVar[str] = "orientation"

    def evaluate(self, robot, m, d, target: OrientationTarget) -> TaskTerms:
        fk = dyn.frame_kinematics(robot, m, d, self.frame)
        e = so3_log(target.R @ fk.R.T)
        b = target.alpha + target.kp * e + target.kd * (target.omega - fk.vel[:3]) - fk.dJ_qd[:3]
        return self._select(fk.J[:3], b)

    def hold_target(self, robot, m, d, kp=0.0, kd=0.0) -> OrientationTarget:
        dt = d.qpos.dtype
        fk = dyn.frame_kinematics(robot, m, d, self.frame)
        z = jnp.zeros(3, dt)
        return OrientationTarget(R=fk.R, omega=z, alpha=z, kp=_vec(kp, 3, dt), kd=_vec(kd, 3, dt))


@dataclasses.dataclass(frozen=True)
class FrameTask(_FrameBound):
    """Full 6-D frame acceleration, rows [angular; linear] (feet and hands, contact or swing).

    e = [log(R_ref Rᵀ); p_ref − p], ė = vel_ref − [ω; v], b = acc_ff + Kp e + Kd ė − J̇ q̇.
    Contact: zero gains and feed-forward (`contact_target`) give b = −J̇ q̇, zero frame acceleration.
    """

    rows: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    suffix: ClassVar[str] = "frame"
    coords: ClassVar[int] = 6

    def evaluate(self, robot, m, d, target: PoseTarget) -> TaskTerms:
        fk = dyn.frame_kinematics(robot, m, d, self.frame)
        e = jnp.concatenate([so3_log(target.R @ fk.R.T), target.pos - fk.pos])
        b = target.acc + target.kp * e + target.kd * (target.vel - fk.vel) - fk.dJ_qd
        return self._select(fk.J, b)

    def hold_target(self, robot, m, d, kp=0.0, kd=0.0) -> PoseTarget:
        dt = d.qpos.dtype
        fk = dyn.frame_kinematics(robot, m, d, self.frame)
        z = jnp.zeros(6, dt)
        return PoseTarget(R=fk.R, pos=fk.pos, vel=z, acc=z, kp=_vec(kp, 6, dt), kd=_vec(kd, 6, dt))

    def contact_target(self, dtype=None) -> PoseTarget:
        """Zero-acceleration (stance) target: every gain and feed-forward 0, so b = −J̇ q̇."""
        dt = dtype or jnp.result_type(float)
        z = jnp.zeros(6, dt)
        return PoseTarget(R=jnp.eye(3, dtype=dt), pos=jnp.zeros(3, dt), vel=z, acc=z, kp=z, kd=z)


@dataclasses.dataclass(frozen=True)
class PostureTask(Task):
    """Joint posture over actuated 1-dof joints: J = selection, b = qdd_ff + Kp (q_ref − q) + Kd (qd_ref − qd).

    `qpos_ids` / `dof_ids` (static) are the joints' qpos and dof addresses; `rows` index into them.
    Build with `PostureTask.create(robot, joints=None)` (None: every actuated joint).
    """

    qpos_ids: tuple[int, ...]
    dof_ids: tuple[int, ...]
    name: str = "posture"
    rows: tuple[int, ...] = ()

    def __post_init__(self):
        if len(self.qpos_ids) != len(self.dof_ids) or not self.qpos_ids:
            raise ValueError("PostureTask needs matching, non-empty qpos_ids and dof_ids")
        rows = self.rows or tuple(range(len(self.dof_ids)))
        object.__setattr__(self, "rows", _check_rows(rows, len(self.dof_ids), self.name))

    @classmethod
    def create(cls, robot: Robot, joints=None, name: str = "posture") -> PostureTask:
        if joints is None:
            return cls(qpos_ids=robot.actuated_qpos, dof_ids=robot.actuated_dofs, name=name)
        idx = [robot.actuator_index(j) for j in joints]
        return cls(
            qpos_ids=tuple(robot.actuated_qpos[i] for i in idx),
            dof_ids=tuple(robot.actuated_dofs[i] for i in idx),
            name=name,
        )

    def evaluate(self, robot, m, d, target: JointTarget) -> TaskTerms:
        qi, vi = np.asarray(self.qpos_ids), np.asarray(self.dof_ids)
        J = jnp.zeros((len(vi), robot.nv), d.qpos.dtype).at[np.arange(len(vi)), vi].set(1.0)
        b = target.qdd + target.kp * (target.q - d.qpos[qi]) + target.kd * (target.qd - d.qvel[vi])
        return self._select(J, b)

    def hold_target(self, robot, m, d, kp=0.0, kd=0.0) -> JointTarget:
        dt = d.qpos.dtype
        n = len(self.dof_ids)
        z = jnp.zeros(n, dt)
        return JointTarget(
            q=d.qpos[np.asarray(self.qpos_ids)], qd=z, qdd=z, kp=_vec(kp, n, dt), kd=_vec(kd, n, dt)
        )


# ------------------------------------------------------------------------------------------------
# a standard stack


def biped_cascade(robot: Robot, feet=("left_foot", "right_foot"), swing="right_foot", pelvis="pelvis"):
    """`(tasks, levels)` of the 4-level biped cascade the benchmarks and tests measure:

        0  both feet as 6-D frame tasks (contact: zero acceleration; names contact_left/contact_right)
        1  COM + centroidal angular momentum
        2  pelvis orientation + the `swing` foot (weight it 0 while that foot is in contact)
        3  posture over every actuated joint

    `tasks` maps name → task; `levels` is a tuple of task tuples, ready for `hierarchy.Stack`.
    """
    left, right = feet
    tasks = dict(
        contact_left=FrameTask(dyn.frame(robot, left), name="contact_left"),
        contact_right=FrameTask(dyn.frame(robot, right), name="contact_right"),
        com=ComTask(),
        angular_momentum=AngularMomentumTask(),
        pelvis=FrameOrientationTask(dyn.frame(robot, pelvis), name="pelvis"),
        swing=FrameTask(dyn.frame(robot, swing), name="swing"),
        posture=PostureTask.create(robot),
    )
    levels = (
        (tasks["contact_left"], tasks["contact_right"]),
        (tasks["com"], tasks["angular_momentum"]),
        (tasks["pelvis"], tasks["swing"]),
        (tasks["posture"],),
    )
    return tasks, levels


# the feed-forward field of each target type (the term a caller offsets to command an acceleration)
_FEEDFORWARD = {PointTarget: "acc", OrientationTarget: "alpha", PoseTarget: "acc", MomentumTarget: "rate",
                JointTarget: "qdd"}


def biped_cascade_inputs(robot: Robot, tasks, qpos, qvel, active, feedforward=None, kp=20.0, kd=5.0):
    """`(terms, task_terms, weights)` of `biped_cascade`'s tasks at the state (qpos, qvel) (jittable).

    `active` (2,) is the contact state of (left, right) foot: the contact tasks get zero-acceleration
    targets, the others hold the current pose with gains (kp, kd) plus `feedforward[name]` (a dict over
    any subset of the task names) added to their feed-forward term; the swing task is weighted
    1 − active[1], so it is off while the right foot is in contact.
    """
    m = robot.m
    d = dyn.forward_terms(m, mjx.make_data(m).replace(qpos=qpos, qvel=qvel))
    terms = dyn.whole_body_terms(robot, m, d, active)
    feedforward = feedforward or {}
    out = {}
    for name, task in tasks.items():
        if name.startswith("contact"):
            target = task.contact_target(qpos.dtype)
        else:
            target = task.hold_target(robot, m, d, kp=kp, kd=kd)
        if name in feedforward:
            field = _FEEDFORWARD[type(target)]
            target = target.replace(**{field: getattr(target, field) + feedforward[name]})
        out[name] = task.evaluate(robot, m, d, target)
    weights = {"contact_left": active[0], "contact_right": active[1], "swing": 1.0 - active[1]}
    return terms, out, weights


# ------------------------------------------------------------------------------------------------
# SO(3)


def so3_log(R: jax.Array) -> jax.Array:
    """Rotation vector θ·axis of R (|θ| ≤ π), smooth and differentiable everywhere incl. θ = 0.

    Via the unit quaternion (w ≥ 0) of R: log = 2 atan2(|v|, w) v / |v|.
    """
    q = _mat2quat(R)
    q = jnp.where(q[0] < 0, -q, q)
    w, v = q[0], q[1:]
    n2 = jnp.sum(v * v)
    small = n2 < 1e-20
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    # atan2(n, w)/n → 1/w as n → 0 (second-order accurate: 1/w − n²/(3 w³))
    scale = jnp.where(small, 1.0 / w - n2 / (3.0 * w**3), jnp.arctan2(n, w) / n)
    return 2.0 * scale * v


def so3_exp(omega: jax.Array) -> jax.Array:
    """exp([ω]×) by Rodrigues' formula (differentiable at 0)."""
    t2 = jnp.sum(omega * omega)
    small = t2 < 1e-12
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    A = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    B = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / jnp.where(small, 1.0, t2))
    K = jnp.array(
        [[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]], [-omega[1], omega[0], 0.0]], dtype=omega.dtype
    )
    return jnp.eye(3, dtype=omega.dtype) + A * K + B * (K @ K)


def _mat2quat(R: jax.Array) -> jax.Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix, Shepperd's method (branch by the largest pivot)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    pivots = jnp.stack([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = jnp.argmax(pivots)

    def safe_sqrt(x):
        return jnp.sqrt(jnp.maximum(x, 1e-12))

    s0 = 2.0 * safe_sqrt(1.0 + tr)
    q0 = jnp.stack([0.25 * s0, (R[2, 1] - R[1, 2]) / s0, (R[0, 2] - R[2, 0]) / s0, (R[1, 0] - R[0, 1]) / s0])
    s1 = 2.0 * safe_sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
    q1 = jnp.stack([(R[2, 1] - R[1, 2]) / s1, 0.25 * s1, (R[0, 1] + R[1, 0]) / s1, (R[0, 2] + R[2, 0]) / s1])
    s2 = 2.0 * safe_sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
    q2 = jnp.stack([(R[0, 2] - R[2, 0]) / s2, (R[0, 1] + R[1, 0]) / s2, 0.25 * s2, (R[1, 2] + R[2, 1]) / s2])
    s3 = 2.0 * safe_sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
    q3 = jnp.stack([(R[1, 0] - R[0, 1]) / s3, (R[0, 2] + R[2, 0]) / s3, (R[1, 2] + R[2, 1]) / s3, 0.25 * s3])
    q = jnp.stack([q0, q1, q2, q3])[k]
    return q / jnp.linalg.norm(q)
