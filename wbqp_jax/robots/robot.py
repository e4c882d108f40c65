"""Floating-base robots: the static description the controller needs, plus the MJX model.

`Robot` is built once, on the host, from an MJCF. It holds

- static structure as Python ints/tuples and numpy constants: dimensions, body ids of the supports,
  the contact lattice of each support **in the support body's frame**, actuated dof indices, torque
  limits;
- `mj_model` (the C `mujoco.MjModel`, host) and `m` (the `mjx.Model`, device arrays).

Crossing `jit` (MJX convention): pass `robot.m` as a traced argument and the robot itself as static
structure, e.g. ``jax.jit(whole_body_terms, static_argnums=0)(robot, robot.m, d, active)`` or a
closure over `robot`. `Robot` hashes by identity (it is never copied), so it is a valid static
argument; nothing of it is ever traced except through `m`.

Torques: `tau` is the **joint** torque (N m, or N for slide joints) of the actuated dofs, in actuator
order. Each actuator must be motor-like (fixed gain, no bias) on a single joint, so

    joint force = gear * gain * ctrl,        ctrl = tau / (gear * gain)        (`Robot.tau_to_ctrl`)

and `tau_min, tau_max` are the actuator limits (ctrlrange × gear × gain, forcerange × gear and the
joint's actuatorfrcrange, whichever is tighter) in joint units. `S` (nu × nv) is then a pure 0/1
selection: joint forces are `Sᵀ tau`. Position and velocity servos can be turned into such motors at
load time (`load_robot(..., servos="convert")`).
"""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from mujoco import mjx

HUMANOID30_XML = Path(__file__).resolve().parent / "humanoid30.xml"
"""Path of the embedded 30-joint humanoid."""


@dataclasses.dataclass(frozen=True)
class BoxCorners:
    """Lattice choice: the four corners of the sole of a box geom, one box per support.

    The sole is the box face whose outward normal points most downward (world −z) at the reference
    configuration (`reference_key` of `load_robot`, else `qpos0`). `geoms` names the box geom of
    each support; `None` takes the support's own geom when the support was named by a geom, else the
    single box geom of the support body.
    """

    geoms: tuple[str, ...] | None = None

    def __post_init__(self):
        if isinstance(self.geoms, str):  # a lone name would be read as one-letter geom names
            raise ValueError(f"BoxCorners.geoms must be a sequence of geom names, one per support, e.g. "
                             f"BoxCorners(geoms=({self.geoms!r},)), got the string {self.geoms!r}")


