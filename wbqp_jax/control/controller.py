"""The whole-body QP controller: one control tick, MJX state → torques (the "QP action layer").

    d ─forward_terms→ WholeBodyTerms ─┐
    targets (traced) → TaskTerms(J, b) per task ─→ solve_hierarchy(stack) → tau, qdd, F_s, λ

Public API (pure functions of arrays; jit and vmap them):

    ctrl = WholeBodyController.create(robot, gains=Gains(), solver=InteriorPoint(...))   # static
    state = ctrl.init(d)                                                           # ControllerState
    targets = ctrl.hold_targets(d)            # or targets_from_reference(ctrl, ref_k, d, state)
    state, tau, info = controller_step(ctrl, state, d, targets)

`targets` is a `Targets` pytree of per-task references, feed-forward accelerations and gains, plus an
additive offset `delta_b` per task (a learned policy may output those: `b_t ← b_t + delta_b_t`).
Changing any of it never retraces. `info` is a `StepInfo` (per-level status, task error, QP failure).

The default priority stack (highest first):

    0  feet             6-D frame task per foot: zero acceleration when in contact, tracking in swing
                        (point feet, N_P = 1: the contact point's linear acceleration, 3 rows)
    1  com              whole-body COM (3 rows)
    2  pelvis, torso    orientation of the pelvis and of the torso (3 rows each)
    3  posture          every actuated joint to the standing pose (the last level also regularizes)

With `create(..., momentum=True)` the COM level also holds `angular_momentum`, the centroidal angular
momentum k_G driven to zero (`AngularMomentumTask`, 3 rows) with the traced weight
`Targets.momentum_weight` (0 removes it): the jump turns it on while the feet push, so that the body
leaves the ground without spin (k_G is conserved in flight, so its take-off value decides how much the
body rotates before landing).

Balance (optional, `create(..., balance=Balance())`; on in `behaviours.default_controller`, which also
moves the torso orientation into the posture level and damps loaded feet, `behaviours.balance_levels`,
`behaviours.BALANCE_GAINS`): the
horizontal COM rows follow a capture-point (DCM) law with the centre of pressure clamped into the
loaded soles and a hip strategy where the DCM leaves them (`Balance`). Without it the COM rows are a
plain PD on the reference, which after a push asks for more than the ankles can give, so the COM level
spends the pelvis orientation on angular momentum and the robot falls earlier.

Control rate: `behaviours.CONTROL_EVERY` = 5 physics steps of 2 ms (100 Hz, torque held in between).
Why: the gains are chosen for it (`Gains`: ω·T ≤ 0.3) and one tick costs ~15 ms of a CPU core. The
rate study (benchmarks/RESULTS.md, Closed loop) measured sway COM RMS 1.6 / 1.2 / 1.0 mm at
50 / 100 / 250 Hz and fewer QP failures under a push at 250 Hz, where the marginal 20 N·s forward
push also held: use 250 Hz where compute allows.

Contacts: `Targets.contact` (N_S,) marks supports in contact (λ free, foot held at zero
acceleration, or damped to rest with `Gains.contact_kd`); others have λ ≤ 0 and follow their swing target. After a flight phase, supports
with `sense_contact` switch themselves on when the sole reaches the ground (`contact_height`) or
the simulator reports a foot normal force above `contact_force` (a foot force sensor).

Warm starts (`create(..., warm_start=True)`, the default): each tick's level solves start from the last
tick's level solutions, carried in `ControllerState.levels` (`solve_hierarchy(warm_start=...)`; `init`
marks every level cold, so the first tick and every reset start cold). The torques agree with cold
starts to the solver's tolerance; in the closed-loop push test (8 pushed robots × 100 ticks, CPU,
benchmarks/RESULTS.md "Warm start across ticks") iterations per tick fell from 25.1 to 19.5 in float32
and 27.7 to 24.3 in float64, the batched simulation took 24 % / 32 % less time, with the same survival
and no QP failure either way. Targets that jump from tick to tick make the last solution a worse start
than the cold one: under random offsets of the COM and orientation targets (an exploring policy) 34.9
against 25.0 iterations per tick, which is why the RL envs' QP layer turns it off
(`envs.config.QPActionConfig.warm_start`).

QP failure: a tick whose hierarchy reports a fallback at any level, or a non-finite torque, counts as
a failure; on a non-finite torque the previous tick's torque is held (it is always finite).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from wbqp_jax import _eager, dynamics as dyn
from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.formulation import Regularization
from wbqp_jax.hierarchy import HierarchySolution, Stack, cold_start, solve_hierarchy
from wbqp_jax.qp.problem import Solution
from wbqp_jax.qp.solvers import InteriorPoint
from wbqp_jax.control.sim import support_forces
from wbqp_jax.robots import Robot
from wbqp_jax.tasks import (
    AngularMomentumTask,
    ComTask,
    FrameOrientationTask,
    FrameTask,
    JointTarget,
    MomentumTarget,
    OrientationTarget,
    PointTarget,
    PoseTarget,
    PostureTask,
    TaskTerms,
)

FOOT_NAMES = ("foot_0", "foot_1", "foot_2", "foot_3")
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class Gains:
    """PD gains of the task references (b = a_ff + Kp e + Kd ė), scalars applied to every row.

    The defaults are critically damped at natural frequencies the 100 Hz zero-order-hold loop
    tolerates (ω·T ≤ 0.3): COM 10 rad/s, orientations 15 rad/s, swing feet 20 rad/s, posture 8 rad/s.

    `contact_kd` damps a loaded foot: its task asks for the acceleration −Kd v instead of zero, so a foot
    that starts to roll about a sole edge (MuJoCo's soft contact, CoP planned near the toes) is driven
    back to rest; with the default 0 its velocity is kept. `behaviours.BALANCE_GAINS` uses 20 1/s.
    """

    com_kp: float = 100.0
    com_kd: float = 20.0
    orient_kp: float = 225.0
    orient_kd: float = 30.0
    foot_kp: float = 400.0
    foot_kd: float = 40.0
    posture_kp: float = 64.0
    posture_kd: float = 16.0
    momentum_kd: float = 10.0  # 1/s: k̇_G = −Kd k_G (angular-momentum task, when the controller has one)
    contact_kd: float = 0.0  # 1/s: a loaded foot's acceleration −Kd v (0: zero acceleration, v kept)


@dataclasses.dataclass(frozen=True)
class Balance:
    """Capture-point (DCM) balance: replaces the horizontal rows of the COM PD while a support is loaded.

    With ω = √(g / z_c) (z_c the standing COM height above the soles), the DCM ξ = c + ċ/ω obeys
    ξ̇ = ω (ξ − p) for the centre of pressure p. The controller asks for the CoP that makes the DCM
    error decay at rate `k_xi`, clamped into the loaded soles' bounding box shrunk by `cop_margin`,

        p_d = ξ − ξ̇_ref/ω + (k_xi/ω)(ξ − ξ_ref),   p_c = clamp(p_d, box),
        c̈_xy = ω² (c − p_c) + hip · ω² h,   h = clamp(p_0, box_h) − p_0,  p_0 = ξ − ξ̇_ref/ω,

    with ξ_ref = c_ref + ċ_ref/ω and ξ̇_ref = ċ_ref + c̈_ref/ω from the COM target. Unsaturated this is a
    COM PD with Kp = ω k_xi, Kd = ω + k_xi around the reference, exact on LIPM references (walking:
    p_d is the planned ZMP). Saturated (after a push) the request is what the ankles can deliver
    (ankle strategy), so the COM level stays feasible and does not spend the pelvis and torso
    orientation on angular momentum. Where the CoP that would merely hold the DCM error (p_0; the
    DCM itself when standing) leaves `box_h` (the box shrunk by a further `hip_margin`: the ankles can
    no longer capture it with a safety margin), `hip` ≥ 0 asks for that multiple of the acceleration
    that would bring it back (h, limited to the DCM error ξ − ξ_ref and only where it reduces it), which the QP can only
    produce by changing the centroidal angular momentum (hip strategy, at the cost of the
    lower-priority orientation tasks). The vertical COM row keeps
    its PD. In flight (no support loaded) the COM target is used unchanged.
    """

    k_xi: float = 5.0
    cop_margin: float = 0.01
    hip: float = 1.0
    hip_margin: float = 0.06


@pytree_dataclass
class Targets:
    """Traced references of every task of the default stack (see the module docstring).

    feet: `PoseTarget` whose leaves have a leading N_S axis; contact, sense_contact, foot_weight (N_S,);
    com: `PointTarget`; pelvis, torso: `OrientationTarget`; posture: `JointTarget`; momentum:
    `MomentumTarget` with its weight `momentum_weight` () (used only by a controller with
    `momentum=True`); delta_b: dict task name → (rows,) additive offset of that task's b_t.
    `foot_weight` weights a foot's task while that support is not in contact (a loaded support's contact
    task always has weight 1); 0 leaves the leg to the posture level (in flight).
    """

    feet: PoseTarget
    com: PointTarget
    pelvis: OrientationTarget
    torso: OrientationTarget
    posture: JointTarget
    momentum: MomentumTarget
    contact: jax.Array
    sense_contact: jax.Array
    foot_weight: jax.Array
    momentum_weight: jax.Array
    delta_b: dict


@pytree_dataclass
class ControllerState:
    """Carried between ticks: the last finite torque (held if a tick's torque is not finite) and the last
    tick's level solutions (`HierarchySolution.levels`: the warm start of `WholeBodyController.warm_start`;
    `init` marks every level cold)."""

    tau: jax.Array
    levels: Solution


@pytree_dataclass
class StepInfo:
    """Per-tick report: qp_failed (), fallback/status/task_error/iterations (K,), active (N_S,),
    dynamics_residual (), F_s (N_S, 6) the QP's planned support wrenches, qdd (nv,) planned."""

    qp_failed: jax.Array
    fallback: jax.Array
    status: jax.Array
    task_error: jax.Array
    iterations: jax.Array
    active: jax.Array
    dynamics_residual: jax.Array
    F_s: jax.Array
    qdd: jax.Array


