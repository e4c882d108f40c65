"""Benchmark of the batched QP solvers on WBC-shaped levels, side by side with the peers.

Problems: `wbqp_jax.qp.problems.wbc_level` — the 110-variable full level (60 equality rows, 30
two-sided torque bounds, 32 λ ≥ 0) and the 68-variable reduced level (18 equality rows, 30 general
two-sided rows, 32 λ ≥ 0). For each form, dtype and batch size it reports, for our solvers, the
compile time (lower + compile, once) and the steady-state time (median over repeats of a
`block_until_ready` call on already-compiled code), iterations and failure rate (status != SOLVED);
for the CPU peers (PIQP, ProxQP, OSQP, Clarabel: float64, one problem at a time, setup + solve, the
usual way they are called) the median per-problem time; for qpax (same device, `jit(vmap)`) the same
numbers as ours. Batch 1 of our solvers is the plain `jit(solve_qp)` on one problem (no vmap).

Tolerance: `--tol` (default 1e-6) is the absolute tolerance of every solver in float64. float32 runs
of our solvers use the documented float32 default (tol 1e-4 + rtol 1e-5 · scale, see
`wbqp_jax.qp.solvers`), since an absolute 1e-6 is below float32 rounding on these problems; qpax in
float32 gets `--tol` as its `solver_tol`.

    python benchmarks/qp.py --quick
    python benchmarks/qp.py --batches 1 64 1024 4096 --dtype float32 --out benchmarks/out/qp_gpu
    python benchmarks/qp.py --batches 1 --pin-core 0 ...     # the whole process on one CPU core

`--pin-core` sets the process's CPU affinity before JAX starts, so XLA:CPU sizes its thread pool to one
core; at batch 1 that saves the cross-thread hand-offs of its many small kernels (benchmarks/RESULTS.md
"Batch 1 on one core"). The peers run in the same process, so they are pinned too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np


def parse():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short run: batches 1 16 64, few repeats")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256, 1024, 4096])
    ap.add_argument("--dtype", choices=["float32", "float64", "both"], default="both")
    ap.add_argument("--forms", nargs="+", choices=["full", "reduced"], default=["full", "reduced"])
    ap.add_argument("--solvers", nargs="+", default=["ipm", "ipm_elim", "admm"],
                    help="ours: ipm (InteriorPoint), ipm_normal / ipm_schur (InteriorPoint(kkt=...)), "
                         "ipm_elim (InteriorPoint(eliminate_equalities=True)), "
                         "ipm_fused / ipm_xla (InteriorPoint(cholesky='fused' / 'xla'), GPU comparisons), "
                         "ipm_r0 / ipm_r1 / ipm_r2 (InteriorPoint(refine=K)), ipm_p0 / ipm_p1 / ipm_p2 (refine_predictor=K; ipm_p2 in float32 is the default before 2026-12-24), admm; "
                         "ipm_plain / "
                         "admm_plain: compaction=0 (every lane runs until the slowest stops)")
    ap.add_argument("--peers", nargs="*", default=["piqp", "proxqp", "osqp", "clarabel", "qpax"])
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--peer-problems", type=int, default=50, help="problems timed per CPU peer")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pin-core", type=int, default=None, metavar="K",
                    help="run the whole process on CPU core K (set before JAX starts; Linux)")
    ap.add_argument("--profile", default=None, metavar="DIR",
                    help="trace one call of each of our solvers at the largest batch with jax.profiler into "
                         "DIR/FORM_DTYPE_SOLVER (summarize with benchmarks/trace_summary.py)")
    ap.add_argument("--out", default="benchmarks/out/qp", help="output prefix: writes PREFIX.json and PREFIX.md")
    a = ap.parse_args()
    if a.quick:
        a.batches = [b for b in a.batches if b <= 64] if a.batches != ap.get_default("batches") else [1, 16, 64]
        a.repeats = min(a.repeats, 5)
        a.peer_problems = min(a.peer_problems, 20)
    return a


def main():
    args = parse()
    if args.pin_core is not None:  # before JAX creates its CPU client and thread pool
        os.sched_setaffinity(0, {args.pin_core})
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from wbqp_jax.qp import ADMM, InteriorPoint, Status, solve_qp
    from wbqp_jax.qp.problems import wbc_batch

    dtypes = ["float32", "float64"] if args.dtype == "both" else [args.dtype]
    device = jax.devices()[0]
    meta = dict(
        jax=jax.__version__, device=str(device), device_kind=getattr(device, "device_kind", "?"),
        platform=platform.platform(), processor=platform.processor(), cpu_count=os.cpu_count(),
        python=sys.version.split()[0], tol=args.tol, repeats=args.repeats,
        cpu_affinity=sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    )
    print(json.dumps(meta), flush=True)
    rows = []
    max_b = max(args.batches)

    def ours(name, dtype):
        tol = args.tol if dtype == "float64" else None
        rtol = 0.0 if dtype == "float64" else None
        if name == "ipm":
            return InteriorPoint(tol=tol, rtol=rtol)
        if name == "ipm_normal":  # the float64 step form, forced (float32 comparison)
            return InteriorPoint(tol=tol, rtol=rtol, kkt="normal")
        if name == "ipm_schur":   # the float32 step form, forced (float64 comparison)
            return InteriorPoint(tol=tol, rtol=rtol, kkt="schur")
        if name == "ipm_fused":
            return InteriorPoint(tol=tol, rtol=rtol, cholesky="fused")
        if name == "ipm_xla":  # cuBLAS' triangular solves (the default before the row-sweep kernel)
            return InteriorPoint(tol=tol, rtol=rtol, cholesky="xla")
        if name in ("ipm_r0", "ipm_r1", "ipm_r2"):  # refinement steps per Newton solve, forced
            return InteriorPoint(tol=tol, rtol=rtol, refine=int(name[-1]))
        if name in ("ipm_p0", "ipm_p1", "ipm_p2"):  # refinement steps of the predictor's solve only, forced
            return InteriorPoint(tol=tol, rtol=rtol, refine_predictor=int(name[-1]))
        if name == "ipm_elim":
            return InteriorPoint(tol=tol, rtol=rtol, eliminate_equalities=True)
        if name == "admm":
            return ADMM(tol=tol, rtol=rtol)
        if name == "ipm_plain":  # no compaction of the last lanes under vmap (`InteriorPoint.compaction`)
            return InteriorPoint(tol=tol, rtol=rtol, compaction=0.0)
        if name == "admm_plain":
            return ADMM(tol=tol, rtol=rtol, compaction=0.0)
        raise ValueError(f"unknown solver {name!r}")

    for form in args.forms:
        qp_np = wbc_batch(args.seed, max(max_b, args.peer_problems), form)
        ref_obj = _reference_objectives(qp_np, min(8, max_b))
        for dtype in dtypes:
            dt = jnp.dtype(dtype)
            qp_all = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), qp_np)
            for name in args.solvers:
                solver = ours(name, dtype)
                for B in args.batches:
                    qp_b = jax.tree_util.tree_map(lambda a: a[:B], qp_all)
                    if B == 1:
                        fn = jax.jit(lambda p: solve_qp(p, solver))
                        arg = jax.tree_util.tree_map(lambda a: a[0], qp_b)
                    else:
                        fn = jax.jit(jax.vmap(lambda p: solve_qp(p, solver)))
                        arg = qp_b
                    row = _time_jax(fn, arg, args.repeats)
                    sol, compiled = row.pop("out"), row.pop("compiled")
                    if args.profile and B == max_b:
                        trace_dir = os.path.join(args.profile, f"{form}_{dtype}_{name}")
                        with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
                            jax.block_until_ready(compiled(arg))
                    status = np.atleast_1d(np.asarray(sol.status))
                    iters = np.atleast_1d(np.asarray(sol.iterations))
                    x = np.atleast_2d(np.asarray(sol.x, np.float64))
                    k = min(len(ref_obj), B)
                    obj_err = max((abs(_obj(qp_np, i, x[i]) - ref_obj[i]) / max(1.0, abs(ref_obj[i])) for i in range(k)),
                                  default=float("nan"))
                    row.update(form=form, dtype=dtype, solver=name, batch=B, per_qp_us=row["steady_s"] / B * 1e6,
                               iters_median=float(np.median(iters)), iters_p99=float(np.percentile(iters, 99)),
                               iters_max=int(iters.max()),
                               fail_rate=float(np.mean(status != Status.SOLVED)), rel_obj_err_vs_clarabel=obj_err)
                    rows.append(row)
                    print(json.dumps(row), flush=True)
            if "qpax" in args.peers:
                for B in args.batches:
                    row = _qpax(qp_np, B, dt, args.tol, args.repeats)
                    if row is not None:
                        row.update(form=form, dtype=dtype, batch=B)
                        rows.append(row)
                        print(json.dumps(row), flush=True)
        for peer in [p for p in args.peers if p != "qpax"]:
            try:
                row = _cpu_peer(peer, qp_np, args.peer_problems, args.tol)
            except ImportError as e:
                print(f"skipping {peer}: {e}", flush=True)
                continue
            row.update(form=form, dtype="float64", batch=1)
            rows.append(row)
            print(json.dumps(row), flush=True)

    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out + ".json", "w") as f:
        json.dump(dict(meta=meta, rows=rows), f, indent=1)
    with open(args.out + ".md", "w") as f:
        f.write(_markdown(meta, rows))
    print(_markdown(meta, rows))


def _time_jax(fn, arg, repeats):
    import jax

    t0 = time.perf_counter()
    compiled = fn.lower(arg).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(arg))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(compiled(arg))
        times.append(time.perf_counter() - t)
    return dict(compile_s=compile_s, steady_s=statistics.median(times), out=out, compiled=compiled)


def _dense_fields(qp_np, i):
    g = {k: None if getattr(qp_np, k) is None else np.ascontiguousarray(getattr(qp_np, k)[i]) for k in
         ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")}
    n = g["q"].shape[0]
    if g["C"] is None:
        g["C"], g["l"], g["u"] = np.zeros((0, n)), np.zeros(0), np.zeros(0)
    return g


def _obj(qp_np, i, x):
    g = _dense_fields(qp_np, i)
    return 0.5 * x @ g["P"] @ x + g["q"] @ x


def _reference_objectives(qp_np, k):
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    from _qp_fixtures import clarabel_solve
    from wbqp_jax.qp.problem import QP

    out = []
    try:
        for i in range(k):
            _, obj, _ = clarabel_solve(QP(**_dense_fields(qp_np, i)), tol=1e-10)
            out.append(obj)
    except ImportError:  # no clarabel on this machine: no accuracy column
        return []
    return out


def _cpu_peer(peer, qp_np, k, tol):
    times, iters, fails = [], [], 0
    _PEERS[peer](_dense_fields(qp_np, 0), tol)  # warm-up (imports, first-call allocations), untimed
    for i in range(k):
        g = _dense_fields(qp_np, i)
        t = time.perf_counter()
        ok, it = _PEERS[peer](g, tol)
        times.append(time.perf_counter() - t)
        iters.append(it)
        fails += not ok
    med = statistics.median(times)
    return dict(solver=peer, compile_s=0.0, steady_s=med, per_qp_us=med * 1e6, iters_median=float(np.median(iters)),
                iters_max=int(max(iters)), fail_rate=fails / k, note=f"CPU, one problem at a time, setup+solve, median of {k}")


def _piqp(g, tol):
    import piqp

    s = piqp.DenseSolver()
    s.settings.eps_abs, s.settings.eps_rel = tol, 0.0
    s.settings.eps_duality_gap_abs, s.settings.eps_duality_gap_rel = tol, 0.0
    s.setup(np.asfortranarray(g["P"]), g["q"], np.asfortranarray(g["A"]), g["b"], np.asfortranarray(g["C"]),
            g["l"], g["u"], g["lb"], g["ub"])
    st = s.solve()
    return st == piqp.PIQP_SOLVED, s.result.info.iter


def _proxqp(g, tol):
    import proxsuite

    n, me, mi = g["q"].shape[0], g["A"].shape[0], g["C"].shape[0]
    qp = proxsuite.proxqp.dense.QP(n, me, mi, True)
    qp.settings.eps_abs, qp.settings.eps_rel = tol, 0.0
    qp.settings.verbose = False
    big = 1e20  # proxqp wants finite box bounds
    qp.init(g["P"], g["q"], g["A"], g["b"], g["C"], g["l"], g["u"],
            np.maximum(g["lb"], -big), np.minimum(g["ub"], big))
    qp.solve()
    return qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED, qp.results.info.iter


def _osqp(g, tol):
    import osqp
    import scipy.sparse as sp

    n = g["q"].shape[0]
    M = sp.csc_matrix(np.vstack([g["A"], g["C"], np.eye(n)]))
    lo = np.concatenate([g["b"], g["l"], g["lb"]])
    hi = np.concatenate([g["b"], g["u"], g["ub"]])
    prob = osqp.OSQP()
    prob.setup(sp.csc_matrix(np.triu(g["P"])), g["q"], M, np.maximum(lo, -1e30), np.minimum(hi, 1e30),
               eps_abs=tol, eps_rel=0.0, verbose=False, max_iter=20000, polishing=False)
    res = prob.solve()
    return res.info.status_val == 1, res.info.iter


def _clarabel(g, tol):
    import clarabel
    import scipy.sparse as sp

    n = g["q"].shape[0]
    I = np.eye(n)
    rows, rhs = [g["A"]], [g["b"]]
    for M, v in ((g["C"], g["u"]), (-g["C"], -g["l"]), (I, g["ub"]), (-I, -g["lb"])):
        f = np.isfinite(v)
        rows.append(M[f])
        rhs.append(v[f])
    G, h = np.vstack(rows), np.concatenate(rhs)
    me = g["A"].shape[0]
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs, s.tol_gap_rel, s.tol_feas = tol, 0.0, tol
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(g["P"])), g["q"], sp.csc_matrix(G), h,
                                    [clarabel.ZeroConeT(me), clarabel.NonnegativeConeT(len(h) - me)], s)
    r = solver.solve()
    return str(r.status) == "Solved", r.iterations


_PEERS = dict(piqp=_piqp, proxqp=_proxqp, osqp=_osqp, clarabel=_clarabel)


def _qpax(qp_np, B, dt, tol, repeats):
    """qpax: Gx ≤ h with every finite bound a dense row (its form), jit(vmap) on the same device."""
    try:
        import qpax
    except ImportError:
        return None
    import jax
    import jax.numpy as jnp

    n = qp_np.q.shape[1]
    I = np.eye(n)
    g0 = _dense_fields(qp_np, 0)
    parts = []  # (matrix rows, rhs selector) with the finite pattern of problem 0 (shared by the batch)
    for M, key, sign in ((g0["C"], "u", 1), (-g0["C"], "l", -1), (I, "ub", 1), (-I, "lb", -1)):
        parts.append((M, key, sign, np.isfinite(g0[key])))
    Gs, hs = [], []
    for i in range(B):
        g = _dense_fields(qp_np, i)
        mats = {"u": g["C"], "l": -g["C"], "ub": I, "lb": -I}
        Gs.append(np.vstack([mats[key][f] for _, key, _, f in parts]))
        hs.append(np.concatenate([sign * g[key][f] for _, key, sign, f in parts]))
    args = [jnp.asarray(a, dt) for a in (qp_np.P[:B], qp_np.q[:B], qp_np.A[:B], qp_np.b[:B], np.stack(Gs), np.stack(hs))]
    fn = jax.jit(jax.vmap(lambda *a: qpax.solve_qp(*a, solver_tol=tol)))
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t)
    x, s, z, y, converged, iters = out
    med = statistics.median(times)
    return dict(solver="qpax", compile_s=compile_s, steady_s=med, per_qp_us=med / B * 1e6,
                iters_median=float(np.median(np.asarray(iters))), iters_max=int(np.max(np.asarray(iters))),
                fail_rate=float(1.0 - np.mean(np.asarray(converged))), note="jit(vmap), bounds as dense rows")


def _markdown(meta, rows):
    out = [f"device: {meta['device']} ({meta['device_kind']}), {meta['cpu_count']} CPU cores, jax {meta['jax']}, "
           f"python {meta['python']}, tol {meta['tol']}, steady = median of {meta['repeats']}, "
           f"CPU affinity {meta.get('cpu_affinity')}\n",
           "| form | dtype | solver | batch | compile s | steady ms | µs/QP | iters med/p99/max | fail | obj err |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['form']} | {r['dtype']} | {r['solver']} | {r['batch']} | {r['compile_s']:.2f} | "
            f"{r['steady_s'] * 1e3:.3f} | {r['per_qp_us']:.1f} | {r['iters_median']:.0f}/{r.get('iters_p99', float('nan')):.0f}/{r['iters_max']} | "
            f"{r['fail_rate']:.3f} | {r.get('rel_obj_err_vs_clarabel', float('nan')):.1e} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
