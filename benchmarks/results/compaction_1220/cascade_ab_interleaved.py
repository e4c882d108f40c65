"""Interleaved A/B of the float32 4-level cascade at batch B (cap 20): compaction off, on with min_lanes 8, on with 32.

    python benchmarks/results/compaction_1220/cascade_ab_interleaved.py 512
"""
import sys, time
sys.path.insert(0, "benchmarks")
import numpy as np, jax, jax.numpy as jnp
import hierarchy as hb
from wbqp_jax.formulation import Layout
from wbqp_jax.hierarchy import Stack, solve_hierarchy
from wbqp_jax.qp.solvers import InteriorPoint
import wbqp_jax.qp.batching as bmod
import wbqp_jax.qp.interior_point as ipm
B = int(sys.argv[1])
robot, tasks, levels = hb.scenario()
inputs = hb.make_inputs(robot, tasks)
layout = Layout.create(n_j=robot.mj_model.nu, n_s=2, n_p=4, n_f=4)
qpos, qvel, active, ff = hb.states(robot, B, 0, np.float32)
probs = jax.jit(jax.vmap(inputs))(qpos, qvel, active, ff)
orig = bmod.while_loop
fs = {}
for name, keep, ml in (("plain", 0.0, 8), ("c8", 0.125, 8), ("c32", 0.125, 32)):
    stack = Stack(levels, solver=InteriorPoint(max_iter=20, compaction=keep))
    class M: pass
    M.while_loop = staticmethod(lambda c, b, i, keep=0.125, ml=ml: orig(c, b, i, keep=keep, min_lanes=ml))
    ipm.batching = M
    f = jax.jit(jax.vmap(lambda t, tt, w, stack=stack: solve_hierarchy(stack, t, tt, w, layout=layout)))
    jax.block_until_ready(f(*probs))  # compile with this patch
    fs[name] = f
ts = {k: [] for k in fs}
for r in range(4):
    for k, f in fs.items():
        t = time.perf_counter(); jax.block_until_ready(f(*probs)); ts[k].append(time.perf_counter() - t)
print({k: [round(x, 2) for x in v] for k, v in ts.items()})
