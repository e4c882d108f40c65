"""Batch-1 time of the default InteriorPoint on the WBC levels, free or pinned to one core (A/B helper).

    python benchmarks/results/cpu_qp/pin_ab_1220.py [pin]        # pin: os.sched_setaffinity(0, {0}) first
    taskset -c 0 python benchmarks/results/cpu_qp/pin_ab_1220.py  # the same from outside
Prints per form: iterations, median and min over 7 blocks of 50 calls (µs per solve)."""
import os
import sys

if len(sys.argv) > 1 and sys.argv[1] == "pin":
    os.sched_setaffinity(0, {0})  # before JAX sizes its CPU thread pool
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
from wbqp_jax.qp import InteriorPoint, solve_qp
from wbqp_jax.qp.problems import wbc_level

for form in ("full", "reduced"):
    qp = wbc_level(np.random.default_rng(0), form)
    f = jax.jit(lambda qp: solve_qp(qp, InteriorPoint(tol=1e-6)))
    s = jax.block_until_ready(f(qp))
    ts = []
    for _ in range(7):
        t = time.perf_counter()
        for _ in range(50):
            jax.block_until_ready(f(qp))
        ts.append((time.perf_counter() - t) / 50 * 1e6)
    print(form, "iters", int(s.iterations), "median us", round(float(np.median(ts))), "min", round(min(ts)), flush=True)
