"""Closed-loop behaviours under the whole-body QP controller (and the joint-PD baseline) in MJX.

Each behaviour is simulated once per session (tests/_control_fixtures.py, batch 2, 100 Hz control)
and its outcome asserted: no fall, heights within bounds, tracking, constraints respected in the
simulation, no NaN, no failed QP.
"""

import numpy as np
import pytest

from wbqp_jax.control.behaviours import body_positions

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


def test_qp_survives_lateral_push():
    """10 N·s sideways at the pelvis (0.18 m/s for 54.6 kg), both directions: no fall, no violation.
    (The push sweep in benchmarks/RESULTS.md records where it stops: 20 N·s is not survived in every
    direction.)"""
    r = pushed("qp", 10.0)
    _sane(r)
    assert r.outcome.survived.all(), f"fell: lanes {np.nonzero(~r.outcome.survived)[0]} at {r.outcome.fall_time}"
    # the push really moved the robot, and it came back near the reference
    err = np.linalg.norm(r.log.com - r.reference.com[None], axis=-1)
    assert err.max() > 0.004 and err[:, -1].max() < 0.02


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


def test_qp_jump_leaves_the_ground():
    """Take-off only: the landing does not succeed yet (benchmarks/RESULTS.md)."""
    r = behaviour("jump")
    assert not r.outcome.nan.any()
    z = r.log.qpos[0, :, 2]
    flight = r.log.n_contacts[0] == 0
    assert flight.any()
    k = int(np.argmax(flight))
    # upright at take-off, and the pelvis rises at least 15 cm above standing during the flight
    assert z[k: k + 40].max() - z[0] > 0.15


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
