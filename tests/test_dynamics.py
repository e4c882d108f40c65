"""MJX dynamics terms against C MuJoCo and finite differences, on random states of two robots."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _robot_fixtures as fx
from wbqp_jax import dynamics as dyn
from wbqp_jax.robots import load_robot

TOL = 1e-8  # C MuJoCo comparisons, float64
N_STATES = 3


@functools.lru_cache(maxsize=None)
def _jitted(robot):
    frames = tuple(dyn.frame(robot, b) for b in range(1, robot.mj_model.nbody))  # ids: the ant has unnamed bodies

    @jax.jit
    def f(m, d, active):
        terms = dyn.whole_body_terms(robot, m, d, active)
        cent = dyn.centroidal(robot, m, d)
        fks = [dyn.frame_kinematics(robot, m, d, fr) for fr in frames]
        return terms, cent, fks

    return frames, f


@functools.lru_cache(maxsize=None)
def _cases(name):
    robot = fx.ROBOTS[name]()
    frames, f = _jitted(robot)
    rng = np.random.default_rng(1)
    out = []
    for _ in range(N_STATES):
        qpos, qvel = fx.random_state(robot, rng)
        d = fx.forward_fn(robot)(qpos, qvel)
        terms, cent, fks = f(robot.m, d, jnp.ones(robot.N_S))
        out.append((qpos, qvel, fx.mj_data(robot, qpos, qvel), d, terms, cent, fks))
    return robot, frames, out


@pytest.fixture(scope="module", params=list(fx.ROBOTS))
def cases(request):
    return _cases(request.param)


def test_mass_matrix_and_bias(cases):
    robot, _, states = cases
    for _, _, md, _, terms, _, _ in states:
        H = np.zeros((robot.nv, robot.nv))
        mujoco.mj_fullM(robot.mj_model, md, H)
        np.testing.assert_allclose(terms.H, H, atol=TOL, rtol=0)
        np.testing.assert_allclose(terms.bias, md.qfrc_bias - md.qfrc_passive, atol=TOL, rtol=0)
        assert np.abs(md.qfrc_passive).max() > 0  # the damping term is really exercised
        np.testing.assert_array_equal(terms.S, robot.S)
        np.testing.assert_array_equal(terms.tau_max, robot.tau_max)


def test_equation_of_motion_matches_mj_inverse(cases):
    """H qdd + bias = Sᵀ tau_inv for MuJoCo's inverse dynamics without contact (qfrc_inverse)."""
    robot, _, states = cases
    mm = robot.mj_model
    rng = np.random.default_rng(2)
    for qpos, qvel, _, _, terms, _, _ in states:
        md = mujoco.MjData(mm)
        md.qpos[:], md.qvel[:] = qpos, qvel
        md.qacc[:] = rng.normal(size=robot.nv)
        flags = int(mm.opt.disableflags)
        mm.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        try:
            mujoco.mj_inverse(mm, md)
        finally:
            mm.opt.disableflags = flags
        np.testing.assert_allclose(terms.H @ md.qacc + terms.bias, md.qfrc_inverse, atol=TOL, rtol=0)


def test_support_jacobians_and_contact_points(cases):
    robot, _, states = cases
    for _, qvel, md, _, terms, _, _ in states:
        for i, s in enumerate(robot.supports):
            o = md.xpos[s.body_id]
            jp, jr = fx.point_jacobian(robot, md, s.body_id, o)
            np.testing.assert_allclose(terms.J_s[i], np.concatenate([jr, jp]), atol=TOL, rtol=0)
            np.testing.assert_allclose(terms.o[i], o, atol=TOL, rtol=0)
            p = o + s.points @ md.xmat[s.body_id].reshape(3, 3).T
            np.testing.assert_allclose(terms.p[i], p, atol=TOL, rtol=0)
            # Σ_i J_siᵀ X_ij f = J_point(p_ij)ᵀ f: the wrench map is consistent with point Jacobians
            for j in range(robot.N_P):
                jpj, _ = fx.point_jacobian(robot, md, s.body_id, p[j])
                np.testing.assert_allclose(terms.J_s[i].T @ terms.X[i, j], jpj.T, atol=TOL, rtol=0)


def test_frame_jacobians_every_body(cases):
    robot, frames, states = cases
    for _, qvel, md, _, _, _, fks in states:
        for fr, fk in zip(frames, fks):
            np.testing.assert_allclose(fk.pos, md.xpos[fr.body_id], atol=TOL, rtol=0)
            np.testing.assert_allclose(fk.R, md.xmat[fr.body_id].reshape(3, 3), atol=TOL, rtol=0)
            jp, jr = fx.point_jacobian(robot, md, fr.body_id, md.xpos[fr.body_id])
            np.testing.assert_allclose(fk.J, np.concatenate([jr, jp]), atol=TOL, rtol=0)
            np.testing.assert_allclose(fk.vel, fk.J @ qvel, atol=TOL, rtol=0)


