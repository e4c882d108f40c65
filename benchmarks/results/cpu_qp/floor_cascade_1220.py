"""The arithmetic floor of `floor_1220.py` at the iteration count of issue 4's CPU cascade.

    taskset -c 0 python benchmarks/results/cpu_qp/floor_cascade_1220.py

The 4-level cascade of `benchmarks/hierarchy.py` takes 44–47 interior-point iterations in all (RESULTS,
"Hierarchy on the CPU"), each on a 68-variable reduced level; this times the linear algebra alone of that
many iterations on the reduced WBC level (`floor_1220.floor_loop`), pinned to one core.
"""
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, "benchmarks/results/cpu_qp")
import floor_1220 as F  # noqa: E402  (enables float64 on import)
from wbqp_jax.qp.problems import wbc_level  # noqa: E402

qp = wbc_level(np.random.default_rng(0), "reduced")
args = [jnp.asarray(getattr(qp, k)) for k in ("P", "q", "A", "b", "C", "l", "u")]
for iters in (45, 47):
    f = F.floor_loop(iters)
    print(iters, "iterations:", round(F.timeit(lambda: jax.block_until_ready(f(*args)))), "us", flush=True)
