"""Env shells over the pure core, on the joint-PD action layer (cheap to compile): checkers, seeding,
vector == single lane by lane, same-step autoreset, SB3 contract, action validation, reward terms,
QP-failure handling (with a deliberately failing layer). The QP action layer has `test_env_qp.py`."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.action_layers import LayerOutput
from envs.config import REWARD_TERMS
from envs.core import HumanoidEnv, next_episode_key
from envs.factory import compiled, humanoid_robot
from envs.gym_env import HumanoidGymEnv
from envs.sb3 import JaxVecEnv
from envs.vector_env import HumanoidVectorEnv
from tests._env_fixtures import TINY_PD
from wbqp_jax import Status

CFG = TINY_PD


@pytest.fixture(scope="module")
def single():
    env = HumanoidGymEnv(CFG)
    yield env
    env.close()


def _actions(rng, n, shape):
    return [rng.uniform(-0.5, 0.5, size=shape).astype(np.float32) for _ in range(n)]


def test_gymnasium_check_env(single):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error", category=UserWarning)  # any checker complaint fails the test
        check_env(single, skip_render_check=True)


def test_sb3_check_env(single):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error", category=UserWarning)
        check_env(single, warn=True, skip_render_check=True)


def test_registered_ids_make_the_right_shells():
    assert set(envs.ENV_CONFIGS) <= set(gym.registry)
    env = gym.make("wbqp/HumanoidBalancePD-v0", config=CFG)
    assert isinstance(env.unwrapped, HumanoidGymEnv)
    assert env.unwrapped.config == CFG
    venv = gym.make_vec("wbqp/HumanoidBalancePD-v0", num_envs=2, vectorization_mode="vector_entry_point", config=CFG)
    assert isinstance(venv, HumanoidVectorEnv) and venv.num_envs == 2
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert envs.ENV_CONFIGS["wbqp/HumanoidBalance-v0"].action is envs.ActionKind.QP
    assert envs.ENV_CONFIGS["wbqp/HumanoidWalk-v0"].task is envs.Task.WALK


def test_seeding_is_deterministic(single):
    o1, _ = single.reset(seed=3)
    a = np.full(single.action_space.shape, 0.2, np.float32)
    s1 = single.step(a)[0]
    o2, _ = single.reset(seed=3)
    s2 = single.step(a)[0]
    o3, _ = single.reset(seed=4)
    o4, _ = single.reset(seed=np.int64(3))  # numpy integers seed like Python ints
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(o1, o4)
    np.testing.assert_array_equal(s1, s2)
    assert not np.array_equal(o1, o3)


@pytest.mark.timeout(2400)  # compiles the single and the batched step: > 15 min on the loaded 2-core VM
def test_vector_env_equals_single_env_lane_by_lane(single):
    """Lane i of a vector env seeded s replays a single env seeded s + i, across an autoreset."""
    n, seed, T = 2, 11, CFG.episode_length + 4
    venv = HumanoidVectorEnv(n, CFG)
    rng = np.random.default_rng(0)
    acts = _actions(rng, T, (n, venv.single_action_space.shape[0]))
    vobs, _ = venv.reset(seed=seed)
    v_trace = [(vobs, None, None, None, None)]
    for t in range(T):
        obs, rew, term, trunc, info = venv.step(acts[t])
        v_trace.append((obs, rew, term, trunc, info.get("final_obs")))
    ended = 0
    for i in range(n):
        o, _ = single.reset(seed=seed + i)
        np.testing.assert_allclose(v_trace[0][0][i], o, rtol=1e-5, atol=1e-5)
        for t in range(T):
            o, r, te, tr, _ = single.step(acts[t][i])
            vo, vr, vte, vtr, vfinal = v_trace[t + 1]
            assert (vte[i], vtr[i]) == (te, tr), f"lane {i} step {t}: flags differ"
            np.testing.assert_allclose(vr[i], r, rtol=1e-4, atol=1e-4)
            if te or tr:
                ended += 1
                np.testing.assert_allclose(vfinal[i], o, rtol=1e-4, atol=1e-4)  # final_obs = last obs
                o, _ = single.reset()  # no seed: continues the key sequence, like the autoreset
            np.testing.assert_allclose(vo[i], o, rtol=1e-4, atol=1e-4)
    assert ended >= n  # every lane crossed at least one episode end
    venv.close()


def test_same_step_autoreset_semantics():
    """At the time limit: truncated (not terminated), final_obs is the old episode's last obs and the
    returned obs is the first obs of the new episode (step counter back to 0)."""
    venv = HumanoidVectorEnv(2, CFG)
    venv.reset(seed=0)
    zero = np.zeros((2, venv.single_action_space.shape[0]), np.float32)
    for t in range(CFG.episode_length):
        obs, rew, term, trunc, info = venv.step(zero)
        done = term | trunc
        if t < CFG.episode_length - 1:
            assert "final_obs" not in info or not info["_final_obs"][~done].any()
    assert np.all(done), "every lane must end at the time limit (or earlier by a fall)"
    assert np.all(info["_final_obs"] == done)
    states = venv.runner.states
    np.testing.assert_array_equal(np.asarray(states.info["step"]), 0)
    for i in range(2):
        assert not np.allclose(info["final_obs"][i], obs[i])
        np.testing.assert_allclose(np.asarray(states.obs[i]), obs[i], rtol=1e-6)
    # a lane that did not fall was truncated, never both
    assert not np.any(term & trunc)
    venv.close()


def test_sb3_vecenv_contract():
    vec = JaxVecEnv(2, CFG, seed=5)
    obs = vec.reset()
    assert obs.shape == (2,) + vec.observation_space.shape and obs.dtype == np.float32
    zero = np.zeros((2, vec.action_space.shape[0]), np.float32)
    for t in range(CFG.episode_length):
        obs, rew, dones, infos = vec.step(zero)
        assert rew.shape == (2,) and dones.dtype == bool and len(infos) == 2
        for i, info in enumerate(infos):
            assert "qp_status" in info
            if dones[i]:
                assert info["terminal_observation"].shape == vec.observation_space.shape
                assert isinstance(info["TimeLimit.truncated"], bool)
            else:
                assert "terminal_observation" not in info
    assert dones.all()
    fell = [not info["TimeLimit.truncated"] for info in infos]
    runner_flags = vec.last_step
    np.testing.assert_array_equal(fell, runner_flags.terminated)
    assert set(vec.last_reward_terms) == set(REWARD_TERMS)
    assert vec.get_attr("render_mode") == [None, None]
    assert vec.env_is_wrapped(gym.Wrapper) == [False, False]
    # seeding: same seed, same first observation (SB3 rule: lane i gets seed + i)
    vec.seed(5)
    o1 = vec.reset()
    vec.seed(5)
    np.testing.assert_array_equal(vec.reset(), o1)
    single = HumanoidGymEnv(CFG)
    np.testing.assert_allclose(single.reset(seed=6)[0], o1[1], rtol=1e-6)


def test_sb3_vecenv_works_under_wrappers():
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    vec = VecNormalize(VecMonitor(JaxVecEnv(2, CFG, seed=0)))
    vec.reset()
    episodes = []
    for _ in range(CFG.episode_length):
        _, _, dones, infos = vec.step(np.zeros((2, vec.action_space.shape[0]), np.float32))
        episodes += [info["episode"] for info in infos if "episode" in info]
    assert len(episodes) == 2 and all(ep["l"] <= CFG.episode_length for ep in episodes)


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1.5, -3.0])
def test_bad_actions_rejected_with_a_clear_error(single, bad):
    single.reset(seed=0)
    a = np.zeros(single.action_space.shape, np.float32)
    a[3] = bad
    with pytest.raises(ValueError, match="NaN or inf" if not np.isfinite(bad) else "out of range"):
        single.step(a)
    vec = JaxVecEnv(2, CFG, seed=0)
    vec.reset()
    with pytest.raises(ValueError):
        vec.step(np.stack([a, np.zeros_like(a)]))
    with pytest.raises(ValueError, match="shape"):
        single.step(np.zeros(3, np.float32))


def test_action_shapes_only_differ_by_size_one_axes():
    """A batch of the right size but the wrong layout (the transpose of (num_envs, action_size)) is an error:
    the former reshape handed each env the other's actions. Size-1 axes may come and go."""
    from envs.batched import check_actions

    a = np.stack([np.ones(9), -np.ones(9)])
    np.testing.assert_array_equal(check_actions(a[None], (2, 9)), a)
    np.testing.assert_array_equal(check_actions(a[:1], (9,)), a[0])
    np.testing.assert_array_equal(check_actions(a[0][:, None], (9,)), a[0])
    for wrong, shape in ((a.T, (2, 9)), (np.zeros(18), (2, 9)), (np.zeros((3, 3)), (9,)), (np.zeros(18), (9,))):
        with pytest.raises(ValueError, match="shape"):
            check_actions(wrong, shape)
    with pytest.raises(ValueError, match="complex"):
        check_actions(np.zeros(9, complex), (9,))


