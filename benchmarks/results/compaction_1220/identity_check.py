"""Compaction on/off: are the float32 cascade torques and a float32 QP batch identical? (batch 512 / 256)

    python benchmarks/results/compaction_1220/identity_check.py
"""
import sys
sys.path.insert(0, "benchmarks")
import numpy as np, jax, jax.numpy as jnp
import hierarchy as hb
from wbqp_jax.formulation import Layout
from wbqp_jax.hierarchy import Stack, solve_hierarchy
import wbqp_jax as wb
from wbqp_jax.qp.problems import wbc_batch
robot, tasks, levels = hb.scenario()
inputs = hb.make_inputs(robot, tasks)
layout = Layout.create(n_j=robot.mj_model.nu, n_s=2, n_p=4, n_f=4)
probs = jax.jit(jax.vmap(inputs))(*hb.states(robot, 512, 0, np.float32))
out = []
for c in (0.0, 0.125):
    st = Stack(levels, solver=wb.InteriorPoint(max_iter=20, compaction=c))
    out.append(jax.jit(jax.vmap(lambda t, tt, w: solve_hierarchy(st, t, tt, w, layout=layout)))(*probs))
print("cascade tau identical:", np.array_equal(out[0].tau, out[1].tau), "iters", np.array_equal(out[0].iterations, out[1].iterations))
qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32) if a is not None else None, wbc_batch(0, 256, "reduced"))
r = [jax.jit(jax.vmap(lambda q: wb.solve_qp(q, wb.InteriorPoint(compaction=c))))(qp) for c in (0.0, 0.125)]
print("qp f32 x identical:", np.array_equal(r[0].x, r[1].x), np.abs(np.asarray(r[0].x) - np.asarray(r[1].x)).max(), np.array_equal(r[0].iterations, r[1].iterations))
a, b = out
print("max |dtau|", float(np.abs(np.asarray(a.tau) - np.asarray(b.tau)).max()), "lanes differing", int(np.any(np.asarray(a.tau) != np.asarray(b.tau), axis=1).sum()))
ia, ib = np.asarray(a.iterations), np.asarray(b.iterations)
print("iteration diffs", int((ia != ib).sum()), ia[ia != ib][:10], ib[ia != ib][:10])
print("status diffs", int((np.asarray(a.status) != np.asarray(b.status)).sum()), "fallback", np.asarray(a.fallback).sum(), np.asarray(b.fallback).sum())
