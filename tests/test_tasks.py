"""Task library: Jacobians and J̇ q̇ by finite differences of C MuJoCo quantities, the PD error
terms, row selection, and no retracing when targets change."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _robot_fixtures as fx
from wbqp_jax import dynamics as dyn
from wbqp_jax import tasks as T


def _task_list(robot):
    foot = robot.support_names[0]
    out = [
        T.ComTask(),
        T.ComTask(name="com_momentum_z", rows=(2,), momentum=True),
        T.AngularMomentumTask(),
        T.FramePositionTask(dyn.frame(robot, robot.mj_model.body(robot.root_body_id).name)),
        T.FrameTask(dyn.frame(robot, foot)),
        T.PostureTask.create(robot),
    ]
    if robot.name == "humanoid30":
        out += [
            T.FrameOrientationTask(dyn.frame(robot, "torso")),
            T.FrameTask(dyn.frame(robot, "right_palm")),
            T.FrameTask(dyn.frame(robot, "left_hand"), rows=(3, 4, 5)),
            T.PostureTask.create(robot, joints=("left_knee", "waist_pitch"), name="knee_waist"),
        ]
    return tuple(out)


TRACES = {}


@functools.lru_cache(maxsize=None)
def _evaluator(robot):
    tasks = _task_list(robot)

    @jax.jit
    def f(m, qpos, qvel, targets):
        TRACES[robot.name] = TRACES.get(robot.name, 0) + 1
        d = dyn.forward_terms(m, mjx.make_data(m).replace(qpos=qpos, qvel=qvel))
        return [t.evaluate(robot, m, d, tg) for t, tg in zip(tasks, targets)]

    @jax.jit
    def holds(m, qpos, qvel, kp, kd):
        d = dyn.forward_terms(m, mjx.make_data(m).replace(qpos=qpos, qvel=qvel))
        return [t.hold_target(robot, m, d, kp, kd) for t in tasks]

    return tasks, f, holds


def _quantity(robot, task, md):
    """C MuJoCo value of the task quantity whose derivative is J q̇ (None for momentum, a velocity)."""
    mm = robot.mj_model
    if isinstance(task, T.ComTask):
        return md.subtree_com[robot.root_body_id].copy()
    if isinstance(task, (T.FramePositionTask, T.FrameOrientationTask, T.FrameTask)):
        fr = task.frame
        R = md.xmat[fr.body_id].reshape(3, 3) @ np.reshape(fr.rot, (3, 3))
        p = md.xpos[fr.body_id] + md.xmat[fr.body_id].reshape(3, 3) @ np.asarray(fr.pos)
        return p, R
    if isinstance(task, T.PostureTask):
        return md.qpos[list(task.qpos_ids)].copy()
    return None


def _fd_jacobian_times(robot, task, qpos, u, eps=1e-6):
    """Finite-difference task velocity (natural rows) along tangent direction u."""
    plus = _quantity(robot, task, fx.mj_data(robot, fx.integrate(robot, qpos, u, eps), u))
    minus = _quantity(robot, task, fx.mj_data(robot, fx.integrate(robot, qpos, u, -eps), u))
    if isinstance(task, (T.FramePositionTask, T.FrameOrientationTask, T.FrameTask)):
        (pp, Rp), (pm, Rm) = plus, minus
        w = np.asarray(T.so3_log(jnp.asarray(Rp @ Rm.T))) / (2 * eps)  # world angular velocity
        v = (pp - pm) / (2 * eps)
        full = np.concatenate([w, v])
        if isinstance(task, T.FramePositionTask):
            return v
        if isinstance(task, T.FrameOrientationTask):
            return w
        return full
    if isinstance(task, T.ComTask):
        v = (plus - minus) / (2 * eps)
        return v * (robot.mj_model.body_subtreemass[robot.root_body_id] if task.momentum else 1.0)
    return (plus - minus) / (2 * eps) if plus is not None else None


def _velocity(robot, task, md, qvel):
    """C MuJoCo task velocity (natural rows) at md; used for J̇ q̇ by finite differences."""
    root = robot.root_body_id
    M = robot.mj_model.body_subtreemass[root]
    if isinstance(task, T.ComTask):
        return md.subtree_linvel[root] * (M if task.momentum else 1.0)
    if isinstance(task, T.AngularMomentumTask):
        return md.subtree_angmom[root].copy()
    if isinstance(task, T.PostureTask):
        return md.qvel[list(task.dof_ids)].copy()
    fr = task.frame
    p = md.xpos[fr.body_id] + md.xmat[fr.body_id].reshape(3, 3) @ np.asarray(fr.pos)
    jp, jr = fx.point_jacobian(robot, md, fr.body_id, p)
    full = np.concatenate([jr @ qvel, jp @ qvel])
    if isinstance(task, T.FramePositionTask):
        return full[3:]
    if isinstance(task, T.FrameOrientationTask):
        return full[:3]
    return full


@functools.lru_cache(maxsize=None)
def _cases(name):
    robot = fx.ROBOTS[name]()
    tasks, f, holds = _evaluator(robot)
    rng = np.random.default_rng(5)
    out = []
    for _ in range(2):
        qpos, qvel = fx.random_state(robot, rng)
        targets = holds(robot.m, jnp.asarray(qpos), jnp.asarray(qvel), 0.0, 0.0)  # zero gains: b = −J̇ q̇
        terms = f(robot.m, jnp.asarray(qpos), jnp.asarray(qvel), targets)
        out.append((qpos, qvel, targets, terms))
    return robot, tasks, out


@pytest.fixture(scope="module", params=list(fx.ROBOTS))
def cases(request):
    return _cases(request.param)


def test_task_shapes_and_rows(cases):
    robot, tasks, states = cases
    for task, tt in zip(tasks, states[0][3]):
        assert tt.J.shape == (task.dim, robot.nv) and tt.b.shape == (task.dim,)
        assert hash(task) == hash(task)  # static, hashable spec


def test_task_jacobians_by_finite_differences(cases):
    """J_t u = d/dε x(q ⊕ ε u) for random tangent directions u (C MuJoCo positions/rotations)."""
    robot, tasks, states = cases
    rng = np.random.default_rng(6)
    for qpos, qvel, _, terms in states:
        for task, tt in zip(tasks, terms):
            for _ in range(2):
                u = rng.normal(size=robot.nv)
                if isinstance(task, T.AngularMomentumTask):
                    # momentum is a velocity: its Jacobian is checked as k_G = A_ang q̇ against C MuJoCo
                    md = fx.mj_data(robot, qpos, u)
                    np.testing.assert_allclose(tt.J @ u, md.subtree_angmom[robot.root_body_id][list(task.rows)], atol=1e-8)
                    continue
                fd = _fd_jacobian_times(robot, task, qpos, u)[list(task.rows)]
                np.testing.assert_allclose(tt.J @ u, fd, atol=1e-6 * (1 + np.abs(fd).max()), err_msg=task.name)


def test_task_bias_by_finite_differences(cases):
    """With zero gains and feed-forward, b_t = −J̇ q̇ = −d/dt (J q̇) at qdd = 0."""
    robot, tasks, states = cases
    for qpos, qvel, _, terms in states:
        for task, tt in zip(tasks, terms):

            def vel(eps):
                md = fx.mj_data(robot, fx.integrate(robot, qpos, qvel, eps), qvel)
                return _velocity(robot, task, md, qvel)

            fd = fx.central_fd(vel)[list(task.rows)]
            np.testing.assert_allclose(-tt.b, fd, atol=1e-6 * (1 + np.abs(fd).max()), err_msg=task.name)


def test_pd_error_terms(cases):
    """b(target) − b(hold) = Kp e + Kd ė + a_ff for a displaced reference (errors in world frame)."""
    robot, tasks, states = cases
    _, f, holds = _evaluator(robot)
    qpos, qvel, _, _ = states[0]
    kp, kd = 7.0, 3.0
    base = holds(robot.m, jnp.asarray(qpos), jnp.asarray(qvel), kp, kd)
    b0 = f(robot.m, jnp.asarray(qpos), jnp.asarray(qvel), base)
    rng = np.random.default_rng(7)
    moved, expect = [], []
    for task, tg in zip(tasks, base):
        if isinstance(tg, T.PointTarget):
            dp, dv, a = rng.normal(size=(3, 3)) * 0.1
            moved.append(tg.replace(pos=tg.pos + dp, vel=tg.vel + dv, acc=tg.acc + a))
            full = a + kp * dp + kd * dv
            expect.append(full * (robot.mj_model.body_subtreemass[robot.root_body_id] if getattr(task, "momentum", False) else 1.0))
        elif isinstance(tg, T.OrientationTarget):
            dr, dw, a = rng.normal(size=(3, 3)) * 0.1
            moved.append(tg.replace(R=T.so3_exp(jnp.asarray(dr)) @ tg.R, omega=tg.omega + dw, alpha=tg.alpha + a))
            expect.append(a + kp * dr + kd * dw)
        elif isinstance(tg, T.PoseTarget):
            dr, dp = rng.normal(size=(2, 3)) * 0.1
            dv, a = rng.normal(size=(2, 6)) * 0.1
            moved.append(tg.replace(R=T.so3_exp(jnp.asarray(dr)) @ tg.R, pos=tg.pos + dp, vel=tg.vel + dv, acc=tg.acc + a))
            expect.append(a + kp * np.concatenate([dr, dp]) + kd * dv)
        elif isinstance(tg, T.MomentumTarget):
            dh, r = rng.normal(size=(2, 3))
            moved.append(tg.replace(h=tg.h + dh, rate=tg.rate + r))
            expect.append(r + kd * dh)
        else:
            n = tg.q.shape[0]
            dq, dqd, a = rng.normal(size=(3, n)) * 0.1
            moved.append(tg.replace(q=tg.q + dq, qd=tg.qd + dqd, qdd=tg.qdd + a))
            expect.append(a + kp * dq + kd * dqd)
    b1 = f(robot.m, jnp.asarray(qpos), jnp.asarray(qvel), moved)
    for task, t0, t1, e in zip(tasks, b0, b1, expect):
        np.testing.assert_allclose(t1.b - t0.b, np.asarray(e)[list(task.rows)], atol=1e-9, err_msg=task.name)
    # the hold targets already carry the current velocity error: ė = 0 − ẋ
    for task, t0, tz in zip(tasks, b0, states[0][3]):
        if isinstance(task, T.PostureTask):
            np.testing.assert_allclose(t0.b - tz.b, -kd * qvel[list(task.dof_ids)][list(task.rows)], atol=1e-9)


def test_new_targets_and_gains_never_retrace():
    robot = fx.humanoid()
    _, f, holds = _evaluator(robot)
    qpos, qvel = fx.random_state(robot, np.random.default_rng(8))
    q, v = jnp.asarray(qpos), jnp.asarray(qvel)
    targets = holds(robot.m, q, v, 1.0, 1.0)
    f(robot.m, q, v, targets)
    before = TRACES[robot.name]
    for k in range(3):
        tg = jax.tree.map(lambda x: x * (1.0 + 0.1 * k) + 0.01 * k, targets)
        out = f(robot.m, q + 0.01 * k, v, tg)
    assert TRACES[robot.name] == before
    assert all(np.all(np.isfinite(o.b)) for o in out)


def test_contact_target_is_zero_acceleration():
    robot = fx.humanoid()
    task = T.FrameTask(dyn.frame(robot, "left_foot"))
    qpos, qvel = fx.random_state(robot, np.random.default_rng(9))
    d = fx.forward_fn(robot)(qpos, qvel)
    tt = task.evaluate(robot, robot.m, d, task.contact_target())
    fk = dyn.frame_kinematics(robot, robot.m, d, task.frame)
    np.testing.assert_allclose(tt.b, -fk.dJ_qd, atol=1e-12)
    # the support Jacobian and the stance-foot task Jacobian are the same rows
    terms = dyn.whole_body_terms(robot, robot.m, d, jnp.ones(2))
    np.testing.assert_allclose(tt.J, terms.J_s[0], atol=1e-12)


def test_so3_log_exp():
    rng = np.random.default_rng(10)
    for _ in range(20):
        w = rng.normal(size=3)
        w = w / np.linalg.norm(w) * rng.uniform(0, np.pi - 1e-6)
        R = T.so3_exp(jnp.asarray(w))
        ref = np.zeros(9)
        quat = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quat, w / np.linalg.norm(w), np.linalg.norm(w))
        mujoco.mju_quat2Mat(ref, quat)
        np.testing.assert_allclose(R, ref.reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(T.so3_log(R), w, atol=1e-9)
    np.testing.assert_allclose(T.so3_log(jnp.eye(3)), 0.0, atol=0)
    g = jax.jacfwd(lambda w: T.so3_log(T.so3_exp(w)))(jnp.zeros(3))
    np.testing.assert_allclose(g, np.eye(3), atol=1e-12)
    near_pi = T.so3_log(T.so3_exp(jnp.array([0.0, 0.0, np.pi - 1e-7])))
    np.testing.assert_allclose(np.abs(near_pi[2]), np.pi - 1e-7, atol=1e-6)


def test_bad_task_specs_raise():
    robot = fx.humanoid()
    with pytest.raises(ValueError, match="rows must be distinct"):
        T.ComTask(rows=(0, 3))
    with pytest.raises(ValueError, match="rows must be distinct"):
        T.FrameTask(dyn.frame(robot, "pelvis"), rows=(1, 1))
    with pytest.raises(ValueError, match="unknown actuator or actuated joint 'left_kne'"):
        T.PostureTask.create(robot, joints=("left_kne",))
