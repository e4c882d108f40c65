"""Closed-loop behaviours under the whole-body QP controller (and the joint-PD baseline) in MJX.

Each behaviour is simulated once per session (tests/_control_fixtures.py, batch 2, 100 Hz control)
and its outcome asserted: no fall, heights within bounds, tracking, constraints respected in the
simulation, no NaN, no failed QP.
"""

import numpy as np
import pytest

from wbqp_jax.control.behaviours import body_positions, jump_metrics

from _control_fixtures import BATCH, behaviour, humanoid, pushed

TORQUE_TOL = 1e-3  # N·m: the QP's torque bounds hold to its solver / pinning tolerance


def _sane(r):
    assert not r.outcome.nan.any(), "non-finite state"
    assert np.all(np.isfinite(r.log.tau_cmd))
    assert r.outcome.torque_violation.max() <= TORQUE_TOL
    # MuJoCo's own friction cone (μ = 1) is never exceeded by a foot's net force while standing
    assert r.outcome.friction_violation.max() <= 1e-6


def test_qp_quiet_standing():
    r = behaviour("stand", duration=1.0)
    _sane(r)
    assert r.outcome.survived.all()
    z = r.log.qpos[..., 2]
    assert np.all(np.abs(z - z[:, :1]) < 0.02)
    # lane 0 starts at rest: the COM stays within 5 mm of its target; lane 1 (0.05 m/s initial
    # base velocity noise) recovers to within 1 cm by the end
    err = np.linalg.norm(r.log.com - r.reference.com[None], axis=-1)
    assert err[0].max() < 5e-3 and err[:, -1].max() < 1e-2
    assert r.outcome.qp_failure_rate.max() == 0.0
    # both feet loaded, friction well inside the QP's μ (lane 0: lane 1's initial velocity kick
    # makes a brief transient)
    assert np.all(r.log.n_contacts[0] == 2)
    assert r.outcome.friction_violation_qp[0] < 0.0


def test_qp_sway_tracks_com():
    r = behaviour("sway", duration=2.0)
    _sane(r)
    assert r.outcome.survived.all()
    y, y_ref = r.log.com[0, :, 1], r.reference.com[:, 1]
    assert np.ptp(y) > 0.05  # it really sways (±4 cm reference)
    assert np.sqrt(np.mean((y - y_ref) ** 2)) < 5e-3
    assert r.outcome.qp_failure_rate.max() == 0.0


def test_qp_squat_tracks_height():
    r = behaviour("squat", duration=2.0)
    _sane(r)
    assert r.outcome.survived.all()
    z, z_ref = r.log.com[0, :, 2], r.reference.com[:, 2]
    assert np.ptp(z) > 0.05
    assert np.sqrt(np.mean((z - z_ref) ** 2)) < 5e-3


@pytest.mark.parametrize("directions", [(0.0, 180.0), (90.0, 270.0)], ids=["forward-backward", "left-right"])
def test_qp_survives_20Ns_push_in_every_direction(directions):
    """20 N·s at the pelvis over 0.1 s (0.37 m/s for 54.6 kg): forward, backward, left and right, no fall,
    no torque-limit or friction violation. The capture-point balance (`Balance`) keeps the COM level
    feasible; backwards the ankles alone cannot capture it (heel 9.5 cm behind the COM) and the hip
    strategy makes up the rest (the waist bends: `behaviours.balance_levels`). The run lasts the push
    behaviour's whole 2.5 s schedule: backwards the COM is back within 3 cm only after ~2 s."""
    r = pushed("qp", 20.0, directions, duration=2.5)
    _sane(r)
    assert r.outcome.survived.all(), f"fell: lanes {np.nonzero(~r.outcome.survived)[0]} at {r.outcome.fall_time}"
    # the push really moved the robot, and it came back near the reference
    err = np.linalg.norm(r.log.com - r.reference.com[None], axis=-1)
    assert err.max() > 0.02 and err[:, -1].max() < 0.03
    # the levels stay solvable: few QP failures (was 15-25 % of ticks forward/backward before the
    # rolling feet were damped, `BALANCE_GAINS`) and both feet loaded at the end
    assert r.outcome.qp_failure_rate.max() < 0.1
    assert np.all(r.log.n_contacts[:, -1] == 2)


