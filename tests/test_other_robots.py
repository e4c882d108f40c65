"""The hierarchy on robots other than the embedded humanoid, under `jit`: Gymnasium's humanoid (actuators
out of dof order, so S is a permuted selection), a quadruped (a passive ball joint, a geared slide joint
whose actuator comes last, point feet on four supports, a 6-edge pyramid) and Gymnasium's ant (supports
named by geoms on unnamed bodies, gear-150 motors, point feet at the ends of its leg capsules). Physical
consistency is checked against C MuJoCo's mass matrix, bias forces and body Jacobians."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _robot_fixtures as fx
import wbqp_jax as wb
from wbqp_jax import dynamics as dyn
from wbqp_jax.formulation import Layout
from wbqp_jax.hierarchy import Formulation, Pinning

ROBOTS = ("gym_humanoid", "quadruped", "ant")


@functools.lru_cache(maxsize=None)
def _setup(name):
    robot = fx.ROBOTS[name]()
    point_feet = robot.N_P == 1  # a point foot has no orientation to hold
    Task = wb.FramePositionTask if point_feet else wb.FrameTask
    # the support itself names the frame (the ant's feet are unnamed bodies); a point foot is its contact point
    feet = tuple(Task(dyn.frame(robot, s, pos=s.points[0] if point_feet else None), name=s.name)
                 for s in robot.supports)
    com, posture = wb.ComTask(), wb.PostureTask.create(robot)
    # The ant's 12 foot rows and 3 COM rows over its 14 dofs are exactly dependent (rank 13: 2-dof legs),
    # the case `orthogonal_pins` is for (`test_ant_row_pins_are_exactly_dependent`).
    stack = wb.Stack(levels=(feet, (com,), (posture,)), orthogonal_pins=name == "ant")

    def inputs(m, qpos, qvel, active):
        d = dyn.forward_terms(m, mjx.make_data(m).replace(qpos=qpos, qvel=qvel))
        terms = dyn.whole_body_terms(robot, m, d, active)
        targets = {f.name: f.contact_target(qpos.dtype) for f in feet}
        targets["com"] = com.hold_target(robot, m, d, kp=50.0, kd=10.0).replace(acc=jnp.array([0.2, -0.1, 0.3]))
        targets["posture"] = posture.hold_target(robot, m, d, kp=30.0, kd=8.0)
        tasks = {t.name: t.evaluate(robot, m, d, targets[t.name]) for t in (*feet, com, posture)}
        return terms, tasks

    rng = np.random.default_rng(3)
    qpos = robot.standing_qpos(robot.keyframe_qpos())  # lowest contact point on the floor
    qvel = 0.05 * rng.standard_normal(robot.nv)
    return robot, stack, jax.jit(inputs), jnp.asarray(qpos), jnp.asarray(qvel)


@functools.lru_cache(maxsize=None)
def _solve(stack):
    return jax.jit(lambda terms, tasks: wb.solve_hierarchy(stack, terms, tasks))


def _c_dynamics_residual(robot, qpos, qvel, sol) -> float:
    """‖M q̈ + qfrc_bias − qfrc_passive − Sᵀτ − Σ_i J_iᵀ F_i‖∞ with C MuJoCo's M, bias and body Jacobians
    (F_i = [moment; force] at the support body's origin, world axes)."""
    mm = robot.mj_model
    md = fx.mj_data(robot, np.asarray(qpos), np.asarray(qvel))
    M = np.zeros((mm.nv, mm.nv))
    mujoco.mj_fullM(mm, md, M)
    gen = robot.S.T @ np.asarray(sol.tau)
    for i, s in enumerate(robot.supports):
        jp, jr = np.zeros((3, mm.nv)), np.zeros((3, mm.nv))
        mujoco.mj_jacBody(mm, md, jp, jr, s.body_id)
        gen = gen + np.vstack([jr, jp]).T @ np.asarray(sol.F_s[i])
    return float(np.abs(M @ np.asarray(sol.qdd) + md.qfrc_bias - md.qfrc_passive - gen).max())


@pytest.mark.parametrize("name", ROBOTS)
def test_jitted_hierarchy_on_other_robots_matches_c_mujoco(name):
    robot, stack, inputs, qpos, qvel = _setup(name)
    terms, tasks = inputs(robot.m, qpos, qvel, jnp.ones(robot.N_S))
    assert terms.actuated_dofs == robot.actuated_dofs  # static: survives jit
    sol = _solve(stack)(terms, tasks)
    assert np.all(np.asarray(sol.status) == wb.Status.SOLVED), sol.status
    assert _c_dynamics_residual(robot, qpos, qvel, sol) < 1e-6
    assert np.all(np.asarray(sol.tau) >= robot.tau_min - 1e-6) and np.all(np.asarray(sol.tau) <= robot.tau_max + 1e-6)
    assert np.all(np.asarray(sol.F_s)[:, 5] > 0)  # every support pushes on the ground
    # outside jit, a layout read from the concrete S (hand-built terms: no actuated_dofs) gives the same answer
    eager = wb.solve_hierarchy(stack, terms.replace(actuated_dofs=None), tasks)
    np.testing.assert_allclose(eager.tau, sol.tau, atol=1e-7)
    np.testing.assert_allclose(eager.qdd, sol.qdd, atol=1e-7)


@pytest.mark.parametrize("name", ROBOTS)
def test_full_formulation_agrees_on_other_robots(name):
    robot, stack, inputs, qpos, qvel = _setup(name)
    terms, tasks = inputs(robot.m, qpos, qvel, jnp.ones(robot.N_S))
    red = _solve(stack)(terms, tasks)
    full = _solve(dataclasses.replace(stack, formulation="full"))(terms, tasks)
    assert np.all(np.asarray(full.status) == wb.Status.SOLVED), full.status
    for a, b in ((red.tau, full.tau), (red.qdd, full.qdd), (red.F_s, full.F_s)):
        np.testing.assert_allclose(a, b, atol=1e-4 * (1 + float(jnp.max(jnp.abs(b)))))


def test_ant_row_pins_are_exactly_dependent():
    """Pinned row by row, the ant's feet and COM bands fence two directions only through exact
    dependencies, so the posture level needs huge duals: the interior point may end at MAX_ITER (about
    100 iterations to converge, against 11 with orthogonal pins). The answer is still accepted, physically
    consistent, and its task errors and achieved higher levels match the orthogonal-pins one (whose rotated
    band is slightly tighter)."""
    robot, stack, inputs, qpos, qvel = _setup("ant")
    terms, tasks = inputs(robot.m, qpos, qvel, jnp.ones(robot.N_S))
    J = np.concatenate([np.asarray(tasks[f.name].J) for f in stack.levels[0]] + [np.asarray(tasks["com"].J)])
    assert J.shape == (15, robot.nv) and np.linalg.matrix_rank(J) == 13
    rows = _solve(dataclasses.replace(stack, orthogonal_pins=False))(terms, tasks)
    orth = _solve(stack)(terms, tasks)
    assert np.all(np.asarray(orth.status) == wb.Status.SOLVED) and int(orth.iterations[-1]) < 25, orth.iterations
    assert set(np.asarray(rows.status).tolist()) <= {wb.Status.SOLVED, wb.Status.MAX_ITER}, rows.status
    assert not np.any(np.asarray(rows.fallback)) and _c_dynamics_residual(robot, qpos, qvel, rows) < 1e-6
    np.testing.assert_allclose(rows.task_error, orth.task_error, rtol=1e-3, atol=1e-5)
    # the feet stay put either way; the torques may differ (four feet's internal forces are set by the
    # small final regularization alone, so tiny band differences move them)
    for a, b in zip(rows.achieved[:2], orth.achieved[:2]):
        np.testing.assert_allclose(a, b, atol=1e-4)


def test_batched_contact_states_on_the_quadruped():
    """One jit(vmap) over lanes with four, three and two feet down (the contact schedule is traced data)."""
    robot, stack, inputs, qpos, qvel = _setup("quadruped")
    active = jnp.asarray([[1, 1, 1, 1], [1, 1, 1, 0], [1, 0, 0, 1]], dtype=qpos.dtype)
    terms, tasks = jax.vmap(lambda a: inputs(robot.m, qpos, qvel, a))(active)
    weights = {s.body: active[:, i] for i, s in enumerate(robot.supports)}  # a lifted foot's task is off
    sol = jax.jit(jax.vmap(lambda t, tt, w: wb.solve_hierarchy(stack, t, tt, w)))(terms, tasks, weights)
    assert np.all(np.asarray(sol.status) == wb.Status.SOLVED), sol.status
    for k in range(3):
        lane = jax.tree_util.tree_map(lambda x: x[k], sol)
        assert _c_dynamics_residual(robot, qpos, qvel, lane) < 1e-6
        off = np.asarray(active[k]) == 0
        np.testing.assert_array_equal(np.asarray(lane.F_s)[off], 0.0)  # no force through a lifted foot


def test_hand_built_terms_under_jit_with_a_permuted_S_fail_loudly():
    """Terms without `actuated_dofs` under jit fall back to the free-joint-first layout; a traced S that
    disagrees is reported as NUMERICAL_ERROR on every level (never silently wrong torques)."""
    robot, stack, inputs, qpos, qvel = _setup("gym_humanoid")
    terms, tasks = inputs(robot.m, qpos, qvel, jnp.ones(robot.N_S))
    sol = _solve(stack)(terms.replace(actuated_dofs=None), tasks)
    assert np.all(np.asarray(sol.status) == wb.Status.NUMERICAL_ERROR), sol.status
    assert np.all(np.asarray(sol.fallback)) and np.all(np.isfinite(np.asarray(sol.tau)))


def test_layout_from_terms_reads_and_checks_actuated_dofs():
    robot, _, inputs, qpos, qvel = _setup("quadruped")
    terms, _ = inputs(robot.m, qpos, qvel, jnp.ones(robot.N_S))
    L = Layout.from_terms(terms)
    assert L.actuated == tuple(sorted(robot.actuated_dofs)) and not L.diagonal_S  # the slide's motor comes last
    assert set(L.unactuated) == set(range(6)) | {6, 7, 8}  # the floating base and the passive ball joint
    assert L == Layout.from_terms(terms.replace(actuated_dofs=None))  # same as read from the concrete S
    with pytest.raises(ValueError, match="does not match the nonzeros"):
        Layout.from_terms(terms.replace(actuated_dofs=tuple(reversed(robot.actuated_dofs))))
    with pytest.raises(ValueError, match="distinct dofs"):
        Layout.from_terms(terms.replace(actuated_dofs=robot.actuated_dofs[:-1]))


def test_stack_accepts_enum_values_as_strings():
    s = wb.Stack(levels=(("a",),), formulation="full", pinning="equality", pin_tol=0.0)
    assert s.formulation is Formulation.FULL and s.pinning is Pinning.EQUALITY
    with pytest.raises(ValueError, match=r"Stack.formulation must be one of \['reduced', 'full'\]"):
        wb.Stack(levels=(("a",),), formulation="fulll")
    with pytest.raises(ValueError, match="task_tol"):
        wb.Stack(levels=(("a",),), task_tol=0.0)


def test_point_feet_hold_their_contact_point_in_three_rows():
    """A point foot (N_P = 1) cannot hold a moment, so the controller's foot task is the linear acceleration
    of its contact point alone (rows 3-5, at the lattice point; here 2.5 cm below the foot origin, the
    bottom of the sphere); the standing reference targets that point. Zero 6-D foot acceleration implies
    zero acceleration of the point, so every lower level can only do as well or better than with 6-D feet,
    and the posture level does strictly better (the 6-D rows fix a foot rotation the 3-dof legs cannot
    choose freely)."""
    import dataclasses

    from wbqp_jax.control import sim
    from wbqp_jax.control.controller import WholeBodyController, controller_step, targets_from_reference
    from wbqp_jax.control.references import standing, standing_geometry

    robot = wb.load_robot(fx._quadruped_xml(), supports=("fl_foot", "fr_foot", "hl_foot", "hr_foot"),
                          lattice=np.array([[0.0, 0.0, -0.025]]), n_faces=6, mu=0.8, reference_key="home")
    ctrl = WholeBodyController.create(robot, torso_body="trunk")
    assert all(f.rows == (3, 4, 5) and f.frame.pos == (0.0, 0.0, -0.025) for f in ctrl.feet)
    assert all(ctrl.task_dims()[f.name] == 3 for f in ctrl.feet)
    # built directly, without feet_point, the controller derives the same offsets as create's
    fields = {f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl) if f.name != "feet_point"}
    np.testing.assert_allclose(WholeBodyController(**fields).feet_point, ctrl.feet_point, atol=1e-12)
    with pytest.raises(ValueError, match="feet_point must be"):
        WholeBodyController(**fields, feet_point=np.zeros((2, 3)))
    q = robot.standing_qpos(robot.keyframe_qpos())
    d = sim.initial_data(robot, q)
    md = fx.mj_data(robot, q, np.zeros(robot.nv))
    points = np.concatenate(robot.lattice_world(md))  # (N_S, 3): one point per foot
    np.testing.assert_allclose(np.asarray(ctrl.hold_targets(d).feet.pos), points, atol=1e-9)
    geo = standing_geometry(robot, ctrl.q_stand)
    ref_d = sim.initial_data(robot, ctrl.q_stand)
    ref_points = np.concatenate(robot.lattice_world(fx.mj_data(robot, ctrl.q_stand, np.zeros(robot.nv))))
    feet_ref = targets_from_reference(ctrl, standing(geo, 0.01, 0.01).at(0), ref_d).feet.pos
    np.testing.assert_allclose(np.asarray(feet_ref), ref_points, atol=1e-9)

    sole = tuple(wb.FrameTask(dyn.Frame(name=f.frame.name, body_id=f.frame.body_id), name=f.name) for f in ctrl.feet)
    ctrl6 = dataclasses.replace(ctrl, feet=sole, feet_point=np.zeros_like(ctrl.feet_point))
    d = d.replace(qvel=d.qvel + 0.05 * jnp.asarray(np.random.default_rng(0).standard_normal(robot.nv)))
    errors = {}
    for name, c in (("point", ctrl), ("6-D", ctrl6)):
        _, tau, info = jax.jit(lambda d, c=c: controller_step(c, c.init(d), d, c.hold_targets(d)))(d)
        assert np.all(np.asarray(info.status) == wb.Status.SOLVED) and not bool(info.qp_failed), (name, info.status)
        errors[name] = np.asarray(info.task_error)
    assert np.all(errors["point"][1:] <= errors["6-D"][1:] + 1e-3), errors
    assert errors["point"][-1] < 0.9 * errors["6-D"][-1], errors
