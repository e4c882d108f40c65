"""Training entry points: a short SB3 PPO run completes, checkpoints, saves, loads and resumes; the
pure-JAX PPO's tiny run completes and each update lowers its loss; evaluation binning."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from tests._env_fixtures import TINY_PD
from train.config import SB3PPOConfig, TrainConfig


def test_sb3_ppo_short_run_saves_loads_and_resumes(tmp_path):
    from stable_baselines3 import PPO

    from train.ppo import latest_checkpoint, train

    ppo = SB3PPOConfig(n_steps=64, batch_size=64, n_epochs=2)
    cfg = TrainConfig(env_id="wbqp/HumanoidBalancePD-v0", env=TINY_PD, timesteps=1024, num_envs=4, seed=0,
                      out_dir=str(tmp_path / "run"), checkpoint_every=512, ppo=ppo)
    path = train(cfg, progress=False)
    assert path.exists()
    ckpt = latest_checkpoint(cfg.out_dir)
    assert ckpt is not None and ckpt.name == "ppo_1024_steps.zip"
    model = PPO.load(path, device="cpu")
    assert model.num_timesteps >= 1024
    obs = np.zeros((3,) + model.observation_space.shape, np.float32)
    a, _ = model.predict(obs, deterministic=True)
    assert a.shape == (3,) + model.action_space.shape
    run = tmp_path / "run"
    assert list(run.glob("events.out.tfevents.*")), "no TensorBoard log"
    header = (run / "progress.csv").read_text().splitlines()[0].split(",")
    assert "reward_terms/alive" in header and "env/qp_failure_rate" in header
    assert (run / "monitor.csv").read_text().count("\n") > 2  # episodes were logged
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps_total"] >= 1024 and summary["wall_clock_s"] > 0
    # resume: continues from the newest checkpoint to the larger budget
    path2 = train(dataclasses.replace(cfg, timesteps=2048), resume=True, progress=False)
    resumed = json.loads((run / "summary.json").read_text())
    assert resumed["resumed_from"].endswith("ppo_1024_steps.zip")
    assert PPO.load(path2, device="cpu").num_timesteps >= 2048
    assert 0 < resumed["timesteps_this_run"] <= 1024 + 256


@pytest.mark.timeout(2400)  # compiles rollout + update of the MJX env: minutes on a 2-core CPU
def test_jax_ppo_tiny_run_completes_and_loss_decreases():
    from envs.factory import compiled
    from train.jax_ppo import JaxPPOConfig, make_train

    env = compiled(TINY_PD).env
    cfg = JaxPPOConfig(num_envs=4, rollout_length=8, epochs=4, minibatches=2, hidden=(32, 32), learning_rate=1e-3)
    init, iteration = make_train(env, cfg)
    ts = init(jax.random.PRNGKey(0))
    p0 = jax.device_get(ts.params)
    info = jax.device_get(ts.env_states.info)   # randomize_start: the envs do not start in lockstep
    assert len(set(info["step"].tolist())) > 1 and np.all((0 <= info["step"]) & (info["step"] < 12))
    lockstep = jax.device_get(make_train(env, dataclasses.replace(cfg, randomize_start=False))[0](
        jax.random.PRNGKey(0)).env_states.info)  # same keys, so the same episodes started at step 0
    assert np.all(lockstep["step"] == 0)
    np.testing.assert_array_equal(info["next_push"] - info["step"], lockstep["next_push"])  # schedule shifted
    history = []
    for _ in range(3):
        ts, m = iteration(ts)
        history.append(jax.device_get(m))
    assert iteration._cache_size() == 1  # the state keeps its avals (weak types too): compiled once
    for m in history:
        assert all(np.isfinite(float(v)) for v in m.values())
        assert float(m["loss_after"]) < float(m["loss_before"]), m  # each update lowers the PPO loss
    assert sum(float(m["episodes_done"]) for m in history) >= 4  # 24 steps > 12-step episodes: resets happened
    moved = jax.tree.map(lambda a, b: float(np.max(np.abs(np.asarray(a) - np.asarray(b)))), p0,
                         jax.device_get(ts.params))
    assert max(jax.tree.leaves(moved)) > 0
    # the observation statistics took in the reset observations and every rollout
    assert float(ts.obs_stats.count) == cfg.num_envs * (1 + 3 * cfg.rollout_length)
    assert "obs_norm" in ts.policy_params(cfg) and "obs_norm" not in ts.params


def test_obs_stats_merge_equals_the_batch_moments_and_normalize_uses_them():
    from train.jax_ppo import OBS_STD_FLOOR, ObsStats, _normalize

    rng = np.random.default_rng(0)
    a = rng.normal(1.0, 3.0, (5, 7, 4))
    b = rng.normal(-2.0, 0.5, (11, 4))
    b[:, 3] = 0.25  # a constant entry: divided by the floor, not by 0
    s = ObsStats.create(4).update(jax.numpy.asarray(a)).update(jax.numpy.asarray(b))
    x = np.concatenate([a.reshape(-1, 4), b])
    np.testing.assert_allclose(float(s.count), x.shape[0])
    np.testing.assert_allclose(np.asarray(s.mean), x.mean(0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(s.m2) / x.shape[0], x.var(0), rtol=1e-10)
    obs = jax.numpy.asarray(x[:3])
    z = np.asarray(_normalize({"obs_norm": s.as_dict()}, obs))
    std = np.maximum(x.std(0), OBS_STD_FLOOR)
    np.testing.assert_allclose(z, np.clip((x[:3] - x.mean(0)) / std, -10, 10), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(_normalize({}, obs)), x[:3])  # no statistics: raw observations


def test_jax_ppo_cli_checkpoints_and_summarizes(tmp_path):
    from train.jax_ppo import load_params, main

    main(["--env", "wbqp/HumanoidBalancePD-v0", "--num-envs", "2", "--rollout-length", "4", "--epochs", "1",
          "--minibatches", "1", "--iterations", "3", "--episode-length", "6", "--checkpoint-every", "0",
          "--push-impulse", "5", "10", "--log-std-init", "-1.5", "--snapshot-every", "2", "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [p.name for p in sorted((tmp_path / "snapshots").iterdir())] == ["it0002.pkl"]  # of iterations 0, 1, 2
    snap, snap_meta = load_params(tmp_path / "snapshots" / "it0002.pkl")
    assert snap_meta["iteration"] == 2 and snap_meta["total_env_steps"] == 3 * 2 * 4
    assert summary["iterations"] == 3 and summary["env_steps"] == 3 * 2 * 4
    assert summary["config"]["log_std_init"] == -1.5
    assert summary["push"]["impulse"] == [5.0, 10.0]
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    params, meta = load_params(tmp_path / "params.pkl")
    assert meta["env_id"] == "wbqp/HumanoidBalancePD-v0"
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(params))
    assert float(params["obs_norm"]["count"]) == 2 * (1 + 3 * 4)  # the policy's statistics travel with it
    np.testing.assert_allclose(np.asarray(params["log_std"]), -1.5, atol=0.01)  # 3 Adam steps of 3e-4 from it

    # --resume continues from the checkpoint: the counts go on and the Adam step count too
    from train.jax_ppo import load_checkpoint

    args = ["--env", "wbqp/HumanoidBalancePD-v0", "--num-envs", "2", "--rollout-length", "4", "--epochs", "1",
            "--minibatches", "1", "--iterations", "2", "--episode-length", "6", "--checkpoint-every", "0",
            "--push-impulse", "5", "10"]
    # the same hyper-parameters as the first run: its program comes back from the persistent cache (a resume
    # with other ones is the same code path; `test_jax_ppo_cli_flags_reach_the_config` checks the flags)
    main(args + ["--resume", str(tmp_path / "params.pkl"), "--out", str(tmp_path / "more")])
    more = json.loads((tmp_path / "more" / "summary.json").read_text())
    assert more["resumed_from"] == str(tmp_path / "params.pkl")
    assert more["totals_including_resumed"]["env_steps"] == (3 + 2) * 2 * 4
    _, opt0, _ = load_checkpoint(tmp_path / "params.pkl")
    _, opt1, _ = load_checkpoint(tmp_path / "more" / "params.pkl")
    assert int(opt0.count) == 3 and int(opt1.count) == 5  # one minibatch per iteration
    p1, _ = load_params(tmp_path / "more" / "params.pkl")
    assert float(p1["obs_norm"]["count"]) == 2 * (1 + 3 * 4) + 2 * 2 * 4  # resumed statistics go on
    with pytest.raises(ValueError, match="trained on"):
        main(["--env", "wbqp/HumanoidBalance-v0", "--iterations", "1", "--resume", str(tmp_path / "params.pkl"),
              "--out", str(tmp_path / "bad")])


def test_jax_ppo_cli_flags_reach_the_config():
    from train.jax_ppo import config_from_args, parser

    a = parser().parse_args(["--out", "x", "--gamma", "0.995", "--reward-scale", "0.1", "--gae-lambda", "0.97",
                             "--learning-rate", "5e-4", "--rollout-length", "32", "--minibatches", "16",
                             "--log-std-init", "-1.5", "--no-normalize-obs", "--snapshot-every", "4"])
    cfg = config_from_args(a)
    assert (cfg.gamma, cfg.reward_scale, cfg.gae_lambda, cfg.learning_rate) == (0.995, 0.1, 0.97, 5e-4)
    assert (cfg.rollout_length, cfg.minibatches, cfg.log_std_init) == (32, 16, -1.5)
    assert not cfg.normalize_observations and a.snapshot_every == 4
    with pytest.raises(ValueError, match="reward_scale"):
        config_from_args(parser().parse_args(["--out", "x", "--reward-scale", "0"]))


def test_jax_ppo_config_rejects_bad_values():
    from train.jax_ppo import JaxPPOConfig

    with pytest.raises(ValueError, match="divisible by minibatches"):
        JaxPPOConfig(num_envs=3, rollout_length=3, minibatches=2)
    with pytest.raises(ValueError, match="gamma"):
        JaxPPOConfig(gamma=0.0)
    with pytest.raises(ValueError, match="reward_scale"):
        JaxPPOConfig(reward_scale=-1.0)
    with pytest.raises(ValueError, match="log_std_init"):
        JaxPPOConfig(log_std_init=float("nan"))


def test_evaluate_summary_bins_success_by_impulse():
    from train.evaluate import EvalConfig, summarize

    cfg = EvalConfig(impulse_max=60.0, bins=3)
    res = {"impulse": [5.0, 15.0, 25.0, 45.0, 59.0, 60.0], "success": [True, True, False, False, True, False],
           "return": [1.0] * 6, "length": [10] * 6, "qp_failure_rate": [0.0] * 6}
    s = summarize(res, cfg)
    assert s["episodes_by_bin"] == [2, 1, 3]
    assert s["success_by_bin"] == [1.0, 0.0, pytest.approx(1 / 3)]
    assert s["success_rate"] == pytest.approx(0.5)


def test_env_config_overrides_push_range_and_rejects_bad_ones():
    from train.ppo import env_config

    cfg = env_config("wbqp/HumanoidBalance-v0", 50, (15.0, 60.0))
    assert cfg.push.impulse == (15.0, 60.0) and cfg.episode_length == 50
    assert cfg.push.first_push == env_config("wbqp/HumanoidBalance-v0").push.first_push  # only the range moves
    once = env_config("wbqp/HumanoidBalance-v0", push_first=(0.5, 1.0), push_interval=(1e6, 1e6))
    assert once.push.first_push == (0.5, 1.0) and once.push.interval == (1e6, 1e6)
    assert once.push.impulse == env_config("wbqp/HumanoidBalance-v0").push.impulse
    with pytest.raises(ValueError, match="0 <= lo <= hi"):
        env_config("wbqp/HumanoidBalance-v0", push_impulse=(30.0, 10.0))
    with pytest.raises(ValueError, match="interval must be > 0"):
        env_config("wbqp/HumanoidBalance-v0", push_interval=(0.0, 1.0))
    from envs.config import PushConfig  # the checks live in PushConfig: user-built configs get them too

    with pytest.raises(ValueError, match="0 <= lo <= hi"):
        PushConfig(first_push=(1.0, float("inf")))
    with pytest.raises(ValueError, match="duration"):
        PushConfig(duration=0.0)
    with pytest.raises(ValueError, match="has no pushes"):
        env_config("wbqp/HumanoidWalk-v0", push_impulse=(0.0, 10.0))
    with pytest.raises(ValueError, match="unknown env id"):
        env_config("wbqp/Nope-v0")

    # the flags both trainers share land in the same fields
    import argparse

    from train.config import add_push_arguments, push_ranges

    ap = argparse.ArgumentParser()
    add_push_arguments(ap)
    ranges = push_ranges(ap.parse_args(["--push-impulse", "15", "35", "--push-interval", "1e6", "1e6"]))
    assert ranges == {"push_impulse": (15.0, 35.0), "push_first": None, "push_interval": (1e6, 1e6)}
    assert TrainConfig(**ranges).push_impulse == (15.0, 35.0)
    assert env_config("wbqp/HumanoidBalance-v0", **ranges).push.interval == (1e6, 1e6)


def test_paired_comparison_counts_discordant_episodes_and_exact_mcnemar_p():
    import math

    from train.evaluate import paired_comparison

    a = np.array([1, 1, 1, 1, 1, 0, 0, 1], bool)
    b = np.array([1, 0, 0, 0, 0, 0, 1, 1], bool)
    c = paired_comparison(a, b)
    assert (c["only_policy"], c["only_baseline"], c["episodes"]) == (4, 1, 8)
    assert c["mcnemar_p"] == pytest.approx(2 * (1 + 5) / 32)  # 2 P(X <= 1), X ~ Bin(5, 1/2)
    assert c["success_difference"] == pytest.approx(3 / 8)
    assert paired_comparison(a, a)["mcnemar_p"] == 1.0  # no discordant pair: no evidence of a difference
    assert paired_comparison(np.ones(12, bool), np.zeros(12, bool))["mcnemar_p"] == pytest.approx(2 / 2**12)
    assert math.isclose(paired_comparison(b, a)["mcnemar_p"], c["mcnemar_p"])  # symmetric
    big = paired_comparison(np.arange(3000) % 2 == 0, np.arange(3000) % 2 == 1)  # 3000 discordant pairs, tied
    assert 0.9 < big["mcnemar_p"] <= 1.0
    with pytest.raises(ValueError, match="same episodes"):
        paired_comparison(a, b[:4])


def test_evaluate_cli_writes_paired_report(tmp_path):
    from train.evaluate import main

    main(["--model", "scripted", "--baseline", "scripted", "--env", "wbqp/HumanoidBalancePD-v0", "--episodes", "2",
          "--episode-length", "4", "--impulse-max", "5", "--bins", "2", "--out", str(tmp_path)])
    report = json.loads((tmp_path / "eval.json").read_text())
    assert list(report["policies"]) == ["scripted", "scripted#2"]  # one spec twice: two entries, not one
    same = report["paired_vs_first"]["scripted#2"]  # the same policy on the same seeded episodes: no discordance
    assert (same["only_policy"], same["only_baseline"], same["mcnemar_p"]) == (0, 0, 1.0)
    assert len(report["policies"]["scripted"]["episodes"]["success"]) == 2
    assert report["policies"]["scripted"]["episodes"]["seed"] == [1000, 1001]
    assert (tmp_path / "push_success.png").stat().st_size > 0
    # --seeds reruns chosen episodes: seed 1001 alone is the same episode as lane 1 above
    main(["--model", "scripted", "--env", "wbqp/HumanoidBalancePD-v0", "--seeds", "1001", "--episode-length", "4",
          "--impulse-max", "5", "--bins", "2", "--out", str(tmp_path / "one")])
    one = json.loads((tmp_path / "one" / "eval.json").read_text())["policies"]["scripted"]["episodes"]
    both = report["policies"]["scripted"]["episodes"]
    assert one["seed"] == [1001] and one["impulse"] == pytest.approx([both["impulse"][1]], rel=1e-9)
    assert one["return"] == pytest.approx([both["return"][1]], rel=1e-6)  # batch of 1 vs 2: round-off only


def test_curves_plot_resumed_runs_and_reject_empty_files(tmp_path):
    from train.curves import load_metrics, plot_curves

    for name, start in (("a", 0), ("b", 3)):
        rows = [{"mean_reward": 1.0 + i, "falls": i, "episodes_done": 4, "qp_failure_rate": 0.1, "log_std": -1.0,
                 "env_steps": 10 * (i + 1), "total_env_steps": 10 * (start + i + 1)} for i in range(3)]
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    cols = load_metrics(tmp_path / "b" / "metrics.jsonl")
    assert cols["total_env_steps"].tolist() == [40, 50, 60] and cols["fall_fraction"].tolist() == [0, 0.25, 0.5]
    out = plot_curves([tmp_path / "a" / "metrics.jsonl", tmp_path / "b" / "metrics.jsonl"], tmp_path / "c.png")
    assert out.stat().st_size > 0
    (tmp_path / "empty.jsonl").write_text("")
    with pytest.raises(ValueError, match="no metrics rows"):
        load_metrics(tmp_path / "empty.jsonl")


def _falling_sweep(monkeypatch):
    """The evaluation protocol on the joint-PD env in a few steps, with a tilt limit so small that the
    harder pushes count as falls: both outcomes occur among 4 episodes."""
    import train.evaluate as ev

    plain = ev.sweep_config
    monkeypatch.setattr(ev, "sweep_config", lambda cfg: dataclasses.replace(plain(cfg), fall_tilt=0.02))
    return ev.EvalConfig(env_id="wbqp/HumanoidBalancePD-v0", episodes=4, episode_length=20, push_time=0.02,
                         impulse_max=40.0, bins=2)


def _random_policy(path, env) -> None:
    """A pure-JAX PPO checkpoint whose mean actions are far from zero (scaled-up last layer)."""
    from train.jax_ppo import JaxPPOConfig, ObsStats, init_params, save_params, with_obs_norm

    params = init_params(jax.random.PRNGKey(3), env.obs_size, env.action_size, JaxPPOConfig(hidden=(8,)))
    params["pi"][-1]["W"] = params["pi"][-1]["W"] * 100.0
    stats = ObsStats.create(env.obs_size).update(jax.random.normal(jax.random.PRNGKey(4), (16, env.obs_size)))
    save_params(with_obs_norm(params, stats), path, {"env_id": "wbqp/HumanoidBalancePD-v0"})


@pytest.mark.timeout(1800)
def test_device_sweep_equals_the_host_sweep_lane_by_lane(tmp_path, monkeypatch):
    import train.evaluate as ev
    from train.jax_ppo import load_params

    cfg = _falling_sweep(monkeypatch)
    env = ev.envs.compiled(ev.sweep_config(cfg)).env
    _random_policy(tmp_path / "pi.pkl", env)
    params = load_params(tmp_path / "pi.pkl")[0]
    for scripted in (True, False):
        policy = ev.load_policy("scripted" if scripted else str(tmp_path / "pi.pkl"), env.action_size)
        host = ev.run_episodes(cfg, policy)
        dev = ev.run_episodes_on_device(cfg, None if scripted else params, scripted=scripted, record_lane0=True)
        assert dev["seed"] == host["seed"] == [1000, 1001, 1002, 1003]
        assert dev["success"] == host["success"] and dev["length"] == host["length"], (scripted, dev, host)
        np.testing.assert_allclose(dev["impulse"], host["impulse"], rtol=1e-6)
        np.testing.assert_allclose(dev["return"], host["return"], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(dev["qp_failure_rate"], host["qp_failure_rate"])
        assert len(dev["lane0_qpos"]) == dev["length"][0] + 1  # the reset pose, then every step of lane 0
        assert 0 < sum(host["success"]) < 4, host  # both outcomes occur: the comparison above can fail
    with pytest.raises(ValueError, match="needs params"):
        ev.run_episodes_on_device(cfg, None)
    with pytest.raises(ValueError, match="--engine host"):
        ev.device_engine("device", ["scripted", "model.zip"])
    assert ev.device_engine("auto", ["scripted", "a.pkl"]) and not ev.device_engine("auto", ["model.zip"])


@pytest.mark.timeout(1800)
def test_select_picks_on_selection_seeds_and_reports_on_held_out_ones(tmp_path, monkeypatch):
    import train.evaluate as ev
    from train.select import best_index, main

    cfg = _falling_sweep(monkeypatch)
    env = ev.envs.compiled(ev.sweep_config(cfg)).env
    snaps = tmp_path / "snapshots"
    snaps.mkdir()
    _random_policy(snaps / "it0008.pkl", env)
    _random_policy(snaps / "it0016.pkl", env)
    args = ["--snapshots", str(snaps), "--env", cfg.env_id, "--episodes", "4", "--episode-length", "20",
            "--push-time", "0.02", "--impulse-max", "40", "--bins", "2"]
    with pytest.raises(ValueError, match="overlap"):
        main(args + ["--select-seed", "1002", "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="no it"):
        main(["--snapshots", str(tmp_path), "--out", str(tmp_path / "x")])
    main(args + ["--out", str(tmp_path / "sel")])
    report = json.loads((tmp_path / "sel" / "select.json").read_text())
    assert set(report["selection"]) == {"scripted", "it0008", "it0016"}
    assert report["best"] == "it0008"  # equal policies score equally: the earlier one wins
    held = report["held_out"]
    assert held["scripted"]["episodes"]["seed"] == [1000, 1001, 1002, 1003]  # the report's seeds, not the selection's
    same = ev.run_episodes_on_device(cfg, None, scripted=True)  # the held-out scripted sweep is the plain one
    assert held["scripted"]["episodes"]["success"] == same["success"]
    p = report["paired_best_vs_scripted"]
    assert p["episodes"] == 4 and p["only_policy"] + p["only_baseline"] <= 4
    assert (tmp_path / "sel" / "push_success.png").stat().st_size > 0
    assert best_index([0.2, 0.5, 0.5, 0.1]) == 1
