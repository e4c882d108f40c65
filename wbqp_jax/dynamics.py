"""Whole-body dynamics terms and kinematics from MJX (jittable, vmappable, differentiable).

Conventions (docs/architecture.md):

- `qdd` is MuJoCo's `qacc`; the free joint's `qvel` is [linear velocity (world); angular velocity
  (body-local)], so all Jacobians here map MuJoCo `qvel` (tangent space) to world quantities.
- Equation of motion: `H qdd + bias = Sᵀ tau + Σ_i J_siᵀ F_si`, `bias = qfrc_bias − qfrc_passive`.
- A "frame" is a point fixed on a body with an orientation fixed to it. Its Jacobian `J` (6 × nv)
  is taken **at the frame's origin, axes aligned with the world**, rows **[angular; linear]**:
  `J qd = [ω; v(p)]`. The matching bias `J̇ q̇` (6,) is the frame's [angular; classical linear]
  acceleration at `qdd = 0`, so `[ω̇; p̈] = J qdd + J̇ q̇`.
- Centroidal momentum `h_G = [k_G; l]` (6,): angular momentum about the whole-body COM `G` and
  linear momentum, world-aligned; `h_G = A qd`, `ḣ_G = A qdd + Ȧ q̇`.

Stages: every function takes `(robot, m, d, ...)` where `robot` is static structure (see
`wbqp_jax.robots`), `m` the traced `mjx.Model`, and `d` an `mjx.Data` whose position and velocity
stages are **current**: run `d = forward_terms(m, d)` (or `mjx.forward`) after changing
`qpos`/`qvel` — in particular after `mjx.step`, whose returned kinematics belong to the previous state.

How `J̇ q̇` is computed: MuJoCo's `cdof` (dof motion axes, world-aligned at the root subtree COM
c) and `cdof_dot = cvel_parent ×ₘ cdof` give the spatial acceleration of every body at `qdd = 0`,
`Σ_j cdof_dot_j q̇_j` (free/ball rotational dofs use the body's own `cvel`, as their axes turn with
the body). A point's classical acceleration is then `a = a_s(p) + ω × v(p)`.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from wbqp_jax import _eager, contact
from wbqp_jax._pytree import pytree_dataclass, static_field
from wbqp_jax.robots.robot import Robot, Support, _names


@pytree_dataclass
class WholeBodyTerms:
    """Everything the level QP needs from the robot's state (shapes for nominal N_S, N_P, N_F).

    H (nv, nv) mass matrix (armature included); bias (nv,) = qfrc_bias − qfrc_passive;
    S (nu, nv) 0/1 actuator selection (joint forces Sᵀ tau, tau in joint units);
    J_s (N_S, 6, nv) support Jacobians at o_i, world-aligned, [angular; linear];
    X (N_S, N_P, 6, 3) point force → support wrench [(p_ij − o_i) × f; f];
    V (3, N_F) friction pyramid edges (world); p (N_S, N_P, 3) contact points (world);
    o (N_S, 3) support origins (world); active (N_S,) 1.0 in contact, 0.0 not;
    tau_min, tau_max (nu,).
    actuated_dofs (static, not traced): the dof of each actuator's joint, actuator order — the structure of
    S, kept static so that `Layout.from_terms` reads it under `jit` too, where S is a tracer. `None` for
    hand-built terms (then `Layout.from_terms` reads S when it is concrete).
    """

    H: jax.Array
    bias: jax.Array
    S: jax.Array
    J_s: jax.Array
    X: jax.Array
    V: jax.Array
    p: jax.Array
    o: jax.Array
    active: jax.Array
    tau_min: jax.Array
    tau_max: jax.Array
    actuated_dofs: tuple[int, ...] | None = static_field(default=None)


@dataclasses.dataclass(frozen=True)
class Frame:
    """A static frame: body `body_id`, origin `pos` (body frame), orientation `rot` (3×3 row-major,
    body frame). World pose: `p = xpos_b + R_b pos`, `R = R_b rot`."""

    name: str
    body_id: int
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rot: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@pytree_dataclass
class FrameKinematics:
    """pos (3,), R (3, 3) world pose; J (6, nv) [angular; linear] at pos; vel (6,) = J q̇;
    dJ_qd (6,) = J̇ q̇ (see module docstring)."""

    pos: jax.Array
    R: jax.Array
    J: jax.Array
    vel: jax.Array
    dJ_qd: jax.Array


@pytree_dataclass
class Centroidal:
    """com (3,) whole-body COM G; J_com (3, nv); dJ_com_qd (3,); mass ();
    h (6,) = [k_G; l] centroidal momentum; A (6, nv) centroidal momentum matrix; dA_qd (6,) = Ȧ q̇."""

    com: jax.Array
    J_com: jax.Array
    dJ_com_qd: jax.Array
    mass: jax.Array
    h: jax.Array
    A: jax.Array
    dA_qd: jax.Array


# ------------------------------------------------------------------------------------------------
# stages


def forward_terms(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Run only the MJX stages the terms need: kinematics → com_pos → crb (H) → com_vel (cvel,
    cdof_dot) → rne (qfrc_bias) → passive (qfrc_passive). No collision, constraints or integration.
    A concrete call (outside `jit`) runs one compiled program, cached (op by op it took 4 s)."""
    if _eager.concrete((m, d)):
        return _eager.run(_forward_program, m, d)
    return _forward_terms(m, d)