def test_joint_pd_baseline_stands_and_takes_a_push():
    r = behaviour("stand", "pd", duration=1.0)
    assert not r.outcome.nan.any() and r.outcome.survived.all()
    assert r.outcome.torque_violation.max() == 0.0  # clipped by construction
    pd = pushed("pd", 10.0)
    assert pd.outcome.survived.all() and not pd.outcome.nan.any()


def test_qp_walks_forward():
    r = behaviour("walk")
    assert not r.outcome.nan.any()
    assert r.outcome.survived[0], f"fell at {r.outcome.fall_time}"
    m = r.metrics
    assert m["walk_speed"] >= 0.5 and m["walk_distance"] > 1.2
    assert m["swing_lift_max"] > 0.03
    assert r.outcome.torque_violation[0] < 0.05


def test_qp_jump_leaves_the_ground_and_lands_upright():
    """Vertical jump (issue 5), both lanes: crouch, push-off with the centroidal angular momentum held
    at zero (`jump_controller`), a flight phase with no loaded foot, COM and pelvis at least 15 cm above
    standing, and a landing on both feet that stays upright for the rest of the run (> 1 s)."""
    r = behaviour("jump")
    _sane(r)
    assert r.outcome.survived.all(), f"fell at {r.outcome.fall_time}"
    plan = r.extra
    for lane in range(BATCH):
        m = jump_metrics(r.log, plan, r.dt, lane=lane, survived=bool(r.outcome.survived[lane]))
        n_c = r.log.n_contacts[lane]
        k_to, k_td = int(round(m["takeoff_time"] / r.dt)), int(round(m["touchdown_time"] / r.dt))
        # take-off: a flight phase of several ticks with no loaded foot, near the planned one
        assert np.all(n_c[k_to:k_td] == 0) and m["flight_time"] >= 0.25
        assert abs(m["takeoff_time"] - plan.t_takeoff) < 0.05
        assert m["com_apex"] >= 0.15 and m["jump_apex"] >= 0.15
        # upright in flight and after touch-down; the base dips and comes back to standing height
        assert m["tilt_flight_max"] < 0.2 and m["tilt_after_landing_max"] < 0.2
        assert m["time_after_landing"] >= 1.0 and m["landed_upright"] == 1.0
        z = r.log.qpos[lane, :, 2]
        assert z[k_td:].min() > z[0] - 0.15 and abs(z[-1] - z[0]) < 0.02
        assert np.all(n_c[-50:] == 2)  # both feet loaded for the last 0.5 s