@dataclasses.dataclass(frozen=True, eq=False)
class Support:
    """One support body (a foot) and its contact lattice.

    `points` (N_P, 3) are the contact points in the support body's frame; the support origin `o_i`
    is that body's frame origin (MuJoCo `xpos`), where the support Jacobian and wrench are taken.
    `name` is the name it was given by (a body or a geom); `body` is its body's MJCF name, `None` when
    the MJCF leaves that body unnamed (`dynamics.frame(robot, support)` takes the support itself).
    """

    name: str
    body: str | None
    body_id: int
    points: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """A floating-base robot: static structure plus the C and MJX models (see module docstring).

    Dimensions: `nq, nv, nu` as MuJoCo; `N_J = nu` actuated joints; `N_S` supports; `N_P` points each.
    """

    name: str
    mj_model: mujoco.MjModel
    m: mjx.Model
    supports: tuple[Support, ...]
    lattice: np.ndarray  # (N_S, N_P, 3), support body frames
    actuator_names: tuple[str, ...]
    actuated_joints: tuple[str, ...]
    actuated_dofs: tuple[int, ...]  # dof index of each actuator's joint, actuator order
    actuated_qpos: tuple[int, ...]  # qpos index of each actuator's joint
    tau_min: np.ndarray  # (nu,) joint units
    tau_max: np.ndarray  # (nu,)
    ctrl_per_tau: np.ndarray  # (nu,) 1 / (gear * gain)
    S: np.ndarray  # (nu, nv) 0/1 selection
    root_body_id: int
    mu: float = 0.7
    """Friction coefficient of the QP's pyramid (kept below the simulator's, for margin)."""
    n_faces: int = 4
    """N_F, edges of the linearized friction cone."""

    # ---- sizes --------------------------------------------------------------------------------
    @property
    def nq(self) -> int:
        return int(self.mj_model.nq)

    @property
    def nv(self) -> int:
        return int(self.mj_model.nv)

    @property
    def nu(self) -> int:
        return int(self.mj_model.nu)

    @property
    def N_J(self) -> int:
        return int(self.mj_model.nu)

    @property
    def N_S(self) -> int:
        return len(self.supports)

    @property
    def N_P(self) -> int:
        return int(self.lattice.shape[1])

    @property
    def N_F(self) -> int:
        return int(self.n_faces)

    @property
    def support_body_ids(self) -> tuple[int, ...]:
        return tuple(s.body_id for s in self.supports)

    @property
    def support_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.supports)

    @property
    def dt(self) -> float:
        return float(self.mj_model.opt.timestep)

    # ---- names --------------------------------------------------------------------------------
    def body_id(self, name: str) -> int:
        """Body id of `name`; unknown names raise with the list of valid ones."""
        return _name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name, "body")

    def site_id(self, name: str) -> int:
        return _name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, name, "site")

    def joint_id(self, name: str) -> int:
        return _name2id(self.mj_model, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")

    def actuator_index(self, name: str) -> int:
        """Position of actuator (or actuated joint) `name` in `tau`."""
        if name in self.actuator_names:
            return self.actuator_names.index(name)
        if name in self.actuated_joints:
            return self.actuated_joints.index(name)
        raise ValueError(
            f"unknown actuator or actuated joint {name!r}; valid actuators: {list(self.actuator_names)}; "
            f"valid joints: {list(self.actuated_joints)}"
        )

    def keyframe_qpos(self, name: str | None = None) -> np.ndarray:
        """qpos of keyframe `name`; with None the first keyframe, or `standing_qpos()` if the model has
        none. The controller, the simulator's initial state and the envs start from `keyframe_qpos()`.

        An unnamed keyframe equal to `qpos0` counts as none: `<size nkey="N"/>` makes N such placeholders
        (Gymnasium's humanoid.xml has 5, its soles 11 cm above the floor at `qpos0`)."""
        mm = self.mj_model
        if name is None:
            placeholder = mm.nkey > 0 and not mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_KEY, 0) and np.array_equal(
                mm.key_qpos[0], mm.qpos0)
            if mm.nkey == 0 or placeholder:
                return self.standing_qpos()
            return np.array(mm.key_qpos[0], dtype=np.float64)
        return np.array(mm.key_qpos[_name2id(mm, mujoco.mjtObj.mjOBJ_KEY, name, "keyframe")], dtype=np.float64)

    def lattice_world(self, md: mujoco.MjData) -> list[np.ndarray]:
        """Each support's lattice points in world coordinates, (N_P, 3) each, from C MuJoCo data whose
        kinematics (`xpos`, `xmat`) are current."""
        return [(md.xpos[b][:, None] + md.xmat[b].reshape(3, 3) @ p.T).T
                for b, p in zip(self.support_body_ids, self.lattice)]

    def standing_qpos(self, qpos=None) -> np.ndarray:
        """`qpos` (default `qpos0`) with the base moved vertically so the lowest support lattice point
        rests on the floor: the highest plane geom of the world body (z = 0 without one).

        Models without a keyframe often put the robot in the air at `qpos0` (dm_control's humanoid: soles
        21 cm up), and a controller that assumes its supports in contact then fails every QP. The joint
        angles are kept: the soles are level only if they are level at `qpos`."""
        mm = self.mj_model
        q = np.array(mm.qpos0 if qpos is None else qpos, dtype=np.float64)
        if q.shape != (mm.nq,):
            raise ValueError(f"qpos must be {mm.nq} finite numbers (nq), got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"qpos must be {mm.nq} finite numbers (nq), got non-finite entries")
        md = mujoco.MjData(mm)
        md.qpos[:] = q
        mujoco.mj_kinematics(mm, md)
        lowest = float(min(p[:, 2].min() for p in self.lattice_world(md)))
        planes = (mm.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) & (mm.geom_bodyid == 0)
        floor = float(mm.geom_pos[planes, 2].max()) if planes.any() else 0.0
        q[2] += floor - lowest
        return q

    # ---- torques ------------------------------------------------------------------------------
    def tau_to_ctrl(self, tau):
        """MuJoCo `ctrl` that applies joint torques `tau` (N_J,): ctrl = tau / (gear · gain)."""
        return tau * self.ctrl_per_tau

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, N_J={self.N_J}, "
            f"supports={self.support_names}, N_P={self.N_P}, N_F={self.N_F}, mu={self.mu})"
        )


