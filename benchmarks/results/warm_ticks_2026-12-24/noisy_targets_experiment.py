"""Controller ticks under random task-target offsets (like an RL policy exploring), warm vs cold."""
import sys, time, dataclasses, numpy as np, jax, jax.numpy as jnp
from wbqp_jax.control import references as R
from wbqp_jax.control.behaviours import default_controller
from wbqp_jax.control.controller import controller_step, targets_from_reference
from wbqp_jax.control.sim import initial_data, simulate
from wbqp_jax.robots import load_humanoid
robot = load_humanoid(); B = int(sys.argv[1]); scale = float(sys.argv[2]); n = 40; ce = 5
geo = R.standing_geometry(robot); ref = R.standing(geo, n * robot.dt * ce, robot.dt * ce)
d0 = initial_data(robot)
base = default_controller(robot)
dims = base.task_dims()
names = ("com", "pelvis", "torso")
for warm in (False, True):
    ctrl = dataclasses.replace(base, warm_start=warm)
    def policy(st, d, x):
        k, r = x
        t = targets_from_reference(ctrl, r, d)
        db = dict(t.delta_b)
        keys = jax.random.split(k, len(names))
        for kk, nm in zip(keys, names):
            db[nm] = db[nm] + scale * jax.random.uniform(kk, (dims[nm],), minval=-1, maxval=1).astype(d.qpos.dtype)
        return controller_step(ctrl, st, d, t.replace(delta_b=db))
    def one(key):
        xs = (jax.random.split(key, ref.n_ticks), ref)
        return simulate(robot, d0, policy, ctrl.init(d0), xs, n_ticks=ref.n_ticks, control_every=ce)
    fn = jax.jit(jax.vmap(one))
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    out = jax.block_until_ready(fn(keys)); t0 = time.time(); out = jax.block_until_ready(fn(keys)); s = time.time() - t0
    it = np.asarray(out[3].iterations)
    print(f"warm={warm} scale={scale}: iters/tick mean {it.sum(-1).mean():.2f} slowest {it.max(0).sum(-1).mean():.2f} per level {np.round(it.mean((0,1)),2)} cap {np.mean(it>=ctrl.stack.solver.max_iter):.3f} fail {np.mean(np.asarray(out[3].qp_failed)):.3f} steady {s:.2f}s", flush=True)
