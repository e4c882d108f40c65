"""`train.recovery_probe`: its jitted open-loop rollouts agree with the host-side env runner.

The probe's claim ("this push is recoverable by the action layer") rests on two things checked here:
copy 0 of a seed is the scripted run of that episode, and the best schedule it reports really reaches
the fall step it reports, replayed step by step through `envs.batched.BatchedRunner`."""

from __future__ import annotations

import numpy as np
import pytest

from tests._env_fixtures import TINY_PD
from train import recovery_probe as probe


def _replay(env_cfg, seeds, schedules, t_push, length):
    """Fall steps (length = survived) of `seeds` under `schedules` [(c, hold_steps)], on the host runner."""
    from envs.batched import BatchedRunner

    runner = BatchedRunner(env_cfg, len(seeds))
    runner.reset(list(seeds))
    fall = np.full(len(seeds), length)
    for t in range(length):
        a = np.stack([c if t_push <= t < t_push + h else np.zeros_like(c) for c, h in schedules])
        step = runner.step(a.astype(np.float32))
        fall = np.where((fall == length) & step.terminated, t + 1, fall)
    return fall


@pytest.mark.timeout(1800)
def test_probe_scripted_copies_and_best_schedule_replay_on_the_host_runner():
    # hard pushes on the cheap joint-PD env: some fall inside 0.4 s, the schedules change when
    cfg = probe.ProbeConfig(seeds=3, samples=4, rounds=2, episode_length=40, push_time=0.05,
                            impulse=(60.0, 120.0), hold=(0.05, 0.2), seed=7)
    env_cfg = probe.probe_env_config(cfg, TINY_PD)
    r = probe.run_probe(cfg, TINY_PD, progress=False)
    per = r["per_seed"]
    assert [p["seed"] for p in per] == [7, 8, 9]
    t_push = int(round(cfg.push_time / r["policy_dt"]))
    A = len(per[0]["best_c"])
    scripted = _replay(env_cfg, [p["seed"] for p in per], [(np.zeros(A), 0)] * 3, t_push, cfg.episode_length)
    np.testing.assert_array_equal(scripted, [p["scripted_fall_step"] for p in per])
    assert all(60.0 <= p["impulse"] <= 120.0 for p in per)
    best = _replay(env_cfg, [p["seed"] for p in per],
                   [(np.asarray(p["best_c"]), int(round(p["best_hold_s"] / r["policy_dt"]))) for p in per],
                   t_push, cfg.episode_length)
    # two differently compiled programs: round-off may move a marginal fall by a step
    np.testing.assert_allclose(best, [p["best_fall_step"] for p in per], atol=1)
    s = r["summary"]
    assert s["scripted_fell"] + s["scripted_survived"] == 3
    assert 0 <= s["scripted_falls_recovered_by_some_schedule"] <= s["scripted_fell"]
    assert len(per[0]["survived_share_by_round"]) == 2


def test_probe_config_rejects_bad_values():
    with pytest.raises(ValueError, match="samples"):
        probe.ProbeConfig(samples=1)
    with pytest.raises(ValueError, match="hold"):
        probe.ProbeConfig(hold=(0.0, 1.0))
    with pytest.raises(ValueError, match="elite_frac"):
        probe.ProbeConfig(elite_frac=0.0)
