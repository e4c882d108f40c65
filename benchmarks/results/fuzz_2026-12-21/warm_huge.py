"""Warm starts with every entry set to s (1e3 … 1e30): status, iterations and distance to the cold solution."""
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from wbqp_jax import QP, solve_qp
from wbqp_jax.qp import ADMM
rng = np.random.default_rng(0)
n, me, mi = 6, 2, 4
M = rng.normal(size=(n, n)); P = M @ M.T + 0.1*np.eye(n)
qp = dict(P=P, q=rng.normal(size=n), A=rng.normal(size=(me, n)), b=rng.normal(size=me),
          C=rng.normal(size=(mi, n)), l=-np.ones(mi), u=np.ones(mi), lb=-2*np.ones(n), ub=2*np.ones(n))
for dt in (jnp.float32, jnp.float64):
    Q = QP(**{k: jnp.asarray(v, dt) for k, v in qp.items()})
    cold = solve_qp(Q)
    for solver in (None, ADMM()):
      for s in (1e3, 1e6, 1e8, 1e12, 1e15, 1e30):
        ws = cold.replace(x=jnp.full(n, s, dt), y=jnp.full(me, s, dt), z=jnp.full(mi, s, dt), z_box=jnp.full(n, s, dt))
        r = solve_qp(Q, solver=solver, warm_start=ws)
        print(dt.__name__, type(solver).__name__, f"{s:.0e}", int(r.status), int(r.iterations), float(jnp.max(jnp.abs(r.x - cold.x))), "cold it", int(cold.iterations))
