"""Pinning.EQUALITY on the embedded cascade with the COM task repeated in level 1 (η = 0 exact, 1e-4), row and
orthogonal pins:  python equality_pins.py"""
import sys
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from _hierarchy_fixtures import humanoid_cascade_inputs, humanoid_cascade_setup, humanoid_cascade_state
from wbqp_jax.hierarchy import Stack, solve_hierarchy, Pinning
robot, tasks, levels = humanoid_cascade_setup()
qpos0, qvel0, offsets = humanoid_cascade_state(robot)
from wbqp_jax.tasks import TaskTerms
levels = (levels[0], levels[1] + ("com_dup",), levels[2], levels[3])
for act, eta in (((1.0, 0.0), 0.0), ((1.0, 0.0), 1e-4), ((1.0, 1.0), 0.0)):
    terms, tt, w = jax.jit(lambda a: humanoid_cascade_inputs(robot, tasks, qpos0, qvel0, a, offsets))(jnp.asarray(act))
    R = jnp.asarray(np.random.default_rng(1).standard_normal(tt["com"].J.shape))
    tt = {**tt, "com_dup": TaskTerms(J=tt["com"].J + eta * R, b=tt["com"].b)}
    for orth in (False, True):
        st = Stack(levels, pinning=Pinning.EQUALITY, orthogonal_pins=orth)
        s = jax.jit(lambda a, b, c: solve_hierarchy(st, a, b, c))(terms, tt, w)
        print(act, orth, "status", np.asarray(s.status), "it", np.asarray(s.iterations), "pres", np.asarray(s.primal_residual), "dres", np.asarray(s.dual_residual))