CONTROLLER_REG = Regularization(tau=1e-5, qdd=1e-5, lam=1e-5)
"""The controller's per-level regularization in float64 and float32 alike (see `WholeBodyController.create`)."""
CONTROLLER_REG_FINAL = Regularization(tau=1e-4, qdd=1e-4, lam=1e-4)


def default_solver(dtype) -> InteriorPoint:
    """The controller's level solver for `dtype`.

    float64: `InteriorPoint(tol=1e-6, max_iter=50)`, what every closed-loop behaviour was validated with.
    float32: the solver's float32 tolerances (1e-4 absolute + 1e-5 relative) and at most 20 iterations.
    Why (CPU, float32, 16 pushed lanes × 150 ticks, benchmarks/RESULTS.md "Float32 controller"): with
    tol 1e-6, below the round-off of these levels, and 50 iterations, 24 % of the COM-level solves ran to
    the cap; under `vmap` every lane waits for the slowest, so the cascade ran 86 iterations per tick
    (slowest lane per level) where the mean lane needed 44. The float32 tolerances alone: 76 vs 41 (the
    stalled lanes sit at the float32 floor, residuals ~1e-4, and still do at 300 iterations). At the cap
    the iterate is still used when its primal residual is within the pin band (`solve_hierarchy`'s
    fallback rule); the 20-iteration cap kept the same survival (15 of 16 lanes), torque-limit violation
    0.018 vs 0.022 N·m, QP-failure rate 4.0 vs 3.1 %, at 42 iterations per tick.
    """
    if np.dtype(dtype) == np.float64:
        return InteriorPoint(tol=1e-6, max_iter=50)
    return InteriorPoint(max_iter=20)


