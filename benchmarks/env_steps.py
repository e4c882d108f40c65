"""Policy steps per second of the batched env against batch size: QP action layer vs joint-PD actions.

    python benchmarks/env_steps.py --batch-sizes 1,8,32 --steps 10 --out benchmarks/results/env_steps_cpu.json
    python benchmarks/env_steps.py --batch-sizes 1024,2048,4096,8192 --steps 20 --float32 \
        --out /tmp/out/env_steps_gpu.json                                                   (GPU)

One measured call is a jitted `lax.scan` of `--steps` policy steps of `vmap(step)` with same-step
autoreset (what the pure-JAX trainer runs), under random actions in [−1, 1]: no host round trip per
step. Compile time (first call) is reported separately from the steady state (median of `--repeats`
calls, `block_until_ready`). A policy step is `sim_substeps` MJX steps plus, for the QP layer, one
solve of the whole priority cascade (so "QP at the policy rate"). Both action kinds run in the same
process, on the same device. `--envs` measures registered env ids instead (their own configs, e.g. the
capture-step env `wbqp/HumanoidBalanceStep-v0`, whose steps add the swing-foot planning of `envs.stepping`):

    python benchmarks/env_steps.py --envs wbqp/HumanoidBalance-v0,wbqp/HumanoidBalanceStep-v0 \
        --batch-sizes 4096 --steps 20 --float32 --out /tmp/out/env_steps_step.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def measure(action: str, batch: int, steps: int, repeats: int, episode_length: int, devices: int = 1,
            env_id: str | None = None) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    from envs.config import ActionKind, EnvConfig
    from envs.core import autoreset_step
    from envs.factory import make_env, replicated_robot

    if env_id is None:
        cfg = EnvConfig(action=ActionKind(action), episode_length=episode_length)
    else:
        from train.ppo import env_config

        cfg = env_config(env_id, episode_length)
        action = cfg.action.value
    if batch % devices:
        raise ValueError(f"batch {batch} must be divisible by --devices {devices}")
    mesh = Mesh(np.asarray(jax.devices()[:devices]), ("data",)) if devices > 1 else None
    env = make_env(cfg, replicated_robot(mesh) if mesh is not None else None)

    def shard(tree):  # data parallel: the env axis split over the mesh (no-op on one device)
        if mesh is None:
            return tree
        return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, NamedSharding(mesh, P("data"))), tree)

    @jax.jit
    def run(states, key):
        def one(states, k):
            a = shard(jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0))
            states, out = autoreset_step(env, states, a)
            return shard(states), (out.qp_failed, out.terminated)

        return jax.lax.scan(one, states, jax.random.split(key, steps))

    t0 = time.perf_counter()
    states = jax.jit(lambda k: shard(jax.vmap(env.reset)(k)))(jax.random.split(jax.random.PRNGKey(0), batch))
    jax.block_until_ready(states)
    t_reset = time.perf_counter() - t0
    t0 = time.perf_counter()
    states, (fail, term) = run(states, jax.random.PRNGKey(1))
    jax.block_until_ready(states)
    t_first = time.perf_counter() - t0
    times, fails, falls = [], [], []
    for r in range(repeats):
        t0 = time.perf_counter()
        states, (fail, term) = run(states, jax.random.PRNGKey(2 + r))
        jax.block_until_ready(states)
        times.append(time.perf_counter() - t0)
        fails.append(float(jnp.mean(fail)))
        falls.append(float(jnp.sum(term)))
    t = statistics.median(times)
    return {
        "action": action,
        "env_id": env_id,
        "batch": batch,
        "devices": devices,
        "steps_per_call": steps,
        "reset_compile_s": t_reset,
        "first_call_s": t_first,
        "call_s_median": t,
        "policy_steps_per_s": batch * steps / t,
        "ms_per_batched_step": 1e3 * t / steps,
        "qp_failure_rate": statistics.mean(fails),
        "falls_per_call": statistics.mean(falls),
        "policy_dt_s": env.policy_dt,
        "sim_substeps": cfg.sim_substeps,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch-sizes", default="1,8,32")
    ap.add_argument("--actions", default="qp,joint_pd", help="comma list of: qp, joint_pd")
    ap.add_argument("--envs", default=None,
                    help="comma list of registered env ids, measured with their own configs (replaces --actions)")
    ap.add_argument("--steps", type=int, default=10, help="policy steps per measured call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episode-length", type=int, default=300)
    ap.add_argument("--devices", default="1", help="comma list of device counts to shard the batch over (issue 9)")
    ap.add_argument("--float32", action="store_true", help="float32 (default float64)")
    ap.add_argument("--out", required=True, help="JSON output file")
    a = ap.parse_args(argv)

    from train._runtime import configure_jax

    configure_jax(float32=a.float32)
    import jax

    dev = jax.devices()[0]
    rows = []
    for n_dev in [int(x) for x in a.devices.split(",")]:
        if n_dev > len(jax.devices()):
            raise ValueError(f"--devices {n_dev} > {len(jax.devices())} available devices")
        kinds = ([(None, e.strip()) for e in a.envs.split(",")] if a.envs
                 else [(x.strip(), None) for x in a.actions.split(",")])
        for action, env_id in kinds:
            for batch in [int(b) for b in a.batch_sizes.split(",")]:
                row = measure(action, batch, a.steps, a.repeats, a.episode_length, n_dev, env_id)
                rows.append(row)
                print(f"{env_id or row['action']:>9} batch {batch:>6} on {n_dev} dev: {row['policy_steps_per_s']:>10.1f} policy steps/s  "
                      f"({row['ms_per_batched_step']:.2f} ms per batched step; first call {row['first_call_s']:.1f} s; "
                      f"QP failures {row['qp_failure_rate']:.3f})", flush=True)
    report = {
        "device": getattr(dev, "device_kind", str(dev)),
        "backend": jax.default_backend(),
        "dtype": "float32" if a.float32 else "float64",
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "rows": rows,
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
