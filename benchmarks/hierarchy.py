"""Benchmark of the strict-priority cascade on the embedded 30-joint humanoid, side by side with CPU peers.

The cascade (4 levels, `wbqp_jax.solve_hierarchy`, reduced formulation: 68 variables per level):
  0 contacts (6-D zero acceleration of each support foot; weight = active)
  1 COM acceleration + centroidal angular momentum rate
  2 pelvis orientation + swing foot (right foot, 6-D; weight = 1 − active[right])
  3 posture (30 joints) + the final regularization
States: the standing keyframe with random joint offsets/velocities per lane and mixed contact states
(double, left-only, right-only support), random task feed-forwards.

For every batch size it reports, in separate columns: the compile time (first call, lower + compile), the
steady-state time of the dynamics + task terms (`inputs`), of the cascade alone (`solve`), and of both
(`tick`), the per-lane time, mean iterations per level and the fraction of lanes with every level SOLVED.
Batch 1 is a plain `jit` (no vmap). At batch 1 it also measures work reuse between levels (warm start on /
off) and the full formulation (110 variables).

Peers (CPU, float64, one problem at a time, in the same run): the same cascade solved level by level by PIQP
and by ProxQP (dense), each level's QP built by `wbqp_jax.hierarchy.level_problem` from that peer's own
previous levels (so it is the peer's own cascade). Their time is setup + solve of the four levels; building
the QPs (a jitted JAX call) is excluded from the peers' time and reported separately — that favours the
peers. Tolerance `--tol` (absolute) for everyone in float64; float32 runs of ours use the solver's float32
defaults, a pin tolerance of 1e-2 and regularization 1e-3 (every level) + 1e-2 (last level).

    python benchmarks/hierarchy.py --quick
    python benchmarks/hierarchy.py --batches 1 64 512 --out benchmarks/out/hierarchy_cpu
    python benchmarks/hierarchy.py --batches 1 64 512 1024 4096 8192 --dtype float32 --out benchmarks/out/hierarchy_gpu
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np


def parse():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short run: batches 1 8, few repeats, 5 peer problems")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64, 512, 1024, 4096, 8192])
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float64")
    ap.add_argument("--tol", type=float, default=1e-6, help="absolute solver tolerance (float64)")
    ap.add_argument("--max-iter", type=int, default=50,
                    help="solver iteration cap per level (the controller's float32 default is 20, "
                         "`control.controller.default_solver`)")
    ap.add_argument("--cholesky", choices=["xla", "fused", "triton"], default="triton",
                    help="factorization of the level solver (`InteriorPoint(cholesky=...)`; fused, triton: GPU batches)")
    ap.add_argument("--refine", type=int, default=None,
                    help="`InteriorPoint(refine=...)`: refinement steps per Newton solve (default: the dtype's)")
    ap.add_argument("--refine-predictor", type=int, default=None,
                    help="`InteriorPoint(refine_predictor=...)`: the same for the predictor's solve (default: --refine)")
    ap.add_argument("--warm-tick", type=float, default=None, metavar="EPS",
                    help="also time the next control tick: the states moved by EPS (qvel and feed-forward by "
                         "EPS·N(0,1), joint angles by 0.1·EPS·N(0,1)) solved cold and warm started from this "
                         "tick's level solutions (`solve_hierarchy(warm_start=...)`)")
    ap.add_argument("--compaction", type=float, default=None,
                    help="`InteriorPoint(compaction=...)`: fraction of lanes below which the unfinished ones "
                         "finish in a smaller batch (0: off; default: the solver's, 0.125)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--peer-problems", type=int, default=20, help="states whose cascade each CPU peer solves")
    ap.add_argument("--peers", nargs="*", default=["piqp", "proxqp"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", default=None,
                    help="directory: trace one cascade solve at the last batch size with jax.profiler "
                         "(perfetto JSON; summarize with benchmarks/trace_summary.py)")
    ap.add_argument("--out", default="benchmarks/out/hierarchy", help="output prefix: PREFIX.json and PREFIX.md")
    a = ap.parse_args()
    if a.quick:
        a.batches = [1, 8] if a.batches == ap.get_default("batches") else a.batches
        a.repeats = min(a.repeats, 5)
        a.peer_problems = min(a.peer_problems, 5)
    return a


# ----------------------------------------------------------------------------------------------------------
# The scenario
# ----------------------------------------------------------------------------------------------------------


def scenario():
    """`(robot, tasks, levels)` of the 4-level humanoid cascade (`wbqp_jax.tasks.biped_cascade`)."""
    from wbqp_jax.robots import load_humanoid
    from wbqp_jax.tasks import biped_cascade

    robot = load_humanoid()
    tasks, levels = biped_cascade(robot)
    return robot, tasks, levels


def make_inputs(robot, tasks):
    """`inputs(qpos, qvel, active, ff) -> (terms, task_terms, weights)` for one robot (jittable)."""
    from wbqp_jax.tasks import biped_cascade_inputs

    return lambda qpos, qvel, active, ff: biped_cascade_inputs(robot, tasks, qpos, qvel, active, ff)


def states(robot, batch, seed, dtype):
    rng = np.random.default_rng(seed)
    mm = robot.mj_model
    qpos = np.tile(mm.key_qpos[0], (batch, 1))
    qpos[:, 7:] += 0.03 * rng.standard_normal((batch, mm.nq - 7))
    qvel = 0.1 * rng.standard_normal((batch, mm.nv))
    modes = np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    active = modes[np.arange(batch) % 3]
    sizes = {"com": 3, "angular_momentum": 3, "pelvis": 3, "swing": 6, "posture": mm.nu}
    ff = {k: 0.3 * rng.standard_normal((batch, n)) for k, n in sizes.items()}
    cast = lambda a: np.asarray(a, dtype)  # noqa: E731
    return cast(qpos), cast(qvel), cast(active), {k: cast(v) for k, v in ff.items()}


# ----------------------------------------------------------------------------------------------------------
# Timing helpers
# ----------------------------------------------------------------------------------------------------------


def timed(f, args, repeats):
    """(compile seconds, median steady-state ms, result) of a jitted `f`."""
    import jax

    t0 = time.perf_counter()
    out = f(*args)
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f(*args)
        jax.block_until_ready(out)
        ts.append(time.perf_counter() - t0)
    return compile_s, 1e3 * statistics.median(ts), out


def lane(tree, i):
    import jax

    return jax.tree_util.tree_map(lambda a: a[i], tree)


# ----------------------------------------------------------------------------------------------------------
# CPU peers: the same cascade, level by level
# ----------------------------------------------------------------------------------------------------------


def _dense(qp):
    n = qp.q.shape[0]
    g = lambda a, shape: np.zeros(shape) if a is None else np.asarray(a, np.float64)  # noqa: E731
    return dict(
        P=g(qp.P, (n, n)), q=g(qp.q, n), A=g(qp.A, (0, n)), b=g(qp.b, 0), C=g(qp.C, (0, n)),
        l=g(qp.l, 0), u=g(qp.u, 0), lb=g(qp.lb, n), ub=g(qp.ub, n),
    )


def peer_solve(name, qp, tol):
    """Setup + solve one dense QP with a CPU peer; returns (x, seconds, solved)."""
    d = _dense(qp)
    if name == "piqp":
        import piqp

        t0 = time.perf_counter()
        s = piqp.DenseSolver()
        s.settings.eps_abs, s.settings.eps_rel = tol, 0.0
        s.setup(np.asfortranarray(d["P"]), d["q"], np.asfortranarray(d["A"]), d["b"], np.asfortranarray(d["C"]),
                d["l"], d["u"], d["lb"], d["ub"])
        st = s.solve()
        dt = time.perf_counter() - t0
        return np.array(s.result.x), dt, st == piqp.PIQP_SOLVED
    if name == "proxqp":
        import proxsuite

        big = 1e20  # ProxQP takes large finite numbers for "no bound"
        clip = lambda a: np.clip(a, -big, big)  # noqa: E731
        n, m_eq, m_in = d["q"].shape[0], d["A"].shape[0], d["C"].shape[0]
        t0 = time.perf_counter()
        s = proxsuite.proxqp.dense.QP(n, m_eq, m_in, box_constraints=True)
        s.settings.eps_abs, s.settings.eps_rel = tol, 0.0
        s.settings.verbose = False
        s.init(d["P"], d["q"], d["A"], d["b"], d["C"], clip(d["l"]), clip(d["u"]), clip(d["lb"]), clip(d["ub"]))
        s.solve()
        dt = time.perf_counter() - t0
        ok = s.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        return np.array(s.results.x), dt, ok
    raise ValueError(f"unknown peer {name!r}")


def peer_cascade(name, stack, build_level, J_levels, terms, tt, w, tol):
    """Solve the cascade level by level with a peer; returns (seconds in the peer, build seconds, ok, tau)."""
    import jax.numpy as jnp

    from wbqp_jax.hierarchy import level_variables

    pinned, t_peer, t_build, ok = [], 0.0, 0.0, True
    for k in range(stack.n_levels):
        t0 = time.perf_counter()
        qp = build_level[k](terms, tt, w, tuple(pinned))
        qp = type(qp)(**{f: None if getattr(qp, f) is None else np.asarray(getattr(qp, f)) for f in
                         ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")})
        t_build += time.perf_counter() - t0
        x, dt, solved = peer_solve(name, qp, tol)
        t_peer += dt
        ok &= bool(solved)
        v = level_variables(stack, terms, jnp.asarray(x))
        pinned.append(J_levels[k](tt) @ v.qdd)
    return t_peer, t_build, ok, np.asarray(v.tau)


# ----------------------------------------------------------------------------------------------------------


def main():
    args = parse()
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from wbqp_jax.formulation import Layout
    from wbqp_jax.hierarchy import Formulation, Stack, level_problem, solve_hierarchy
    from wbqp_jax.qp.problem import Status
    from wbqp_jax.qp.solvers import InteriorPoint

    dtype = np.float64 if args.dtype == "float64" else np.float32
    robot, tasks, levels = scenario()
    comp = {} if args.compaction is None else {"compaction": args.compaction}
    if args.refine is not None:
        comp["refine"] = args.refine
    if args.refine_predictor is not None:
        comp["refine_predictor"] = args.refine_predictor
    if dtype == np.float64:
        solver = InteriorPoint(tol=args.tol, max_iter=args.max_iter, cholesky=args.cholesky, **comp)
        pin_tol = max(1e-5, 10 * args.tol)
    else:
        # float32: the stack's float32 defaults (`Stack.resolve`: 1e-2 band, 1e-5 / 1e-4 regularization,
        # δ_min 1e-5), the solver's float32 tolerances
        solver, pin_tol = InteriorPoint(max_iter=args.max_iter, cholesky=args.cholesky, **comp), None
    regs = {}
    stack = Stack(levels, solver=solver, pin_tol=pin_tol, **regs)
    inputs = make_inputs(robot, tasks)
    layout = Layout.create(n_j=robot.mj_model.nu, n_s=2, n_p=4, n_f=4)
    dev = jax.devices()[0]
    hw = dict(
        platform=dev.platform,
        device=getattr(dev, "device_kind", str(dev)),
        cpu=_cpu_name(),
        cores=os.cpu_count(),
        jax=jax.__version__,
        python=platform.python_version(),
    )
    print(f"# hierarchy benchmark: {hw}, dtype {args.dtype}, tol {args.tol if dtype == np.float64 else 'f32 default'}")

    def solve_fn(st):
        return lambda terms, tt, w: solve_hierarchy(st, terms, tt, w, layout=layout)

    def warm_fn(st):
        return lambda terms, tt, w, ws: solve_hierarchy(st, terms, tt, w, layout=layout, warm_start=ws)

    rows = []
    for batch in args.batches:
        qpos, qvel, active, ff = states(robot, batch, args.seed, dtype)
        if batch == 1:
            one = lambda a: jax.tree_util.tree_map(lambda x: jnp.asarray(x[0]), a)  # noqa: E731
            ins = (one(qpos), one(qvel), one(active), one(ff))
            f_in = jax.jit(inputs)
            f_solve = jax.jit(solve_fn(stack))
            f_tick = jax.jit(lambda *a: solve_fn(stack)(*inputs(*a)))
        else:
            ins = (jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(active), jax.tree_util.tree_map(jnp.asarray, ff))
            f_in = jax.jit(jax.vmap(inputs))
            f_solve = jax.jit(jax.vmap(solve_fn(stack)))
            f_tick = jax.jit(jax.vmap(lambda *a: solve_fn(stack)(*inputs(*a))))
        c_in, t_in, probs = timed(f_in, ins, args.repeats)
        c_solve, t_solve, sol = timed(f_solve, probs, args.repeats)
        c_tick, t_tick, _ = timed(f_tick, ins, args.repeats)
        status = np.asarray(sol.status).reshape(-1, stack.n_levels)
        iters = np.asarray(sol.iterations).reshape(-1, stack.n_levels)
        row = dict(
            batch=batch, compile_inputs_s=c_in, compile_solve_s=c_solve, compile_tick_s=c_tick,
            inputs_ms=t_in, solve_ms=t_solve, tick_ms=t_tick, solve_us_per_lane=1e3 * t_solve / batch,
            iterations_per_level=iters.mean(axis=0).round(2).tolist(),
            # under vmap every lane runs until the slowest lane of its level stops: this is what costs
            iterations_max_per_level=iters.max(axis=0).tolist(),
            solved_fraction=float(np.mean(np.all(status == Status.SOLVED, axis=1))),
            fallback_fraction=float(np.mean(np.any(np.asarray(sol.fallback).reshape(-1, stack.n_levels), axis=1))),
        )
        if args.warm_tick is not None:
            row.update(warm_tick(args.warm_tick, robot, batch, dtype, stack, f_in, f_solve, warm_fn, sol, args))
        if batch == 1:
            alt = not stack.resolve(dtype).warm_start  # the other level start than the default's
            for label, st in (("alt_start", Stack(levels, solver=solver, pin_tol=pin_tol, warm_start=alt, **regs)),
                              ("full_formulation", Stack(levels, solver=solver, pin_tol=pin_tol,
                                                         formulation=Formulation.FULL, **regs))):
                _, t_v, s_v = timed(jax.jit(solve_fn(st)), probs, args.repeats)
                row[f"{label}_solve_ms"] = t_v
                row[f"{label}_iterations"] = np.asarray(s_v.iterations).tolist()
                row[f"{label}_solved"] = bool(np.all(np.asarray(s_v.status) == Status.SOLVED))
        rows.append(row)
        print(json.dumps(row))
    if args.profile:
        with jax.profiler.trace(args.profile, create_perfetto_trace=True):
            jax.block_until_ready(f_solve(*probs))

    peers = {}
    if args.peers and dtype == np.float64:
        qpos, qvel, active, ff = states(robot, args.peer_problems, args.seed + 1, dtype)
        f_in = jax.jit(inputs)
        f_solve = jax.jit(solve_fn(stack))
        build_level = [
            jax.jit(lambda terms, tt, w, pinned, k=k: level_problem(stack, terms, tt, k, pinned, w, layout))
            for k in range(stack.n_levels)
        ]
        names = [[t.name for t in level] for level in levels]
        J_levels = [(lambda tt, n=n: jnp.concatenate([tt[x].J for x in n])) for n in names]
        ours, per = [], {p: dict(t=[], build=[], ok=0, dtau=[]) for p in args.peers}
        for i in range(args.peer_problems):
            terms, tt, w = f_in(*(jax.tree_util.tree_map(lambda a: jnp.asarray(a[i]), x) for x in (qpos, qvel, active, ff)))
            _, t_ours, s = timed(f_solve, (terms, tt, w), max(3, args.repeats // 4))
            ours.append(t_ours)
            for p in args.peers:
                peer_cascade(p, stack, build_level, J_levels, terms, tt, w, args.tol)  # warm the builders
                t_p, t_b, ok, tau = peer_cascade(p, stack, build_level, J_levels, terms, tt, w, args.tol)
                per[p]["t"].append(1e3 * t_p)
                per[p]["build"].append(1e3 * t_b)
                per[p]["ok"] += int(ok)
                per[p]["dtau"].append(float(np.max(np.abs(tau - np.asarray(s.tau)))))
        peers["ours_solve_ms_median"] = statistics.median(ours)
        for p, r in per.items():
            peers[p] = dict(
                cascade_ms_median=statistics.median(r["t"]),
                build_ms_median=statistics.median(r["build"]),
                solved=f"{r['ok']}/{args.peer_problems}",
                max_abs_tau_difference_vs_ours=max(r["dtau"]),
            )
        print(json.dumps(peers))

    result = dict(hardware=hw, dtype=args.dtype, tol=args.tol, pin_tol=stack.resolve(dtype).pin_tol, max_iter=args.max_iter,
                  cholesky=args.cholesky, refine=args.refine, refine_predictor=args.refine_predictor,
                  warm_start=stack.resolve(dtype).warm_start, batches=rows, peers=peers)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out + ".json", "w") as fh:
        json.dump(result, fh, indent=1)
    with open(args.out + ".md", "w") as fh:
        fh.write(markdown(result))
    print(markdown(result))


def _or_default(v):
    return "default" if v is None else v


def next_states(robot, batch, seed, dtype, eps):
    """`states(...)` one control tick later, roughly: velocities and feed-forward moved by eps·N(0, 1),
    joint angles by 0.1·eps·N(0, 1); the contact modes kept."""
    qpos, qvel, active, ff = states(robot, batch, seed, dtype)
    rng = np.random.default_rng(seed + 1000)
    qpos = qpos.copy()
    qpos[:, 7:] += 0.1 * eps * rng.standard_normal(qpos[:, 7:].shape)
    qvel = qvel + eps * rng.standard_normal(qvel.shape)
    ff = {k: v + eps * rng.standard_normal(v.shape) for k, v in ff.items()}
    cast = lambda a: np.asarray(a, dtype)  # noqa: E731
    return cast(qpos), cast(qvel), cast(active), {k: cast(v) for k, v in ff.items()}


def warm_tick(eps, robot, batch, dtype, stack, f_in, f_solve, warm_fn, sol, args) -> dict:
    """The next tick's cascade (`next_states`), cold and warm started from `sol.levels`: times, iterations,
    and how far the warm torques are from the cold ones."""
    import jax
    import jax.numpy as jnp

    from wbqp_jax.qp.problem import Status

    nxt = next_states(robot, batch, args.seed, dtype, eps)
    if batch == 1:
        nxt = jax.tree_util.tree_map(lambda x: jnp.asarray(x[0]), nxt)
        f_warm = jax.jit(warm_fn(stack))
    else:
        nxt = jax.tree_util.tree_map(jnp.asarray, nxt)
        f_warm = jax.jit(jax.vmap(warm_fn(stack)))
    _, _, probs = timed(f_in, nxt, 1)
    _, t_cold, s_cold = timed(f_solve, probs, args.repeats)
    c_warm, t_warm, s_warm = timed(f_warm, (*probs, sol.levels), args.repeats)
    K = stack.n_levels
    out = {}
    for label, t, s in (("next_cold", t_cold, s_cold), ("next_warm", t_warm, s_warm)):
        it = np.asarray(s.iterations).reshape(-1, K)
        out[f"{label}_solve_ms"] = t
        out[f"{label}_iterations_per_level"] = it.mean(axis=0).round(2).tolist()
        out[f"{label}_iterations_max_per_level"] = it.max(axis=0).tolist()
        out[f"{label}_solved_fraction"] = float(np.mean(np.all(np.asarray(s.status).reshape(-1, K) == Status.SOLVED, axis=1)))
    dtau = np.abs(np.asarray(s_warm.tau) - np.asarray(s_cold.tau)).reshape(batch, -1)
    out.update(warm_tick_eps=eps, compile_warm_s=c_warm, warm_vs_cold_tau_max=float(dtau.max()),
               warm_vs_cold_tau_median=float(np.median(dtau.max(axis=1))))
    return out


def markdown(r) -> str:
    hw = r["hardware"]
    lines = [
        f"Hardware: {hw['device']} ({hw['platform']}; CPU {hw['cpu']}, {hw['cores']} cores), jax {hw['jax']}, "
        f"{r['dtype']}, tol {r['tol']}, pin_tol {r['pin_tol']}, max_iter {r.get('max_iter')}, "
        f"cholesky {r.get('cholesky', 'xla')}, refine {_or_default(r.get('refine'))}, "
        f"refine_predictor {_or_default(r.get('refine_predictor'))}",
        "",
        "| batch | compile solve (s) | compile tick (s) | inputs (ms) | cascade solve (ms) | tick (ms) | µs / lane | iterations / level (mean; max) | all SOLVED | fallback |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for b in r["batches"]:
        lines.append(
            f"| {b['batch']} | {b['compile_solve_s']:.1f} | {b['compile_tick_s']:.1f} | {b['inputs_ms']:.2f} | "
            f"{b['solve_ms']:.2f} | {b['tick_ms']:.2f} | {b['solve_us_per_lane']:.1f} | "
            f"{b['iterations_per_level']}; {b.get('iterations_max_per_level')} | {100 * b['solved_fraction']:.1f} % | "
            f"{100 * b['fallback_fraction']:.1f} % |"
        )
    warm = [b for b in r["batches"] if "next_warm_solve_ms" in b]
    if warm:
        lines += ["", f"Next control tick (states moved by eps = {warm[0]['warm_tick_eps']}), cold against warm "
                  "started from this tick's level solutions (`solve_hierarchy(warm_start=...)`):", "",
                  "| batch | cold (ms) | warm (ms) | cold iterations / level (mean; max) | warm iterations / level "
                  "(mean; max) | all SOLVED cold / warm | max abs(tau warm − cold) (median lane) |",
                  "|---|---|---|---|---|---|---|"]
        for b in warm:
            lines.append(
                f"| {b['batch']} | {b['next_cold_solve_ms']:.2f} | {b['next_warm_solve_ms']:.2f} | "
                f"{b['next_cold_iterations_per_level']}; {b['next_cold_iterations_max_per_level']} | "
                f"{b['next_warm_iterations_per_level']}; {b['next_warm_iterations_max_per_level']} | "
                f"{100 * b['next_cold_solved_fraction']:.1f} / {100 * b['next_warm_solved_fraction']:.1f} % | "
                f"{b['warm_vs_cold_tau_max']:.1e} ({b['warm_vs_cold_tau_median']:.1e}) |")
    b1 = next((b for b in r["batches"] if b["batch"] == 1), None)
    if b1 is not None:
        lines += [
            "",
            f"Batch 1 work reuse: the default level start ({'warm' if r['warm_start'] else 'cold'}) "
            f"{b1['solve_ms']:.2f} ms (iterations {b1['iterations_per_level']}) vs the other "
            f"{b1['alt_start_solve_ms']:.2f} ms (iterations {b1['alt_start_iterations']}); "
            f"full formulation (110 variables) {b1['full_formulation_solve_ms']:.2f} ms "
            f"(iterations {b1['full_formulation_iterations']}, all solved: {b1['full_formulation_solved']}).",
        ]
    if r["peers"]:
        p = r["peers"]
        lines += ["", "| solver (CPU, float64, one state) | cascade (4 levels) ms, median | solved | max |Δtau| vs ours |",
                  "|---|---|---|---|",
                  f"| wbqp_jax solve_hierarchy (jit) | {p['ours_solve_ms_median']:.2f} | | |"]
        for name in ("piqp", "proxqp"):
            if name in p:
                q = p[name]
                lines.append(f"| {name} level by level (setup + solve; QP building {q['build_ms_median']:.2f} ms excluded) | "
                             f"{q['cascade_ms_median']:.2f} | {q['solved']} | {q['max_abs_tau_difference_vs_ours']:.1e} |")
    return "\n".join(lines) + "\n"


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


if __name__ == "__main__":
    main()
