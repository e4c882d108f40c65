"""Closed-loop benchmark: control-rate study and batched throughput of the QP controller in MJX.

    python benchmarks/closed_loop.py rate  [--behaviour sway] [--rates 2 5 10] [--push 20] [--out rate.json]
    python benchmarks/closed_loop.py batch [--batch-sizes 1 8 64] [--seconds 0.5] [--float32] [--out batch.json]
    python benchmarks/closed_loop.py jump  [--apex 0.18 0.2] [--controllers jump default] [--out jump.json]
    python benchmarks/closed_loop.py warm  [--batch 8] [--push 20] [--seconds 1] [--float32] [--out warm.json]

`rate`: one behaviour under different control periods (`control_every` physics steps of 2 ms with the
torque held); reports COM tracking error, survival and wall time per simulated second; with `--push J`
also a standing push of J N·s in 4 directions (0/90/180/270°) per rate (survival, QP failures).
`batch`: the push-recovery scenario with `B` robots in one `jit(vmap(simulate))` call; reports
compile time separately from steady state (`block_until_ready`), control ticks per second and robot
physics steps per second, for the QP controller and the joint-PD baseline (the peer) in the same run.
`jump`: the vertical jump for each planned COM apex under each controller (`jump`: the jump's own
controller with the angular-momentum task, `behaviours.jump_controller`; `default`: without it);
reports take-off, flight time, apex (COM and pelvis), base tilt at take-off / in flight / after
touch-down, time survived after touch-down, QP failure rate and torque-limit violation.
`warm`: the push-recovery batch with the controller's warm start across ticks off and on
(`WholeBodyController.warm_start`): iterations per tick, cap hits, QP failures, survival, steady time.
Runs unchanged on a GPU (`JAX_PLATFORMS=cuda`); the device is printed and stored.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax


def _setup(float32: bool):
    if not float32:
        jax.config.update("jax_enable_x64", True)
    from wbqp_jax.compile_cache import enable_compilation_cache

    enable_compilation_cache(0.5)


def _device() -> str:
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', '')} ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


def rate_study(args) -> dict:
    import numpy as np

    from wbqp_jax.control.behaviours import push_grid, run_behaviour
    from wbqp_jax.robots import load_humanoid

    robot = load_humanoid()
    dirs = (0.0, 90.0, 180.0, 270.0)
    rows = []
    for k in args.rates:
        t0 = time.time()
        r = run_behaviour(args.behaviour, robot, controller="qp", batch=1, control_every=k, duration=args.seconds)
        wall = time.time() - t0
        err = np.linalg.norm(r.log.com[0] - r.reference.com, axis=-1)
        row = {"control_every": k, "control_hz": 1.0 / (robot.dt * k), "com_rms_error_m": float(np.sqrt(np.mean(err**2))),
               "com_max_error_m": float(err.max()), "survived": bool(r.outcome.survived.all()),
               "qp_failure_rate": float(r.outcome.qp_failure_rate.mean()),
               "torque_violation": float(r.outcome.torque_violation.max()), "wall_s_incl_compile": wall}
        if args.push > 0:
            pushes, _ = push_grid([args.push], dirs)
            p = run_behaviour("push", robot, controller="qp", batch=len(dirs), pushes=pushes, control_every=k,
                              duration=2.0)
            row.update({"push_Ns": args.push, "push_directions_deg": list(dirs),
                        "push_survived": [bool(x) for x in p.outcome.survived],
                        "push_qp_failure_rate": float(p.outcome.qp_failure_rate.mean()),
                        "push_torque_violation": float(p.outcome.torque_violation.max())})
        rows.append(row)
        print(json.dumps(row))
    return {"study": "rate", "behaviour": args.behaviour, "seconds": args.seconds, "device": _device(), "rows": rows}


def batch_study(args) -> dict:
    import jax.numpy as jnp
    import numpy as np

    from wbqp_jax.control import references as R
    from wbqp_jax.control.behaviours import default_baseline, default_controller, push_grid
    from wbqp_jax.control.controller import reference_policy
    from wbqp_jax.control.sim import initial_data, simulate
    from wbqp_jax.robots import load_humanoid

    robot = load_humanoid()
    dt = robot.dt * args.control_every
    ref = R.standing(R.standing_geometry(robot), args.seconds, dt)
    n = ref.n_ticks
    d0 = initial_data(robot)
    rows = []
    for name in ("qp", "pd"):
        if name == "qp":
            ctrl = default_controller(robot)
            policy, ps0 = reference_policy(ctrl), ctrl.init(d0)
        else:
            policy, ps0 = default_baseline(robot).policy(robot.m), jnp.zeros((), d0.qpos.dtype)

        def one(push, policy=policy, ps0=ps0):
            return simulate(robot, d0, policy, ps0, ref, n_ticks=n, control_every=args.control_every, push=push)

        fn = jax.jit(jax.vmap(one))
        for B in args.batch_sizes:
            pushes, _ = push_grid([20.0], np.linspace(0, 360, B, endpoint=False), t_start=0.1)
            t0 = time.time()
            out = fn(pushes)
            jax.block_until_ready(out)
            compile_s = time.time() - t0
            times = []
            for _ in range(args.repeats):
                t0 = time.time()
                jax.block_until_ready(fn(pushes))
                times.append(time.time() - t0)
            steady = float(np.median(times))
            fails = float(np.mean(np.asarray(out[3].qp_failed))) if name == "qp" else 0.0
            row = {"controller": name, "batch": B, "ticks": n, "compile_plus_first_s": compile_s, "steady_s": steady,
                   "control_ticks_per_s": B * n / steady, "physics_steps_per_s": B * n * args.control_every / steady,
                   "realtime_factor_per_robot": args.seconds / steady, "qp_failure_rate": fails}
            rows.append(row)
            print(json.dumps(row))
    return {"study": "batch", "seconds": args.seconds, "control_every": args.control_every,
            "dtype": "float32" if args.float32 else "float64", "device": _device(), "rows": rows}


def jump_study(args) -> dict:
    import jax.numpy as jnp
    import numpy as np

    from wbqp_jax.control import references as R
    from wbqp_jax.control.behaviours import default_controller, jump_controller, jump_metrics, run_chunked
    from wbqp_jax.control.metrics import outcome
    from wbqp_jax.control.sim import Push
    from wbqp_jax.robots import load_humanoid

    robot = load_humanoid()
    dt = robot.dt * args.control_every
    geo = R.standing_geometry(robot)
    pushes = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (args.batch, *jnp.shape(x))), Push.none())
    rows = []
    for name in args.controllers:
        ctrl = jump_controller(robot) if name == "jump" else default_controller(robot)
        for apex in args.apex:
            ref, plan = R.jump(geo, dt, apex=apex)
            t0 = time.time()
            log, info = run_chunked(robot, "qp", ref, pushes, control_every=args.control_every, ctrl=ctrl)
            wall = time.time() - t0
            out = outcome(log, tau_min=robot.tau_min, tau_max=robot.tau_max, mu_sim=1.0, mu_qp=robot.mu,
                          qp_failed=info.qp_failed)
            m = jump_metrics(log, plan, dt, survived=bool(out.survived[0]))
            row = {"controller": name, "apex_planned_m": apex, "ticks": ref.n_ticks, "survived": bool(out.survived.all()),
                   **m, "qp_failure_rate": float(out.qp_failure_rate.mean()),
                   "torque_violation": float(out.torque_violation.max()),
                   "friction_violation": float(out.friction_violation.max()), "wall_s_incl_compile": wall}
            rows.append(row)
            print(json.dumps(row))
    return {"study": "jump", "control_every": args.control_every, "batch": args.batch, "device": _device(),
            "rows": rows}


def warm_study(args) -> dict:
    """The push-recovery batch with the controller's warm start across ticks off and on
    (`WholeBodyController.warm_start`): iterations per tick (the mean lane, and the slowest lane per level
    summed, which is what a vmapped batch pays), cap hits, QP failures, survival, steady time, and how far
    the commanded torques move."""
    import dataclasses

    import numpy as np

    from wbqp_jax.control import references as R
    from wbqp_jax.control.behaviours import default_controller, push_grid
    from wbqp_jax.control.controller import reference_policy
    from wbqp_jax.control.sim import initial_data, simulate
    from wbqp_jax.robots import load_humanoid

    robot = load_humanoid()
    ref = R.standing(R.standing_geometry(robot), args.seconds, robot.dt * args.control_every)
    d0 = initial_data(robot)
    pushes, _ = push_grid([args.push], np.linspace(0, 360, args.batch, endpoint=False), t_start=0.1)
    rows, taus = [], {}
    for warm in (False, True):
        ctrl = dataclasses.replace(default_controller(robot), warm_start=warm)
        policy, ps0 = reference_policy(ctrl), ctrl.init(d0)
        fn = jax.jit(jax.vmap(lambda p: simulate(robot, d0, policy, ps0, ref, n_ticks=ref.n_ticks,
                                                 control_every=args.control_every, push=p)))
        t0 = time.time()
        jax.block_until_ready(fn(pushes))
        compile_s = time.time() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.time()
            out = jax.block_until_ready(fn(pushes))
            times.append(time.time() - t0)
        _, _, log, info = out
        it = np.asarray(info.iterations)  # (batch, ticks, K)
        taus[warm] = np.asarray(log.tau_cmd)
        row = {"warm_start": warm, "batch": args.batch, "ticks": ref.n_ticks, "compile_plus_first_s": compile_s,
               "steady_s": float(np.median(times)), "iterations_per_tick_mean_lane": float(it.sum(-1).mean()),
               "iterations_per_tick_slowest_lanes": float(it.max(0).sum(-1).mean()),
               "iterations_per_level": it.mean((0, 1)).round(2).tolist(),
               "at_cap": float(np.mean(it >= ctrl.stack.solver.max_iter)),
               "qp_failure_rate": float(np.mean(np.asarray(info.qp_failed))),
               "final_pelvis_height_min": float(np.asarray(log.qpos)[:, -1, 2].min())}
        rows.append(row)
        print(json.dumps(row), flush=True)
    dtau = np.abs(taus[True] - taus[False])
    return {"study": "warm", "push": args.push, "seconds": args.seconds, "control_every": args.control_every,
            "dtype": "float32" if args.float32 else "float64", "device": _device(), "rows": rows,
            "tau_difference_median": float(np.median(dtau)), "tau_difference_max": float(dtau.max())}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="study", required=True)
    r = sub.add_parser("rate")
    r.add_argument("--behaviour", default="sway")
    r.add_argument("--rates", type=int, nargs="+", default=[2, 5, 10], help="physics steps (2 ms) per control tick")
    r.add_argument("--seconds", type=float, default=3.0)
    r.add_argument("--push", type=float, default=0.0, help="also a standing push of this many N·s per rate")
    b = sub.add_parser("batch")
    b.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8, 64])
    b.add_argument("--seconds", type=float, default=0.5)
    b.add_argument("--control-every", type=int, default=5)
    b.add_argument("--repeats", type=int, default=3)
    j = sub.add_parser("jump")
    j.add_argument("--apex", type=float, nargs="+", default=[0.18], help="planned COM rise above standing, m")
    j.add_argument("--controllers", nargs="+", choices=("jump", "default"), default=["jump"])
    j.add_argument("--control-every", type=int, default=5)
    j.add_argument("--batch", type=int, default=1)
    w = sub.add_parser("warm")
    w.add_argument("--batch", type=int, default=8, help="pushed robots (directions evenly spread)")
    w.add_argument("--push", type=float, default=20.0, help="push impulse, N·s")
    w.add_argument("--seconds", type=float, default=1.0)
    w.add_argument("--control-every", type=int, default=5)
    w.add_argument("--repeats", type=int, default=1)
    for sp in (r, b, j, w):
        sp.add_argument("--float32", action="store_true")
        sp.add_argument("--out", default=None, help="JSON output file")
    args = p.parse_args(argv)
    _setup(args.float32)
    res = {"rate": rate_study, "batch": batch_study, "jump": jump_study, "warm": warm_study}[args.study](args)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
