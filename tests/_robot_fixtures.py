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


GYM_ANT_XML = Path(gymnasium.__file__).resolve().parent / "envs" / "mujoco" / "assets" / "ant.xml"
# Gymnasium's ant: its lower legs are unnamed bodies, so the supports are named by their geoms. Each foot
# is one point at the far end of its leg capsule (body frame); the keyframe bends the ankles 50° down.
ANT_FEET = ("left_ankle_geom", "right_ankle_geom", "third_ankle_geom", "fourth_ankle_geom")
ANT_TIPS = np.array([[[0.4, 0.4, 0.0]], [[-0.4, 0.4, 0.0]], [[-0.4, -0.4, 0.0]], [[0.4, -0.4, 0.0]]])


@functools.lru_cache(maxsize=None)
def ant():
    """Supports on unnamed bodies (`Support.body` is None), gear-150 motors, four point feet."""
    a = np.deg2rad(50.0)  # qpos: free joint, then (hip, ankle) of legs 1-4
    qpos = [0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, a, 0.0, -a, 0.0, -a, 0.0, a]
    key = f'<keyframe><key name="stand" qpos="{" ".join(f"{v:.6f}" for v in qpos)}"/></keyframe>'
    xml = GYM_ANT_XML.read_text().replace("</mujoco>", key + "</mujoco>")
    return load_robot(xml, supports=ANT_FEET, lattice=ANT_TIPS, mu=1.0, reference_key="stand")


def _quadruped_xml() -> str:
    legs, motors = [], []
    for leg, x, y in (("fl", 0.25, 0.12), ("fr", 0.25, -0.12), ("hl", -0.25, 0.12), ("hr", -0.25, -0.12)):
        legs.append(f"""
      <body name="{leg}_hip" pos="{x} {y} 0">
        <joint name="{leg}_abd" axis="1 0 0" range="-0.5 0.5"/>
        <joint name="{leg}_hip" axis="0 1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.03" mass="1"/>
        <body name="{leg}_shin" pos="0 0 -0.2">
          <joint name="{leg}_knee" axis="0 1 0" range="-2.5 0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02" mass="0.3"/>
          <body name="{leg}_foot" pos="0 0 -0.2"><geom name="{leg}_foot" type="sphere" size="0.025" mass="0.05"/></body>
        </body>
      </body>""")
        motors += [f'<motor name="{leg}_{j}" joint="{leg}_{j}" ctrlrange="-40 40"/>' for j in ("abd", "hip", "knee")]
    return f"""
<mujoco model="quadruped">
  <option timestep="0.002" solver="Newton"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="trunk" pos="0 0 0.425">
      <freejoint/>
      <geom type="box" size="0.3 0.15 0.05" mass="10"/>
      <body name="tail" pos="-0.3 0 0">
        <joint name="tail" type="ball" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 -0.2 0 0" size="0.02" mass="0.3"/>
      </body>
      <body name="rail" pos="0 0 0.06">
        <joint name="rail" type="slide" axis="1 0 0" range="-0.1 0.1"/>
        <geom type="box" size="0.05 0.05 0.02" mass="1"/>
      </body>{"".join(legs)}
    </body>
  </worldbody>
  <actuator>{"".join(motors)}<motor name="rail" joint="rail" gear="50" ctrlrange="-1 1"/></actuator>
  <keyframe><key name="home" qpos="0 0 0.425 1 0 0 0  1 0 0 0  0  {" ".join(["0 0 0"] * 4)}"/></keyframe>
</mujoco>"""


@functools.lru_cache(maxsize=None)
def quadruped():
    """Not a humanoid: a passive ball joint (the tail, so nu < nv − 6), a slide joint driven through a gear
    of 50 whose actuator comes last (S is a permuted selection), point feet (N_P = 1) on four supports
    and a 6-edge friction pyramid."""
    return load_robot(_quadruped_xml(), supports=("fl_foot", "fr_foot", "hl_foot", "hr_foot"),
                      lattice=np.zeros((1, 3)), n_faces=6, mu=0.8, reference_key="home")


ROBOTS = {"humanoid30": humanoid, "gym_humanoid": gym_humanoid, "quadruped": quadruped, "ant": ant}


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
        elif t == mujoco.mjtJoint.mjJNT_BALL:
            quat = rng.normal(size=4)
            qpos[adr : adr + 4] = quat / np.linalg.norm(quat)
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