# ------------------------------------------------------------------------------------------------
# loading


def load_humanoid(*, mu: float = 0.7, n_faces: int = 4) -> Robot:
    """The embedded 30-joint humanoid (`humanoid30.xml`): feet as supports, sole corners as lattice.

    N_J = 30, nv = 36, N_S = 2 (`left_foot`, `right_foot`), N_P = 4. Keyframe "stand".
    """
    return load_robot(
        HUMANOID30_XML,
        supports=("left_foot", "right_foot"),
        lattice=BoxCorners(),
        mu=mu,
        n_faces=n_faces,
        reference_key="stand",
        name="humanoid30",
    )


def load_robot(
    xml_or_path: str | os.PathLike | mujoco.MjModel,
    *,
    supports: Sequence[str],
    lattice: BoxCorners | np.ndarray | Sequence,
    mu: float = 0.7,
    n_faces: int = 4,
    reference_key: str | None = None,
    option_overrides: dict | None = None,
    servos: str = "reject",
    name: str | None = None,
) -> Robot:
    """Load a floating-base robot from an MJCF (path, XML string, or an `MjModel`).

    Args:
      supports: names of the support bodies, or of geoms (their body is the support), in order.
      lattice: `BoxCorners(...)`, or explicit contact points in the support body frame: an array
        (N_P, 3) used for every support, or (N_S, N_P, 3).
      mu, n_faces: friction coefficient and number of edges N_F of the QP's friction pyramid.
      reference_key: keyframe whose pose decides which box face is the sole (default: `qpos0`).
      option_overrides: `mj_model.opt` attributes set before building the MJX model, e.g.
        ``{"solver": mujoco.mjtSolver.mjSOL_NEWTON}`` for a model that uses PGS (MJX rejects PGS).
      servos: "reject" (default) refuses position/velocity servos; "convert" turns each one into a
        motor on the same joint and gear whose ctrl is the actuator force, limited by the servo's
        forcerange (its kp/kv are dropped: the controller computes the torques). The robot's
        `mj_model` and `m` are the converted model; a model passed in is never modified.
      name: a label (defaults to the model name).

    Raises ValueError for a model without a leading free joint, non-motor actuators, missing
    torque limits, unknown names (listing the valid ones), or a badly shaped lattice.
    """
    if servos not in ("reject", "convert"):
        raise ValueError(f"servos must be 'reject' or 'convert', got {servos!r}")
    mm = _as_mj_model(xml_or_path)
    if servos == "convert":
        _servos_to_motors(mm)
    for key, value in (option_overrides or {}).items():
        _set_option(mm.opt, key, value)

    if mm.njnt == 0 or mm.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or mm.jnt_dofadr[0] != 0:
        raise ValueError("the model must have a free joint as its first joint (floating base)")
    if np.count_nonzero(mm.jnt_type == mujoco.mjtJoint.mjJNT_FREE) != 1:
        raise ValueError("the model must have exactly one free joint")
    if mm.nu == 0:
        raise ValueError("the model has no actuators: add motor actuators on the joints to be controlled")
    if mm.opt.solver == mujoco.mjtSolver.mjSOL_PGS:
        raise ValueError(
            "MJX does not support the PGS solver: pass option_overrides={'solver': mujoco.mjtSolver.mjSOL_NEWTON}"
        )
    n_faces = int(n_faces)
    if n_faces < 3:
        raise ValueError(f"n_faces must be >= 3, got {n_faces}")
    if not (np.isfinite(mu) and mu > 0):
        raise ValueError(f"mu must be a positive number, got {mu}")

    if reference_key is not None:  # checked for any lattice: a misspelt key is an error, not qpos0
        _name2id(mm, mujoco.mjtObj.mjOBJ_KEY, reference_key, "keyframe")
    act = _actuators(mm)
    body_names, body_ids, support_geoms = _resolve_supports(mm, supports)
    points = _lattice(mm, lattice, body_ids, support_geoms, reference_key)

    sup = tuple(
        Support(name=str(s), body=b, body_id=i, points=p)
        for s, b, i, p in zip(supports, body_names, body_ids, points, strict=True)
    )
    nv = int(mm.nv)
    S = np.zeros((mm.nu, nv))
    S[np.arange(mm.nu), np.asarray(act["dofs"])] = 1.0
    return Robot(
        name=name or _model_name(mm),
        mj_model=mm,
        m=mjx.put_model(mm),
        supports=sup,
        lattice=np.stack(points),
        actuator_names=act["names"],
        actuated_joints=act["joints"],
        actuated_dofs=act["dofs"],
        actuated_qpos=act["qpos"],
        tau_min=act["tau_min"],
        tau_max=act["tau_max"],
        ctrl_per_tau=act["ctrl_per_tau"],
        S=S,
        root_body_id=int(mm.jnt_bodyid[0]),
        mu=float(mu),
        n_faces=n_faces,
    )