@dataclasses.dataclass(frozen=True, eq=False)
class WholeBodyController:
    """Static structure of the controller: robot, task specs, the priority stack, gains.

    Hashes by identity, so it can be closed over or passed as a static argument.
    """

    robot: Robot
    feet: tuple[FrameTask, ...]
    com: ComTask
    pelvis: FrameOrientationTask
    torso: FrameOrientationTask
    posture: PostureTask
    stack: Stack
    gains: Gains
    q_stand: np.ndarray  # (nq,) standing pose (posture reference)
    feet_stand_z: np.ndarray  # (N_S,) foot-origin heights when standing (contact sensing)
    # (N_S, 3) foot task point − foot origin when standing, world axes (0 for soles); None → from `feet`
    # and `q_stand` by C MuJoCo kinematics, as `create` does
    feet_point: np.ndarray | None = None
    contact_height: float = 0.02
    contact_force: float = 20.0
    balance: Balance | None = None
    omega: float = 1.0  # √(g / z_c) of the standing pose (Balance)
    momentum: AngularMomentumTask | None = None
    # start each tick's level solves from the last tick's (`solve_hierarchy(warm_start=...)`)
    warm_start: bool = True

    def __post_init__(self) -> None:
        if self.feet_point is None:
            from wbqp_jax.control.references import standing_geometry

            pts = _foot_points(self.robot, self.feet, self.q_stand) - standing_geometry(self.robot, self.q_stand).feet
            object.__setattr__(self, "feet_point", pts)
        shape = np.shape(self.feet_point)
        if shape != (self.robot.N_S, 3):
            raise ValueError(f"feet_point must be (N_S, 3) = ({self.robot.N_S}, 3), one offset per support; got {shape}")

    @staticmethod
    def create(robot: Robot, *, gains: Gains | None = None, solver=None, torso_body: str = "torso",
               pelvis_body: str | None = None, q_stand: np.ndarray | None = None, pin_tol: float | None = None,
               levels: tuple[tuple[str, ...], ...] | None = None,
               balance: Balance | None = None, momentum: bool = False,
               warm_start: bool = True) -> "WholeBodyController":
        """The default stack (module docstring) on `robot`. `levels` may regroup the task names;
        `balance` switches on capture-point feedback of the horizontal COM rows (`Balance`);
        `momentum` adds the centroidal angular-momentum task `angular_momentum` (to the COM level
        unless `levels` places it). `solver=None` takes `default_solver` for the precision of
        `robot.m` (float64 or float32). `warm_start` starts each tick's level solves from the last
        tick's solutions (module docstring, "Warm starts")."""
        if robot.N_S > len(FOOT_NAMES):
            raise ValueError(f"at most {len(FOOT_NAMES)} supports are supported, robot has {robot.N_S}")
        feet = _foot_tasks(robot)
        # the root body by id: MJCFs may leave it unnamed
        pelvis = FrameOrientationTask(frame=dyn.frame(robot, pelvis_body or int(robot.root_body_id)), name="pelvis")
        torso = FrameOrientationTask(frame=dyn.frame(robot, torso_body), name="torso")
        com = ComTask(name="com")
        posture = PostureTask.create(robot, name="posture")
        names = tuple(f.name for f in feet)
        if levels is None:
            levels = (names, ("com", "angular_momentum") if momentum else ("com",), ("pelvis", "torso"), ("posture",))
        placed = any("angular_momentum" in lv for lv in levels)
        if placed != momentum:
            raise ValueError(f"levels must name 'angular_momentum' exactly when momentum=True; got momentum={momentum}, "
                             f"levels={levels}")
        solver = solver or default_solver(robot.m.body_mass.dtype)  # the MJX model's precision
        # float64's regularization in both precisions, set explicitly: it weighs τ and λ in physical units, and
        # Stack's former float32 default (1e-3 / 1e-2) made the float32 controller fall to every 15 N·s push
        # of the sweep (0 / 8 lanes vs 8 / 8 with these; RESULTS.md "Float32 controller under pushes").
        # Stack's default is the same value now; the controller does not depend on it.
        stack = Stack(levels=levels, solver=solver, pin_tol=pin_tol, reg=CONTROLLER_REG, reg_final=CONTROLLER_REG_FINAL)
        q_stand = robot.keyframe_qpos() if q_stand is None else np.asarray(q_stand, float)
        from wbqp_jax.control.references import standing_geometry

        geo = standing_geometry(robot, q_stand)
        z_c = float(geo.com[2] - geo.ground)
        if not z_c > 0:
            raise ValueError(f"standing COM must be above the soles, got height {z_c}")
        if balance is not None and not (balance.k_xi >= 0 and balance.cop_margin >= 0 and balance.hip_margin >= 0
                                       and balance.hip >= 0):
            raise ValueError(f"Balance needs k_xi, cop_margin, hip_margin and hip >= 0, got {balance}")
        return WholeBodyController(robot=robot, feet=feet, com=com, pelvis=pelvis, torso=torso, posture=posture,
                                   stack=stack, gains=gains or Gains(), q_stand=q_stand,
                                   feet_stand_z=geo.feet[:, 2].copy(),
                                   balance=balance,
                                   omega=float(np.sqrt(GRAVITY / z_c)),
                                   momentum=AngularMomentumTask(name="angular_momentum") if momentum else None,
                                   warm_start=warm_start)

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(self.stack.names)

    def task_dims(self) -> dict[str, int]:
        out = {f.name: f.dim for f in self.feet}
        out.update({"com": self.com.dim, "pelvis": self.pelvis.dim, "torso": self.torso.dim,
                    "posture": self.posture.dim})
        if self.momentum is not None:
            out[self.momentum.name] = self.momentum.dim
        return out

    def init(self, d: mjx.Data) -> ControllerState:
        # the shapes of the tick's problem, traced abstractly (nothing is computed)
        terms, tasks, weights, _ = jax.eval_shape(lambda d: tick_problem(self, d, self.hold_targets(d)), d)
        return ControllerState(tau=jnp.zeros(self.robot.nu, d.qpos.dtype),
                               levels=cold_start(self.stack, terms, tasks, weights))

    def hold_targets(self, d: mjx.Data) -> Targets:
        """Stand still where the robot is: COM and feet held at their current values, pelvis and torso
        upright (yaw kept), posture at the standing pose, every support in contact."""
        if _eager.concrete(d):
            return _eager.run(_hold_program, self, d)
        return self._hold_targets(d)

    def _hold_targets(self, d: mjx.Data) -> Targets:
        robot, g, m = self.robot, self.gains, self.robot.m
        dt = d.qpos.dtype
        d = dyn.forward_terms(m, d)
        com = self.com.hold_target(robot, m, d, g.com_kp, g.com_kd)
        feet = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[f.hold_target(robot, m, d, g.foot_kp, g.foot_kd)
                                                                  for f in self.feet])
        return self._assemble(d, com_pos=com.pos, com_vel=jnp.zeros(3, dt), com_acc=jnp.zeros(3, dt), feet=feet,
                              contact=jnp.ones(robot.N_S, dt), sense=jnp.zeros(robot.N_S, dt))

    def _upright(self, R: jax.Array) -> jax.Array:
        """The yaw-only rotation closest to `R` (keeps heading, removes roll and pitch)."""
        yaw = jnp.arctan2(R[1, 0], R[0, 0])
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        z, o = jnp.zeros_like(c), jnp.ones_like(c)
        return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])

    def _assemble(self, d, *, com_pos, com_vel, com_acc, feet: PoseTarget, contact, sense, foot_weight=None,
                  momentum_weight=None) -> Targets:
        robot, g = self.robot, self.gains
        dt = d.qpos.dtype
        v3 = lambda x: jnp.full(3, x, dt)  # noqa: E731
        z3 = jnp.zeros(3, dt)
        R_pelvis = d.xmat[self.pelvis.frame.body_id]
        up = self._upright(R_pelvis)
        orient = OrientationTarget(R=up, omega=z3, alpha=z3, kp=v3(g.orient_kp), kd=v3(g.orient_kd))
        nu = robot.nu
        posture = JointTarget(q=jnp.asarray(self.q_stand[list(robot.actuated_qpos)], dt), qd=jnp.zeros(nu, dt),
                              qdd=jnp.zeros(nu, dt), kp=jnp.full(nu, g.posture_kp, dt),
                              kd=jnp.full(nu, g.posture_kd, dt))
        dims = self.task_dims()
        foot_weight = jnp.ones(robot.N_S, dt) if foot_weight is None else jnp.asarray(foot_weight, dt)
        momentum_weight = jnp.zeros((), dt) if momentum_weight is None else jnp.asarray(momentum_weight, dt)
        return Targets(feet=feet, com=PointTarget(pos=com_pos, vel=com_vel, acc=com_acc, kp=v3(g.com_kp),
                                                  kd=v3(g.com_kd)),
                       pelvis=orient, torso=orient, posture=posture,
                       momentum=MomentumTarget(h=z3, rate=z3, kd=v3(g.momentum_kd)), contact=jnp.asarray(contact, dt),
                       sense_contact=jnp.asarray(sense, dt), foot_weight=foot_weight, momentum_weight=momentum_weight,
                       delta_b={n: jnp.zeros(k, dt) for n, k in dims.items()})