def test_config_strings_are_the_enums():
    """`task="walk"` used to match neither `Task.BALANCE` nor `Task.WALK` (compared by identity): a balance
    action layout with walking commands and rewards. Strings are coerced; unknown ones raise."""
    from envs.config import ActionKind, EnvConfig, Task

    cfg = EnvConfig(task="walk", action="joint_pd")
    assert cfg.task is Task.WALK and cfg.action is ActionKind.JOINT_PD
    assert EnvConfig(task="walk") == EnvConfig(task=Task.WALK)
    with pytest.raises(ValueError, match="EnvConfig.task must be one of"):
        EnvConfig(task="run")


def test_inside_jit_bad_actions_are_clipped_and_flagged():
    fns = compiled(CFG)
    s0 = fns.reset(jax.random.PRNGKey(0))
    n = fns.env.action_size
    nan_a = jnp.zeros(n).at[0].set(jnp.nan)
    s_nan = fns.step(s0, nan_a)
    s_zero = fns.step(s0, jnp.zeros(n))
    assert float(s_nan.info["action_invalid"]) == 1.0 and float(s_zero.info["action_invalid"]) == 0.0
    np.testing.assert_allclose(s_nan.obs, s_zero.obs, rtol=1e-12, atol=1e-12)  # NaN → 0
    big = jnp.full(n, 4.0)
    s_big, s_one = fns.step(s0, big), fns.step(s0, jnp.ones(n))
    assert float(s_big.info["action_clipped"]) == 1.0 and float(s_one.info["action_clipped"]) == 0.0
    np.testing.assert_allclose(s_big.obs, s_one.obs, rtol=1e-12, atol=1e-12)
    assert bool(jnp.all(jnp.isfinite(s_nan.obs)))


