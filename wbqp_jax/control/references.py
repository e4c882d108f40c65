"""Reference generators: scripted task schedules sampled at the control rate.

Every generator returns a `Reference` whose leaves have a leading axis of control ticks (tick k is
time `k * dt`). They are host-side numpy computations (run once per behaviour) turned into arrays
that `simulate` scans over, so a new schedule never retraces the controller.

Quantities (world frame, z up):
  com, com_vel, com_acc    (3,)      whole-body centre-of-mass position / velocity / feed-forward acc.
  feet, feet_vel, feet_acc (N_S, 3)  support-body origins (the feet), same triple.
  contact                  (N_S,)    1.0 where the schedule wants the support loaded, 0.0 where not.
  sense_contact            (N_S,)    1.0 where the controller should decide contact from the measured
                                     foot height instead (landing after a flight phase).
  foot_weight              (N_S,)    weight of a foot's task while it is not in contact (1: track `feet`;
                                     0: no foot task, the leg follows the posture level, as in flight).
  momentum_weight          ()        weight of the centroidal angular-momentum task (k_G → 0) in the
                                     COM level of a controller that has one (`momentum=True`), else unused.

The walking planner is a LIPM / divergent-component-of-motion (DCM) planner: with ω = √(g / z_c),
the DCM ξ = c + ċ/ω obeys ξ̇ = ω (ξ − p) for the ZMP p. Given a piecewise-linear ZMP plan over the
footsteps, ξ is integrated backwards from its end value (ξ_end = p_end) and the COM forwards from
the initial COM through ċ = ω (ξ − c); the feed-forward is c̈ = ω² (c − p).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.robots import Robot

GRAVITY = 9.81


@pytree_dataclass
class Reference:
    """A task reference per control tick (see module docstring for shapes and meaning)."""

    com: jax.Array
    com_vel: jax.Array
    com_acc: jax.Array
    feet: jax.Array
    feet_vel: jax.Array
    feet_acc: jax.Array
    contact: jax.Array
    sense_contact: jax.Array
    foot_weight: jax.Array
    momentum_weight: jax.Array

    @property
    def n_ticks(self) -> int:
        return int(self.com.shape[0])

    def at(self, k: int) -> "Reference":
        """The reference of tick `k` (host-side helper)."""
        return jax.tree_util.tree_map(lambda a: a[k], self)


@dataclasses.dataclass(frozen=True)
class StandingGeometry:
    """The standing pose's COM and feet positions (host numpy), the origin of every schedule."""

    com: np.ndarray  # (3,)
    feet: np.ndarray  # (N_S, 3)
    qpos: np.ndarray  # (nq,)
    ground: float  # height of the lowest lattice point (the floor under the soles)


def standing_geometry(robot: Robot, qpos: np.ndarray | None = None) -> StandingGeometry:
    """COM and support origins at `qpos` (default: the first keyframe), by C MuJoCo kinematics."""
    mm = robot.mj_model
    qpos = robot.keyframe_qpos() if qpos is None else np.asarray(qpos, float)
    d = mujoco.MjData(mm)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(mm, d)
    mujoco.mj_comPos(mm, d)
    com = np.array(d.subtree_com[robot.root_body_id])
    feet = np.array([d.xpos[b] for b in robot.support_body_ids])
    ground = float(min(p[:, 2].min() for p in robot.lattice_world(d)))
    return StandingGeometry(com=com, feet=feet, qpos=np.array(qpos), ground=ground)


def _pack(com, com_vel, com_acc, feet, feet_vel, feet_acc, contact, sense=None, foot_weight=None,
          momentum_weight=None) -> Reference:
    sense = np.zeros_like(contact) if sense is None else sense
    foot_weight = np.ones_like(contact) if foot_weight is None else foot_weight
    momentum_weight = np.zeros(len(contact)) if momentum_weight is None else momentum_weight
    f = lambda a: jnp.asarray(np.asarray(a, dtype=np.float64))  # noqa: E731
    return Reference(com=f(com), com_vel=f(com_vel), com_acc=f(com_acc), feet=f(feet), feet_vel=f(feet_vel),
                     feet_acc=f(feet_acc), contact=f(contact), sense_contact=f(sense), foot_weight=f(foot_weight),
                     momentum_weight=f(momentum_weight))


