import pickle, dataclasses, sys
import jax, jax.numpy as jnp, numpy as np
import wbqp_jax.qp.interior_point as ipm
from wbqp_jax import solve_qp, InteriorPoint
orig = ipm._params
qp = jax.tree_util.tree_map(jnp.asarray, pickle.load(open("/tmp/diag/stalled_qp.pkl", "rb")))
for boost in (1e-5, 3e-6, 1e-6, 3e-7):
    for r in (1, 2, 3, 4):
        ipm._params = lambda cfg, dtype, b=boost: dataclasses.replace(orig(cfg, dtype), boost=b)
        sol = jax.jit(lambda q: solve_qp(q, solver=InteriorPoint(max_iter=60, delta_min=1e-5, refine=r)))(qp)
        print(f"boost {boost:.0e} refine {r} status {int(sol.status)} it {int(sol.iterations):3d} prim {float(sol.primal_residual):.1e} dual {float(sol.dual_residual):.1e} gap {float(sol.gap):.1e}", flush=True)
