"""Shared helpers for the robot, dynamics, contact and task tests: cached robots, random states,
C-MuJoCo oracles, and jitted MJX functions compiled once per robot."""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

import gymnasium
from wbqp_jax import dynamics as dyn
from wbqp_jax.robots import load_humanoid, load_robot

GYM_HUMANOID_XML = Path(gymnasium.__file__).resolve().parent / "envs" / "mujoco" / "assets" / "humanoid.xml"

# Gymnasium's humanoid has sphere feet (radius 0.075 at z = +0.1 in the foot body frame, so their
# lowest point is at z = +0.025): a 10 cm × 6 cm rectangle of points under each foot.
GYM_FOOT_LATTICE = np.array([[sx * 0.05, sy * 0.03, 0.025] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)])


@functools.lru_cache(maxsize=None)
def humanoid():
    return load_humanoid()


@functools.lru_cache(maxsize=None)
def gym_humanoid():
    return load_robot(
        GYM_HUMANOID_XML,
        supports=("left_foot", "right_foot"),
        lattice=GYM_FOOT_LATTICE,
        option_overrides={"solver": mujoco.mjtSolver.mjSOL_NEWTON},
    )


ROBOTS = {"humanoid30": humanoid, "gym_humanoid": gym_humanoid}


def random_state(robot, rng: np.random.Generator, vel_scale: float = 1.0):
    """A random (qpos, qvel): joints uniform inside their limits, random base pose and velocity."""
    mm = robot.mj_model
    qpos = robot.keyframe_qpos().copy() if mm.nkey else mm.qpos0.copy()
    for j in range(mm.njnt):
        adr = mm.jnt_qposadr[j]
        t = mm.jnt_type[j]
        if t == mujoco.mjtJoint.mjJNT_FREE:
            qpos[adr : adr + 3] = rng.normal(size=3) * 0.3 + np.array([0.0, 0.0, 1.0])
            quat = rng.normal(size=4)
            qpos[adr + 3 : adr + 7] = quat / np.linalg.norm(quat)
        elif t in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            lo, hi = mm.jnt_range[j] if mm.jnt_limited[j] else (-1.0, 1.0)
            qpos[adr] = rng.uniform(lo, hi)
    qvel = rng.normal(size=mm.nv) * vel_scale
    return qpos, qvel


def mj_data(robot, qpos, qvel) -> mujoco.MjData:
    """C MuJoCo data at (qpos, qvel): forward pass plus subtree velocities (momentum)."""
    mm = robot.mj_model
    md = mujoco.MjData(mm)
    md.qpos[:] = qpos
    md.qvel[:] = qvel
    mujoco.mj_forward(mm, md)
    mujoco.mj_subtreeVel(mm, md)
    return md


def integrate(robot, qpos, qvel, eps) -> np.ndarray:
    """qpos ⊕ eps·qvel on the configuration manifold (free joint: quaternion exponential)."""
    q = np.array(qpos, dtype=np.float64)
    mujoco.mj_integratePos(robot.mj_model, q, np.asarray(qvel, dtype=np.float64), eps)
    return q


def central_fd(f, eps=1e-5):
    """(f(ε) − f(−ε)) / 2ε for a function of the scalar ε returning an array."""
    return (np.asarray(f(eps)) - np.asarray(f(-eps))) / (2.0 * eps)


@functools.lru_cache(maxsize=None)
def forward_fn(robot):
    """Jitted (qpos, qvel) → forwarded mjx.Data, compiled once per robot."""

    @jax.jit
    def f(m, qpos, qvel):
        d = mjx.make_data(m).replace(qpos=qpos, qvel=qvel)
        return dyn.forward_terms(m, d)

    return lambda qpos, qvel: f(robot.m, jnp.asarray(qpos), jnp.asarray(qvel))


def point_jacobian(robot, md, body_id, point):
    """C MuJoCo (3, nv) linear and angular Jacobians of a world point fixed on a body."""
    mm = robot.mj_model
    jp = np.zeros((3, mm.nv))
    jr = np.zeros((3, mm.nv))
    mujoco.mj_jac(mm, md, jp, jr, np.asarray(point, dtype=np.float64), int(body_id))
    return jp, jr


def floating_base_gravity_comp(robot, md) -> np.ndarray:
    """Joint torques that hold the current pose statically with vertical point forces at the lattice.

    Solves bias_base = Σ Jz_baseᵀ f_z (minimum norm over the lattice points), then
    tau = bias_act − Σ Jz_actᵀ f_z: the quasi-static inverse dynamics of the standing robot.
    """
    rows = []
    for s in robot.supports:
        R = md.xmat[s.body_id].reshape(3, 3)
        for r in s.points:
            p = md.xpos[s.body_id] + R @ r
            jp, _ = point_jacobian(robot, md, s.body_id, p)
            rows.append(jp[2])
    Jz = np.array(rows)
    bias = md.qfrc_bias - md.qfrc_passive
    fz = np.linalg.lstsq(Jz[:, :6].T, bias[:6], rcond=None)[0]
    act = np.asarray(robot.actuated_dofs)
    return bias[act] - Jz[:, act].T @ fz


def stand_gains(robot):
    """PD gains (Kp, Kd) per actuated joint for the standing test of humanoid30.

    Kp by joint group (N m/rad); Kd = Kp/20 but capped at 0.5·M_ii/dt so the explicit damping stays
    stable for the light distal links (the wrists have M_ii ≈ 0.01 kg m²).
    """
    groups = {"hip": 350.0, "knee": 400.0, "ankle_pitch": 300.0, "ankle_roll": 150.0, "waist": 300.0,
              "neck": 10.0, "shoulder": 60.0, "elbow": 40.0, "wrist": 10.0}
    kp = []
    for j in robot.actuated_joints:
        for key, val in groups.items():
            if key in j:
                kp.append(val)
                break
        else:
            raise KeyError(j)
    kp = np.array(kp)
    md = mujoco.MjData(robot.mj_model)
    md.qpos[:] = robot.keyframe_qpos("stand")
    mujoco.mj_forward(robot.mj_model, md)
    M = np.zeros((robot.nv, robot.nv))
    mujoco.mj_fullM(robot.mj_model, md, M)
    Mii = np.diag(M)[np.asarray(robot.actuated_dofs)]
    kd = np.minimum(kp / 20.0, 0.5 * Mii / robot.dt)
    return kp, kd
