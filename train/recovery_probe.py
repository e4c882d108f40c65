"""Can the action space recover a push at all? Open-loop search over actions, per push, on the device.

    python -m train.recovery_probe --seeds 32 --samples 128 --impulse 20 40 --rounds 2 --float32 \
        --out runs/probe.json

A policy over the QP action layer can only beat the scripted targets (a = 0) on pushes that *some*
action sequence survives. This probe asks that question directly, without training: each seed fixes
one episode of the evaluation protocol (`train.evaluate`: one pelvis push at `--push-time` s, random
direction, impulse uniform in `--impulse`), and `--samples` copies of it run side by side in one
`jit(vmap)` program, each under its own open-loop schedule

    a(t) = c   for  t_push ≤ t < t_push + h,   else 0        (c ∈ [−1, 1]^A, h ∈ [--hold] s)

with copy 0 of every seed at c = 0 (the scripted targets, in the same program). The copies share the
episode's rng, so they meet the same push. A few rounds of the cross-entropy method refine (c, h) per
seed around the copies that stayed up longest. Reported per seed: the impulse, the scripted fall step,
the best fall step among the other copies (`episode_length` = survived; earlier than the scripted
one where every schedule tried hurt), the share of samples that survived, and the best (c, h); in total,
how many scripted falls some schedule turned into a recovery.

Open-loop schedules are a lower bound on what a feedback policy can do, so a push that no sample
survives is not proven unrecoverable; a push that one survives is proven recoverable by this layer.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class ProbeConfig:
    env_id: str = "wbqp/HumanoidBalance-v0"
    seeds: int = 32
    samples: int = 128
    """Copies of each seed's episode per round (copy 0: the scripted targets)."""
    rounds: int = 2
    elite_frac: float = 0.1
    episode_length: int = 250
    push_time: float = 0.5
    impulse: tuple[float, float] = (20.0, 40.0)
    hold: tuple[float, float] = (0.1, 1.0)
    seed: int = 1000

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.samples < 2 or self.rounds < 1 or self.episode_length < 1:
            raise ValueError("need seeds >= 1, samples >= 2 (copy 0 is the scripted run), rounds >= 1, "
                             "episode_length >= 1")
        if not 0.0 < self.elite_frac <= 1.0:
            raise ValueError(f"elite_frac must be in (0, 1], got {self.elite_frac}")
        if not 0.0 < self.hold[0] <= self.hold[1]:
            raise ValueError(f"hold must be 0 < lo <= hi seconds, got {self.hold}")


def probe_env_config(cfg: ProbeConfig, base=None):
    """The env of `cfg.env_id` (or `base`, an `EnvConfig`) with the evaluation protocol's one push."""
    from train.evaluate import one_push_config
    from train.ppo import env_config

    base = env_config(cfg.env_id) if base is None else base
    return one_push_config(base, cfg.impulse, cfg.push_time, cfg.episode_length)


def make_rollout(env, episode_length: int):
    """`rollout(states, c (L, A), start (L,), stop (L,)) -> (fall_step (L,), impulse (L,), upright (L,))`,
    jitted: `fall_step` is the first step at which the lane fell (`episode_length` if it never did)."""
    import jax
    import jax.numpy as jnp

    step = jax.vmap(env.step)

    def rollout(states, c, start, stop):
        def one(carry, t):
            states, fall = carry
            on = ((t >= start) & (t < stop))[:, None]
            states = step(states, jnp.where(on, c, 0.0).astype(states.obs.dtype))
            fell = states.terminated > 0
            fall = jnp.where((fall == episode_length) & fell, t + 1, fall)
            return (states, fall), None

        fall0 = jnp.full(c.shape[0], episode_length, jnp.int32)
        (states, fall), _ = jax.lax.scan(one, (states, fall0), jnp.arange(episode_length, dtype=jnp.int32))
        return fall, states.info["push_impulse"], states.metrics["upright"]

    return jax.jit(rollout)


def _score(fall: np.ndarray, upright: np.ndarray) -> np.ndarray:
    # later falls first; among survivors, the more upright at the end
    return fall + np.where(np.isfinite(upright), upright, 0.0) * 1e-3


