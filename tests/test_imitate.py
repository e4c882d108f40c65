"""Imitation warm start (`train.imitate`): DAgger distils an expert into the PPO networks, the checkpoint
resumes in `train.jax_ppo` and loads in `train.evaluate`; the step rule is one rule in NumPy and JAX."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests._env_fixtures import TINY_PD, TINY_QP


def test_reflex_action_is_the_same_rule_in_numpy_and_jax():
    from train.evaluate import reflex_action

    obs = np.random.default_rng(0).normal(scale=0.4, size=(64, 40)).astype(np.float32)
    a_np = reflex_action(obs, 9, 15)
    a_jx = np.asarray(jax.jit(lambda o: reflex_action(o, 9, 15, xp=jnp))(obs))
    np.testing.assert_array_equal(a_np, a_jx)
    fired = np.hypot(obs[:, 4], obs[:, 5]) > 0.3
    assert 0 < fired.sum() < 64  # both branches seen
    np.testing.assert_array_equal(a_np.sum(axis=1), fired)  # one trigger per fast lane, none otherwise
    np.testing.assert_array_equal(a_np[fired, 10], obs[fired, 5] > 0)  # toward +y: the right foot


def test_expert_by_name_needs_a_stepping_env_and_follows_its_layout():
    from envs.config import QPActionConfig
    from envs.factory import make_env
    from train.evaluate import reflex_action
    from train.imitate import expert_by_name

    with pytest.raises(ValueError, match="capture steps"):
        expert_by_name("step_reflex", make_env(TINY_QP))
    env = make_env(dataclasses.replace(TINY_QP, qp=QPActionConfig(stepping=True)))
    with pytest.raises(ValueError, match="unknown expert"):
        expert_by_name("walker", env)
    first = env.layer.describe()["trigger"][0]
    obs = np.random.default_rng(1).normal(scale=0.4, size=(16, env.obs_size)).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(expert_by_name("step_reflex", env)(jnp.asarray(obs))),
                                  reflex_action(obs, first, env.action_size))


def test_imitation_config_rejects_bad_values():
    from train.imitate import ImitationConfig

    for bad in ({"rounds": 0}, {"epochs": 0}, {"batch_size": 0}, {"beta": 1.5}):
        with pytest.raises(ValueError):
            ImitationConfig(**bad)


@pytest.mark.timeout(1800)  # DAgger rounds + a PPO resume, each compiling the MJX env: 920 s on the loaded 2-core VM
def test_dagger_distils_an_expert_and_the_checkpoint_resumes_in_ppo(tmp_path, monkeypatch):
    import train.imitate as imitate_mod
    from envs.factory import compiled
    from train.evaluate import load_policy
    from train.imitate import ImitationConfig, imitate
    from train.jax_ppo import JaxPPOConfig, load_checkpoint, make_train, resume_state, save_params

    env = compiled(TINY_PD).env
    A = env.action_size

    def expert(obs):  # a smooth state feedback the MLP can represent, in [−1, 1]
        return jnp.broadcast_to(0.3 + 0.4 * jnp.tanh(5.0 * obs[:, 4:5]), (obs.shape[0], A))

    ppo = JaxPPOConfig(num_envs=4, rollout_length=8, hidden=(32, 32), learning_rate=3e-3, log_std_init=-2.0)
    cfg = ImitationConfig(rounds=3, epochs=40, batch_size=16, ppo=ppo)
    programs = []
    make_dagger = imitate_mod.make_dagger

    def recording(*args):
        programs.extend(make_dagger(*args))
        return programs

    monkeypatch.setattr(imitate_mod, "make_dagger", recording)
    params, rows = imitate(env, expert, cfg, jax.random.PRNGKey(0), progress=False)
    # rollout and fit compile once: round 0's fresh (uncommitted) state once compiled them a second time
    assert [f._cache_size() for f in programs] == [1, 1]
    assert [r["round"] for r in rows] == [0, 1, 2] and [r["beta"] for r in rows] == [1.0, 0.5, 0.25]
    assert [r["samples"] for r in rows] == [32, 64, 96]
    assert all(np.isfinite(list(r.values())).all() for r in rows)
    # a fresh policy's mean is ≈ 0, so its loss is ≈ E‖a*‖² ≳ A·0.3²: imitation takes most of it away
    assert rows[-1]["policy_loss"] < 0.05 * A * 0.3**2, rows[-1]
    assert "obs_norm" in params and float(params["obs_norm"]["count"]) == 96
    np.testing.assert_allclose(np.asarray(params["log_std"]), -2.0)

    path = tmp_path / "params.pkl"
    save_params(params, path, {"env_id": "tiny", "config": dataclasses.asdict(ppo)})
    assert load_checkpoint(path)[1] is None  # no Adam state: PPO starts its own
    # the saved policy acts like the expert on observations it was trained on
    obs = np.asarray(jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(5), 8)).obs)
    np.testing.assert_allclose(load_policy(str(path), A)(obs), np.asarray(expert(jnp.asarray(obs))), atol=0.1)
    init, iteration = make_train(env, ppo)
    ts, _ = resume_state(init(jax.random.PRNGKey(1)), path, "tiny")
    np.testing.assert_allclose(np.asarray(ts.params["pi"][0]["W"]), np.asarray(params["pi"][0]["W"]), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ts.obs_stats.mean), np.asarray(params["obs_norm"]["mean"]), rtol=1e-6)
    # --critic-warmup: an iteration with learn_policy = 0 fits the value net and leaves the policy as imitated
    before = jax.device_get(ts.params)
    ts, m = iteration(ts, jnp.asarray(0.0, ts.obs_stats.mean.dtype))
    after = jax.device_get(ts.params)
    iteration(ts, jnp.asarray(0.0, ts.obs_stats.mean.dtype))
    assert iteration._cache_size() == 1  # the resumed (loaded) state is placed like a fresh one: no recompile
    for key in ("pi", "log_std"):
        jax.tree.map(np.testing.assert_array_equal, after[key], before[key])
    assert float(np.max(np.abs(after["v"][0]["W"] - before["v"][0]["W"]))) > 0
    assert float(m["loss_after"]) < float(m["loss_before"])
    # its rows draw with `train.curves`, beside the PPO run that continues it
    from train.curves import load_metrics, plot_curves

    (tmp_path / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    cols = load_metrics(tmp_path / "metrics.jsonl")
    assert {"agreement", "fall_fraction", "mean_reward", "log_std"} <= set(cols)
    assert cols["total_env_steps"].tolist() == [32, 64, 96]
    assert np.all((0 <= cols["agreement"]) & (cols["agreement"] <= 1))
    assert plot_curves([tmp_path / "metrics.jsonl"], tmp_path / "c.png").stat().st_size > 0
