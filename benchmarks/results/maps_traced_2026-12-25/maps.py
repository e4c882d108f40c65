import os, sys, time
import numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wq
def nmaps(): return sum(1 for _ in open("/proc/self/maps"))
rng = np.random.default_rng(0)
solve = wq.solve_qp if os.environ.get("EAGER") else jax.jit(wq.solve_qp)
m0 = nmaps(); t0=time.time()
for k in range(int(sys.argv[1])):
    n = 3 + k; me = 1 + k % 3; mi = 2 + k % 5
    M = rng.standard_normal((n, n)); P = M @ M.T
    qp = wq.QP(P=P, q=rng.standard_normal(n), A=rng.standard_normal((me, n)), b=rng.standard_normal(me),
               C=rng.standard_normal((mi, n)), l=-np.ones(mi), u=np.ones(mi), lb=-np.ones(n)*5, ub=np.ones(n)*5)
    s = solve(qp); s.x.block_until_ready()
    if k % 5 == 0: print(k, nmaps() - m0, f"{time.time()-t0:.0f}s", int(s.status), flush=True)
