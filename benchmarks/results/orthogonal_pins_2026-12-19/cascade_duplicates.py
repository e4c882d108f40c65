"""Stack.orthogonal_pins vs row pins on the embedded cascade (LEFT_ONLY), optionally with a COM task repeated
in level 1 with its Jacobian moved by η:  python cascade_duplicates.py [eta]"""
import sys, time
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from _hierarchy_fixtures import humanoid_cascade_inputs, humanoid_cascade_setup, humanoid_cascade_state
from wbqp_jax.hierarchy import Stack, solve_hierarchy
from wbqp_jax.tasks import TaskTerms
robot, tasks, levels = humanoid_cascade_setup()
qpos0, qvel0, offsets = humanoid_cascade_state(robot)
terms, tt, w = jax.jit(lambda a: humanoid_cascade_inputs(robot, tasks, qpos0, qvel0, a, offsets))(jnp.asarray((1.0, 0.0)))
eta = float(sys.argv[1]) if len(sys.argv) > 1 else None
if eta is not None:
    R = jnp.asarray(np.random.default_rng(1).standard_normal(tt["com"].J.shape))
    tt = {**tt, "com_dup": TaskTerms(J=tt["com"].J + eta * R, b=tt["com"].b)}
    levels = (levels[0], levels[1] + ("com_dup",), levels[2], levels[3])
for orth in (False, True):
    st = Stack(levels, orthogonal_pins=orth)
    t0 = time.time()
    s = jax.jit(lambda a, b, c: solve_hierarchy(st, a, b, c))(terms, tt, w)
    eps = st.resolve(np.float64).pin_tol
    nm = lambda t: t if isinstance(t, str) else t.name
    live = [np.concatenate([np.broadcast_to(np.asarray(w.get(nm(t), 1.0)), tt[nm(t)].b.shape) for t in lv]) > 0 for lv in levels]
    drift = [float(jnp.max(jnp.abs(s.achieved[k] - s.pinned[k])[live[k]])) / eps for k in range(4)]
    print(orth, "status", np.asarray(s.status), "it", np.asarray(s.iterations), "drift/eps", np.round(drift, 3),
          "err", np.asarray(s.task_error), "tau0", np.asarray(s.tau[:3]), f"{time.time()-t0:.1f}s")
