"""Float32 interior point on the Maros–Meszaros problems of tests/_maros_small.py at two floors of δ.

    python benchmarks/results/float32_delta_2026-12-20/maros32_delta.py   (from the repository root)
Prints name:status/iterations/relative objective error per problem, for δ_min 1e-3 (the former float32
default) and 1e-5 (the Schur form's default since 2026-12-20)."""
import sys

sys.path.insert(0, "tests")
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
from _maros_small import GENERATED, MEDIUM, PROBLEMS

from wbqp_jax import InteriorPoint, solve_qp

for dm in (1e-3, 1e-5):
    solve = jax.jit(lambda qp, dm=dm: solve_qp(qp, InteriorPoint(delta_min=dm)))
    row = []
    for name, p in {**PROBLEMS, **GENERATED, **MEDIUM}.items():
        qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), p.qp)
        s = solve(qp)
        x = np.asarray(s.x, np.float64)
        f = 0.5 * x @ np.asarray(p.qp.P) @ x + np.asarray(p.qp.q) @ x + p.c0
        rel = abs(f - p.opt) / max(1, abs(p.opt))
        row.append(f"{name}:{int(s.status)}/{int(s.iterations)}/{rel:.0e}")
        print(f"delta_min {dm:.0e}", row[-1], flush=True)
    print(f"delta_min {dm:.0e}", " ".join(row), flush=True)
