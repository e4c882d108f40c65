"""Throughput of the MJX dynamics terms and the task library, batched, next to `mjx.step`.

Measures, per batch size, the steady-state time of one jitted, vmapped call of

- `terms`:  forward_terms → whole_body_terms (H, bias, J_s, X, V)
- `tasks`:  forward_terms → whole_body_terms + centroidal + a typical task set (COM, angular
            momentum, pelvis and torso orientation, both feet, both hands, posture)
- `step`:   mjx.step (the peer: one physics step of the same robot)

with compile time reported separately. Runs unchanged on CPU or GPU.

    python benchmarks/bench_dynamics.py --batch 1,64,1024,4096 --dtype float32 --out results.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", default="1,64,1024", help="comma-separated batch sizes")
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    ap.add_argument("--iters", type=int, default=20, help="timed calls per measurement")
    ap.add_argument("--out", default=None, help="write results as JSON here")
    args = ap.parse_args()

    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx

    from wbqp_jax import dynamics as dyn
    from wbqp_jax import tasks as T
    from wbqp_jax.robots import load_humanoid

    robot = load_humanoid()
    m = robot.m
    dt = jnp.float64 if args.dtype == "float64" else jnp.float32
    task_list = (
        T.ComTask(),
        T.AngularMomentumTask(),
        T.FrameOrientationTask(dyn.frame(robot, "pelvis")),
        T.FrameOrientationTask(dyn.frame(robot, "torso")),
        T.FrameTask(dyn.frame(robot, "left_foot")),
        T.FrameTask(dyn.frame(robot, "right_foot")),
        T.FramePositionTask(dyn.frame(robot, "left_palm")),
        T.FramePositionTask(dyn.frame(robot, "right_palm")),
        T.PostureTask.create(robot),
    )

    def data(qpos, qvel):
        return mjx.make_data(m).replace(qpos=qpos, qvel=qvel)

    def terms_one(qpos, qvel):
        d = dyn.forward_terms(m, data(qpos, qvel))
        return dyn.whole_body_terms(robot, m, d, jnp.ones(robot.N_S, dt))

    def tasks_one(qpos, qvel, targets):
        d = dyn.forward_terms(m, data(qpos, qvel))
        wbt = dyn.whole_body_terms(robot, m, d, jnp.ones(robot.N_S, dt))
        return wbt, [t.evaluate(robot, m, d, tg) for t, tg in zip(task_list, targets)]

    def step_one(qpos, qvel):
        return mjx.step(m, data(qpos, qvel)).qpos

    q0 = jnp.asarray(robot.keyframe_qpos("stand"), dt)
    d0 = dyn.forward_terms(m, data(q0, jnp.zeros(robot.nv, dt)))
    targets0 = [t.hold_target(robot, m, d0, 10.0, 2.0) for t in task_list]

    results = {
        "device": jax.devices()[0].device_kind,
        "platform": jax.devices()[0].platform,
        "host": platform.node(),
        "jax": jax.__version__,
        "dtype": args.dtype,
        "robot": repr(robot),
        "rows": [],
    }
    print(f"device: {results['device']} ({results['platform']}), dtype {args.dtype}")
    with jax.default_matmul_precision("highest"):
        for B in [int(b) for b in args.batch.split(",")]:
            rng = np.random.default_rng(0)
            qpos = jnp.tile(q0, (B, 1)).at[:, 7:].add(jnp.asarray(rng.normal(size=(B, robot.nq - 7)) * 0.1, dt))
            qvel = jnp.asarray(rng.normal(size=(B, robot.nv)) * 0.3, dt)
            targets = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), targets0)
            cases = {
                "terms": (jax.jit(jax.vmap(terms_one)), (qpos, qvel)),
                "tasks": (jax.jit(jax.vmap(tasks_one)), (qpos, qvel, targets)),
                "step": (jax.jit(jax.vmap(step_one)), (qpos, qvel)),
            }
            row = {"batch": B}
            for name, (fn, fargs) in cases.items():
                t0 = time.perf_counter()
                jax.block_until_ready(fn(*fargs))
                compile_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                for _ in range(args.iters):
                    out = fn(*fargs)
                jax.block_until_ready(out)
                per_call = (time.perf_counter() - t0) / args.iters
                row[name] = {"compile_s": compile_s, "call_ms": 1e3 * per_call, "us_per_robot": 1e6 * per_call / B}
            results["rows"].append(row)
            print(
                f"B={B:6d}  "
                + "  ".join(f"{k}: {row[k]['call_ms']:8.3f} ms ({row[k]['us_per_robot']:7.2f} us/robot)" for k in cases)
            )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
