import pickle
import jax, jax.numpy as jnp, numpy as np
from wbqp_jax import solve_qp, InteriorPoint
qp = jax.tree_util.tree_map(jnp.asarray, pickle.load(open("/tmp/diag/stalled_qp.pkl", "rb")))
for r in (2, 3, 4, 5, 6, 8, 12):
    for its in (60,):
        sol = jax.jit(lambda q: solve_qp(q, solver=InteriorPoint(max_iter=its, delta_min=1e-5, refine=r)))(qp)
        print(f"refine {r:2d} status {int(sol.status)} it {int(sol.iterations):3d} prim {float(sol.primal_residual):.1e} dual {float(sol.dual_residual):.1e} gap {float(sol.gap):.1e}", flush=True)