def _set_option(opt: mujoco.MjOption, key: str, value) -> None:
    """Set `mj_model.opt.<key>`, with an error naming the option and its current value's type."""
    if not hasattr(opt, key):
        valid = sorted(k for k in dir(opt) if not k.startswith("_") and not callable(getattr(opt, k)))
        raise ValueError(f"unknown MuJoCo option {key!r}; valid options: {valid}")
    current = getattr(opt, key)
    kind = f"an array of shape {np.shape(current)}" if np.ndim(current) else type(current).__name__
    hint = "; enums are integers such as mujoco.mjtSolver.mjSOL_NEWTON" if kind == "int" else ""
    problem = f"option_overrides[{key!r}]={value!r} is invalid: mj_model.opt.{key} takes {kind} (now {current!r}){hint}"
    try:
        finite = np.all(np.isfinite(np.asarray(value, dtype=float)))
    except (TypeError, ValueError):
        finite = True  # not a number: the setter below reports it
    if not finite:  # MuJoCo would take a NaN timestep or gravity and simulate garbage
        raise ValueError(f"{problem}; it must be finite")
    try:
        setattr(opt, key, value)
    except (TypeError, ValueError):  # pybind's message prints the whole MjOption, not the cause
        raise ValueError(problem) from None


def _as_mj_model(xml_or_path) -> mujoco.MjModel:
    if isinstance(xml_or_path, mujoco.MjModel):
        return copy.copy(xml_or_path)  # overrides and conversion must not touch the caller's model
    if isinstance(xml_or_path, os.PathLike) or (
        isinstance(xml_or_path, str) and "<mujoco" not in xml_or_path
    ):
        path = Path(xml_or_path)
        if not path.is_file():
            raise ValueError(f"no MJCF file at {str(path)!r} (pass a path, an XML string, or an MjModel)")
        return mujoco.MjModel.from_xml_path(str(path))
    return mujoco.MjModel.from_xml_string(xml_or_path)


def _model_name(mm: mujoco.MjModel) -> str:
    return mm.names[: mm.names.index(b"\0")].decode() if mm.names else "robot"