def _forward_terms(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.crb(m, d)
    d = mjx.com_vel(m, d)
    d = mjx.rne(m, d)
    d = mjx.passive(m, d)
    return d


_forward_program = jax.jit(_forward_terms)


def whole_body_terms(robot: Robot, m: mjx.Model, d: mjx.Data, active, *, mu=None) -> WholeBodyTerms:
    """Assemble `WholeBodyTerms` for `H qdd + bias = Sᵀ tau + Σ_i J_siᵀ F_si`.

    `active` (N_S,): 1.0 for a support in contact, 0.0 otherwise (traced). `mu` overrides
    `robot.mu` (may be traced). `d` must be current (`forward_terms`).
    """
    active = jnp.asarray(active)
    if active.shape != (robot.N_S,):
        raise ValueError(f"active must have shape (N_S,) = ({robot.N_S},), got {active.shape}")
    dtype = d.qpos.dtype
    H = mjx.full_m(m, d)
    bias = d.qfrc_bias - d.qfrc_passive
    ids = np.asarray(robot.support_body_ids)
    o = d.xpos[ids]  # (N_S, 3)
    R = d.xmat[ids]  # (N_S, 3, 3)
    p = o[:, None, :] + jnp.einsum("iab,ijb->ija", R, jnp.asarray(robot.lattice, dtype))
    Jw, Jv, *_ = _point_motion(robot, d, ids, o)
    J_s = jnp.concatenate([Jw, Jv], axis=1)
    V = contact.friction_pyramid(robot.mu if mu is None else mu, robot.n_faces, dtype=dtype)
    return WholeBodyTerms(
        H=H,
        bias=bias,
        S=jnp.asarray(robot.S, dtype),
        J_s=J_s,
        X=contact.wrench_maps(p, o),
        V=V,
        p=p,
        o=o,
        active=active.astype(dtype),
        tau_min=jnp.asarray(robot.tau_min, dtype),
        tau_max=jnp.asarray(robot.tau_max, dtype),
        actuated_dofs=tuple(int(i) for i in robot.actuated_dofs),
    )


# ------------------------------------------------------------------------------------------------
# frames


def frame(robot: Robot, name: str | int | Support, pos=None) -> Frame:
    """The frame of a body, a site or a support.

    `name`: a body name, else a site name, else the name of one of `robot.supports` (which may be a
    geom's: the frame is then its body's); a body id (int); or a `Support` itself. Ids and supports
    reach bodies the MJCF leaves unnamed. `pos` (3,) shifts the origin, in the body (or site) frame.
    Unknown names raise with the valid ones.
    """
    mm = robot.mj_model
    off = np.zeros(3) if pos is None else np.asarray(pos, dtype=np.float64)
    if isinstance(name, Support):
        return Frame(name=name.body or name.name, body_id=int(name.body_id), pos=_tup(off))
    if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
        if not 0 < name < mm.nbody:
            raise ValueError(f"body id {name} is out of range: the robot's bodies are 1..{mm.nbody - 1} (0 is the world)")
        return Frame(name=mm.body(int(name)).name or f"body{int(name)}", body_id=int(name), pos=_tup(off))
    if not isinstance(name, str):
        # MuJoCo's name lookup crashes the process on None (an unnamed body's `Support.body`)
        raise TypeError(f"frame expects a body or site name (str), a body id (int) or one of robot.supports, "
                        f"got {name!r}; for a support on an unnamed body pass the support itself: "
                        "dyn.frame(robot, robot.supports[i])")
    b = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, name) if name else -1
    if b >= 0:
        return Frame(name=name, body_id=int(b), pos=_tup(off))
    s = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_SITE, name) if name else -1
    if s >= 0:
        R_bs = np.zeros(9)
        mujoco.mju_quat2Mat(R_bs, mm.site_quat[s])
        R_bs = R_bs.reshape(3, 3)
        return Frame(name=name, body_id=int(mm.site_bodyid[s]), pos=_tup(mm.site_pos[s] + R_bs @ off), rot=_tup(R_bs))
    for sup in robot.supports:
        if sup.name == name:
            return frame(robot, sup, pos)
    raise ValueError(f"unknown frame {name!r}: not a body, site or support; valid bodies: "
                     f"{_names(mm, mujoco.mjtObj.mjOBJ_BODY, mm.nbody)}; "
                     f"valid sites: {_names(mm, mujoco.mjtObj.mjOBJ_SITE, mm.nsite)}; "
                     f"supports: {[sp.name for sp in robot.supports]}; a body without a name is reached by its id")


