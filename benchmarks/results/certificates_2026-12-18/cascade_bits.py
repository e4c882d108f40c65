"""Cascade on 128 benchmark states (seeds 0, 1); saves tau / iterations / status to compare two versions bit for bit."""
import sys, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
import hierarchy as hb
from wbqp_jax.formulation import Layout
from wbqp_jax.hierarchy import Stack, solve_hierarchy
from wbqp_jax.qp.solvers import InteriorPoint
out = sys.argv[1]
robot, tasks, levels = hb.scenario()
stack = Stack(levels, solver=InteriorPoint(tol=1e-6), pin_tol=1e-5)
layout = Layout.create(n_j=robot.mj_model.nu, n_s=2, n_p=4, n_f=4)
inputs = jax.jit(jax.vmap(hb.make_inputs(robot, tasks)))
f = jax.jit(jax.vmap(lambda t, k, w: solve_hierarchy(stack, t, k, w, layout=layout)))
res = {}
for seed in (0, 1):
    qpos, qvel, active, ff = hb.states(robot, 64, seed, np.float64)
    sol = f(*inputs(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(active), jax.tree.map(jnp.asarray, ff)))
    res[f"tau{seed}"] = np.asarray(sol.tau); res[f"it{seed}"] = np.asarray(sol.iterations); res[f"st{seed}"] = np.asarray(sol.status)
np.savez(out, **res)
print(out, {k: v.mean(axis=0).round(2).tolist() for k, v in res.items() if k.startswith("it")})
