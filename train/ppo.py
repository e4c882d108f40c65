"""Stable-Baselines3 PPO over a registered env (natively batched through `envs.sb3.JaxVecEnv`).

    python -m train.ppo --env wbqp/HumanoidBalance-v0 --timesteps 20000 --num-envs 8 --out runs/qp
    python -m train.ppo ... --resume            # continue from the newest checkpoint in --out

Writes into `--out`: TensorBoard event files (`tensorboard --logdir <out>`: SB3's losses, episode
returns, `reward_terms/*`, `env/qp_failure_rate`), `progress.csv` (the same scalars), `monitor.csv` (one row per episode),
`checkpoints/ppo_<steps>_steps.zip`, `model.zip` (final), `train_config.json`, `summary.json`
(wall-clock, env steps per second, hardware).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import re
import time
from pathlib import Path

import envs
from train._runtime import configure_jax
from train.config import SB3PPOConfig, TrainConfig, add_push_arguments, push_ranges


def env_config(env_id: str, episode_length: int | None = None, push_impulse: tuple[float, float] | None = None,
               push_first: tuple[float, float] | None = None,
               push_interval: tuple[float, float] | None = None) -> envs.EnvConfig:
    """The registered config of `env_id`, optionally with another episode length or push schedule: ranges
    (uniform in [lo, hi]) of the impulse (N·s), of the first push's time and of the time between pushes (s);
    e.g. `push_impulse=(15, 35), push_interval=(1e6, 1e6)` trains on one push per episode in the band where
    the scripted targets start to fail."""
    if env_id not in envs.ENV_CONFIGS:
        raise ValueError(f"unknown env id {env_id!r}; registered: {sorted(envs.ENV_CONFIGS)}")
    cfg = envs.ENV_CONFIGS[env_id]
    if episode_length is not None:
        cfg = dataclasses.replace(cfg, episode_length=int(episode_length))
    push = {field: tuple(float(v) for v in rng)
            for field, rng in (("impulse", push_impulse), ("first_push", push_first), ("interval", push_interval))
            if rng is not None}
    if push and not cfg.push.enabled:
        raise ValueError(f"{env_id} has no pushes; a push schedule needs a balance env")
    return dataclasses.replace(cfg, push=dataclasses.replace(cfg.push, **push)) if push else cfg  # PushConfig checks


def _jsonable(obj):
    if dataclasses.is_dataclass(obj):
        return {k: _jsonable(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "value") and not isinstance(obj, (int, float, str)):
        return obj.value
    return obj


def latest_checkpoint(out_dir: str | os.PathLike) -> Path | None:
    """The checkpoint with the most env steps in `out_dir/checkpoints`, or None."""
    folder = Path(out_dir) / "checkpoints"
    best, best_steps = None, -1
    for p in folder.glob("ppo_*_steps.zip"):
        m = re.fullmatch(r"ppo_(\d+)_steps\.zip", p.name)
        if m and int(m.group(1)) > best_steps:
            best, best_steps = p, int(m.group(1))
    return best


def hardware() -> dict[str, str | int]:
    import jax

    dev = jax.devices()[0]
    return {
        "jax_backend": jax.default_backend(),
        "jax_device": getattr(dev, "device_kind", str(dev)),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count() or 0,
    }


def train(cfg: TrainConfig, *, resume: bool = False, progress: bool = True) -> Path:
    """Run (or resume) one training run; returns the path of the final model."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor

    from envs.sb3 import JaxVecEnv
    from train.callbacks import RewardTermsLogger, TqdmProgress

    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(json.dumps(_jsonable(cfg), indent=2))
    ecfg = cfg.env if cfg.env is not None else env_config(cfg.env_id, cfg.episode_length, cfg.push_impulse, cfg.push_first, cfg.push_interval)
    raw = JaxVecEnv(cfg.num_envs, ecfg, seed=cfg.seed)
    venv = VecMonitor(raw, filename=str(out / "monitor.csv"))
    p: SB3PPOConfig = cfg.ppo
    ckpt = latest_checkpoint(out) if resume else None
    if resume and ckpt is None:
        print(f"no checkpoint in {out / 'checkpoints'}: starting a new run")
    if ckpt is not None:
        model = PPO.load(ckpt, env=venv, device="cpu")
        print(f"resuming from {ckpt} at {model.num_timesteps} steps")
    else:
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=p.n_steps,
            batch_size=p.batch_size,
            n_epochs=p.n_epochs,
            learning_rate=p.learning_rate,
            gamma=p.gamma,
            gae_lambda=p.gae_lambda,
            clip_range=p.clip_range,
            ent_coef=p.ent_coef,
            vf_coef=p.vf_coef,
            max_grad_norm=p.max_grad_norm,
            policy_kwargs={"net_arch": list(p.net_arch), "log_std_init": p.log_std_init},
            seed=cfg.seed,
            device="cpu",
            verbose=0,
        )
    model.set_logger(configure(str(out), ["csv", "tensorboard"] + (["stdout"] if not progress else [])))
    callbacks = [
        CheckpointCallback(save_freq=max(cfg.checkpoint_every // cfg.num_envs, 1), save_path=str(out / "checkpoints"),
                           name_prefix="ppo"),
        RewardTermsLogger(raw),
    ]
    if progress:
        callbacks.append(TqdmProgress(cfg.timesteps))
    start_steps = model.num_timesteps
    remaining = max(cfg.timesteps - start_steps, 0)
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=CallbackList(callbacks), reset_num_timesteps=ckpt is None,
                    tb_log_name="tb")
    wall = time.perf_counter() - t0
    final = out / "model.zip"
    model.save(final)
    steps = model.num_timesteps - start_steps
    summary = {
        "env_id": cfg.env_id,
        "num_envs": cfg.num_envs,
        "timesteps_total": int(model.num_timesteps),
        "timesteps_this_run": int(steps),
        "wall_clock_s": wall,
        "env_steps_per_s_incl_updates": steps / wall if wall > 0 else None,
        "resumed_from": str(ckpt) if ckpt else None,
        "hardware": hardware(),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    venv.close()
    return final


def main(argv: list[str] | None = None) -> None:
    d = TrainConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default=d.env_id, help=f"registered id, one of {sorted(envs.ENV_CONFIGS)}")
    ap.add_argument("--timesteps", type=int, default=d.timesteps, help="total env steps (all envs together)")
    ap.add_argument("--num-envs", type=int, default=d.num_envs)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--out", default=d.out_dir, help="output folder (logs, checkpoints, model)")
    ap.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every)
    ap.add_argument("--episode-length", type=int, default=None, help="override the env's episode length")
    add_push_arguments(ap)
    ap.add_argument("--n-steps", type=int, default=d.ppo.n_steps, help="rollout length per env")
    ap.add_argument("--batch-size", type=int, default=d.ppo.batch_size)
    ap.add_argument("--n-epochs", type=int, default=d.ppo.n_epochs)
    ap.add_argument("--learning-rate", type=float, default=d.ppo.learning_rate)
    ap.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar (log to stdout instead)")
    ap.add_argument("--float32", action="store_true", help="run the env in float32 (default: float64)")
    a = ap.parse_args(argv)
    configure_jax(float32=a.float32)
    ppo = dataclasses.replace(d.ppo, n_steps=a.n_steps, batch_size=a.batch_size, n_epochs=a.n_epochs,
                              learning_rate=a.learning_rate)
    cfg = TrainConfig(env_id=a.env, timesteps=a.timesteps, num_envs=a.num_envs, seed=a.seed, out_dir=a.out,
                      checkpoint_every=a.checkpoint_every, episode_length=a.episode_length,
                      ppo=ppo, **push_ranges(a))
    path = train(cfg, resume=a.resume, progress=not a.no_progress)
    print(f"saved {path}")


if __name__ == "__main__":
    main()