def _n_ticks(duration: float, dt: float) -> int:
    if not (duration > 0 and dt > 0):
        raise ValueError(f"duration and dt must be positive, got {duration}, {dt}")
    return int(round(duration / dt))


def min_jerk(tau: np.ndarray, xp=np) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1] (clipped) and its first two τ-derivatives; `xp` is `numpy`
    or `jax.numpy` (the capture steps of `envs.stepping` trace it)."""
    t = xp.clip(tau, 0.0, 1.0)
    inside = (tau > 0) & (tau < 1)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    ds = (30 * t**2 - 60 * t**3 + 30 * t**4) * inside
    dds = (60 * t - 180 * t**2 + 120 * t**3) * inside
    return s, ds, dds


def swing_bump(tau: np.ndarray, xp=np) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b(τ) = 64 τ³(1−τ)³ on τ ∈ [0, 1] (clipped) and its first two τ-derivatives: a foot's lift, peak 1
    at τ = ½, zero velocity and acceleration at both ends."""
    t = xp.clip(tau, 0.0, 1.0)
    b = 64 * t**3 * (1 - t) ** 3
    db = 64 * (3 * t**2 * (1 - t) ** 3 - 3 * t**3 * (1 - t) ** 2)
    ddb = 64 * (6 * t * (1 - t) ** 3 - 18 * t**2 * (1 - t) ** 2 + 6 * t**3 * (1 - t))
    return b, db, ddb


def _hold_feet(geo: StandingGeometry, n: int):
    feet = np.broadcast_to(geo.feet, (n, *geo.feet.shape)).copy()
    return feet, np.zeros_like(feet), np.zeros_like(feet)


def standing(geo: StandingGeometry, duration: float, dt: float) -> Reference:
    """Quiet standing: COM and feet held where they are, both supports loaded."""
    n = _n_ticks(duration, dt)
    com = np.broadcast_to(geo.com, (n, 3))
    feet, fv, fa = _hold_feet(geo, n)
    return _pack(com, np.zeros((n, 3)), np.zeros((n, 3)), feet, fv, fa, np.ones((n, len(geo.feet))))


def oscillation(geo: StandingGeometry, duration: float, dt: float, *, amplitude: np.ndarray,
                frequency: float, ramp: float = 0.5) -> Reference:
    """COM oscillation `c(t) = c0 + a · r(t) sin(2π f t)` (sway: `a` lateral; squat: `a` vertical).

    `r(t)` is a min-jerk ramp over `ramp` s so that the reference starts at rest.
    """
    n = _n_ticks(duration, dt)
    a = np.asarray(amplitude, float).reshape(3)
    t = np.arange(n) * dt
    w = 2 * np.pi * frequency
    r, dr, ddr = min_jerk(t / ramp) if ramp > 0 else (np.ones(n), np.zeros(n), np.zeros(n))
    dr, ddr = dr / max(ramp, 1e-12), ddr / max(ramp, 1e-12) ** 2
    s, ds, dds = np.sin(w * t), w * np.cos(w * t), -(w**2) * np.sin(w * t)
    g = r * s
    dg = dr * s + r * ds
    ddg = ddr * s + 2 * dr * ds + r * dds
    com = geo.com + g[:, None] * a
    feet, fv, fa = _hold_feet(geo, n)
    return _pack(com, dg[:, None] * a, ddg[:, None] * a, feet, fv, fa, np.ones((n, len(geo.feet))))


