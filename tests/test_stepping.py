"""Capture steps (`envs.stepping`): trigger, landing, swing reference, and the layer's action layout."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import stepping
from envs.config import QPActionConfig, Task
from wbqp_jax.control.references import StandingGeometry, standing

GEO = StandingGeometry(com=np.array([0.02, 0.0, 0.97]), feet=np.array([[0.0, 0.1, 0.07], [0.0, -0.1, 0.07]]),
                       qpos=np.zeros(7), ground=0.0)
KW = dict(geo=GEO, step_time=0.3, gain=1.6, land_scale=0.15, max_step=0.45)
REF0 = standing(GEO, 0.01, 0.01).at(0)


def _advance(state, t, xi, trigger, land=np.zeros((2, 2))):
    return stepping.advance(state, jnp.asarray(t), jnp.asarray(xi, jnp.float64), jnp.asarray(trigger, jnp.float64),
                            jnp.asarray(land, jnp.float64), **KW)


def test_zero_action_never_steps_and_keeps_the_standing_reference():
    s0 = stepping.init_state(GEO, jnp.float64)
    s = _advance(s0, 0.5, [0.3, 0.2], [0.0, 0.5])  # far capture point, triggers at (not above) the threshold
    assert int(s.swing) == -1
    np.testing.assert_array_equal(np.asarray(s.feet_xy), GEO.feet[:, :2])
    ref = stepping.reference(s, 0.5, REF0, geo=GEO, step_time=0.3, height=0.05)
    for name in ("com", "feet", "feet_vel", "feet_acc", "contact"):
        np.testing.assert_allclose(np.asarray(getattr(ref, name)), np.asarray(getattr(REF0, name)), atol=1e-15)


def test_trigger_lifts_the_larger_foot_toward_the_capture_point():
    s0 = stepping.init_state(GEO, jnp.float64)
    c_ref = GEO.feet[:, :2].mean(0) + stepping.com_offset(GEO)
    xi = c_ref + np.array([0.1, 0.0])
    s = _advance(s0, 0.6, xi, [0.6, 0.9], land=[[0.0, 0.0], [0.0, 1.0]])
    assert int(s.swing) == 1
    expect = GEO.feet[1, :2] + 1.6 * np.array([0.1, 0.0]) + 0.15 * np.array([0.0, 1.0])
    np.testing.assert_allclose(np.asarray(s.land), expect, atol=1e-12)
    np.testing.assert_allclose(float(s.t_lift), 0.6)
    # a step is capped at max_step
    far = _advance(s0, 0.6, c_ref + np.array([2.0, 0.0]), [1.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(np.asarray(far.land) - GEO.feet[0, :2]), 0.45, atol=1e-12)
    # no new trigger during a swing; the foot lands after step_time, then may step again
    mid = _advance(s, 0.75, xi, [1.0, 0.0])
    assert int(mid.swing) == 1 and float(mid.t_lift) == pytest.approx(0.6)
    done = _advance(s, 0.9, xi, [0.0, 0.0])
    assert int(done.swing) == -1
    np.testing.assert_allclose(np.asarray(done.feet_xy[1]), expect, atol=1e-12)
    np.testing.assert_allclose(np.asarray(done.feet_xy[0]), GEO.feet[0, :2])
    again = _advance(done, 0.95, xi, [0.7, 0.0])
    assert int(again.swing) == 0
    # retargeting: early in the swing the landing follows the capture point, later it is frozen
    moved = xi + np.array([0.05, 0.0])
    early = stepping.advance(s, jnp.asarray(0.7), jnp.asarray(moved), jnp.zeros(2), jnp.asarray([[0.0, 0.0], [0.0, 1.0]]),
                             **KW, retarget=0.5)
    np.testing.assert_allclose(np.asarray(early.land), expect + 1.6 * np.array([0.05, 0.0]), atol=1e-12)
    np.testing.assert_allclose(np.asarray(early.start), GEO.feet[1, :2])
    late = stepping.advance(s, jnp.asarray(0.76), jnp.asarray(moved), jnp.zeros(2), jnp.zeros((2, 2)), **KW, retarget=0.5)
    np.testing.assert_allclose(np.asarray(late.land), expect, atol=1e-12)
    # the gate: no step while the capture point is within `gate` of the COM reference
    gated = stepping.advance(s0, jnp.asarray(0.6), jnp.asarray(xi), jnp.asarray([1.0, 0.0]), jnp.zeros((2, 2)),
                             **KW, gate=0.11)
    assert int(gated.swing) == -1
    assert int(stepping.advance(s0, jnp.asarray(0.6), jnp.asarray(xi), jnp.asarray([1.0, 0.0]), jnp.zeros((2, 2)),
                                **KW, gate=0.09).swing) == 0


def test_swing_reference_is_a_smooth_lift_and_moves_the_com_over_the_new_support():
    s0 = stepping.init_state(GEO, jnp.float64)
    c_ref = GEO.feet[:, :2].mean(0) + stepping.com_offset(GEO)
    s = _advance(s0, 0.6, c_ref + np.array([0.15, 0.0]), [1.0, 0.0])
    land = np.asarray(s.land)
    ref_at = jax.jit(lambda t: stepping.reference(s, t, REF0, geo=GEO, step_time=0.3, height=0.05))
    mid = ref_at(0.75)
    np.testing.assert_array_equal(np.asarray(mid.contact), [0.0, 1.0])
    feet = np.asarray(mid.feet)
    np.testing.assert_allclose(feet[0, :2], 0.5 * (GEO.feet[0, :2] + land), atol=1e-12)  # min-jerk midpoint
    np.testing.assert_allclose(feet[0, 2], GEO.feet[0, 2] + 0.05, atol=1e-12)  # bump peak
    np.testing.assert_allclose(feet[1], GEO.feet[1])  # the stance foot stays
    np.testing.assert_allclose(np.asarray(mid.com[:2]), 0.5 * (land + GEO.feet[1, :2]) + stepping.com_offset(GEO))
    # velocity and acceleration are the derivatives of the position (central differences)
    h = 1e-5
    for t in (0.65, 0.7, 0.8, 0.85):
        p = [np.asarray(ref_at(t + k * h).feet[0]) for k in (-1, 0, 1)]
        np.testing.assert_allclose(np.asarray(ref_at(t).feet_vel[0]), (p[2] - p[0]) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(np.asarray(ref_at(t).feet_acc[0]), (p[2] - 2 * p[1] + p[0]) / h**2, atol=2e-3)
    # at lift and at touchdown the foot is at rest on the ground
    for t in (0.6, 0.9):
        r = ref_at(t)
        np.testing.assert_allclose(np.asarray(r.feet_vel[0]), 0.0, atol=1e-12)
        np.testing.assert_allclose(float(r.feet[0, 2]), GEO.feet[0, 2], atol=1e-12)


def test_stepping_layer_layout_and_bad_configs():
    from envs.factory import humanoid_robot
    from envs.qp_layer import QPLayer

    layer = QPLayer(humanoid_robot(), QPActionConfig(stepping=True), Task.BALANCE)
    assert layer.action_size == 15
    lay = layer.describe()
    assert list(lay) == ["com", "pelvis", "torso", "trigger", "landing"]
    assert lay["trigger"][:2] == (9, 2) and lay["landing"] == (11, 4, 0.15)
    with pytest.raises(ValueError, match="balance task"):
        QPLayer(humanoid_robot(), QPActionConfig(stepping=True), Task.WALK)
    with pytest.raises(ValueError, match="step_time"):
        QPActionConfig(stepping=True, step_time=0.0)
    with pytest.raises(ValueError, match="step_gate"):
        QPActionConfig(stepping=True, step_gate=-1.0)
    with pytest.raises(ValueError, match="step_retarget"):
        QPActionConfig(stepping=True, step_retarget=1.5)


@pytest.fixture(scope="module")
def step_fns():
    import dataclasses

    from envs.factory import compiled
    from tests._env_fixtures import TINY_QP

    # no gate: the trigger test steps from quiet standing
    return compiled(TINY_QP), compiled(dataclasses.replace(TINY_QP, qp=QPActionConfig(stepping=True, step_gate=0.0)))


def test_stepping_env_at_zero_action_is_the_balance_env(step_fns):
    plain, step = step_fns
    s0, s1 = plain.reset(jax.random.PRNGKey(3)), step.reset(jax.random.PRNGKey(3))
    for _ in range(8):
        s0, s1 = plain.step(s0, jnp.zeros(9)), step.step(s1, jnp.zeros(15))
        assert int(s1.info["layer"].step.swing) == -1
    # the same controller on the same reference; only the compiled programs differ
    np.testing.assert_allclose(np.asarray(s1.data.qpos), np.asarray(s0.data.qpos), atol=1e-6)


def test_a_trigger_lifts_that_foot_in_the_simulation(step_fns):
    _, step = step_fns
    env = step.env
    foot = env.robot.robot.support_body_ids[0]
    s = step.reset(jax.random.PRNGKey(3))
    z0 = float(s.data.xpos[foot, 2])
    s = step.step(s, jnp.zeros(15).at[9].set(1.0))
    assert int(s.info["layer"].step.swing) == 0
    for _ in range(9):  # 0.1 s of the 0.3 s swing: the reference is 3.5 cm up at τ = 1/3
        s = step.step(s, jnp.zeros(15))
        assert float(s.info["qp_failed"]) == 0.0
    assert float(s.data.xpos[foot, 2]) - z0 > 0.01
    assert float(s.info["layer"].step.swing) == 0


def test_step_reflex_triggers_the_foot_away_from_the_motion():
    from train.evaluate import load_policy

    layout = {"com": (0, 3, 2.0), "pelvis": (3, 3, 4.0), "torso": (6, 3, 4.0), "trigger": (9, 2, np.nan),
              "landing": (11, 4, 0.15)}
    policy = load_policy("step_reflex", 15, layout)
    obs = np.zeros((3, 40), np.float32)
    obs[0, 4:6] = [0.5, 0.2]  # moving forward and toward +y: the right foot crosses
    obs[1, 4:6] = [0.0, -0.4]  # toward −y: the left foot
    obs[2, 4:6] = [0.1, 0.1]  # slow: no step
    a = policy(obs)
    assert a.shape == (3, 15) and a.dtype == np.float32
    np.testing.assert_array_equal(np.flatnonzero(a[0]), [10])
    np.testing.assert_array_equal(np.flatnonzero(a[1]), [9])
    assert not a[2].any()
    with pytest.raises(ValueError, match="capture steps"):
        load_policy("step_reflex", 9, {"com": (0, 3, 2.0)})
