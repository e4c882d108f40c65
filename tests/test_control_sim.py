"""Closed-loop building blocks that need no controller compile: pushes, references, metrics."""

import jax.numpy as jnp
import numpy as np
import pytest

from wbqp_jax.control import references as R
from wbqp_jax.control.metrics import base_tilt, outcome
from wbqp_jax.control.sim import Push, TickLog

from _control_fixtures import humanoid


def test_push_force_integrates_to_impulse():
    p = Push.make([30.0, -10.0, 0.0], t_start=0.5, duration=0.1)
    dt = 1e-4
    t = jnp.arange(0.0, 1.0, dt)
    F = jnp.stack([p.force(tt) for tt in t[::10]])  # coarse grid for speed
    assert np.allclose(np.asarray(F.sum(0)) * dt * 10, [30.0, -10.0, 0.0], atol=0.5)
    assert np.allclose(np.asarray(p.force(jnp.asarray(0.49))), 0.0)
    assert np.allclose(np.asarray(p.force(jnp.asarray(0.55))), [300.0, -100.0, 0.0])
    assert np.allclose(np.asarray(p.force(jnp.asarray(0.61))), 0.0)


def test_push_rejects_bad_input():
    with pytest.raises(ValueError, match="3-vector"):
        Push.make([1.0, 2.0])
    with pytest.raises(ValueError, match="positive"):
        Push.make(10.0, duration=0.0)


def test_min_jerk_boundary_conditions():
    s, ds, dds = R.min_jerk(np.array([0.0, 0.5, 1.0]))
    assert np.allclose(s, [0.0, 0.5, 1.0]) and np.allclose(ds[[0, 2]], 0.0) and np.allclose(dds[[0, 2]], 0.0)


def _fd_consistent(x, v, dt, tol):
    """Central differences of x match v (interior ticks)."""
    fd = (x[2:] - x[:-2]) / (2 * dt)
    return np.max(np.abs(fd - v[1:-1])) < tol


def test_sway_and_squat_references():
    geo = R.standing_geometry(humanoid())
    dt = 0.01
    sw = R.sway(geo, 4.0, dt, amplitude=0.04, frequency=0.5)
    c = np.asarray(sw.com)
    assert np.isclose(np.max(c[:, 1] - geo.com[1]), 0.04, atol=2e-3)
    assert np.allclose(c[:, [0, 2]], geo.com[[0, 2]])
    assert _fd_consistent(c, np.asarray(sw.com_vel), dt, 2e-3)
    # the min-jerk ramp has a jerk step at its end: central differences err by ~jerk·dt/4 there
    assert _fd_consistent(np.asarray(sw.com_vel), np.asarray(sw.com_acc), dt, 8e-2)
    sq = R.squat(geo, 4.0, dt, depth=0.04)
    assert np.isclose(np.min(np.asarray(sq.com)[:, 2] - geo.com[2]), -0.04, atol=2e-3)
    assert np.all(np.asarray(sw.contact) == 1.0)


def test_walk_plan_is_lipm_consistent():
    geo = R.standing_geometry(humanoid())
    dt = 0.01
    ref, plan = R.walk(geo, dt, speed=0.5, n_steps=6)
    assert np.isclose(plan.step_length, 0.5 * 0.5)
    com, vel, acc = (np.asarray(x) for x in (ref.com, ref.com_vel, ref.com_acc))
    assert _fd_consistent(com[:, :2], vel[:, :2], dt, 0.03)
    # LIPM: c̈ = ω² (c − p) with the planned ZMP
    omega2 = 9.81 / (geo.com[2] - geo.ground)
    assert np.allclose(acc[:, :2], omega2 * (com[:, :2] - plan.zmp), atol=1e-9)
    # the walk ends at rest between the feet, having covered the footsteps
    assert abs(com[-1, 0] - plan.footsteps[-1, 0]) < 0.05 and np.linalg.norm(vel[-1]) < 0.05
    contact = np.asarray(ref.contact)
    assert np.all(contact.sum(1) >= 1)  # never both feet in the air
    assert (contact.sum(1) == 1).any()
    # the swing foot rises by the step height and lands where planned
    feet = np.asarray(ref.feet)
    assert np.isclose(feet[:, :, 2].max() - geo.feet[:, 2].max(), 0.05, atol=2e-3)
    assert np.isclose(feet[-1, :, 0].max(), plan.footsteps[:, 0].max())


