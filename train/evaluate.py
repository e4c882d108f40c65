"""Evaluate policies on push recovery: success rate against push impulse, returns, QP failures, a video.

    python -m train.evaluate --model runs/qp/model.zip --baseline scripted --out runs/qp/eval
    python -m train.evaluate --model scripted --env wbqp/HumanoidBalancePD-v0 --out runs/pd/eval

Protocol (paired: every policy sees the same episodes): `--episodes` lanes, one episode each, seeded
`seed + i`. Each episode is pushed once at `--push-time` s at the pelvis, horizontally in a random
direction, for 0.1 s, with an impulse uniform in [0, `--impulse-max`] N·s; it succeeds when the robot
has not fallen after `--episode-length` policy steps. Success rates are binned by impulse.
`scripted` means the zero action: over the QP layer that is exactly the closed-loop controller's
scripted standing targets; over joint PD, the standing pose. `step_reflex` (stepping envs) is a scripted
capture-step rule (`step_reflex`), the reference a trained stepping policy should also be measured against.

Two engines give the same episodes and records (tested lane by lane): `device` runs each policy's whole
sweep as one jitted program (`run_episodes_on_device`: reset, `lax.scan` of the env step, the bookkeeping;
one transfer at the end) and takes `scripted` and pure-JAX `.pkl` policies; `host` steps the batch once per
tick with the policy on the host (`run_episodes`) and takes any policy, SB3 `.zip` included. `--engine auto`
(the default) picks `device` when every policy allows it.

Writes `eval.json` (per-policy metrics, the per-episode table and, under `paired_vs_first`, each baseline
against `--model` on the same episodes: discordant pairs and the exact McNemar p-value), `push_success.png`, and with
`--video` an MP4 of lane 0 under the first policy.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first `import mujoco`

import envs  # noqa: E402
from train._runtime import configure_jax
from train.ppo import env_config, hardware  # noqa: E402

Policy = Callable[[np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    env_id: str = "wbqp/HumanoidBalance-v0"
    episodes: int = 32
    episode_length: int = 300
    """Policy steps (3 s at 100 Hz): long enough after the 0.5 s push that a delayed fall counts as a fall
    (at 150 steps the scripted falls came at 1.04–1.5 s, and a policy that only delays them looked better)."""
    push_time: float = 0.5
    push_duration: float = 0.1
    impulse_max: float = 60.0
    bins: int = 6
    seed: int = 1000


def one_push_config(base: envs.EnvConfig, impulse: tuple[float, float], push_time: float, episode_length: int,
                    duration: float | None = None) -> envs.EnvConfig:
    """`base` with the evaluation protocol's push: exactly one, at `push_time` s, impulse uniform in
    `impulse` N·s, lasting `duration` s (`None`: `base`'s), in episodes of `episode_length` policy steps."""
    push = dataclasses.replace(base.push, impulse=tuple(impulse), first_push=(push_time, push_time),
                               interval=(1e6, 1e6), enabled=True,
                               duration=base.push.duration if duration is None else duration)
    return dataclasses.replace(base, episode_length=episode_length, push=push)


def sweep_config(cfg: EvalConfig) -> envs.EnvConfig:
    return one_push_config(env_config(cfg.env_id), (0.0, cfg.impulse_max), cfg.push_time, cfg.episode_length,
                           cfg.push_duration)


def device_engine(engine: str, specs: Sequence[str]) -> bool:
    """Whether `main` runs the sweeps on the device (`--engine`): only scripted and pure-JAX `.pkl`
    policies can, an SB3 `.zip` runs its policy on the host."""
    can = all(s == "scripted" or s.endswith(".pkl") for s in specs)
    if engine == "device" and not can:
        raise ValueError(f"--engine device runs only 'scripted' and pure-JAX .pkl policies, got {list(specs)}; "
                         "use --engine host for SB3 .zip models")
    return engine == "device" or (engine == "auto" and can)


def check_action_shape(shape: tuple, action_size: int, what: str) -> None:
    """A policy of `shape` actions must fit the env's `action_size`; else a ValueError naming `what`."""
    if tuple(shape) != (action_size,):
        raise ValueError(f"{what}: policy has {tuple(shape)} actions, env has {action_size}")


REFLEX_SPEED = 0.3
"""`step_reflex` steps while the base moves faster than this, m/s (quiet standing: < 0.05; 20 N·s: ≈ 0.4)."""

V_BODY = slice(4, 7)
"""The base linear velocity (base frame) in the env's observation (`envs.core.HumanoidEnv`)."""


def reflex_action(obs, first: int, action_size: int, speed: float = REFLEX_SPEED, xp=np):
    """The action of `step_reflex` for observations `obs (n, obs_size)`: a one-hot trigger at index
    `first` (left foot) or `first + 1` (right foot), else zeros; `xp` is `numpy` or `jax.numpy` (the
    imitation expert of `train.imitate` traces it)."""
    v = obs[:, V_BODY]
    fire = xp.hypot(v[:, 0], v[:, 1]) > speed
    foot = (v[:, 1] > 0).astype(xp.int32)  # 0: left (support 0), 1: right
    hot = xp.arange(action_size)[None, :] == (first + foot)[:, None]
    return (fire[:, None] & hot).astype(xp.float32)


def action_layout(layer) -> dict:
    """The action layout of an env's action layer (`QPLayer.describe`; joint PD has none: {})."""
    return layer.describe() if hasattr(layer, "describe") else {}


def trigger_index(layout: dict) -> int:
    """The first trigger action of a capture-step layout; a clear error for an env without capture steps."""
    if "trigger" not in layout:
        raise ValueError("step_reflex needs an env with capture steps (e.g. wbqp/HumanoidBalanceStep-v0), "
                         f"this one's actions are {list(layout)}")
    return layout["trigger"][0]


def step_reflex(layout: dict, action_size: int, speed: float = REFLEX_SPEED) -> Policy:
    """A scripted capture-step rule for `wbqp/HumanoidBalanceStep-v0`, a reference for trained policies:
    while the base moves faster than `speed` m/s horizontally, trigger the foot on the side away from the
    motion (left foot when moving toward −y, right foot toward +y: a crossover of the unloaded foot) with
    the default landing; the layer's gate and its one-step-at-a-time rule do the rest."""
    first = trigger_index(layout)
    return lambda obs: reflex_action(np.asarray(obs), first, action_size, speed)


def load_policy(spec: str, action_size: int, layout: dict | None = None) -> Policy:
    """`scripted` (zero action), `step_reflex` (`step_reflex`, needs the action `layout` of a stepping env),
    an SB3 PPO `.zip`, or pure-JAX PPO `params.pkl` (mean actions, clipped)."""
    if spec == "scripted":
        return lambda obs: np.zeros((obs.shape[0], action_size), np.float32)
    if spec == "step_reflex":
        return step_reflex(layout or {}, action_size)
    if spec.endswith(".pkl"):
        from train.jax_ppo import deterministic_policy, load_params

        params, _ = load_params(spec)
        check_action_shape(params["log_std"].shape, action_size, spec)
        return deterministic_policy(params)
    from stable_baselines3 import PPO

    model = PPO.load(spec, device="cpu")
    check_action_shape(model.action_space.shape, action_size, spec)
    return lambda obs: np.clip(model.predict(obs, deterministic=True)[0], -1.0, 1.0).astype(np.float32)


def episode_seeds(cfg: EvalConfig, seeds: Sequence[int] | None) -> list[int]:
    """The episodes' seeds: `seeds`, or `cfg.seed + i` for `cfg.episodes` lanes; never empty."""
    seeds = [cfg.seed + i for i in range(cfg.episodes)] if seeds is None else [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no episodes to run: pass episodes >= 1 or a non-empty seeds list")
    return seeds


def run_episodes(cfg: EvalConfig, policy: Policy, *, record_lane0: bool = False,
                 seeds: Sequence[int] | None = None) -> dict:
    """One episode per lane (seeds `cfg.seed + i`, or `seeds`: e.g. only the discordant episodes of an
    earlier evaluation, rerun longer); returns per-episode seed, impulse, success, return, length, QP
    failure rate."""
    from envs.batched import BatchedRunner

    seeds = episode_seeds(cfg, seeds)
    runner = BatchedRunner(sweep_config(cfg), len(seeds))
    obs = runner.reset(seeds)
    n = len(seeds)
    finished = np.zeros(n, bool)
    success = np.zeros(n, bool)
    impulse = np.zeros(n)
    ret = np.zeros(n)
    length = np.zeros(n, int)
    qp_fail = np.zeros(n)
    frames_qpos = [np.asarray(runner.states.data.qpos[0])] if record_lane0 else []
    for _ in range(cfg.episode_length):
        h = runner.step(policy(obs))
        obs = h.obs
        live = ~finished
        ret[live] += h.reward[live]
        length[live] += 1
        qp_fail[live] += h.qp_failed[live]
        impulse = np.where(live, h.push_impulse, impulse)
        done = (h.terminated | h.truncated) & live
        success[done] = h.truncated[done] & ~h.terminated[done]
        if record_lane0 and not finished[0]:
            frames_qpos.append(np.asarray(runner.states.data.qpos[0]) if not done[0] else None)
        finished |= done
        if finished.all():
            break
    frames_qpos = [q for q in frames_qpos if q is not None]
    return {
        "seed": seeds,
        "impulse": impulse.tolist(),
        "success": success.tolist(),
        "return": ret.tolist(),
        "length": length.tolist(),
        "qp_failure_rate": (qp_fail / np.maximum(length, 1)).tolist(),
        "lane0_qpos": [q.tolist() for q in frames_qpos],
        "policy_dt": runner.env.policy_dt,
    }


def _dummy_params(obs_size: int, action_size: int) -> dict:
    """A minimal policy pytree: the structure the device program takes when only `scripted` runs."""
    import jax

    from train.jax_ppo import JaxPPOConfig, init_params

    return init_params(jax.random.PRNGKey(0), obs_size, action_size, JaxPPOConfig(hidden=(1,)))


@functools.lru_cache(maxsize=4)
def _device_program(config: envs.EnvConfig, episode_length: int):
    """One jitted program: reset every lane, run `episode_length` policy steps (lax.scan, no autoreset), and
    keep `run_episodes`' per-lane bookkeeping on the device. Its arguments are the policy's params (any
    pytree `train.jax_ppo.policy_mean` takes), `use_policy` (0: the zero action, `scripted`) and the keys."""
    import jax
    import jax.numpy as jnp

    from train.jax_ppo import policy_mean

    env = envs.compiled(config).env

    def program(params, use_policy, keys):
        states = jax.vmap(env.reset)(keys)
        n = keys.shape[0]
        dt = states.reward.dtype

        def act(obs):
            # the host path's policies see the float32 observation of the packed transfer: so does this one
            a = jnp.clip(policy_mean(params, obs.astype(jnp.float32)), -1.0, 1.0)
            return jnp.where(use_policy, a, 0.0).astype(obs.dtype)

        def one(carry, _):
            states, finished, success, impulse, ret, length, qp_fail = carry
            new = jax.vmap(env.step)(states, act(states.obs))
            live = ~finished
            ret = ret + jnp.where(live, new.reward, 0.0)
            length = length + live
            qp_fail = qp_fail + jnp.where(live, new.info["qp_failed"], 0.0)
            impulse = jnp.where(live, new.info["push_impulse"], impulse)
            terminated, truncated = new.terminated > 0.5, new.truncation > 0.5
            done = (terminated | truncated) & live
            success = jnp.where(done, truncated & ~terminated, success)
            carry = (new, finished | done, success, impulse, ret, length, qp_fail)
            return carry, new.data.qpos[0]

        zeros = jnp.zeros(n, dt)
        carry = (states, jnp.zeros(n, bool), jnp.zeros(n, bool), zeros, zeros, jnp.zeros(n, jnp.int32), zeros)
        (_, _, success, impulse, ret, length, qp_fail), qpos0 = jax.lax.scan(
            one, carry, None, length=episode_length)
        return {"success": success, "impulse": impulse, "return": ret, "length": length, "qp_fail": qp_fail,
                "qpos0": jnp.concatenate([states.data.qpos[:1], qpos0])}

    return jax.jit(program)


def run_episodes_on_device(cfg: EvalConfig, params: dict | None, *, scripted: bool = False,
                           record_lane0: bool = False, seeds: Sequence[int] | None = None) -> dict:
    """`run_episodes` for pure-JAX PPO params (`scripted=True`: the zero action; `params` then only gives the
    program's argument structure and may be None) with the whole sweep on the device: one jitted program
    (reset, the episodes, the bookkeeping) and one transfer at the end, no host round trip per step.

    Same episodes (seeds `cfg.seed + i`), same protocol and the same per-episode record as `run_episodes`
    (tested lane by lane), so the two paths can be mixed in one paired comparison."""
    import jax
    import jax.numpy as jnp

    from envs.batched import lane_keys

    seeds = episode_seeds(cfg, seeds)
    config = sweep_config(cfg)
    core = envs.compiled(config).env
    if params is None:
        if not scripted:
            raise ValueError("run_episodes_on_device needs params unless scripted=True")
        params = _dummy_params(core.obs_size, core.action_size)
    check_action_shape(params["log_std"].shape, core.action_size, "run_episodes_on_device")
    out = jax.device_get(_device_program(config, cfg.episode_length)(
        params, jnp.asarray(not scripted), lane_keys(seeds)))
    length = np.asarray(out["length"])
    # lane 0's poses from the reset to its episode's last step
    frames = int(length[0]) + 1
    return {
        "seed": seeds,
        "impulse": np.asarray(out["impulse"], float).tolist(),
        "success": np.asarray(out["success"], bool).tolist(),
        "return": np.asarray(out["return"], float).tolist(),
        "length": length.astype(int).tolist(),
        "qp_failure_rate": (np.asarray(out["qp_fail"], float) / np.maximum(length, 1)).tolist(),
        "lane0_qpos": np.asarray(out["qpos0"][:frames]).tolist() if record_lane0 else [],
        "policy_dt": core.policy_dt,
    }


def summarize(result: dict, cfg: EvalConfig) -> dict:
    imp, ok = np.asarray(result["impulse"]), np.asarray(result["success"])
    edges = np.linspace(0.0, cfg.impulse_max, cfg.bins + 1)
    idx = np.clip(np.digitize(imp, edges) - 1, 0, cfg.bins - 1)
    rates = [float(ok[idx == b].mean()) if np.any(idx == b) else None for b in range(cfg.bins)]
    counts = [int(np.sum(idx == b)) for b in range(cfg.bins)]
    return {
        "success_rate": float(ok.mean()),
        "bin_edges": edges.tolist(),
        "success_by_bin": rates,
        "episodes_by_bin": counts,
        "mean_return": float(np.mean(result["return"])),
        "mean_length": float(np.mean(result["length"])),
        "qp_failure_rate": float(np.mean(result["qp_failure_rate"])),
    }


def paired_comparison(success: np.ndarray, baseline_success: np.ndarray) -> dict:
    """Paired test of two policies on the same episodes: the discordant pairs and the exact two-sided
    McNemar p-value (binomial test of `only_policy` against `only_baseline` at 1/2), the test that fits
    paired pass/fail outcomes; the concordant episodes carry no information about the difference."""
    a, b = np.asarray(success, bool), np.asarray(baseline_success, bool)
    if a.shape != b.shape:
        raise ValueError(f"paired comparison needs the same episodes, got {a.shape} and {b.shape}")
    only_a, only_b = int(np.sum(a & ~b)), int(np.sum(b & ~a))
    n, k = only_a + only_b, min(only_a, only_b)
    p = min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)  # exact integers: no overflow at large n
    return {"episodes": int(a.size), "only_policy": only_a, "only_baseline": only_b,
            "success_difference": float(a.mean() - b.mean()), "mcnemar_p": p}


def write_video(qpos: list, path: Path, policy_dt: float, robot) -> None:
    import imageio.v2 as imageio

    from envs.render import StateRenderer

    r = StateRenderer(robot.mj_model, robot.base_body)
    stride = max(1, int(round(1.0 / (30 * policy_dt))))
    fps = 1.0 / (stride * policy_dt)
    with imageio.get_writer(path, fps=fps) as w:
        for q in qpos[::stride]:
            w.append_data(r.render(np.asarray(q)))
    r.close()


def plot(summaries: dict[str, dict], cfg: EvalConfig, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, s in summaries.items():
        edges = np.asarray(s["bin_edges"])
        mid = 0.5 * (edges[1:] + edges[:-1])
        y = [np.nan if v is None else v for v in s["success_by_bin"]]
        ax.plot(mid, y, marker="o", label=name)
    ax.set_xlabel("push impulse (N·s)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(cfg.env_id)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    d = EvalConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="SB3 .zip, pure-JAX params .pkl, 'scripted' (zero action) or "
                    "'step_reflex' (a scripted capture-step rule, stepping envs only)")
    ap.add_argument("--baseline", action="append", default=[], help="more policies to compare (e.g. scripted)")
    ap.add_argument("--env", default=d.env_id)
    ap.add_argument("--episodes", type=int, default=d.episodes)
    ap.add_argument("--episode-length", type=int, default=d.episode_length)
    ap.add_argument("--push-time", type=float, default=d.push_time)
    ap.add_argument("--impulse-max", type=float, default=d.impulse_max)
    ap.add_argument("--bins", type=int, default=d.bins)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                    help="run exactly these episodes instead of --episodes from --seed (e.g. an earlier "
                         "evaluation's discordant ones, rerun with a longer --episode-length)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--video", action="store_true", help="write an MP4 of lane 0 under --model")
    ap.add_argument("--engine", choices=("auto", "host", "device"), default="auto",
                    help="device: each policy's sweep is one jitted program on the device (scripted and .pkl "
                         "policies only); host: one batched step per tick, the policy on the host (any "
                         "policy); auto: device when every policy allows it")
    ap.add_argument("--float32", action="store_true")
    a = ap.parse_args(argv)
    configure_jax(float32=a.float32)
    cfg = EvalConfig(env_id=a.env, episodes=a.episodes, episode_length=a.episode_length, push_time=a.push_time,
                     impulse_max=a.impulse_max, bins=a.bins, seed=a.seed)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    core = envs.compiled(sweep_config(cfg)).env
    report: dict = {"config": dataclasses.asdict(cfg), "hardware": hardware(), "policies": {}}
    summaries = {}
    specs = [a.model] + a.baseline
    on_device = device_engine(a.engine, specs)
    if on_device:
        from train.jax_ppo import load_params

        loaded = {s: load_params(s)[0] for s in specs if s.endswith(".pkl")}
        template = next(iter(loaded.values()), None)  # scripted runs take the policies' program
    for i, spec in enumerate(specs):
        name = "scripted" if spec == "scripted" else f"{Path(spec).parent.name}/{Path(spec).stem}"
        name = name if name not in summaries else f"{name}#{i + 1}"  # two specs of one name stay apart
        record = i == 0 and a.video
        if on_device:
            scripted = spec == "scripted"
            res = run_episodes_on_device(cfg, template if scripted else loaded[spec], scripted=scripted,
                                         record_lane0=record, seeds=a.seeds)
        else:
            res = run_episodes(cfg, load_policy(spec, core.action_size, action_layout(core.layer)),
                               record_lane0=record, seeds=a.seeds)
        lane0 = res.pop("lane0_qpos")
        summaries[name] = summarize(res, cfg)
        report["policies"][name] = {"spec": spec, "summary": summaries[name], "episodes": res}
        print(f"{name:>12}: success {summaries[name]['success_rate']:.2f}  by impulse bin "
              f"{summaries[name]['success_by_bin']}  qp failures {summaries[name]['qp_failure_rate']:.3f}")
        (out / "eval.json").write_text(json.dumps(report, indent=2))  # after every policy: nothing is lost
        if i == 0:
            video = (lane0, res["policy_dt"])
    (first_name, first), *rest = report["policies"].items()
    report["paired_vs_first"] = {}
    for name, rec in rest:
        c = paired_comparison(first["episodes"]["success"], rec["episodes"]["success"])
        report["paired_vs_first"][name] = c
        print(f"{first_name} vs {name}: succeeds alone on {c['only_policy']} episodes, fails alone "
              f"on {c['only_baseline']} (of {c['episodes']}); exact McNemar p = {c['mcnemar_p']:.2g}")
    if report["paired_vs_first"]:
        (out / "eval.json").write_text(json.dumps(report, indent=2))
    plot(summaries, cfg, out / "push_success.png")
    print(f"wrote {out / 'eval.json'}")
    if a.video:  # last: an EGL teardown crash (seen once on the CPU VM) cannot cost the metrics
        write_video(video[0], out / "lane0.mp4", video[1], core.robot)
        print(f"wrote {out / 'lane0.mp4'}")


if __name__ == "__main__":
    main()
