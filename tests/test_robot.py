"""The embedded humanoid model and the robot loader."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _robot_fixtures as fx
from wbqp_jax.robots import HUMANOID30_XML, BoxCorners, load_robot


@pytest.fixture(scope="module")
def robot():
    return fx.humanoid()


# ---- the embedded humanoid ------------------------------------------------------------------------


def test_humanoid_sizes_and_joints(robot):
    mm = robot.mj_model
    assert (robot.nq, robot.nv, robot.nu, robot.N_J) == (37, 36, 30, 30)
    assert (robot.N_S, robot.N_P, robot.N_F) == (2, 4, 4)
    assert robot.support_names == ("left_foot", "right_foot")
    hinge = [j for j in range(mm.njnt) if mm.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinge) == 30 and mm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    # every hinge is actuated, once, with a motor of gear 1 so that ctrl = tau
    assert sorted(robot.actuated_dofs) == sorted(int(mm.jnt_dofadr[j]) for j in hinge)
    np.testing.assert_array_equal(robot.ctrl_per_tau, np.ones(30))
    np.testing.assert_array_equal(robot.S[:, 6:], np.eye(30))
    assert np.all(robot.S[:, :6] == 0)
    groups = {"hip": 6, "knee": 2, "ankle": 4, "waist": 3, "shoulder": 6, "elbow": 2, "wrist": 6, "neck": 1}
    for key, n in groups.items():
        assert sum(key in j for j in robot.actuated_joints) == n, key


def test_humanoid_masses_inertias_limits(robot):
    mm = robot.mj_model
    total = mm.body_subtreemass[robot.root_body_id]
    assert 40.0 <= total <= 70.0
    for b in range(1, mm.nbody):
        I = mm.body_inertia[b]
        assert mm.body_mass[b] >= 0.2 and np.all(I > 0), mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_BODY, b)
        assert I[0] + I[1] >= I[2] and I[1] + I[2] >= I[0] and I[0] + I[2] >= I[1]  # physical inertia
    # joint limits everywhere, torque limits symmetric and sane, damping/armature small but nonzero
    assert np.all(mm.jnt_limited[1:] == 1) and np.all(mm.jnt_range[1:, 0] < mm.jnt_range[1:, 1])
    np.testing.assert_array_equal(robot.tau_min, -robot.tau_max)
    assert np.all(robot.tau_max >= 10.0) and np.all(robot.tau_max <= 300.0)
    np.testing.assert_array_equal(mm.actuator_forcerange[:, 1], robot.tau_max)
    assert np.all(mm.actuator_forcelimited == 1) and np.all(mm.actuator_ctrllimited == 1)
    assert np.all((mm.dof_damping[6:] > 0) & (mm.dof_damping[6:] <= 1.0))
    assert np.all((mm.dof_armature[6:] > 0) & (mm.dof_armature[6:] <= 0.1))


def test_humanoid_contact_settings(robot):
    mm = robot.mj_model
    assert mm.opt.timestep == 0.002
    assert mm.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and mm.opt.impratio == 1.0
    assert mm.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON and mm.opt.iterations >= 4
    # no geom collides by contype/conaffinity: only the two explicit foot-floor pairs exist
    assert np.all(mm.geom_contype == 0) and np.all(mm.geom_conaffinity == 0)
    assert mm.npair == 2
    floor = mm.geom("floor").id
    pairs = {tuple(sorted((mm.pair_geom1[i], mm.pair_geom2[i]))) for i in range(mm.npair)}
    assert pairs == {tuple(sorted((mm.geom("left_foot").id, floor))), tuple(sorted((mm.geom("right_foot").id, floor)))}
    np.testing.assert_allclose(mm.pair_solref[:, 0], 2 * mm.opt.timestep)
    assert np.all(mm.pair_solimp[:, 0] >= 0.9) and np.all(mm.pair_solimp[:, 1] < 0.9999)  # float32-safe


def test_humanoid_keyframe_feet_flat_on_floor(robot):
    md = fx.mj_data(robot, robot.keyframe_qpos("stand"), np.zeros(robot.nv))
    mm = robot.mj_model
    corners = np.concatenate([md.xpos[s.body_id] + s.points @ md.xmat[s.body_id].reshape(3, 3).T for s in robot.supports])
    assert np.all(corners[:, 2] >= 0.0) and np.all(corners[:, 2] <= 1e-4)  # soles at z = 0, a hair above
    np.testing.assert_allclose(corners[:, 2], corners[0, 2], atol=1e-9)  # flat
    q = robot.keyframe_qpos("stand")[7:]
    assert np.all(q >= mm.jnt_range[1:, 0]) and np.all(q <= mm.jnt_range[1:, 1])
    knees = [robot.actuated_qpos[robot.actuator_index(j)] for j in ("left_knee", "right_knee")]
    assert np.all(robot.keyframe_qpos("stand")[knees] > 0.2)  # knees bent
    # the COM projects inside the support polygon (between heels and toes, between the feet)
    com = md.subtree_com[robot.root_body_id]
    assert corners[:, 0].min() < com[0] < corners[:, 0].max() and corners[:, 1].min() < com[1] < corners[:, 1].max()
    # the box-plane collision produces exactly the lattice: 4 contacts per foot at the corners
    md.qpos[2] -= 1e-4
    mujoco.mj_forward(mm, md)
    assert md.ncon == 8
    cpos = np.array([md.contact[i].pos for i in range(md.ncon)])
    for p in corners:
        assert np.min(np.linalg.norm(cpos[:, :2] - p[:2], axis=1)) < 1e-6


def test_humanoid_lattice_is_sole_corners(robot):
    mm = robot.mj_model
    for s in robot.supports:
        g = mm.geom(s.name).id
        assert mm.geom_bodyid[g] == s.body_id
        half, pos = mm.geom_size[g], mm.geom_pos[g]
        expect = np.array([pos + np.array([sx * half[0], sy * half[1], -half[2]]) for sx in (-1, 1) for sy in (-1, 1)])
        np.testing.assert_allclose(s.points, expect, atol=1e-12)


def _simulate_stand(robot, seconds):
    mm = robot.mj_model
    md = mujoco.MjData(mm)
    mujoco.mj_resetDataKeyframe(mm, md, mm.key("stand").id)
    mujoco.mj_forward(mm, md)
    q0 = md.qpos.copy()
    feet0 = md.xpos[list(robot.support_body_ids)].copy()
    kp, kd = fx.stand_gains(robot)
    tau_g = fx.floating_base_gravity_comp(robot, md)
    qa, va = np.asarray(robot.actuated_qpos), np.asarray(robot.actuated_dofs)
    for _ in range(int(round(seconds / robot.dt))):
        tau = tau_g + kp * (q0[qa] - md.qpos[qa]) - kd * md.qvel[va]
        md.ctrl[:] = robot.tau_to_ctrl(np.clip(tau, robot.tau_min, robot.tau_max))
        mujoco.mj_step(mm, md)
        assert np.all(np.isfinite(md.qacc))
    return q0, feet0, md


def test_humanoid_stands_two_seconds_c_mujoco(robot):
    """PD + quasi-static gravity compensation from the keyframe: stands still, feet do not slip."""
    q0, feet0, md = _simulate_stand(robot, 2.0)
    assert np.abs(md.qpos[:3] - q0[:3]).max() < 0.01
    dquat = np.zeros(3)
    mujoco.mju_subQuat(dquat, md.qpos[3:7], q0[3:7])
    assert np.linalg.norm(dquat) < 0.02
    assert np.abs(md.qpos[7:] - q0[7:]).max() < 0.03
    assert np.abs(md.xpos[list(robot.support_body_ids)] - feet0).max() < 2e-3  # no slip / no sinking
    assert np.abs(md.qvel).max() < 0.05  # came to rest
    assert md.ncon == 8  # both feet flat: four corners each


def test_humanoid_mjx_model_steps_like_c(robot):
    """put_model works and 0.2 s of MJX stepping (same controller, float64) tracks C MuJoCo."""
    mm = robot.mj_model
    md = mujoco.MjData(mm)
    mujoco.mj_resetDataKeyframe(mm, md, mm.key("stand").id)
    mujoco.mj_forward(mm, md)
    q0 = md.qpos.copy()
    kp, kd = fx.stand_gains(robot)
    tau_g = fx.floating_base_gravity_comp(robot, md)
    qa, va = np.asarray(robot.actuated_qpos), np.asarray(robot.actuated_dofs)
    n = 100

    @jax.jit
    def rollout(m, d):
        def body(d, _):
            tau = tau_g + kp * (q0[qa] - d.qpos[qa]) - kd * d.qvel[va]
            d = d.replace(ctrl=jnp.clip(tau, robot.tau_min, robot.tau_max) * robot.ctrl_per_tau)
            d = mjx.step(m, d)
            return d, None

        return jax.lax.scan(body, d, None, length=n)[0]

    d = mjx.make_data(robot.m).replace(qpos=jnp.asarray(q0))
    d = rollout(robot.m, d)
    for _ in range(n):
        tau = tau_g + kp * (q0[qa] - md.qpos[qa]) - kd * md.qvel[va]
        md.ctrl[:] = np.clip(tau, robot.tau_min, robot.tau_max)
        mujoco.mj_step(mm, md)
    assert np.all(np.isfinite(np.asarray(d.qpos)))
    assert np.abs(np.asarray(d.qpos)[:3] - q0[:3]).max() < 0.01
    np.testing.assert_allclose(np.asarray(d.qpos), md.qpos, atol=2e-3)


# ---- the loader on other models -------------------------------------------------------------------


def test_gym_humanoid_loads():
    r = fx.gym_humanoid()
    mm = r.mj_model
    assert (r.nv, r.N_J, r.N_S, r.N_P) == (23, 17, 2, 4)
    gear = mm.actuator_gear[:, 0]
    np.testing.assert_allclose(r.tau_max, 0.4 * gear)  # ctrlrange ±0.4 times gear
    np.testing.assert_allclose(r.tau_to_ctrl(r.tau_max), np.full(17, 0.4))
    np.testing.assert_array_equal(r.lattice, np.broadcast_to(fx.GYM_FOOT_LATTICE, (2, 4, 3)))
    assert mm.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON  # override applied before put_model


_BOX_BOT = """
<mujoco model="boxbot">
  <worldbody>
    <body name="base" pos="0 0 0.5">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="5"/>
      <body name="leg" pos="0 0 -0.2">
        <joint name="hinge" axis="0 1 0" range="-1 1"/>
        <geom name="sole" type="box" size="0.1 0.05 0.02" pos="0 0 -0.1" euler="90 0 0" mass="1"/>
        <geom name="shin" type="capsule" fromto="0 0 0 0 0 -0.08" size="0.02" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m" joint="hinge" gear="20" ctrlrange="-1 1" forcerange="-0.5 0.5"/>
  </actuator>