def test_jump_reference_phases():
    geo = R.standing_geometry(humanoid())
    dt = 0.01
    ref, plan = R.jump(geo, dt, apex=0.2)
    # take-off near standing height (push over the crouch depth, rounded to whole ticks), apex 0.2 m
    # above the standing COM; the push ends on a tick
    assert abs(plan.z_takeoff - geo.com[2]) < 5e-3
    assert np.isclose(plan.v_takeoff, np.sqrt(2 * 9.81 * (0.2 + geo.com[2] - plan.z_takeoff)))
    assert np.isclose(plan.t_takeoff / dt, round(plan.t_takeoff / dt))
    t = np.arange(ref.n_ticks) * dt
    contact = np.asarray(ref.contact)
    assert np.all(contact[t < plan.t_takeoff - 0.011] == 1.0) and np.all(contact[t > plan.t_takeoff + 0.011] == 0.0)
    assert np.any(np.asarray(ref.sense_contact) == 1.0)
    z, vz = np.asarray(ref.com)[:, 2], np.asarray(ref.com_vel)[:, 2]
    assert np.isclose(vz.max(), plan.v_takeoff, atol=0.2)
    assert np.isclose(z.max() - geo.com[2], 0.2, atol=2e-3)
    # angular-momentum task on while the feet push, off in flight; foot tasks off from take-off on
    mw, fw = np.asarray(ref.momentum_weight), np.asarray(ref.foot_weight)
    assert np.all(mw[t < plan.t_takeoff] == 1.0) and np.all(mw[t >= plan.t_takeoff] == 0.0)
    assert np.all(fw[t < plan.t_takeoff] == 1.0) and np.all(fw[t >= plan.t_takeoff] == 0.0)
    # the landing dip continues the fall smoothly (no velocity step), bottoms out, and returns to standing
    assert _fd_consistent(z, vz, dt, 0.1)
    land = t >= plan.t_land_expected
    assert np.isclose(vz[land][0], -plan.v_takeoff, atol=0.3)
    assert -0.12 < z[land].min() - geo.com[2] < -0.04 and abs(z[-1] - geo.com[2]) < 0.01
    with pytest.raises(ValueError, match="apex"):
        R.jump(geo, dt, apex=0.05, crouch=0.1, push_height=0.2)


def test_controller_momentum_task_option():
    """`momentum=True` adds the angular-momentum task to the COM level; the default stack is unchanged."""
    from wbqp_jax.control.controller import WholeBodyController

    robot = humanoid()
    plain = WholeBodyController.create(robot)
    ctrl = WholeBodyController.create(robot, momentum=True)
    assert "angular_momentum" not in plain.task_dims() and plain.momentum is None
    assert ctrl.stack.levels[1] == ("com", "angular_momentum") and ctrl.task_dims()["angular_momentum"] == 3
    with pytest.raises(ValueError, match="angular_momentum"):
        WholeBodyController.create(robot, momentum=True, levels=plain.stack.levels)


def test_weight_shift_schedule():
    geo = R.standing_geometry(humanoid())
    ref = R.weight_shift(geo, 0.01, stance=0)
    contact = np.asarray(ref.contact)
    lifted = contact[:, 1] == 0.0
    assert lifted.any() and np.all(contact[:, 0] == 1.0)
    feet = np.asarray(ref.feet)
    assert np.isclose(feet[:, 1, 2].max() - geo.feet[1, 2], 0.05)
    com = np.asarray(ref.com)
    # over the stance foot while the other one is up; back at the start at the end
    assert np.all(np.abs(com[lifted, 1] - geo.feet[0, 1]) < 0.02)
    assert np.allclose(com[-1], geo.com, atol=1e-6)
    with pytest.raises(ValueError):
        R.weight_shift(geo, 0.01, stance=5)


def test_outcome_detects_falls_and_violations():
    n = 10
    q0 = np.zeros(37)
    q0[2], q0[3] = 1.0, 1.0
    qpos = np.tile(q0, (2, n, 1))
    qpos[1, 5:, 2] = 0.3  # lane 1 falls at tick 5
    tau = np.zeros((2, n, 30))
    tau[0, 3, 4] = 105.0  # 5 N·m over a 100 N·m limit
    log = TickLog(t=np.tile(np.arange(n) * 0.01, (2, 1)), qpos=qpos, qvel=np.zeros((2, n, 36)),
                  com=np.zeros((2, n, 3)), tau_cmd=tau, tau_applied=tau, friction_ratio=np.full((2, n), 0.2),
                  normal_force=np.zeros((2, n)), n_contacts=np.zeros((2, n), int))
    o = outcome(log, tau_min=-100 * np.ones(30), tau_max=100 * np.ones(30), mu_sim=1.0, mu_qp=0.7,
                qp_failed=np.zeros((2, n), bool))
    assert o.survived.tolist() == [True, False]
    assert np.isclose(o.fall_time[1], 0.05)
    assert np.isclose(o.torque_violation[0], 5.0) and o.torque_violation[1] == 0.0
    assert np.allclose(o.friction_violation, 0.2 - 1.0)
    q = np.zeros((1, 7))
    q[0, 3:] = [np.cos(0.25), np.sin(0.25), 0, 0]  # 0.5 rad about x
    assert np.isclose(base_tilt(q)[0], 0.5)
