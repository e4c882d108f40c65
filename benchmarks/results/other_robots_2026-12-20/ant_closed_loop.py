"""Gymnasium's ant under the default controller: 50 standing ticks (0.5 s at 100 Hz), hold targets, float64.

    python benchmarks/results/other_robots_2026-12-20/ant_closed_loop.py [TICKS]

The ant's lower legs are unnamed bodies, so `tests/_robot_fixtures.ant` names its supports by their geoms
(point feet at the capsule ends; the keyframe bends the ankles 50° down). Prints iterations and status per
level and tick, the base height and the controller's fallback count.
"""
import pathlib
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[3] / "tests"))
import _robot_fixtures as fx  # noqa: E402
from wbqp_jax.control import sim  # noqa: E402
from wbqp_jax.control.controller import WholeBodyController, controller_step  # noqa: E402

n_ticks = int(sys.argv[1]) if len(sys.argv) > 1 else 50
robot = fx.ant()
q0 = robot.standing_qpos(robot.keyframe_qpos())
ctrl = WholeBodyController.create(robot, torso_body="torso", q_stand=q0)
d0 = sim.initial_data(robot, q0)


def policy(state, d, x):
    return controller_step(ctrl, state, d, ctrl.hold_targets(d))


t0 = time.time()
f = jax.jit(lambda d0: sim.simulate(robot, d0, policy, ctrl.init(d0), None, n_ticks=n_ticks, control_every=5))
dF, _, log, infos = f(d0)
jax.block_until_ready(dF)
print("ant", "time %.1fs" % (time.time() - t0), "levels", ctrl.stack.names)
print("iterations per level (rows) and tick:\n", np.asarray(infos.iterations).T)
print("status per level and tick:\n", np.asarray(infos.status).T)
print("base z:", np.asarray(log.qpos[:, 2]).round(3))
print("qp_failed ticks:", int(np.asarray(infos.qp_failed).sum()))