def test_reward_terms_are_named_and_sum_to_reward():
    fns = compiled(CFG)
    s = fns.reset(jax.random.PRNGKey(1))
    for _ in range(3):
        s = fns.step(s, jnp.full(fns.env.action_size, 0.1))
        assert set(s.metrics) == set(REWARD_TERMS)
        total = sum(float(v) for v in s.metrics.values())
        np.testing.assert_allclose(float(s.reward), total, rtol=1e-10, atol=1e-10)
    assert float(s.metrics["alive"]) == pytest.approx(CFG.reward.alive)


def test_fall_terminates_not_truncates():
    fns = compiled(CFG)
    s = fns.reset(jax.random.PRNGKey(2))
    low = s.data.qpos.at[2].set(0.3)  # base far below the fall height
    s = s.replace(data=s.data.replace(qpos=low))
    s = fns.step(s, jnp.zeros(fns.env.action_size))
    assert float(s.done) == 1.0 and float(s.truncation) == 0.0 and float(s.terminated) == 1.0
    assert float(s.metrics["termination"]) == -CFG.reward.termination
    assert float(s.metrics["alive"]) == 0.0


def test_finite_blowup_terminates_without_its_reward_terms():
    """A lane whose base spins at 400 rad/s (finite, but a simulation blow-up) ends like a non-finite
    one: termination penalty only, no −ω² from `ang_vel_xy` (envs.core.QVEL_BLOWUP)."""
    fns = compiled(CFG)
    s = fns.reset(jax.random.PRNGKey(2))
    spin = s.data.qvel.at[3].set(400.0)
    s = fns.step(s.replace(data=s.data.replace(qvel=spin)), jnp.zeros(fns.env.action_size))
    assert float(s.terminated) == 1.0 and float(s.info["physics_nan"]) == 1.0
    assert float(s.metrics["ang_vel_xy"]) == 0.0
    np.testing.assert_allclose(float(s.reward), -CFG.reward.termination, rtol=1e-12)


