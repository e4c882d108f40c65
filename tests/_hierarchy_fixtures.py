"""Shared helpers for the formulation and hierarchy tests (test-only).

* `synthetic_terms`: physically shaped whole-body terms (random SPD H, bias, S = [0 I], support Jacobians,
  X from a random box-sole lattice, a friction pyramid V) with the `WholeBodyTerms` fields.
* `mujoco_terms`: the same terms computed directly with C MuJoCo for the embedded humanoid (an oracle that
  does not depend on `wbqp_jax.dynamics`).
* `reference_solve`: an independent dense QP solve (Clarabel or PIQP) of a `wbqp_jax.QP`.
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from wbqp_jax._pytree import pytree_dataclass


@pytree_dataclass
class Terms:
    """The fields of `WholeBodyTerms` (docs/architecture.md), for tests that must not depend on dynamics.py."""

    H: jnp.ndarray
    bias: jnp.ndarray
    S: jnp.ndarray
    J_s: jnp.ndarray
    X: jnp.ndarray
    V: jnp.ndarray
    active: jnp.ndarray
    tau_min: jnp.ndarray
    tau_max: jnp.ndarray


def skew(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def point_wrench_map(p: np.ndarray, o: np.ndarray) -> np.ndarray:
    """X (6×3): world point force f at p → world-aligned wrench [(p − o) × f; f] about o."""
    return np.concatenate([skew(p - o), np.eye(3)], axis=0)


def pyramid(mu: float, n_f: int) -> np.ndarray:
    """V (3 × n_f): unit edges normalize(n + μ (cos θ t1 + sin θ t2)), n = z, θ_k = 2πk/n_f + π/n_f."""
    th = 2 * np.pi * np.arange(n_f) / n_f + np.pi / n_f
    E = np.stack([mu * np.cos(th), mu * np.sin(th), np.ones(n_f)])
    return E / np.linalg.norm(E, axis=0)


def synthetic_terms(
    seed: int, n_j: int = 8, n_s: int = 2, n_p: int = 4, n_f: int = 4, active=None, mu: float = 0.7
) -> Terms:
    """Random but physically shaped terms: contact points at the corners of 0.2 × 0.1 soles 0.05 below
    each support origin, supports 0.2 m apart, gravity-dominated bias, torque limits 20–80."""
    rng = np.random.default_rng(seed)
    nv = n_j + 6
    Q = rng.standard_normal((nv, nv))
    H = Q @ Q.T / nv + np.eye(nv) * 0.5
    H[:3, :3] += 30.0 * np.eye(3)  # a heavy floating base
    bias = rng.standard_normal(nv) * 3.0
    bias[2] += 30.0 * 9.81  # gravity on the base's vertical dof
    S = np.concatenate([np.zeros((n_j, 6)), np.eye(n_j)], axis=1)
    J_s = np.zeros((n_s, 6, nv))
    X = np.zeros((n_s, n_p, 6, 3))
    corners = np.array([[0.1, 0.05], [0.1, -0.05], [-0.1, 0.05], [-0.1, -0.05]])
    for i in range(n_s):
        o = np.array([0.0, 0.2 * i - 0.1, 0.05])
        J_s[i, :, :6] = np.eye(6)[[3, 4, 5, 0, 1, 2]]  # base motion moves the support ...
        J_s[i, :, 6:] = rng.standard_normal((6, n_j)) * 0.3  # ... and so do the joints
        for j in range(n_p):
            c = corners[j % 4] * (1.0 + 0.1 * (j // 4))
            p = o + np.array([c[0], c[1], -0.05]) + rng.standard_normal(3) * 0.005
            X[i, j] = point_wrench_map(p, o)
    tau_max = rng.uniform(20.0, 80.0, n_j)
    act = np.ones(n_s) if active is None else np.asarray(active, float)
    return Terms(
        H=jnp.asarray(H),
        bias=jnp.asarray(bias),
        S=jnp.asarray(S),
        J_s=jnp.asarray(J_s),
        X=jnp.asarray(X),
        V=jnp.asarray(pyramid(mu, n_f)),
        active=jnp.asarray(act),
        tau_min=jnp.asarray(-tau_max),
        tau_max=jnp.asarray(tau_max),
    )


# ----------------------------------------------------------------------------------------------------------
# C MuJoCo terms of the embedded humanoid
# ----------------------------------------------------------------------------------------------------------

HUMANOID_XML = os.path.join(os.path.dirname(__file__), "..", "wbqp_jax", "robots", "humanoid30.xml")
FEET = ("left_foot", "right_foot")


def mujoco_model():
    import mujoco

    return mujoco.MjModel.from_xml_path(HUMANOID_XML)


def mujoco_terms(m, d, active=(1.0, 1.0), mu: float = 0.7, n_f: int = 4) -> Terms:
    """Terms from C MuJoCo at `d` (after `mj_forward`): H = mj_fullM, bias = qfrc_bias − qfrc_passive,
    S from the joint-motor gears, J_si = [jacr; jacp] at each foot body's origin, lattice = sole corners
    of each foot's box geom."""
    import mujoco

    nv, nu = m.nv, m.nu
    H = np.zeros((nv, nv))
    mujoco.mj_fullM(m, d, H)
    S = np.zeros((nu, nv))
    for a in range(nu):
        S[a, m.jnt_dofadr[m.actuator_trnid[a, 0]]] = m.actuator_gear[a, 0]
    J_s = np.zeros((len(FEET), 6, nv))
    X = np.zeros((len(FEET), 4, 6, 3))
    for i, name in enumerate(FEET):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        jacp, jacr = np.zeros((3, nv)), np.zeros((3, nv))
        mujoco.mj_jacBody(m, d, jacp, jacr, b)
        J_s[i] = np.concatenate([jacr, jacp])
        g = [k for k in range(m.ngeom) if m.geom_bodyid[k] == b and m.geom_type[k] == mujoco.mjtGeom.mjGEOM_BOX][0]
        size, gpos = m.geom_size[g], d.geom_xpos[g]
        R = d.geom_xmat[g].reshape(3, 3)
        o = d.xpos[b]
        for j, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            p = gpos + R @ np.array([sx * size[0], sy * size[1], -size[2]])
            X[i, j] = point_wrench_map(p, o)
    lo, hi = m.actuator_forcerange[:, 0], m.actuator_forcerange[:, 1]
    return Terms(
        H=jnp.asarray(H),
        bias=jnp.asarray(d.qfrc_bias - d.qfrc_passive),
        S=jnp.asarray(S),
        J_s=jnp.asarray(J_s),
        X=jnp.asarray(X),
        V=jnp.asarray(pyramid(mu, n_f)),
        active=jnp.asarray(np.asarray(active, float)),
        tau_min=jnp.asarray(lo),
        tau_max=jnp.asarray(hi),
    )