</mujoco>
"""


def test_loader_geom_support_and_rotated_box_sole():
    """A support named by geom; the sole is the box face that points down (here the box's local ±y face, half size 0.05)."""
    r = load_robot(_BOX_BOT, supports=("sole",), lattice=BoxCorners())
    assert r.supports[0].body == "leg" and r.N_P == 4
    md = fx.mj_data(r, r.mj_model.qpos0, np.zeros(r.nv))
    s = r.supports[0]
    world = md.xpos[s.body_id] + s.points @ md.xmat[s.body_id].reshape(3, 3).T
    g = r.mj_model.geom("sole").id
    # the four corners are the lowest points of the box: z = center − half height along world z
    np.testing.assert_allclose(world[:, 2], md.geom_xpos[g][2] - 0.05, atol=1e-12)
    assert np.ptp(world[:, 0]) == pytest.approx(0.2) and np.ptp(world[:, 1]) == pytest.approx(0.04)
    # limits: min(ctrlrange × gear, forcerange × gear) = ±10
    np.testing.assert_allclose(r.tau_max, [10.0])
    np.testing.assert_allclose(r.ctrl_per_tau, [1 / 20])


def _actuator_torque(r, ctrl, qpos, qvel):
    """C MuJoCo's joint torque at the actuated dof for `ctrl` at state (qpos, qvel)."""
    md = mujoco.MjData(r.mj_model)
    md.qpos[:], md.qvel[:], md.ctrl[:] = qpos, qvel, ctrl
    mujoco.mj_forward(r.mj_model, md)
    return md.qfrc_actuator[list(r.actuated_dofs)]


_SERVO_BOT = _BOX_BOT.replace('<motor name="m"', '<position name="m" kp="40" kv="3"')


@pytest.mark.parametrize("servo", ["position", "velocity"])
def test_servos_convert_to_motors(servo):
    """A servo is refused with a hint; with servos="convert" ctrl = tau_to_ctrl(tau) applies tau at any state."""
    xml = _SERVO_BOT if servo == "position" else _BOX_BOT.replace('<motor name="m"', '<velocity name="m" kv="7"')
    with pytest.raises(ValueError, match="servos='convert'"):
        load_robot(xml, supports=("sole",), lattice=BoxCorners())
    given = mujoco.MjModel.from_xml_string(xml)
    r = load_robot(given, supports=("sole",), lattice=BoxCorners(), servos="convert")
    assert given.actuator_biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE  # the caller's model is untouched
    np.testing.assert_allclose([r.tau_min[0], r.tau_max[0]], [-10.0, 10.0])  # forcerange × gear
    rng = np.random.default_rng(0)
    for tau in (-10.0, -3.7, 0.0, 6.2, 10.0):
        qpos = r.mj_model.qpos0.copy()
        qpos[7] = rng.uniform(-0.8, 0.8)
        qvel = rng.normal(size=r.nv)
        np.testing.assert_allclose(_actuator_torque(r, r.tau_to_ctrl(np.array([tau])), qpos, qvel), [tau],
                                   atol=1e-12)
    # the MJX model is the converted one too
    d = mjx.forward(r.m, mjx.make_data(r.m).replace(ctrl=jnp.asarray(r.tau_to_ctrl(np.array([4.0])))))
    np.testing.assert_allclose(np.asarray(d.qfrc_actuator)[list(r.actuated_dofs)], [4.0], atol=1e-9)


def test_servo_without_forcerange_is_refused():
    xml = _SERVO_BOT.replace(' forcerange="-0.5 0.5"', "")
    with pytest.raises(ValueError, match="no forcerange"):
        load_robot(xml, supports=("sole",), lattice=BoxCorners(), servos="convert")
    with pytest.raises(ValueError, match="servos must be"):
        load_robot(_BOX_BOT, supports=("sole",), lattice=BoxCorners(), servos="motors")


def test_joint_actuatorfrcrange_limits_the_torque():
    """MuJoCo clips a joint's actuator force to its actuatorfrcrange: the QP's torque bounds must too."""
    tight = _BOX_BOT.replace('range="-1 1"/>', 'range="-1 1" actuatorfrcrange="-3 4"/>')
    r = load_robot(tight, supports=("sole",), lattice=BoxCorners())
    np.testing.assert_allclose([r.tau_min[0], r.tau_max[0]], [-3.0, 4.0])
    q0, v0 = r.mj_model.qpos0, np.zeros(r.nv)
    # inside the range the torque is applied, beyond it MuJoCo clips at the bound the robot reports
    np.testing.assert_allclose(_actuator_torque(r, r.tau_to_ctrl(np.array([3.5])), q0, v0), [3.5], atol=1e-12)
    np.testing.assert_allclose(_actuator_torque(r, r.tau_to_ctrl(np.array([8.0])), q0, v0), [4.0], atol=1e-12)
    # a motor without ctrl/force limits is limited by the joint's range alone
    free = tight.replace(' ctrlrange="-1 1" forcerange="-0.5 0.5"', ' ctrllimited="false"')
    r = load_robot(free, supports=("sole",), lattice=BoxCorners())
    np.testing.assert_allclose([r.tau_min[0], r.tau_max[0]], [-3.0, 4.0])


def test_option_overrides_leave_a_passed_model_alone():
    given = mujoco.MjModel.from_xml_string(_BOX_BOT)
    r = load_robot(given, supports=("sole",), lattice=BoxCorners(), option_overrides={"timestep": 0.004})
    assert r.mj_model.opt.timestep == 0.004 and given.opt.timestep == 0.002


@pytest.mark.parametrize("key, value, message", [
    ("timestep", "fast", r"option_overrides\['timestep'\]='fast' is invalid: mj_model.opt.timestep takes float"),
    ("timestep", float("nan"), r"timestep takes float .*must be finite"),
    ("solver", "newton", r"opt.solver takes int .*mujoco.mjtSolver.mjSOL_NEWTON"),
    ("gravity", (0.0, -9.81), r"opt.gravity takes an array of shape \(3,\)"),
    ("timestp", 0.001, r"unknown MuJoCo option 'timestp'; valid options: .*'timestep'"),
])
def test_bad_option_overrides_say_what_the_option_takes(key, value, message):
    with pytest.raises(ValueError, match=message):
        load_robot(_BOX_BOT, supports=("sole",), lattice=BoxCorners(), option_overrides={key: value})


def test_loader_explicit_lattice_per_support():
    pts = np.random.default_rng(0).normal(size=(2, 3, 3)) * 0.05
    r = load_robot(HUMANOID30_XML, supports=("left_foot", "right_foot"), lattice=pts)
    np.testing.assert_array_equal(r.lattice, pts)
    assert r.N_P == 3


def test_standing_qpos_rejects_bad_configurations():
    r = fx.humanoid()
    with pytest.raises(ValueError, match=rf"qpos must be {r.nq} finite numbers \(nq\), got shape \(3,\)"):
        r.standing_qpos(np.zeros(3))
    with pytest.raises(ValueError, match=r"non-finite entries"):
        r.standing_qpos(np.full(r.nq, np.nan))


def test_loader_unknown_names_list_valid_ones():
    with pytest.raises(ValueError, match=r"unknown support 'left_fot'.*valid bodies: .*'left_foot'.*valid geoms"):
        load_robot(HUMANOID30_XML, supports=("left_fot", "right_foot"), lattice=BoxCorners())
    with pytest.raises(ValueError, match=r"unknown geom 'nope'.*valid geom names"):
        load_robot(HUMANOID30_XML, supports=("left_foot", "right_foot"), lattice=BoxCorners(geoms=("nope", "right_foot")))
    with pytest.raises(ValueError, match=r"unknown keyframe 'stnad'.*\['stand'\]"):  # explicit lattice too
        load_robot(HUMANOID30_XML, supports=("left_foot", "right_foot"), lattice=np.zeros((1, 3)), reference_key="stnad")
    r = fx.humanoid()
    with pytest.raises(ValueError, match=r"unknown keyframe 'crouch'.*\['stand'\]"):
        r.keyframe_qpos("crouch")
    with pytest.raises(ValueError, match=r"unknown actuator or actuated joint 'left_toe'.*left_knee"):
        r.actuator_index("left_toe")
    with pytest.raises(ValueError, match=r"unknown body 'hed'.*'head'"):
        r.body_id("hed")


def test_loader_rejects_bad_models_and_lattices():
    with pytest.raises(ValueError, match="0 box geoms"):
        load_robot(fx.GYM_HUMANOID_XML, supports=("left_foot",), lattice=BoxCorners(),
                   option_overrides={"solver": mujoco.mjtSolver.mjSOL_NEWTON})
    with pytest.raises(ValueError, match="PGS"):
        load_robot(fx.GYM_HUMANOID_XML, supports=("left_foot",), lattice=fx.GYM_FOOT_LATTICE)
    with pytest.raises(ValueError, match="shape"):
        load_robot(HUMANOID30_XML, supports=("left_foot", "right_foot"), lattice=np.zeros((3, 4, 3)))
    with pytest.raises(ValueError, match="finite"):
        load_robot(HUMANOID30_XML, supports=("left_foot", "right_foot"), lattice=np.full((4, 3), np.nan))
    with pytest.raises(ValueError, match="free joint"):
        load_robot(_BOX_BOT.replace("<freejoint/>", ""), supports=("sole",), lattice=BoxCorners())
    with pytest.raises(ValueError, match="motor-like"):
        load_robot(_BOX_BOT.replace("<motor", "<position kp=\"10\"").replace(' forcerange="-0.5 0.5"', ""),
                   supports=("sole",), lattice=BoxCorners())
    with pytest.raises(ValueError, match="no torque limit"):
        load_robot(_BOX_BOT.replace(' ctrlrange="-1 1" forcerange="-0.5 0.5"', ' ctrllimited="false"'),
                   supports=("sole",), lattice=BoxCorners())
    with pytest.raises(ValueError, match="n_faces"):
        load_robot(HUMANOID30_XML, supports=("left_foot", "right_foot"), lattice=BoxCorners(), n_faces=2)
    with pytest.raises(ValueError, match="no MJCF file"):
        load_robot("/nonexistent/robot.xml", supports=("a",), lattice=BoxCorners())
    with pytest.raises(ValueError, match="sequence of geom names"):
        BoxCorners(geoms="left_sole")  # read as 9 one-letter names before


def test_keyframeless_robot_starts_on_the_floor():
    """Without a keyframe, `keyframe_qpos()` is `qpos0` moved vertically until the lowest lattice point
    rests on the highest world plane (here at z = 0.3, with the feet built 0.725 m above it), joint angles
    kept; a model with keyframes still gets its first one."""
    xml = fx._quadruped_xml()
    xml = xml[:xml.index("  <keyframe>")] + "</mujoco>"
    xml = xml.replace('<body name="trunk" pos="0 0 0.425">', '<body name="trunk" pos="0 0 1.425">')
    xml = xml.replace('<geom name="floor" type="plane"', '<geom name="floor" type="plane" pos="0 0 0.3"')
    r = load_robot(xml, supports=("fl_foot", "fr_foot", "hl_foot", "hr_foot"), lattice=np.zeros((1, 3)))
    q, q0 = r.keyframe_qpos(), r.mj_model.qpos0
    np.testing.assert_allclose(q[2], q0[2] - 0.725, atol=1e-12)  # foot centres at 1.425 − 0.4 → 0.3
    np.testing.assert_array_equal(np.delete(q, 2), np.delete(q0, 2))
    md = fx.mj_data(r, q, np.zeros(r.nv))
    assert min(md.xpos[b][2] for b in r.support_body_ids) == pytest.approx(0.3, abs=1e-12)
    h = fx.humanoid()
    np.testing.assert_array_equal(h.keyframe_qpos(), h.mj_model.key_qpos[0])
    # `<size nkey="3"/>` makes unnamed keyframes equal to qpos0 (Gymnasium's humanoid.xml has 5): placeholders,
    # not a standing pose, so the robot is still set down on the floor
    sized = xml.replace("</mujoco>", '<size nkey="3"/></mujoco>')
    rp = load_robot(sized, supports=("fl_foot", "fr_foot", "hl_foot", "hr_foot"), lattice=np.zeros((1, 3)))
    assert rp.mj_model.nkey == 3
    np.testing.assert_allclose(rp.keyframe_qpos(), q, atol=1e-12)