def _foot_tasks(robot: Robot) -> tuple[FrameTask, ...]:
    """One frame task per support. A sole (a lattice of several points) is held by its full 6-D frame
    acceleration; a point foot (N_P = 1) by the linear acceleration of its contact point alone
    (rows 3-5): one point's friction cone cannot hold a moment, so a 6-D task asks for a foot rotation
    the legs may not have (a 3-dof leg pinned at 6 rows per foot over-determines the contact level, and
    its least-squares pins are nearly dependent: benchmarks/RESULTS.md, "Other robots")."""
    if robot.N_P == 1:
        return tuple(FrameTask(frame=dyn.frame(robot, s, pos=p[0]),
                               name=FOOT_NAMES[i], rows=(3, 4, 5))
                     for i, (s, p) in enumerate(zip(robot.supports, robot.lattice)))
    return tuple(FrameTask(frame=dyn.frame(robot, s), name=FOOT_NAMES[i])
                 for i, s in enumerate(robot.supports))


def _foot_points(robot: Robot, feet: tuple[FrameTask, ...], qpos: np.ndarray) -> np.ndarray:
    """(N_S, 3) world positions of the foot tasks' points at `qpos`, by C MuJoCo kinematics."""
    md = mujoco.MjData(robot.mj_model)
    md.qpos[:] = qpos
    mujoco.mj_kinematics(robot.mj_model, md)
    return np.array([md.xpos[f.frame.body_id] + md.xmat[f.frame.body_id].reshape(3, 3) @ np.asarray(f.frame.pos)
                     for f in feet])