def test_qp_weight_shift_single_leg():
    r = behaviour("weight_shift")
    _sane(r)
    assert r.outcome.survived.all()
    lifted = r.reference.contact[:, 1] == 0.0
    feet = body_positions(humanoid(), r.log.qpos[0], humanoid().support_body_ids)
    up = feet[lifted, 1, 2] - feet[0, 1, 2]
    assert up.max() > 0.03  # the right foot really leaves the ground
    # single support: the left foot alone carries the weight while the right one is up
    mid = np.nonzero(lifted)[0][len(np.nonzero(lifted)[0]) // 2]
    assert r.log.n_contacts[0, mid] == 1
    assert np.allclose(r.log.com[0, -1], r.reference.com[-1], atol=0.02)


def test_balance_com_target_clamps_cop_and_adds_hip_strategy():
    """The capture-point law of `Balance` (controller.balance_com_target) against its formula, with no
    closed loop: at rest on target it asks for nothing; a fast forward COM velocity clamps the CoP at
    the toes' edge and adds the hip term; with no loaded support the target is unchanged."""
    import jax
    import jax.numpy as jnp

    from wbqp_jax import dynamics as dyn
    from wbqp_jax.control.behaviours import default_controller
    from wbqp_jax.control.controller import balance_com_target, support_box
    from wbqp_jax.control.sim import initial_data

    robot = humanoid()
    ctrl = default_controller(robot)
    bal, w = ctrl.balance, ctrl.omega
    assert np.isclose(w, np.sqrt(9.81 / 0.967), atol=0.01)  # standing COM 0.967 m above the soles
    d0 = initial_data(robot)

    @jax.jit
    def run(qvel, active):
        d = dyn.forward_terms(robot.m, d0.replace(qvel=qvel))
        c = dyn.centroidal(robot, robot.m, d)
        tgt = ctrl.hold_targets(d0).com
        return balance_com_target(ctrl, d, active, tgt), support_box(ctrl, d, active), c.com, c.J_com @ qvel, tgt

    both = jnp.ones(2)
    out, (lo, hi), com, vel, tgt = run(jnp.zeros(robot.nv), both)
    # the soles' box: heel 7.5 cm behind and toes 14.5 cm ahead of the ankles, feet at y = ±0.1 ± 0.045
    assert np.allclose(lo, [-0.075, -0.145], atol=1e-6) and np.allclose(hi, [0.145, 0.145], atol=1e-6)
    assert np.allclose(out.acc[:2], 0.0, atol=1e-6) and np.allclose(out.kp[:2], 0.0) and out.kp[2] == tgt.kp[2]
    qvel = jnp.zeros(robot.nv).at[0].set(1.0)  # the whole robot moving forward at 1 m/s
    out, (lo, hi), com, vel, tgt = run(qvel, both)
    xi = float(com[0] + vel[0] / w)
    edge = float(hi[0]) - bal.cop_margin
    expect = w**2 * (float(com[0]) - edge) + bal.hip * w**2 * ((edge - bal.hip_margin) - xi)
    assert xi > edge and np.isclose(float(out.acc[0]), expect, rtol=1e-9)
    off, _, _, _, tgt = run(qvel, jnp.zeros(2))
    assert np.allclose(off.acc, tgt.acc) and np.allclose(off.kp, tgt.kp) and np.allclose(off.kd, tgt.kd)


def test_qp_beats_joint_pd_at_25Ns_sideways():
    """25 N·s to the left and to the right: the QP hierarchy with capture-point balance stays up, the
    joint-PD baseline falls in both directions (benchmarks/RESULTS.md has the whole sweep)."""
    qp, pd = pushed("qp", 25.0), pushed("pd", 25.0)
    _sane(qp)
    assert qp.outcome.survived.all(), f"QP fell: lanes {np.nonzero(~qp.outcome.survived)[0]}"
    assert not pd.outcome.survived.any(), "the joint-PD baseline survived: the comparison no longer holds"


def test_default_solver_follows_the_model_precision():
    """float64 keeps the validated 1e-6 / 50 iterations; float32 takes the solver's float32 tolerances
    and a 20-iteration cap (a 1e-6 tolerance is below float32 round-off: lanes stall at the cap and,
    under vmap, every lane waits for them)."""
    from wbqp_jax.control.controller import WholeBodyController, default_solver
    from wbqp_jax.qp.solvers import _default_tol

    s64, s32 = default_solver(np.float64), default_solver(np.float32)
    assert (s64.tol, s64.max_iter) == (1e-6, 50)
    assert s32.max_iter == 20 and _default_tol(np.float32, s32.tol, s32.rtol) == (1e-4, 1e-5)
    robot = humanoid()
    assert WholeBodyController.create(robot).stack.solver == default_solver(robot.m.body_mass.dtype)


def test_controller_keeps_float64_regularization_in_float32():
    """The controller's stack sets its regularization explicitly, so float32 does not take Stack's wider
    float32 default (physical units: it made the float32 controller fall to 15 N·s pushes)."""
    from wbqp_jax.control.controller import CONTROLLER_REG, CONTROLLER_REG_FINAL, WholeBodyController

    stack = WholeBodyController.create(humanoid()).stack
    for dtype in (np.float64, np.float32):
        r = stack.resolve(dtype)
        assert (r.reg, r.reg_final) == (CONTROLLER_REG, CONTROLLER_REG_FINAL)
        assert r.reg.tau == 1e-5 and r.reg_final.tau == 1e-4
    assert stack.resolve(np.float32).pin_tol == 1e-2  # the float32 pin band is still Stack's


def test_controller_warm_starts_across_ticks():
    """`ControllerState.levels` carries each tick's level solutions into the next. `init` marks them cold
    with exactly the types a tick returns (a carry whose types change after the first tick recompiles
    every jitted loop over ticks: it did, once per call, in the RL env's scan of steps). A second tick
    at the same state starts warm and needs almost no iterations, to the same torques; with
    `warm_start=False` every tick starts cold."""
    import dataclasses

    import jax

    from wbqp_jax.control.behaviours import default_controller
    from wbqp_jax.control.controller import controller_step
    from wbqp_jax.control.sim import initial_data
    from wbqp_jax.qp.problem import Status

    robot = humanoid()
    d = initial_data(robot)
    avals = lambda t: jax.tree_util.tree_map(lambda a: jax.typeof(a), t)  # noqa: E731
    for warm in (True, False):
        ctrl = dataclasses.replace(default_controller(robot), warm_start=warm)
        assert ctrl.warm_start is warm
        step = jax.jit(lambda st, d, ctrl=ctrl: controller_step(ctrl, st, d, ctrl.hold_targets(d)))
        st0 = ctrl.init(d)
        assert np.all(np.asarray(st0.levels.status) == Status.NUMERICAL_ERROR)
        st1, tau1, info1 = step(st0, d)
        assert avals(st1) == avals(st0)
        assert np.all(np.asarray(st1.levels.status) == np.asarray(info1.status))
        st2, tau2, info2 = step(st1, d)
        assert np.all(np.asarray(info2.status) == Status.SOLVED), info2.status
        np.testing.assert_allclose(tau2, tau1, atol=1e-3, rtol=1e-4)
        if warm:
            assert np.all(np.asarray(info2.iterations) <= 2), info2.iterations
        else:
            assert np.array_equal(np.asarray(info2.iterations), np.asarray(info1.iterations))


def test_concrete_controller_steps_compile_once():
    """Un-jitted ticks run one cached program (op by op a tick took 6.5 s on this CPU), with the jitted
    tick's torques. (`init`'s arrays are uncommitted to a device and a tick's are committed, which jit
    keys apart: the second tick compiles once more, then none does.)"""
    import jax

    from wbqp_jax.control import controller as C
    from wbqp_jax.control.behaviours import default_controller
    from wbqp_jax.control.sim import initial_data

    robot = humanoid()
    d = initial_data(robot)
    ctrl = default_controller(robot)
    st0 = ctrl.init(d)
    st1, tau1, _ = C.controller_step(ctrl, st0, d, ctrl.hold_targets(d))
    st2, _, _ = C.controller_step(ctrl, st1, d, ctrl.hold_targets(d))
    size = C._controller_program._cache_size()
    for _ in range(2):
        st2, _, info2 = C.controller_step(ctrl, st2, d, ctrl.hold_targets(d))
    assert C._controller_program._cache_size() == size
    assert not bool(info2.qp_failed)
    _, tau_jit, _ = jax.jit(lambda st, d: C.controller_step(ctrl, st, d, ctrl.hold_targets(d)))(st0, d)
    np.testing.assert_allclose(tau1, tau_jit, atol=1e-6)
