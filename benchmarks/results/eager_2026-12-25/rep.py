import sys, time, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wq
def nmaps(): return sum(1 for _ in open("/proc/self/maps"))
rng = np.random.default_rng(0)
n = 5
def qp():
    M = rng.standard_normal((n, n)); return wq.QP(P=M@M.T, q=rng.standard_normal(n), lb=-np.ones(n), ub=np.ones(n))
mode = sys.argv[1]
for k in range(5):
    t = time.time()
    if mode == "vmap":
        qs = [qp() for _ in range(4)]
        b = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *qs)
        s = jax.vmap(wq.solve_qp)(b)
    elif mode == "grad":
        p = qp()
        s = jax.grad(lambda q: wq.solve_qp(wq.QP(P=p.P, q=q, lb=p.lb, ub=p.ub)).x.sum())(p.q)
    else:
        s = wq.solve_qp(qp())
    jax.block_until_ready(s)
    print(mode, k, nmaps(), f"{time.time()-t:.2f}s", flush=True)