def targets_from_reference(ctrl: WholeBodyController, ref, d: mjx.Data) -> Targets:
    """Targets of one tick from a `references.Reference` tick `ref` (feet keep their standing,
    upright orientation; the pelvis and torso are held upright with their current heading; foot and
    angular-momentum weights from the reference)."""
    g = ctrl.gains
    dt = d.qpos.dtype
    n_s = ctrl.robot.N_S
    eye = jnp.broadcast_to(jnp.eye(3, dtype=dt), (n_s, 3, 3))
    zeros3 = jnp.zeros((n_s, 3), dt)
    # references give foot origins; a point foot's task is at its contact point
    feet = PoseTarget(R=eye, pos=ref.feet + jnp.asarray(ctrl.feet_point, dt),
                      vel=jnp.concatenate([zeros3, ref.feet_vel], axis=1),
                      acc=jnp.concatenate([zeros3, ref.feet_acc], axis=1), kp=jnp.full((n_s, 6), g.foot_kp, dt),
                      kd=jnp.full((n_s, 6), g.foot_kd, dt))
    return ctrl._assemble(d, com_pos=ref.com, com_vel=ref.com_vel, com_acc=ref.com_acc, feet=feet,
                          contact=ref.contact, sense=ref.sense_contact, foot_weight=ref.foot_weight,
                          momentum_weight=ref.momentum_weight)