def _names(mm: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    out = []
    for i in range(count):
        n = mujoco.mj_id2name(mm, obj, i)
        if n:
            out.append(n)
    return out


_COUNTS = {
    mujoco.mjtObj.mjOBJ_BODY: "nbody",
    mujoco.mjtObj.mjOBJ_SITE: "nsite",
    mujoco.mjtObj.mjOBJ_JOINT: "njnt",
    mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
    mujoco.mjtObj.mjOBJ_KEY: "nkey",
}


def _name2id(mm: mujoco.MjModel, obj: mujoco.mjtObj, name: str, kind: str) -> int:
    if not isinstance(name, str):  # MuJoCo's lookup crashes the process on None
        raise TypeError(f"a {kind} name must be a str, got {name!r}")
    i = mujoco.mj_name2id(mm, obj, name)
    if i < 0:
        valid = _names(mm, obj, getattr(mm, _COUNTS[obj]))
        raise ValueError(f"unknown {kind} {name!r}; valid {kind} names: {valid}")
    return int(i)


def _is_servo(mm: mujoco.MjModel, a: int) -> bool:
    """<position>, <velocity> or a <general> alike: fixed gain, affine bias, no activation dynamics."""
    return (
        mm.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        and mm.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        and mm.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        and mm.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
    )


def _servos_to_motors(mm: mujoco.MjModel) -> None:
    """Make every joint servo of `mm` a motor whose ctrl is the actuator force (in place).

    A servo's force is kp·(ctrl − q) − kv·q̇ clipped to forcerange, and the joint gets gear × that
    force. As a motor (gain 1, no bias) with ctrlrange = forcerange, ctrl is the actuator force
    itself, so the joint torque range is the servo's. Without a forcerange the servo's torque
    limit moves with the state, which fixed QP bounds cannot express: that is refused.
    """
    for a in range(mm.nu):
        if not _is_servo(mm, a):
            continue
        if not mm.actuator_forcelimited[a]:
            aname = mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
            raise ValueError(
                f"servo {aname!r} has no forcerange, so its torque limit depends on the state; "
                "give it forcerange (its peak torque) to convert it to a motor"
            )
        mm.actuator_gainprm[a] = 0.0
        mm.actuator_gainprm[a, 0] = 1.0
        mm.actuator_biasprm[a] = 0.0
        mm.actuator_biastype[a] = mujoco.mjtBias.mjBIAS_NONE
        mm.actuator_ctrlrange[a] = mm.actuator_forcerange[a]
        mm.actuator_ctrllimited[a] = 1


def _actuators(mm: mujoco.MjModel) -> dict:
    names, joints, dofs, qpos = [], [], [], []
    tau_min, tau_max, ctrl_per_tau = [], [], []
    for a in range(mm.nu):
        aname = mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
        if mm.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ValueError(f"actuator {aname!r} does not drive a joint; only joint actuators are supported")
        j = int(mm.actuator_trnid[a, 0])
        if int(mm.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"actuator {aname!r} drives a non-hinge/slide joint; only 1-dof joints are supported")
        if (
            mm.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
            or mm.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE
            or mm.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE
        ):
            hint = (
                "; it is a position/velocity servo: pass servos='convert' to load it as a motor"
                if _is_servo(mm, a) else ""
            )
            raise ValueError(
                f"actuator {aname!r} is not motor-like (fixed gain, no bias, no dynamics); "
                f"torque control needs <motor> actuators{hint}"
            )
        gear = float(mm.actuator_gear[a, 0])
        gain = float(mm.actuator_gainprm[a, 0])
        k = gear * gain  # joint force per unit ctrl
        if k == 0.0:
            raise ValueError(f"actuator {aname!r} has zero gear*gain")
        lo, hi = -np.inf, np.inf
        if mm.actuator_ctrllimited[a]:
            c = np.sort(mm.actuator_ctrlrange[a] * k)
            lo, hi = max(lo, c[0]), min(hi, c[1])
        if mm.actuator_forcelimited[a]:
            # actuator_force = gain * ctrl is clipped to forcerange, joint force = gear * actuator_force
            f = np.sort(mm.actuator_forcerange[a] * gear)
            lo, hi = max(lo, f[0]), min(hi, f[1])
        if mm.jnt_actfrclimited[j]:
            # MuJoCo clips the joint's total actuator force to actuatorfrcrange (joint units)
            lo, hi = max(lo, mm.jnt_actfrcrange[j, 0]), min(hi, mm.jnt_actfrcrange[j, 1])
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(
                f"actuator {aname!r} has no torque limit: set its ctrlrange or forcerange, "
                "or the joint's actuatorfrcrange (a range counts only where it is limited: ctrllimited / "
                "forcelimited \"true\", or \"auto\" with the range given)"
            )
        if not lo < hi:
            raise ValueError(f"actuator {aname!r} has an empty torque range [{lo:g}, {hi:g}]")
        names.append(aname)
        joints.append(mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}")
        dofs.append(int(mm.jnt_dofadr[j]))
        qpos.append(int(mm.jnt_qposadr[j]))
        tau_min.append(lo)
        tau_max.append(hi)
        ctrl_per_tau.append(1.0 / k)
    if len(set(dofs)) != len(dofs):
        raise ValueError("two actuators drive the same joint; one actuator per joint is required")
    return {
        "names": tuple(names),
        "joints": tuple(joints),
        "dofs": tuple(dofs),
        "qpos": tuple(qpos),
        "tau_min": np.array(tau_min),
        "tau_max": np.array(tau_max),
        "ctrl_per_tau": np.array(ctrl_per_tau),
    }


def _resolve_supports(mm: mujoco.MjModel, supports: Sequence[str]):
    if isinstance(supports, str):
        raise ValueError("supports must be a sequence of names, e.g. ('left_foot', 'right_foot')")
    supports = tuple(supports)
    if len(supports) == 0:
        raise ValueError("name at least one support body or geom")
    if len(set(supports)) != len(supports):
        raise ValueError(f"duplicate support names: {supports}")
    body_names, body_ids, geoms = [], [], []
    for s in supports:
        if not isinstance(s, str):  # MuJoCo's lookup crashes the process on None
            raise TypeError(f"support names must be body or geom names (str), got {s!r} in {supports}")
        b = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, s)
        g = -1
        if b < 0:
            g = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_GEOM, s)
            if g < 0:
                raise ValueError(
                    f"unknown support {s!r}: not a body or geom name; valid bodies: "
                    f"{_names(mm, mujoco.mjtObj.mjOBJ_BODY, mm.nbody)}; valid geoms: "
                    f"{_names(mm, mujoco.mjtObj.mjOBJ_GEOM, mm.ngeom)}"
                )
            b = int(mm.geom_bodyid[g])
        if b == 0:
            raise ValueError(f"support {s!r} is the world body; name a body of the robot")
        body_names.append(mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_BODY, b))
        body_ids.append(int(b))
        geoms.append(int(g))
    if len(set(body_ids)) != len(body_ids):
        raise ValueError(f"two supports resolve to the same body: {body_names}")
    return body_names, body_ids, geoms


