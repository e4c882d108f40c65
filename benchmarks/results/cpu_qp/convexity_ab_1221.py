"""What `InteriorPoint.check_convexity` (one Cholesky of P + shift·I per solve) costs: A/B, interleaved.

    taskset -c 0 python benchmarks/results/cpu_qp/convexity_ab_1221.py [BATCH]
Per WBC form and setting: iterations, and the median over ROUNDS interleaved blocks of CALLS calls
(µs per call, and per QP for BATCH > 1 under vmap)."""
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
from wbqp_jax.qp import InteriorPoint, solve_qp
from wbqp_jax.qp.problems import wbc_level

batch = int(sys.argv[1]) if len(sys.argv) > 1 else 1
ROUNDS, CALLS = 9, 50 if batch == 1 else 5
for form in ("full", "reduced"):
    rng = np.random.default_rng(0)
    qps = [wbc_level(rng, form) for _ in range(batch)]
    qp = qps[0] if batch == 1 else jax.tree_util.tree_map(lambda *a: np.stack(a), *qps)
    fs = {}
    for on in (True, False):
        solve = lambda p, on=on: solve_qp(p, InteriorPoint(tol=1e-6, check_convexity=on))  # noqa: E731
        fs[on] = jax.jit(solve if batch == 1 else jax.vmap(solve))
        s = jax.block_until_ready(fs[on](qp))
        print(form, "check" if on else "no check", "iterations", np.asarray(s.iterations).max(),
              "solved", float(np.mean(np.asarray(s.status) == 0)), flush=True)
    ts = {True: [], False: []}
    for _ in range(ROUNDS):
        for on in (True, False):
            t = time.perf_counter()
            for _ in range(CALLS):
                jax.block_until_ready(fs[on](qp))
            ts[on].append((time.perf_counter() - t) / CALLS * 1e6)
    med = {on: float(np.median(v)) for on, v in ts.items()}
    print(f"{form} batch {batch}: check {med[True]:.0f} µs, no check {med[False]:.0f} µs per call "
          f"({med[True] / batch:.1f} / {med[False] / batch:.1f} µs per QP), ratio {med[True] / med[False]:.3f}; "
          f"paired rounds with check slower: {sum(a > b for a, b in zip(ts[True], ts[False]))}/{ROUNDS}", flush=True)