def sway(geo: StandingGeometry, duration: float, dt: float, *, amplitude: float = 0.05,
         frequency: float = 0.5) -> Reference:
    """Lateral COM sway of ±`amplitude` m at `frequency` Hz."""
    return oscillation(geo, duration, dt, amplitude=np.array([0.0, amplitude, 0.0]), frequency=frequency)


def squat(geo: StandingGeometry, duration: float, dt: float, *, depth: float = 0.05,
          frequency: float = 0.5) -> Reference:
    """Vertical COM oscillation of ±`depth` m at `frequency` Hz."""
    return oscillation(geo, duration, dt, amplitude=np.array([0.0, 0.0, depth]), frequency=frequency)


def weight_shift(geo: StandingGeometry, dt: float, *, stance: int = 0, shift: float = 1.0, hold: float = 1.5,
                 lift: float = 0.05, lift_time: float = 0.4, settle: float = 0.3, inset: float = 0.01) -> Reference:
    """Weight shift to single-leg stance on support `stance` and back.

    Phases: COM moves over the stance foot (min-jerk, `shift` s) → the other foot lifts by `lift`
    m (`lift_time` s), is held up (`hold` s), comes down (`lift_time` s) → `settle` → COM moves back
    (`shift` s) → `settle`. The COM target sits `inset` m inside the stance foot centre line.
    """
    ns = len(geo.feet)
    if not 0 <= stance < ns or ns < 2:
        raise ValueError(f"stance must be a support index in [0, {ns}) of a robot with >= 2 supports")
    swing = 1 - stance if ns == 2 else (stance + 1) % ns
    target = geo.com.copy()
    toward = geo.feet[stance, :2] - geo.com[:2]
    target[:2] = geo.feet[stance, :2] - inset * toward / max(np.linalg.norm(toward), 1e-9)
    # foot frame origin sits ahead of the sole centre on this robot; keep the COM's x where it was.
    target[0] = geo.com[0]
    phases = [shift, settle, lift_time, hold, lift_time, settle, shift, settle]
    edges = np.cumsum([0.0] + phases)
    n = _n_ticks(edges[-1], dt)
    t = np.arange(n) * dt
    com = np.zeros((n, 3)); cv = np.zeros((n, 3)); ca = np.zeros((n, 3))
    feet, fv, fa = _hold_feet(geo, n)
    contact = np.ones((n, ns))
    # COM out and back
    for (t0, T, c_from, c_to) in ((edges[0], shift, geo.com, target), (edges[6], shift, target, geo.com)):
        s, ds, dds = min_jerk((t - t0) / T)
        sel = t >= t0
        com[sel] = (c_from + s[:, None] * (c_to - c_from))[sel]
        cv[sel] = (ds[:, None] * (c_to - c_from) / T)[sel]
        ca[sel] = (dds[:, None] * (c_to - c_from) / T**2)[sel]
    # swing foot up and down
    for (t0, sign) in ((edges[2], 1.0), (edges[4], -1.0)):
        s, ds, dds = min_jerk((t - t0) / lift_time)
        sel = t >= t0
        base = 0.0 if sign > 0 else lift
        feet[sel, swing, 2] = (geo.feet[swing, 2] + base + sign * lift * s)[sel]
        fv[sel, swing, 2] = (sign * lift * ds / lift_time)[sel]
        fa[sel, swing, 2] = (sign * lift * dds / lift_time**2)[sel]
    contact[(t >= edges[2]) & (t < edges[5]), swing] = 0.0
    return _pack(com, cv, ca, feet, fv, fa, contact)


@dataclasses.dataclass(frozen=True)
class WalkPlan:
    """The footstep plan behind a walking reference (host numpy, for plots and checks)."""

    speed: float  # m/s, average forward speed during the stepping phase
    step_length: float
    footsteps: np.ndarray  # (n_steps, 3): x, y, support index of each landing
    landing_times: np.ndarray  # (n_steps,) s
    zmp: np.ndarray  # (n_ticks, 2)
    dcm: np.ndarray  # (n_ticks, 2)