def _lattice(mm, lattice, body_ids, support_geoms, reference_key) -> list[np.ndarray]:
    n_s = len(body_ids)
    if isinstance(lattice, BoxCorners):
        return _box_corners(mm, lattice, body_ids, support_geoms, reference_key)
    if isinstance(lattice, str):
        raise ValueError("lattice must be BoxCorners(...) or an array of points in the support body frame")
    pts = np.asarray(lattice, dtype=np.float64)
    if pts.ndim == 2:
        pts = np.broadcast_to(pts, (n_s, *pts.shape))
    if pts.ndim != 3 or pts.shape[0] != n_s or pts.shape[2] != 3 or pts.shape[1] < 1:
        raise ValueError(
            f"lattice points must have shape (N_P, 3) or (N_S={n_s}, N_P, 3), got {np.shape(lattice)}"
        )
    if not np.all(np.isfinite(pts)):
        raise ValueError("lattice points must be finite")
    return [np.array(p) for p in pts]


def _box_corners(mm, spec: BoxCorners, body_ids, support_geoms, reference_key) -> list[np.ndarray]:
    n_s = len(body_ids)
    if spec.geoms is not None and len(spec.geoms) != n_s:
        raise ValueError(f"BoxCorners.geoms names {len(spec.geoms)} geoms for {n_s} supports")
    d = mujoco.MjData(mm)
    if reference_key is not None:
        mujoco.mj_resetDataKeyframe(mm, d, _name2id(mm, mujoco.mjtObj.mjOBJ_KEY, reference_key, "keyframe"))
    mujoco.mj_kinematics(mm, d)
    out = []
    for i, b in enumerate(body_ids):
        bname = mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_BODY, b)
        if spec.geoms is not None:
            g = _name2id(mm, mujoco.mjtObj.mjOBJ_GEOM, spec.geoms[i], "geom")
            if mm.geom_bodyid[g] != b:
                raise ValueError(f"geom {spec.geoms[i]!r} is not on support body {bname!r}")
        elif support_geoms[i] >= 0:
            g = support_geoms[i]
        else:
            boxes = [j for j in range(mm.ngeom) if mm.geom_bodyid[j] == b and mm.geom_type[j] == mujoco.mjtGeom.mjGEOM_BOX]
            if len(boxes) != 1:
                raise ValueError(
                    f"support body {bname!r} has {len(boxes)} box geoms; name the sole box with "
                    "BoxCorners(geoms=...) or pass explicit lattice points"
                )
            g = boxes[0]
        if mm.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            raise ValueError(f"geom {mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_GEOM, g)!r} is not a box")
        half = mm.geom_size[g]
        R_g = d.geom_xmat[g].reshape(3, 3)  # geom → world
        # Sole: the face whose outward normal ±R_g[:, k] points most downward.
        k = int(np.argmax(np.abs(R_g[2])))
        sign = -np.sign(R_g[2, k])
        a, c = [ax for ax in range(3) if ax != k]
        corners_g = []
        for sa in (-1.0, 1.0):
            for sc in (-1.0, 1.0):
                p = np.zeros(3)
                p[k] = sign * half[k]
                p[a] = sa * half[a]
                p[c] = sc * half[c]
                corners_g.append(p)
        # geom frame → body frame (geom_pos, geom_quat are relative to the body)
        R_bg = np.zeros(9)
        mujoco.mju_quat2Mat(R_bg, mm.geom_quat[g])
        R_bg = R_bg.reshape(3, 3)
        out.append(np.array([mm.geom_pos[g] + R_bg @ p for p in corners_g]))
    return out