def test_site_frame_and_offset():
    robot, _, states = _cases("humanoid30")  # Gymnasium's humanoid has no sites
    mm = robot.mj_model
    sname = "right_palm"
    fr = dyn.frame(robot, sname, pos=(0.01, -0.02, 0.03))
    for qpos, qvel, md, d, _, _, _ in states[:1]:
        fk = dyn.frame_kinematics(robot, robot.m, d, fr)
        sid = mm.site(sname).id
        R = md.site_xmat[sid].reshape(3, 3)
        p = md.site_xpos[sid] + R @ np.array([0.01, -0.02, 0.03])
        np.testing.assert_allclose(fk.pos, p, atol=TOL, rtol=0)
        np.testing.assert_allclose(fk.R, R, atol=TOL, rtol=0)
        jp, jr = fx.point_jacobian(robot, md, mm.site_bodyid[sid], p)
        np.testing.assert_allclose(fk.J, np.concatenate([jr, jp]), atol=TOL, rtol=0)


def test_frame_bias_acceleration_by_finite_differences(cases):
    """J̇ q̇ = d/dt (J q̇) along q(ε) = q ⊕ ε q̇ at constant q̇ (qdd = 0), C MuJoCo velocities."""
    robot, frames, states = cases
    for qpos, qvel, _, _, _, _, fks in states:

        def vel(eps, body_id):
            md = fx.mj_data(robot, fx.integrate(robot, qpos, qvel, eps), qvel)
            jp, jr = fx.point_jacobian(robot, md, body_id, md.xpos[body_id])
            return np.concatenate([jr @ qvel, jp @ qvel])

        for fr, fk in list(zip(frames, fks))[::3]:
            fd = fx.central_fd(lambda e: vel(e, fr.body_id))
            np.testing.assert_allclose(fk.dJ_qd, fd, atol=1e-6 * (1 + np.abs(fd).max()), rtol=0)


def test_com_and_centroidal_momentum(cases):
    robot, _, states = cases
    mm = robot.mj_model
    root = robot.root_body_id
    for qpos, qvel, md, _, _, cent, _ in states:
        M = mm.body_subtreemass[root]
        np.testing.assert_allclose(cent.mass, M, rtol=1e-12)
        np.testing.assert_allclose(cent.com, md.subtree_com[root], atol=TOL, rtol=0)
        J_com = np.zeros((3, robot.nv))
        mujoco.mj_jacSubtreeCom(mm, md, J_com, root)
        np.testing.assert_allclose(cent.J_com, J_com, atol=TOL, rtol=0)
        np.testing.assert_allclose(cent.h[3:], M * md.subtree_linvel[root], atol=TOL, rtol=0)
        np.testing.assert_allclose(cent.h[:3], md.subtree_angmom[root], atol=TOL, rtol=0)
        np.testing.assert_allclose(cent.A @ qvel, cent.h, atol=TOL, rtol=0)
        np.testing.assert_allclose(cent.A[3:], M * J_com, atol=TOL * M, rtol=0)


def test_centroidal_bias_by_finite_differences(cases):
    """Ȧ q̇ and J̇_com q̇ = d/dt of C MuJoCo's momentum and COM velocity at qdd = 0."""
    robot, _, states = cases
    root = robot.root_body_id
    M = robot.mj_model.body_subtreemass[root]
    for qpos, qvel, _, _, _, cent, _ in states:

        def h(eps):
            md = fx.mj_data(robot, fx.integrate(robot, qpos, qvel, eps), qvel)
            return np.concatenate([md.subtree_angmom[root], M * md.subtree_linvel[root]])

        fd = fx.central_fd(h)
        np.testing.assert_allclose(cent.dA_qd, fd, atol=1e-6 * (1 + np.abs(fd).max()), rtol=0)
        np.testing.assert_allclose(cent.dJ_com_qd, fd[3:] / M, atol=1e-6 * (1 + np.abs(fd).max()) / M, rtol=0)


def test_vmap_matches_single_states(cases):
    robot, _, states = cases
    frames, f = _jitted(robot)
    qpos = jnp.stack([jnp.asarray(s[0]) for s in states])
    qvel = jnp.stack([jnp.asarray(s[1]) for s in states])

    @jax.jit
    def batched(m, qpos, qvel, active):
        def one(qp, qv, a):
            d = dyn.forward_terms(m, mjx.make_data(m).replace(qpos=qp, qvel=qv))
            return dyn.whole_body_terms(robot, m, d, a), dyn.centroidal(robot, m, d)

        return jax.vmap(one)(qpos, qvel, active)

    active = jnp.tile(jnp.array([1.0] + [0.0] * (robot.N_S - 1)), (len(states), 1))
    terms, cent = batched(robot.m, qpos, qvel, active)
    for k, (_, _, _, _, t1, c1, _) in enumerate(states):
        np.testing.assert_allclose(terms.H[k], t1.H, atol=1e-12, rtol=0)
        np.testing.assert_allclose(terms.J_s[k], t1.J_s, atol=1e-12, rtol=0)
        np.testing.assert_allclose(cent.dA_qd[k], c1.dA_qd, atol=1e-10, rtol=0)
        np.testing.assert_array_equal(terms.active[k], active[k])