def mujoco_state(m, seed: int, noise: float = 0.05):
    """The standing keyframe with small random joint offsets and velocities, after `mj_forward`."""
    import mujoco

    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[7:] += noise * rng.standard_normal(m.nq - 7)
    d.qvel[:] = noise * 5 * rng.standard_normal(m.nv)
    mujoco.mj_forward(m, d)
    return d


# ----------------------------------------------------------------------------------------------------------
# Independent reference solvers
# ----------------------------------------------------------------------------------------------------------


def _np(a):
    return None if a is None else np.asarray(a, dtype=float)


def reference_solve(qp, solver: str = "clarabel", tol: float = 1e-10) -> np.ndarray:
    """Solve a `wbqp_jax.QP` with Clarabel or PIQP (dense, float64); raise if it does not solve."""
    P, q = _np(qp.P), _np(qp.q)
    n = q.shape[0]
    A, b = _np(qp.A), _np(qp.b)
    C, l, u = _np(qp.C), _np(qp.l), _np(qp.u)
    lb, ub = _np(qp.lb), _np(qp.ub)
    if A is None:
        A, b = np.zeros((0, n)), np.zeros(0)
    if C is None:
        C, l, u = np.zeros((0, n)), np.zeros(0), np.zeros(0)
    if lb is None:
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    if solver == "piqp":
        import piqp

        s = piqp.DenseSolver()
        s.settings.eps_abs = tol
        s.settings.eps_rel = 0.0
        s.settings.max_iter = 500
        s.setup(np.asfortranarray(P), q, np.asfortranarray(A), b, np.asfortranarray(C), l, u, lb, ub)
        status = s.solve()
        if status != piqp.PIQP_SOLVED:
            raise RuntimeError(f"PIQP: {status}")
        return np.array(s.result.x)
    if solver != "clarabel":
        raise ValueError(f"unknown reference solver {solver!r}")
    import clarabel

    # Clarabel: A x + s = b, s in cones. Equalities first (zero cone), then every finite one-sided bound.
    rows, rhs = [A], [b]
    I = np.eye(n)
    for M, lo, hi in ((C, l, u), (I, lb, ub)):
        fu, fl = np.isfinite(hi), np.isfinite(lo)
        rows += [M[fu], -M[fl]]
        rhs += [hi[fu], -lo[fl]]
    G = np.concatenate(rows)
    h = np.concatenate(rhs)
    cones = [clarabel.ZeroConeT(A.shape[0]), clarabel.NonnegativeConeT(G.shape[0] - A.shape[0])]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.max_iter = 200
    s = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(G), h, cones, settings)
    sol = s.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"Clarabel: {sol.status}")
    return np.array(sol.x)


