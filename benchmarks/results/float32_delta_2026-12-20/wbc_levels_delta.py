"""Iterations of the float32 interior point on the WBC-shaped levels of benchmarks/qp.py at two δ floors.

    python benchmarks/results/float32_delta_2026-12-20/wbc_levels_delta.py [BATCH]
Per form (full, reduced): the iteration median / p99 / max and the share of SOLVED lanes of one vmapped
batch (seed 0, `wbc_batch`), for δ_min 1e-3 (the former float32 default) and 1e-5 (the Schur form's now).
On the GPU a vmapped while_loop runs every lane for the batch's largest count, so the max sets the time."""
import sys

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np

from wbqp_jax.qp import InteriorPoint, Status, solve_qp
from wbqp_jax.qp.problems import wbc_batch

B = int(sys.argv[1]) if len(sys.argv) > 1 else 256
for form in ("full", "reduced"):
    qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), wbc_batch(0, B, form))
    for dm in (1e-3, 1e-5):
        sol = jax.jit(jax.vmap(lambda p, dm=dm: solve_qp(p, InteriorPoint(delta_min=dm))))(qp)
        it = np.asarray(sol.iterations)
        ok = np.mean(np.asarray(sol.status) == Status.SOLVED)
        print(f"{form} batch {B} delta_min {dm:.0e}: iterations median {np.median(it):.0f} / p99 "
              f"{np.percentile(it, 99):.0f} / max {it.max()}, SOLVED {ok:.3f}", flush=True)
