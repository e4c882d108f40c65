import sys, time, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, "/work/main/tests")
from _hierarchy_fixtures import humanoid_cascade_inputs, humanoid_cascade_setup, humanoid_cascade_state
from wbqp_jax.hierarchy import Stack, solve_hierarchy
def nmaps(): return sum(1 for _ in open("/proc/self/maps"))
robot, tasks, levels = humanoid_cascade_setup()
stack = Stack(levels)
qpos, qvel, off = humanoid_cascade_state(robot)
inp = jax.jit(lambda a: humanoid_cascade_inputs(robot, tasks, qpos, qvel, a, off))
terms, tt, w = inp(jnp.ones(2))
for k in range(4):
    t = time.time(); s = solve_hierarchy(stack, terms, tt, w); jax.block_until_ready(s)
    print(k, nmaps(), f"{time.time()-t:.2f}s", flush=True)