def test_pushes_happen_with_the_configured_impulse():
    fns = compiled(CFG)
    s = fns.reset(jax.random.PRNGKey(3))
    impulses = []
    for _ in range(CFG.episode_length):
        s = fns.step(s, jnp.zeros(fns.env.action_size))
        impulses.append(float(s.info["push_impulse"]))
    lo, hi = CFG.push.impulse
    assert any(i > 0 for i in impulses), "no push happened in the episode"
    assert all(i == 0.0 or lo <= i <= hi for i in impulses)


class _FailingLayer:
    """A layer whose solver always fails and returns NaN torques: the env must stay finite and penalize."""

    per_substep = False

    def __init__(self, nu):
        self.action_size = nu

    def init(self, robot, d):
        return jnp.zeros((), jnp.int32)

    def apply(self, robot, d, carry, action, command):
        tau = jnp.full(robot.nu, jnp.nan)
        return LayerOutput(tau=tau, carry=carry + 1, qp_status=jnp.asarray(Status.MAX_ITER, jnp.int32),
                           qp_failed=jnp.ones((), bool))


def test_failed_qp_is_penalized_and_never_crashes():
    robot = humanoid_robot()
    env = HumanoidEnv(dataclasses.replace(CFG, episode_length=4), robot, _FailingLayer(robot.nu))
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    for _ in range(3):
        s = step(s, jnp.zeros(env.action_size))
        assert int(s.info["qp_status"]) == Status.MAX_ITER and float(s.info["qp_failed"]) == 1.0
        assert float(s.metrics["qp_failure"]) == -CFG.reward.qp_failure
        assert bool(jnp.all(jnp.isfinite(s.obs))) and bool(jnp.all(jnp.isfinite(s.data.qpos)))
    assert int(s.info["layer"]) == 3  # the layer's carry threads through the steps


def test_step_after_episode_end_needs_reset(single):
    single.reset(seed=0)
    zero = np.zeros(single.action_space.shape, np.float32)
    done = False
    while not done:
        _, _, te, tr, _ = single.step(zero)
        done = te or tr
    with pytest.raises(RuntimeError, match="reset"):
        single.step(zero)
    assert next_episode_key(single.state).shape == single.state.info["rng"].shape


def test_walk_task_samples_commands_into_obs_and_rewards_tracking():
    from tests._env_fixtures import TINY_WALK_PD

    fns = compiled(TINY_WALK_PD)
    c = TINY_WALK_PD.command
    cmds = []
    for seed in range(3):
        s = fns.reset(jax.random.PRNGKey(seed))
        cmd = np.asarray(s.info["command"])
        cmds.append(cmd)
        assert c.vx[0] <= cmd[0] <= c.vx[1] and c.vy[0] <= cmd[1] <= c.vy[1]
        np.testing.assert_allclose(np.asarray(s.obs[-3:]), cmd)  # the command is the last 3 obs entries
    assert len({tuple(x) for x in cmds}) == 3
    # tracking reward: standing still scores higher for a zero command than for a fast one
    s0 = fns.reset(jax.random.PRNGKey(0))
    still = s0.replace(info=dict(s0.info, command=jnp.zeros(3)))
    fast = s0.replace(info=dict(s0.info, command=jnp.array([0.6, 0.0, 0.0])))
    a = jnp.zeros(fns.env.action_size)
    assert float(fns.step(still, a).metrics["lin_vel"]) > float(fns.step(fast, a).metrics["lin_vel"])