# ----------------------------------------------------------------------------------------------------------
# The 4-level humanoid cascade on the library's own MJX terms and tasks
# ----------------------------------------------------------------------------------------------------------


def humanoid_cascade_setup(dtype=np.float64):
    """`(robot, tasks, levels)`: the embedded humanoid and the 4-level stack of the benchmark
    (`wbqp_jax.tasks.biped_cascade`: contacts > COM + angular momentum > pelvis + right swing foot > posture)."""
    from wbqp_jax.robots import load_humanoid
    from wbqp_jax.tasks import biped_cascade

    robot = load_humanoid()
    tasks, levels = biped_cascade(robot, feet=FEET)
    return robot, tasks, levels


def humanoid_cascade_state(robot):
    """`(qpos0, qvel0, offsets)`: the state and target offsets the hierarchy tests and their certificate
    scripts share: the keyframe pose, a small seeded velocity, and feed-forward offsets that push every
    level off its hold target (the posture offsets from the same generator, after qvel0)."""
    m = robot.mj_model
    rng = np.random.default_rng(0)
    qpos0 = jnp.asarray(m.key_qpos[0])
    qvel0 = jnp.asarray(0.05 * rng.standard_normal(m.nv))
    offsets = dict(
        com=jnp.asarray([0.3, -0.2, 0.5]),
        angular_momentum=jnp.asarray([0.5, -0.3, 0.2]),
        pelvis=jnp.asarray([0.5, 0.2, -0.3]),
        swing=jnp.asarray([0.0, 0.0, 0.0, 0.1, 0.0, 1.0]),
        posture=jnp.asarray(rng.standard_normal(m.nu)),
    )
    return qpos0, qvel0, offsets


def humanoid_cascade_inputs(robot, tasks, qpos, qvel, active, offsets):
    """`(terms, task_terms, weights)` at the state (qpos, qvel) for a contact state `active` (2,), with the
    tasks' targets = hold-current-pose targets plus `offsets` (a dict name → extra feed-forward acc)."""
    from wbqp_jax.tasks import biped_cascade_inputs

    return biped_cascade_inputs(robot, tasks, qpos, qvel, active, offsets)