def test_differentiable_through_forward_terms():
    """jax.jvp of the COM and of H along a joint-space direction matches finite differences."""
    robot = fx.humanoid()
    qpos, qvel = fx.random_state(robot, np.random.default_rng(3))
    u = np.zeros(robot.nq)
    u[7:] = np.random.default_rng(4).normal(size=robot.nq - 7)

    def f(qp):
        d = dyn.forward_terms(robot.m, mjx.make_data(robot.m).replace(qpos=qp, qvel=jnp.asarray(qvel)))
        return dyn.centroidal(robot, robot.m, d).com, mjx.full_m(robot.m, d)

    _, (dcom, dH) = jax.jit(lambda q, t: jax.jvp(f, (q,), (t,)))(jnp.asarray(qpos), jnp.asarray(u))
    eps = 1e-6

    def c_terms(qp):
        md = fx.mj_data(robot, qp, qvel)
        H = np.zeros((robot.nv, robot.nv))
        mujoco.mj_fullM(robot.mj_model, md, H)
        return md.subtree_com[robot.root_body_id].copy(), H

    (cp, Hp), (cm, Hm) = c_terms(qpos + eps * u), c_terms(qpos - eps * u)
    np.testing.assert_allclose(dcom, (cp - cm) / (2 * eps), atol=1e-7)
    np.testing.assert_allclose(dH, (Hp - Hm) / (2 * eps), atol=1e-6)


def test_bad_active_shape_raises():
    robot = fx.humanoid()
    d = fx.forward_fn(robot)(robot.keyframe_qpos(), np.zeros(robot.nv))
    with pytest.raises(ValueError, match=r"active must have shape \(N_S,\) = \(2,\)"):
        dyn.whole_body_terms(robot, robot.m, d, jnp.ones(3))


def test_unknown_frame_lists_valid_names():
    robot = fx.humanoid()
    with pytest.raises(ValueError, match=r"unknown frame 'left_hnd'.*valid bodies: .*'left_hand'.*valid sites: .*'left_palm'"):
        dyn.frame(robot, "left_hnd")


def test_frames_of_unnamed_bodies_and_bad_frame_arguments():
    """The ant's feet are unnamed bodies: its supports, their names and body ids all give their frame.
    A `None` name (an unnamed body's `Support.body`) is a TypeError, never a crash inside MuJoCo."""
    robot = fx.ant()
    sup = robot.supports[0]
    assert sup.body is None and sup.name == "left_ankle_geom"
    by_support, by_name, by_id = dyn.frame(robot, sup), dyn.frame(robot, sup.name), dyn.frame(robot, sup.body_id)
    assert by_support.body_id == by_name.body_id == by_id.body_id == sup.body_id
    assert dyn.frame(robot, sup, pos=sup.points[0]).pos == tuple(sup.points[0])
    with pytest.raises(TypeError, match=r"robot.supports\[i\]"):
        dyn.frame(robot, None)
    with pytest.raises(ValueError, match=r"body id 99 is out of range"):
        dyn.frame(robot, 99)
    with pytest.raises(ValueError, match=r"unknown frame ''"):
        dyn.frame(robot, "")
    with pytest.raises(TypeError, match=r"support names must be body or geom names"):
        load_robot(fx.GYM_ANT_XML, supports=(None,), lattice=np.zeros((1, 3)))


def test_robot_is_a_static_jit_argument_and_mu_is_traced():
    """`jit(..., static_argnums=0)` over the robot; a new mu changes V without retracing."""
    robot = fx.humanoid()
    traces = []

    def f(robot, m, d, active, mu):
        traces.append(1)
        return dyn.whole_body_terms(robot, m, d, active, mu=mu).V

    g = jax.jit(f, static_argnums=0)
    d = fx.forward_fn(robot)(robot.keyframe_qpos(), np.zeros(robot.nv))
    V1 = g(robot, robot.m, d, jnp.ones(2), 0.5)
    V2 = g(robot, robot.m, d, jnp.ones(2), 0.9)
    assert len(traces) == 1
    np.testing.assert_allclose(np.linalg.norm(V1[:2], axis=0) / V1[2], 0.5, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(V2[:2], axis=0) / V2[2], 0.9, atol=1e-12)