def _sensed_contact(ctrl: WholeBodyController, d: mjx.Data, targets: Targets) -> jax.Array:
    """The schedule's contacts, plus (where `sense_contact`) supports that touch the ground: the sole
    within `contact_height` of its standing height, or a net normal force above `contact_force` N in
    the simulator's last step (a foot force sensor)."""
    ids = np.asarray(ctrl.robot.support_body_ids)
    z = d.xpos[ids, 2]
    F = support_forces(ctrl.robot, d)
    touching = ((z - jnp.asarray(ctrl.feet_stand_z, z.dtype)) < ctrl.contact_height) | (F[:, 2] > ctrl.contact_force)
    sensed = jnp.where(targets.sense_contact > 0.5, touching.astype(z.dtype), 0.0)
    return jnp.maximum(targets.contact, sensed)


def support_box(ctrl: WholeBodyController, d: mjx.Data, active: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(lo, hi) (2,) world xy bounding box of the sole lattice points of the loaded supports."""
    robot = ctrl.robot
    lo, hi = [], []
    for i, b in enumerate(robot.support_body_ids):
        P = jnp.asarray(robot.lattice[i], d.xpos.dtype)  # (N_P, 3) body frame
        pts = d.xpos[b][None, :2] + (P @ d.xmat[b].T)[:, :2]
        on = active[i] > 0.5
        lo.append(jnp.where(on, pts.min(0), jnp.inf))
        hi.append(jnp.where(on, pts.max(0), -jnp.inf))
    return jnp.min(jnp.stack(lo), 0), jnp.max(jnp.stack(hi), 0)


def balance_com_target(ctrl: WholeBodyController, d: mjx.Data, active: jax.Array, target: PointTarget,
                       ) -> PointTarget:
    """The COM target with its horizontal rows replaced by the capture-point law of `Balance`.

    `d` must be forward-evaluated (`dyn.forward_terms`). Without any loaded support `target` is
    returned unchanged (its values, same structure).
    """
    bal, w = ctrl.balance, ctrl.omega
    c = dyn.centroidal(ctrl.robot, ctrl.robot.m, d)
    com, vel = c.com[:2], (c.J_com @ d.qvel)[:2]
    xi = com + vel / w
    xi_ref = target.pos[:2] + target.vel[:2] / w
    dxi_ref = target.vel[:2] + target.acc[:2] / w
    p_d = xi - dxi_ref / w + (bal.k_xi / w) * (xi - xi_ref)
    lo, hi = support_box(ctrl, d, active)
    lo, hi = lo + bal.cop_margin, hi - bal.cop_margin
    mid = 0.5 * (lo + hi)
    # a box thinner than twice the margin collapses to its centre line
    lo, hi = jnp.minimum(lo, mid), jnp.maximum(hi, mid)
    p_c = jnp.clip(p_d, lo, hi)
    # hip strategy: only the part of the CoP that would merely hold the DCM error (p_0, k_xi = 0) beyond
    # the box shrunk by a further hip_margin, i.e. what the ankles cannot capture (not the
    # fast-convergence part of p_d), is asked of angular momentum, and never more than the DCM error
    # itself in the direction that reduces it (standing: p_0 = ξ; walking: p_0 is the planned ZMP
    # plus the error, so a small error never asks for a large hip motion)
    lo_h, hi_h = jnp.minimum(lo + bal.hip_margin, mid), jnp.maximum(hi - bal.hip_margin, mid)
    p_0 = xi - dxi_ref / w
    e_xi = xi - xi_ref
    excess = jnp.clip(p_0, lo_h, hi_h) - p_0
    hip_xy = jnp.where(excess * e_xi < 0, jnp.sign(excess) * jnp.minimum(jnp.abs(excess), jnp.abs(e_xi)), 0.0)
    acc_xy = w**2 * (com - p_c) + bal.hip * w**2 * hip_xy
    on = jnp.any(active > 0.5)
    acc = target.acc.at[:2].set(jnp.where(on, acc_xy, target.acc[:2]))
    mask = jnp.asarray([0.0, 0.0, 1.0], target.kp.dtype)
    keep = jnp.where(on, mask, 1.0)
    return target.replace(acc=acc, kp=target.kp * keep, kd=target.kd * keep)


def controller_step(ctrl: WholeBodyController, state: ControllerState, d: mjx.Data, targets: Targets,
                    ) -> tuple[ControllerState, jax.Array, StepInfo]:
    """One control tick: `(state, d, targets) -> (state, tau, info)` (see the module docstring).

    `d` may come straight from `mjx.step` (its kinematics are recomputed here). Pure, jittable,
    vmappable over any leading batch of `state, d, targets`. A concrete call (outside `jit`) runs one
    compiled program per controller and shapes, cached (op by op, one tick took 6.5 s on a CPU).
    """
    if _eager.concrete((state, d, targets)):
        return _eager.run(_controller_program, ctrl, state, d, targets)
    return _controller_step(ctrl, state, d, targets)


def _controller_step(ctrl: WholeBodyController, state: ControllerState, d: mjx.Data, targets: Targets):
    terms, tasks, weights, active = tick_problem(ctrl, d, targets)
    warm = state.levels if ctrl.warm_start else None
    sol: HierarchySolution = solve_hierarchy(ctrl.stack, terms, tasks, weights, warm_start=warm)
    finite = jnp.all(jnp.isfinite(sol.tau))
    tau = jnp.where(finite, sol.tau, state.tau)
    failed = jnp.any(sol.fallback) | ~finite
    info = StepInfo(qp_failed=failed, fallback=sol.fallback, status=sol.status, task_error=sol.task_error,
                    iterations=sol.iterations, active=active, dynamics_residual=sol.dynamics_residual,
                    F_s=sol.F_s, qdd=sol.qdd)
    return ControllerState(tau=tau, levels=sol.levels), tau, info


_controller_program = jax.jit(_controller_step, static_argnums=0)
_hold_program = jax.jit(WholeBodyController._hold_targets, static_argnums=0)


def tick_problem(ctrl: WholeBodyController, d: mjx.Data, targets: Targets):
    """The hierarchy's inputs of one tick: `(terms, tasks, weights, active)` for `solve_hierarchy`."""
    robot, m = ctrl.robot, ctrl.robot.m
    d = dyn.forward_terms(m, d)
    active = _sensed_contact(ctrl, d, targets)
    terms = dyn.whole_body_terms(robot, m, d, active)
    tasks: dict[str, TaskTerms] = {}
    weights: dict[str, jax.Array] = {}
    for i, foot in enumerate(ctrl.feet):
        tgt = jax.tree_util.tree_map(lambda x: x[i], targets.feet)
        # a foot in contact is held at zero acceleration (zero gains and feed-forward), or damped to rest
        # at the rate Gains.contact_kd
        on = active[i]
        tgt = tgt.replace(acc=tgt.acc * (1 - on), vel=tgt.vel * (1 - on), kp=tgt.kp * (1 - on),
                          kd=tgt.kd * (1 - on) + on * ctrl.gains.contact_kd)
        tasks[foot.name] = foot.evaluate(robot, m, d, tgt)
        weights[foot.name] = jnp.where(on > 0.5, 1.0, targets.foot_weight[i])
    com_target = targets.com if ctrl.balance is None else balance_com_target(ctrl, d, active, targets.com)
    tasks["com"] = ctrl.com.evaluate(robot, m, d, com_target)
    tasks["pelvis"] = ctrl.pelvis.evaluate(robot, m, d, targets.pelvis)
    tasks["torso"] = ctrl.torso.evaluate(robot, m, d, targets.torso)
    tasks["posture"] = ctrl.posture.evaluate(robot, m, d, targets.posture)
    if ctrl.momentum is not None:
        tasks[ctrl.momentum.name] = ctrl.momentum.evaluate(robot, m, d, targets.momentum)
        weights[ctrl.momentum.name] = targets.momentum_weight
    tasks = {n: TaskTerms(J=t.J, b=t.b + targets.delta_b[n]) for n, t in tasks.items()}
    return terms, tasks, weights, active


def reference_policy(ctrl: WholeBodyController):
    """A `simulate` policy that tracks a `Reference` (the scan's `x`) with the QP controller."""

    def policy(state, d, ref):
        return controller_step(ctrl, state, d, targets_from_reference(ctrl, ref, d))

    return policy
