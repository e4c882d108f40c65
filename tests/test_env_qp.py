"""The env over the QP action layer (the whole-body controller inside `step`): Gymnasium and SB3
checkers, per-env QP status in infos, a = 0 reproducing the scripted controller, action layout."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.factory import compiled
from envs.gym_env import HumanoidGymEnv
from envs.sb3 import JaxVecEnv
from tests._env_fixtures import TINY_QP
from wbqp_jax import Status
from wbqp_jax.control.controller import controller_step, targets_from_reference


@pytest.fixture(scope="module")
def single():
    env = HumanoidGymEnv(TINY_QP)
    yield env
    env.close()


def test_qp_env_passes_gymnasium_and_sb3_checkers(single):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error", category=UserWarning)
        gym_check(single, skip_render_check=True)
        sb3_check(single, warn=True, skip_render_check=True)


def test_action_layout_is_the_documented_one(single):
    layer = single.core.layer
    assert single.action_space.shape == (9,)
    assert layer.describe() == {
        "com": (0, 3, TINY_QP.qp.com_scale),
        "pelvis": (3, 3, TINY_QP.qp.torso_scale),
        "torso": (6, 3, TINY_QP.qp.torso_scale),
    }


def test_zero_action_is_the_scripted_controller(single):
    """a = 0 gives exactly the torque of the closed-loop controller on its standing reference."""
    fns = compiled(TINY_QP)
    layer = fns.env.layer
    s = fns.reset(jax.random.PRNGKey(0))
    d = s.data
    _, tau_ref, _ = jax.jit(lambda st, d: controller_step(layer.ctrl, st, d, targets_from_reference(layer.ctrl, layer.ref0, d)))(
        s.info["layer"], d
    )
    out = jax.jit(lambda c, d, a: layer.apply(fns.env.robot, d, c, a, jnp.zeros(3)))(s.info["layer"], d, jnp.zeros(9))
    # equal to the interior point's tolerance (1e-6): the two programs are compiled separately
    np.testing.assert_allclose(out.tau, tau_ref, rtol=1e-5, atol=1e-5)
    out2 = jax.jit(lambda c, d, a: layer.apply(fns.env.robot, d, c, a, jnp.zeros(3)))(
        s.info["layer"], d, jnp.zeros(9).at[0].set(1.0)
    )
    assert float(jnp.max(jnp.abs(out2.tau - tau_ref))) > 1e-3  # the action reaches the torques


def test_qp_status_per_env_in_infos_and_steps_are_finite():
    vec = JaxVecEnv(2, TINY_QP, seed=0)
    obs = vec.reset()
    rng = np.random.default_rng(0)
    for _ in range(TINY_QP.episode_length):
        obs, rew, dones, infos = vec.step(rng.uniform(-1, 1, size=(2, 9)).astype(np.float32))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
        for info in infos:
            assert info["qp_status"] in {int(s) for s in Status}
            assert isinstance(info["qp_failed"], bool)
    assert dones.all()
    assert all("terminal_observation" in info for info in infos)


def test_walk_action_layout_adds_feet_and_contacts():
    from envs.config import QPActionConfig, Task
    from envs.factory import humanoid_robot
    from envs.qp_layer import QPLayer

    layer = QPLayer(humanoid_robot(), QPActionConfig(), Task.WALK)
    lay = layer.describe()
    assert layer.action_size == 23
    assert [k for k in lay] == ["com", "pelvis", "torso", "foot_0", "foot_1", "contact"]
    assert lay["foot_0"][:2] == (9, 6) and lay["foot_1"][:2] == (15, 6) and lay["contact"][:2] == (21, 2)
    # a = 0 keeps both feet loaded; a_contact < -0.5 lifts that foot
    from wbqp_jax.control.sim import initial_data

    data = initial_data(humanoid_robot().robot)
    ref = layer._reference(data, jnp.zeros(23).at[22].set(-1.0), jnp.array([0.3, 0.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(ref.contact), [1.0, 0.0])
    np.testing.assert_allclose(np.asarray(ref.com_vel), [0.3, 0.0, 0.0])
