"""Stack.orthogonal_pins vs row pins on 8 perturbed cascade states, float64 and float32 (vmapped), and the
slow float32 lane 6 under larger iteration caps:  python float32_lanes.py"""
import sys
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from _hierarchy_fixtures import humanoid_cascade_inputs, humanoid_cascade_setup
from wbqp_jax.hierarchy import Stack, solve_hierarchy
robot, tasks, levels = humanoid_cascade_setup()
m = robot.mj_model
rng = np.random.default_rng(3); n = 8
qpos = np.tile(m.key_qpos[0], (n, 1)); qpos[:, 7:] += 0.03 * rng.standard_normal((n, qpos.shape[1] - 7))
qvel = 0.1 * rng.standard_normal((n, m.nv))
act = np.asarray([(1.,1.),(1.,0.),(0.,1.),(1.,1.)] * 2)
offs = dict(com=np.zeros((n,3)), posture=0.3*rng.standard_normal((n,30)))
probs = jax.jit(jax.vmap(lambda q, v, a, o: humanoid_cascade_inputs(robot, tasks, q, v, a, o)))(qpos, qvel, act, offs)
f32 = jax.tree_util.tree_map(lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, probs)
for dt, p in (("f64", probs), ("f32", f32)):
    for orth in (False, True):
        st = Stack(levels, orthogonal_pins=orth)
        s = jax.jit(jax.vmap(lambda a, b, c: solve_hierarchy(st, a, b, c)))(*p)
        print(dt, orth, np.asarray(s.status).tolist(), np.asarray(s.iterations).max(0), np.asarray(s.tau[:, 1]))
        if dt == "f32":
            print(" it", np.asarray(s.iterations)[6], "pres", np.asarray(s.primal_residual)[6], "dres", np.asarray(s.dual_residual)[6], "fb", np.asarray(s.fallback)[6], "err", np.asarray(s.task_error)[6])
for orth in (False, True):
    st = Stack(levels, orthogonal_pins=orth)
    for mi in (50, 100, 200):
        import dataclasses
        st2 = dataclasses.replace(st.resolve(np.float32), solver=dataclasses.replace(st.resolve(np.float32).solver, max_iter=mi))
        one = jax.tree_util.tree_map(lambda a: a[6], f32)
        s = jax.jit(lambda a, b, c: solve_hierarchy(st2, a, b, c))(*one)
        print("lane6", orth, mi, np.asarray(s.status), np.asarray(s.iterations), np.asarray(s.primal_residual))