def frame_kinematics(robot: Robot, m: mjx.Model, d: mjx.Data, f: Frame) -> FrameKinematics:
    """World pose, Jacobian (6, nv) [angular; linear] at the frame origin, velocity and J̇ q̇ of `f`."""
    dtype = d.qpos.dtype
    Rb = d.xmat[f.body_id]
    pos = d.xpos[f.body_id] + Rb @ jnp.asarray(f.pos, dtype)
    R = Rb @ jnp.asarray(f.rot, dtype).reshape(3, 3)
    ids = np.array([f.body_id])
    Jw, Jv, w, v, alpha, a = _point_motion(robot, d, ids, pos[None])
    J = jnp.concatenate([Jw[0], Jv[0]], axis=0)
    return FrameKinematics(
        pos=pos,
        R=R,
        J=J,
        vel=jnp.concatenate([w[0], v[0]]),
        dJ_qd=jnp.concatenate([alpha[0], a[0]]),
    )


# ------------------------------------------------------------------------------------------------
# COM and centroidal momentum


def centroidal(robot: Robot, m: mjx.Model, d: mjx.Data) -> Centroidal:
    """Whole-body COM, its Jacobian and bias, and the centroidal momentum matrix with its bias.

    With x_b, m_b, I_b (world-aligned inertia about x_b) of every robot body, G = Σ m_b x_b / M::

        l   = Σ m_b v_b                        A_lin = Σ m_b Jv_b         Ȧq̇_lin = Σ m_b a_b
        k_G = Σ I_b ω_b + m_b (x_b − G) × v_b  A_ang = Σ I_b Jω_b + m_b [x_b − G]× Jv_b
        Ȧq̇_ang = Σ I_b α_b + ω_b × I_b ω_b + m_b (x_b − G) × a_b

    where (α_b, a_b) are the bodies' accelerations at qdd = 0. J_com = A_lin / M.
    """
    st = _structure(robot)
    ids = st.robot_bodies
    mass_b = m.body_mass[ids]
    M = jnp.sum(mass_b)
    x = d.xipos[ids]
    G = jnp.sum(mass_b[:, None] * x, axis=0) / M
    Jw, Jv, w, v, alpha, a = _point_motion(robot, d, ids, x)
    Rb = d.ximat[ids]
    I_b = jnp.einsum("kab,kb,kcb->kac", Rb, m.body_inertia[ids], Rb)  # R diag(I) Rᵀ
    r = x - G
    A_lin = jnp.einsum("k,kan->an", mass_b, Jv)
    A_ang = jnp.einsum("kab,kbn->an", I_b, Jw) + jnp.einsum("k,kab,kbn->an", mass_b, contact.skew(r), Jv)
    Iw = jnp.einsum("kab,kb->ka", I_b, w)
    dA_ang = jnp.sum(
        jnp.einsum("kab,kb->ka", I_b, alpha) + jnp.cross(w, Iw) + mass_b[:, None] * jnp.cross(r, a), axis=0
    )
    dA_lin = jnp.sum(mass_b[:, None] * a, axis=0)
    h_ang = jnp.sum(Iw + mass_b[:, None] * jnp.cross(r, v), axis=0)
    h_lin = jnp.sum(mass_b[:, None] * v, axis=0)
    return Centroidal(
        com=G,
        J_com=A_lin / M,
        dJ_com_qd=dA_lin / M,
        mass=M,
        h=jnp.concatenate([h_ang, h_lin]),
        A=jnp.concatenate([A_ang, A_lin], axis=0),
        dA_qd=jnp.concatenate([dA_ang, dA_lin]),
    )


