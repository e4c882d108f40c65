"""Pick a training run's best policy on push recovery, then report it on episodes it was not picked on.

    python -m train.select --snapshots runs/jax/snapshots --episodes 1024 --float32 --out runs/jax/select

PPO's last iterate is not its best one (a late bad update, a value blow-up), and picking the best of many
snapshots on the same episodes that report it flatters it: the winner of K noisy scores is biased upward.
So the selection and the report use disjoint episodes:

  1. selection: every `snapshots/it*.pkl` of `train.jax_ppo --snapshot-every` and `scripted` run the
     protocol of `train.evaluate` on the episodes seeded `--select-seed + i`; the snapshot with the highest
     success rate wins (ties: the earlier one);
  2. report: the winner and `scripted` run again on the held-out episodes seeded `--seed + i` (by default
     `train.evaluate`'s seeds, so the report is comparable with earlier sweeps), paired, with the exact
     McNemar p-value of `train.evaluate.paired_comparison`.

Every sweep is one jitted program on the device (`train.evaluate.run_episodes_on_device`); all of them
share one compiled program. Writes `select.json` (every score, the winner, the held-out report and its
per-episode table) and `push_success.png` (the held-out success rate against impulse).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from tqdm import tqdm

from train._runtime import configure_jax


def snapshot_paths(folder: str | Path) -> list[Path]:
    """The `it*.pkl` snapshots of `folder`, in iteration order; a clear error when there are none."""
    paths = sorted(Path(folder).glob("it*.pkl"))
    if not paths:
        raise ValueError(f"no it*.pkl snapshots in {folder}: train with `python -m train.jax_ppo --snapshot-every K`")
    return paths


def best_index(rates: list[float]) -> int:
    """The index of the highest success rate (the earliest of equal ones)."""
    return max(range(len(rates)), key=lambda i: (rates[i], -i))


def main(argv: list[str] | None = None) -> None:
    from train.evaluate import EvalConfig

    d = EvalConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshots", required=True, help="folder of it*.pkl policies (train.jax_ppo --snapshot-every)")
    ap.add_argument("--env", default=d.env_id)
    ap.add_argument("--episodes", type=int, default=256, help="episodes of the selection and of the report, each")
    ap.add_argument("--select-seed", type=int, default=50_000, help="first seed of the selection episodes")
    ap.add_argument("--seed", type=int, default=d.seed, help="first seed of the held-out report episodes")
    ap.add_argument("--episode-length", type=int, default=d.episode_length)
    ap.add_argument("--push-time", type=float, default=d.push_time)
    ap.add_argument("--impulse-max", type=float, default=d.impulse_max)
    ap.add_argument("--bins", type=int, default=d.bins)
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    paths = snapshot_paths(a.snapshots)
    if a.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {a.episodes}")
    if abs(a.select_seed - a.seed) < a.episodes:
        raise ValueError(f"the selection seeds [{a.select_seed}, {a.select_seed + a.episodes}) overlap the report's "
                         f"[{a.seed}, {a.seed + a.episodes}): choose --select-seed at least --episodes away")
    configure_jax(float32=a.float32)
    from train.evaluate import paired_comparison, plot, run_episodes_on_device, summarize
    from train.jax_ppo import load_params
    from train.ppo import hardware

    base = EvalConfig(env_id=a.env, episodes=a.episodes, episode_length=a.episode_length, push_time=a.push_time,
                      impulse_max=a.impulse_max, bins=a.bins)
    select_cfg, report_cfg = (dataclasses.replace(base, seed=s) for s in (a.select_seed, a.seed))
    names = [p.stem for p in paths]
    policies = [load_params(p)[0] for p in paths]
    template = policies[0]

    def sweep(cfg: EvalConfig, params, scripted=False) -> tuple[dict, dict]:
        res = run_episodes_on_device(cfg, template if scripted else params, scripted=scripted)
        res.pop("lane0_qpos")
        return res, summarize(res, cfg)

    scores = {}
    bar = tqdm([("scripted", None)] + list(zip(names, policies)), desc="selection", unit="policy")
    for name, params in bar:
        scores[name] = sweep(select_cfg, params, scripted=params is None)[1]
        bar.set_postfix(last=f"{name} {scores[name]['success_rate']:.3f}")
    best = names[best_index([scores[n]["success_rate"] for n in names])]
    print(f"selection (seeds {a.select_seed}+): scripted {scores['scripted']['success_rate']:.3f}, best {best} "
          f"{scores[best]['success_rate']:.3f}")

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    # the selection alone first: a run cut short in the held-out sweeps keeps it
    (out / "select.json").write_text(json.dumps({"selection": scores, "best": best}, indent=2))
    held = {}
    for name, params in ((best, policies[names.index(best)]), ("scripted", None)):
        res, summ = sweep(report_cfg, params, scripted=params is None)
        held[name] = {"summary": summ, "episodes": res}
    paired = paired_comparison(held[best]["episodes"]["success"], held["scripted"]["episodes"]["success"])
    report = {"config": {**dataclasses.asdict(base), "select_seed": a.select_seed, "seed": a.seed},
              "snapshots": [str(p) for p in paths], "selection": scores, "best": best,
              "best_path": str(paths[names.index(best)]), "held_out": held, "paired_best_vs_scripted": paired,
              "hardware": hardware()}
    (out / "select.json").write_text(json.dumps(report, indent=2))
    plot({n: h["summary"] for n, h in held.items()}, report_cfg, out / "push_success.png")
    print(f"held out (seeds {a.seed}+): {best} {held[best]['summary']['success_rate']:.3f} vs scripted "
          f"{held['scripted']['summary']['success_rate']:.3f}; alone {paired['only_policy']} vs "
          f"{paired['only_baseline']}, exact McNemar p = {paired['mcnemar_p']:.2g}")
    print(f"wrote {out / 'select.json'}")


if __name__ == "__main__":
    main()