def walk(geo: StandingGeometry, dt: float, *, speed: float = 0.5, n_steps: int = 6, t_single: float = 0.4,
         t_double: float = 0.1, t_start: float = 0.8, t_end: float = 1.0, step_height: float = 0.05,
         first_swing: int = 0) -> tuple[Reference, WalkPlan]:
    """LIPM/DCM forward walking at `speed` m/s (see module docstring).

    The step length is `speed · (t_single + t_double)`. The first swing foot (`first_swing`) lands
    one step length ahead, each later swing foot lands one step length ahead of the other foot, and
    the last step closes the stance. The ZMP sits at the stance foot (at the sole centre below the
    COM's initial x-offset from the feet) during single support and moves linearly in double support.
    """
    if len(geo.feet) != 2:
        raise ValueError("walk needs exactly two supports (feet)")
    if n_steps < 2 or speed < 0:
        raise ValueError(f"need n_steps >= 2 and speed >= 0, got {n_steps}, {speed}")
    z_c = geo.com[2] - geo.ground
    omega = np.sqrt(GRAVITY / z_c)
    T = t_single + t_double
    L = speed * T
    offset = geo.com[:2] - geo.feet[:, :2].mean(0)  # COM above this point of the support polygon
    offset[1] = 0.0
    pos = geo.feet[:, :2].copy()  # current xy of each foot
    # events: (t0, duration, kind, data)
    knots_t = [0.0, t_start * 0.5]  # ZMP piecewise-linear knots
    knots_p = [pos.mean(0) + offset, pos.mean(0) + offset]
    swings = []  # (t_lift, foot, from_xyz, to_xyz)
    footsteps = []
    landings = []
    t = t_start * 0.5
    swing = first_swing
    stance = 1 - swing
    # move the ZMP to the first stance foot during the rest of the start phase
    t += t_start * 0.5
    knots_t.append(t); knots_p.append(pos[stance] + offset)
    lead_x = pos[stance, 0]
    for j in range(n_steps):
        last = j == n_steps - 1
        target_x = lead_x + (L if j == 0 else (0.0 if last else L))
        if j > 0 and not last:
            target_x = pos[stance, 0] + L
        if last:
            target_x = pos[stance, 0]
        frm = np.array([*pos[swing], geo.feet[swing, 2]])
        to = np.array([target_x, pos[swing, 1], geo.feet[swing, 2]])
        swings.append((t, swing, frm, to))
        footsteps.append((to[0], to[1], swing))
        t += t_single
        landings.append(t)
        knots_t.append(t); knots_p.append(pos[stance] + offset)
        pos[swing] = to[:2]
        # double support: ZMP to the new stance foot (or to the middle after the last step)
        t += t_double if not last else t_end * 0.5
        knots_t.append(t); knots_p.append(pos[swing] + offset if not last else pos.mean(0) + offset)
        swing, stance = stance, swing
    t_total = t + t_end * 0.5
    knots_t.append(t_total); knots_p.append(pos.mean(0) + offset)
    n = _n_ticks(t_total, dt)
    tt = np.arange(n) * dt
    kt, kp = np.array(knots_t), np.array(knots_p)
    zmp = np.stack([np.interp(tt, kt, kp[:, i]) for i in range(2)], axis=-1)
    # DCM backwards (exact for a ZMP constant over each tick), COM forwards.
    a = np.exp(-omega * dt)
    dcm = np.zeros((n, 2))
    dcm[-1] = zmp[-1]
    for k in range(n - 2, -1, -1):
        dcm[k] = zmp[k] + a * (dcm[k + 1] - zmp[k])
    c = np.zeros((n, 2))
    c[0] = geo.com[:2]
    for k in range(n - 1):
        c[k + 1] = dcm[k] + (c[k] - dcm[k]) * a
    cv = omega * (dcm - c)
    ca = omega**2 * (c - zmp)
    com = np.concatenate([c, np.full((n, 1), geo.com[2])], axis=1)
    com_vel = np.concatenate([cv, np.zeros((n, 1))], axis=1)
    com_acc = np.concatenate([ca, np.zeros((n, 1))], axis=1)
    # feet: swing trajectories, contact schedule
    feet = np.zeros((n, 2, 3)); fv = np.zeros((n, 2, 3)); fa = np.zeros((n, 2, 3))
    contact = np.ones((n, 2))
    cur = np.array([[*geo.feet[i, :2], geo.feet[i, 2]] for i in range(2)])
    feet[:] = cur
    for (t0, foot, frm, to) in swings:
        tau = (tt - t0) / t_single
        s, ds, dds = min_jerk(tau)
        after = tt >= t0
        during = (tau >= 0) & (tau < 1)
        feet[after, foot, :2] = (frm[:2] + s[:, None] * (to[:2] - frm[:2]))[after]
        fv[after, foot, :2] = (ds[:, None] * (to[:2] - frm[:2]) / t_single)[after]
        fa[after, foot, :2] = (dds[:, None] * (to[:2] - frm[:2]) / t_single**2)[after]
        bump, dbump, ddbump = swing_bump(tau)  # vertical: h·b(τ)
        feet[during, foot, 2] = frm[2] + step_height * bump[during]
        fv[during, foot, 2] = step_height * dbump[during] / t_single
        fa[during, foot, 2] = step_height * ddbump[during] / t_single**2
        contact[during, foot] = 0.0
    plan = WalkPlan(speed=float(speed), step_length=float(L), footsteps=np.array(footsteps),
                    landing_times=np.array(landings), zmp=zmp, dcm=dcm)
    return _pack(com, com_vel, com_acc, feet, fv, fa, contact), plan