# ------------------------------------------------------------------------------------------------
# internals


@dataclasses.dataclass(frozen=True)
class _Structure:
    anc: np.ndarray  # (nbody, nv) bool: dof j moves body b (j's body is b or an ancestor)
    quat_dof: np.ndarray  # (nv,) bool: rotational dof of a free or ball joint
    dof_body: np.ndarray  # (nv,) int
    body_root: np.ndarray  # (nbody,) int
    robot_bodies: np.ndarray  # bodies of the floating robot's tree


@functools.lru_cache(maxsize=64)
def _structure(robot: Robot) -> _Structure:
    mm = robot.mj_model
    parent = np.asarray(mm.body_parentid)
    dof_body = np.asarray(mm.dof_bodyid)
    anc_body = np.zeros((mm.nbody, mm.nbody), dtype=bool)  # anc_body[b, a]: a is b or an ancestor
    for b in range(mm.nbody):
        a = b
        while True:
            anc_body[b, a] = True
            if a == 0:
                break
            a = parent[a]
    anc = anc_body[:, dof_body]
    jtype = np.asarray(mm.jnt_type)[mm.dof_jntid]
    dofadr = np.asarray(mm.jnt_dofadr)[mm.dof_jntid]
    quat_dof = (jtype == mujoco.mjtJoint.mjJNT_BALL) | (
        (jtype == mujoco.mjtJoint.mjJNT_FREE) & (np.arange(mm.nv) >= dofadr + 3)
    )
    root = robot.root_body_id
    robot_bodies = np.nonzero(np.asarray(mm.body_rootid) == root)[0]
    return _Structure(
        anc=anc,
        quat_dof=np.asarray(quat_dof),
        dof_body=dof_body,
        body_root=np.asarray(mm.body_rootid),
        robot_bodies=robot_bodies,
    )


def _motion_cross(v: jax.Array, u: jax.Array) -> jax.Array:
    """Spatial motion cross product v ×ₘ u for [ang; lin] 6-vectors (batched)."""
    w, vl = v[..., :3], v[..., 3:]
    uw, ul = u[..., :3], u[..., 3:]
    return jnp.concatenate([jnp.cross(w, uw), jnp.cross(w, ul) + jnp.cross(vl, uw)], axis=-1)


def _point_motion(robot: Robot, d: mjx.Data, body_ids: np.ndarray, points: jax.Array):
    """For points fixed on bodies `body_ids` (k,) at world positions `points` (k, 3), return

    Jw, Jv (k, 3, nv): angular / linear Jacobians; w, v (k, 3): angular / point velocity;
    alpha, a (k, 3): angular / classical point acceleration at qdd = 0 (J̇ q̇).
    """
    st = _structure(robot)
    body_ids = np.asarray(body_ids)
    mask = jnp.asarray(st.anc[body_ids], dtype=points.dtype)  # (k, nv)
    c = d.subtree_com[st.body_root[body_ids]]  # (k, 3) reference point of cdof / cvel
    r = points - c
    cdof = d.cdof  # (nv, 6)
    ang, lin = cdof[:, :3], cdof[:, 3:]
    Jw = mask[:, :, None] * ang[None]
    Jv = mask[:, :, None] * (lin[None] + jnp.cross(ang[None], r[:, None, :]))
    cdof_dot = jnp.where(
        jnp.asarray(st.quat_dof)[:, None], _motion_cross(d.cvel[st.dof_body], cdof), d.cdof_dot
    )
    acc = (mask * d.qvel[None]) @ cdof_dot  # (k, 6) spatial acceleration at c, qdd = 0
    vel = d.cvel[body_ids]  # (k, 6) spatial velocity at c
    w = vel[:, :3]
    v = vel[:, 3:] + jnp.cross(w, r)
    alpha = acc[:, :3]
    a = acc[:, 3:] + jnp.cross(alpha, r) + jnp.cross(w, v)
    return jnp.swapaxes(Jw, 1, 2), jnp.swapaxes(Jv, 1, 2), w, v, alpha, a


def _tup(x) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x).ravel())
