import sys, dataclasses
sys.path.insert(0, "tests")
import jax
import jax.numpy as jnp, numpy as np
import wbqp_jax.qp.interior_point as ipm
from _maros_small import PROBLEMS
from _qp_fixtures import planted
from wbqp_jax.qp import InteriorPoint, solve_qp
orig = ipm._params
for boost in (1e-5, 1e-6):
    ipm._params = lambda cfg, dtype, b=boost: dataclasses.replace(orig(cfg, dtype), boost=b)
    row = []
    for name, p in PROBLEMS.items():
        qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), p.qp)
        s = solve_qp(qp, InteriorPoint())
        x = np.asarray(s.x, np.float64)
        P = np.asarray(p.qp.P); q = np.asarray(p.qp.q)
        f = 0.5 * x @ P @ x + q @ x + p.c0
        rel = abs(f - p.opt) / max(1, abs(p.opt))
        row.append(f"{name}:{int(s.status)}/{int(s.iterations)}/{rel:.0e}")
    print(f"boost {boost:.0e}", " ".join(row), flush=True)