def run_probe(cfg: ProbeConfig, base=None, progress: bool = True) -> dict:
    """The probe of the module docstring; `base` replaces the registered env config (tests)."""
    import jax
    import jax.numpy as jnp
    from tqdm.auto import tqdm

    import envs
    from envs.batched import lane_keys

    env = envs.compiled(probe_env_config(cfg, base)).env
    A, S, K = env.action_size, cfg.seeds, cfg.samples
    dt = env.policy_dt
    t_push = int(round(cfg.push_time / dt))
    h_lo, h_hi = (max(1, int(round(h / dt))) for h in cfg.hold)
    keys = lane_keys([cfg.seed + s for s in range(S) for _ in range(K)])  # K copies of each seed's episode
    states0 = jax.jit(jax.vmap(env.reset))(keys)
    rollout = make_rollout(env, cfg.episode_length)
    rng = np.random.default_rng(cfg.seed)
    mean_c, std_c = np.zeros((S, A)), np.ones((S, A))
    mean_h, std_h = np.full(S, 0.5 * (h_lo + h_hi)), np.full(S, 0.5 * (h_hi - h_lo) + 1.0)
    best = {"fall": np.full(S, -1), "score": np.full(S, -np.inf), "c": np.zeros((S, A)), "h": np.zeros(S, int)}
    rounds = []
    scripted_fall = impulse = None
    t0 = time.perf_counter()
    for r in tqdm(range(cfg.rounds), desc="probe rounds", disable=not progress):
        if r == 0:
            c = rng.uniform(-1.0, 1.0, (S, K, A))
            h = rng.integers(h_lo, h_hi + 1, (S, K))
        else:
            c = np.clip(mean_c[:, None] + std_c[:, None] * rng.standard_normal((S, K, A)), -1.0, 1.0)
            h = np.clip(np.round(mean_h[:, None] + std_h[:, None] * rng.standard_normal((S, K))), h_lo, h_hi)
        c[:, 0] = 0.0  # copy 0: the scripted targets
        h = h.astype(np.int32)
        start = np.full(S * K, t_push, np.int32)
        fall, imp, upright = jax.device_get(rollout(states0, jnp.asarray(c.reshape(S * K, A)),
                                                    jnp.asarray(start), jnp.asarray(start + h.reshape(-1))))
        fall, imp, upright = (np.asarray(x).reshape(S, K) for x in (fall, imp, upright))
        if scripted_fall is None:
            scripted_fall, impulse = fall[:, 0].copy(), imp[:, 0].copy()
        elif not np.array_equal(fall[:, 0], scripted_fall):
            raise RuntimeError("the scripted copies disagree between rounds: the episodes are not reproducible")
        score = _score(fall, upright)
        score[:, 0] = -np.inf  # the scripted copy is the reference, not a candidate
        n_elite = max(2, int(round(cfg.elite_frac * (K - 1))))
        elite = np.argsort(-score, axis=1)[:, :n_elite]
        take = lambda x: np.take_along_axis(x, elite if x.ndim == 2 else elite[..., None], axis=1)  # noqa: E731
        mean_c, std_c = take(c).mean(1), take(c).std(1) + 0.05
        mean_h, std_h = take(h).mean(1), take(h).std(1) + 1.0
        top = elite[:, 0]
        top_score = score[np.arange(S), top]
        better = top_score > best["score"]
        best["score"] = np.where(better, top_score, best["score"])
        best["fall"] = np.where(better, fall[np.arange(S), top], best["fall"])
        best["c"][better] = c[np.arange(S), top][better]
        best["h"] = np.where(better, h[np.arange(S), top], best["h"])
        survived = fall[:, 1:] == cfg.episode_length
        rounds.append({"round": r, "survived_share": survived.mean(1).tolist(),
                       "seconds": time.perf_counter() - t0})
    L = cfg.episode_length
    falls = scripted_fall < L
    saved = falls & (best["fall"] == L)
    return {
        "config": dataclasses.asdict(cfg),
        "policy_dt": dt,
        "lanes_per_round": S * K,
        "per_seed": [
            {"seed": cfg.seed + s, "impulse": float(impulse[s]), "scripted_fall_step": int(scripted_fall[s]),
             "best_fall_step": int(best["fall"][s]), "best_c": best["c"][s].tolist(),
             "best_hold_s": float(best["h"][s] * dt),
             "survived_share_by_round": [rd["survived_share"][s] for rd in rounds]}
            for s in range(S)
        ],
        "summary": {"seeds": S, "scripted_survived": int(np.sum(~falls)), "scripted_fell": int(np.sum(falls)),
                    "scripted_falls_recovered_by_some_schedule": int(np.sum(saved)),
                    "falls_delayed_steps_mean": float(np.mean(best["fall"][falls] - scripted_fall[falls]))
                    if np.any(falls) else None},
        "seconds": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> None:
    d = ProbeConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default=d.env_id)
    ap.add_argument("--seeds", type=int, default=d.seeds)
    ap.add_argument("--samples", type=int, default=d.samples)
    ap.add_argument("--rounds", type=int, default=d.rounds)
    ap.add_argument("--episode-length", type=int, default=d.episode_length)
    ap.add_argument("--push-time", type=float, default=d.push_time)
    ap.add_argument("--impulse", type=float, nargs=2, default=d.impulse, metavar=("LO", "HI"))
    ap.add_argument("--hold", type=float, nargs=2, default=d.hold, metavar=("LO", "HI"))
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--out", required=True, help="output JSON")
    a = ap.parse_args(argv)
    from train._runtime import configure_jax

    configure_jax(float32=a.float32)
    cfg = ProbeConfig(env_id=a.env, seeds=a.seeds, samples=a.samples, rounds=a.rounds,
                      episode_length=a.episode_length, push_time=a.push_time, impulse=tuple(a.impulse),
                      hold=tuple(a.hold), seed=a.seed)
    result = run_probe(cfg)
    from train.ppo import hardware

    result["hardware"] = hardware()
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=2))
    s = result["summary"]
    print(f"{s['seeds']} pushes: scripted survived {s['scripted_survived']}, fell {s['scripted_fell']}; "
          f"some open-loop schedule recovered {s['scripted_falls_recovered_by_some_schedule']} of those falls "
          f"(mean delay of the best schedule {s['falls_delayed_steps_mean']} steps); {result['seconds']:.0f} s")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
