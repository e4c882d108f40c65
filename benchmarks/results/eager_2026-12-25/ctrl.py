import time, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from mujoco import mjx
import wbqp_jax as wq
from wbqp_jax.control.controller import targets_from_reference, reference_policy
def nmaps(): return sum(1 for _ in open("/proc/self/maps"))
robot = wq.load_humanoid()
ctrl = wq.WholeBodyController.create(robot)
m = robot.m
d = mjx.make_data(m).replace(qpos=jnp.asarray(robot.standing_qpos()))
d = wq.forward_terms(m, d)
st = ctrl.init(d)
print(sorted(k for k in dir(wq.control) if not k.startswith("_"))[:40])
for k in range(3):
    t = time.time(); terms = wq.whole_body_terms(robot, m, d, jnp.ones(2)); jax.block_until_ready(terms)
    print("terms", k, nmaps(), f"{time.time()-t:.2f}s", flush=True)
tg = ctrl.targets(d) if hasattr(ctrl, "targets") else None
print(type(tg))
for k in range(3):
    t = time.time(); out = wq.controller_step(ctrl, st, d, ctrl.hold_targets(d)); jax.block_until_ready(out)
    print("step", k, nmaps(), f"{time.time()-t:.2f}s", flush=True)