@dataclasses.dataclass(frozen=True)
class JumpPlan:
    """Timing of a vertical jump (seconds from the start), its take-off speed and planned COM apex."""

    t_crouch: float
    t_push: float
    t_takeoff: float
    t_land_expected: float
    v_takeoff: float
    apex: float  # planned COM rise above the standing COM height, m
    z_takeoff: float  # COM height at take-off (and at the expected touch-down), m


def jump(geo: StandingGeometry, dt: float, *, apex: float = 0.18, crouch: float = 0.1, t_rest: float = 0.3,
         t_crouch: float = 0.5, push_height: float | None = None, t_after: float = 1.5,
         landing_omega: float = 7.0) -> tuple[Reference, JumpPlan]:
    """A vertical jump: support → flight → landing, the COM rising `apex` m above its standing height.

    Crouch the COM by `crouch` m (min-jerk), then accelerate it upwards at a constant `a` over about
    `push_height` m (default `crouch`: the legs leave the ground in their standing pose, bent, not at
    full stretch; the push time is rounded to whole control ticks, `a = v_to / T_push`) so it leaves at
    `z_to` with `v_to = √(2 g (z0 + apex − z_to))`. While the feet are loaded the angular-momentum task is on
    (`momentum_weight` 1): the body leaves the ground without spin, and in flight, where the centroidal
    angular momentum is conserved, it stays upright. In flight the supports are unloaded and their foot
    tasks off (`foot_weight` 0): the legs hold the standing posture under the upright pelvis, feet flat,
    so they land as they left; from half-way through the expected flight the controller senses contact
    (a foot at the ground switches its support on, with its full contact task). From the expected
    touch-down (COM back at `z_to`, moving down at `v_to`) the COM follows a critically damped dip back
    to standing height (critically damped at ω = `landing_omega`: with `z_to = z0`, `z = z0 − v_to τ e^{−ωτ}`,
    a dip of `v_to / (e ω)`), so the landing starts at the speed of the fall instead of asking for a
    step stop.
    """
    push_height = crouch if push_height is None else push_height
    if apex <= 0 or crouch < 0 or push_height <= 0 or landing_omega <= 0:
        raise ValueError("apex, push_height and landing_omega must be positive, crouch non-negative")
    z0 = geo.com[2]
    z_to = z0 - crouch + push_height
    if not apex > z_to - z0:
        raise ValueError(f"apex {apex} m must exceed the take-off height above standing ({z_to - z0:.3f} m)")
    v_to = np.sqrt(2 * GRAVITY * (z0 + apex - z_to))
    # the push lasts a whole number of control ticks and starts on one: the torque is held over a
    # tick, so a push that ended inside a tick would go on to its end and overshoot the apex
    t1 = t_rest
    k2 = int(round((t1 + t_crouch) / dt))
    n_push = max(1, int(round(2 * push_height / v_to / dt)))
    t2, T_push = k2 * dt, n_push * dt
    # with the push time fixed, the take-off speed that still reaches the apex: the push covers
    # v T / 2 and the flight v² / (2 g) of the apex + crouch rise
    h = apex + crouch
    v_to = GRAVITY * (-0.5 * T_push + np.sqrt(0.25 * T_push**2 + 2 * h / GRAVITY))
    a_push = v_to / T_push
    z_to = z0 - crouch + 0.5 * v_to * T_push
    t3 = t2 + T_push
    T_flight = 2 * v_to / GRAVITY
    t_land = t3 + T_flight
    n = _n_ticks(t3 + t_after, dt)
    k = np.arange(n)
    tt = k * dt
    com = np.broadcast_to(geo.com, (n, 3)).copy(); cv = np.zeros((n, 3)); ca = np.zeros((n, 3))
    T_crouch = t2 - t1
    s, ds, dds = min_jerk((tt - t1) / T_crouch)
    sel = k < k2
    com[sel, 2] = (z0 - crouch * s)[sel]
    cv[sel, 2] = (-crouch * ds / T_crouch)[sel]
    ca[sel, 2] = (-crouch * dds / T_crouch**2)[sel]
    k3 = k2 + n_push
    sel = (k >= k2) & (k < k3)
    tp = tt - t2
    com[sel, 2] = (z0 - crouch + 0.5 * a_push * tp**2)[sel]
    cv[sel, 2] = (a_push * tp)[sel]
    ca[sel, 2] = a_push
    # after take-off: ballistic prediction, then the damped landing dip
    tf = tt - t3
    flight = (k >= k3) & (tt < t_land)
    com[flight, 2] = (z_to + v_to * tf - 0.5 * GRAVITY * tf**2)[flight]
    cv[flight, 2] = (v_to - GRAVITY * tf)[flight]
    ca[flight, 2] = -GRAVITY
    land = tt >= t_land
    w, e0, tl = landing_omega, z_to - z0, tt - t_land
    # critically damped error e(τ) = (e0 + (ω e0 + ė0) τ) e^{−ωτ} from e0 = z_to − z0, ė0 = −v_to
    decay = np.exp(-w * tl)
    e = (e0 + (w * e0 - v_to) * tl) * decay
    de = ((w * e0 - v_to) - w * (e0 + (w * e0 - v_to) * tl)) * decay
    dde = -w * (w * e0 - v_to) * decay - w * de
    com[land, 2] = (z0 + e)[land]
    cv[land, 2] = de[land]
    ca[land, 2] = dde[land]
    feet, fv, fa = _hold_feet(geo, n)
    contact = np.ones((n, len(geo.feet)))
    sense = np.zeros_like(contact)
    contact[k >= k3] = 0.0
    sense[tt >= t3 + 0.5 * T_flight] = 1.0
    foot_weight = np.where(k[:, None] >= k3, 0.0, 1.0) * np.ones_like(contact)
    momentum_weight = (k < k3).astype(float)
    plan = JumpPlan(t_crouch=t1, t_push=t2, t_takeoff=t3, t_land_expected=t_land, v_takeoff=float(v_to),
                    apex=float(apex), z_takeoff=float(z_to))
    return _pack(com, cv, ca, feet, fv, fa, contact, sense, foot_weight, momentum_weight), plan
