"""Closed loop of the default controller on a fixture robot (25 ticks, hold targets): iterations and status per level and tick.

    python benchmarks/results/certificates_2026-12-18/gym_closed_loop.py gym_humanoid 25 [orth]   (or quadruped, ant)

`orth` runs the stack with `Stack.orthogonal_pins=True` (benchmarks/RESULTS.md, "Orthogonal pins").
"""
import dataclasses, sys, time, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import _robot_fixtures as fx
from wbqp_jax.control.controller import WholeBodyController, controller_step
from wbqp_jax.control import sim
name = sys.argv[1] if len(sys.argv) > 1 else "gym_humanoid"
n_ticks = int(sys.argv[2]) if len(sys.argv) > 2 else 25
robot = fx.ROBOTS[name]()
torso = {"gym_humanoid": "torso", "quadruped": "trunk", "ant": "torso"}[name]
ctrl = WholeBodyController.create(robot, torso_body=torso)
if "orth" in sys.argv[3:]:
    ctrl = dataclasses.replace(ctrl, stack=dataclasses.replace(ctrl.stack, orthogonal_pins=True))
q0 = robot.standing_qpos(robot.keyframe_qpos())
d0 = sim.initial_data(robot, q0)
def policy(state, d, x):
    return controller_step(ctrl, state, d, ctrl.hold_targets(d))
t0 = time.time()
f = jax.jit(lambda d0: sim.simulate(robot, d0, policy, ctrl.init(d0), None, n_ticks=n_ticks, control_every=5))
dF, _, log, infos = f(d0)
jax.block_until_ready(dF)
it = np.asarray(infos.iterations); st = np.asarray(infos.status)
print(name, "time %.1fs" % (time.time() - t0), "levels", ctrl.stack.names)
print("iterations per tick:\n", it.T)
print("status per tick:\n", st.T)
print("base z:", np.asarray(log.qpos[:, 2]).round(3))
print("qp_failed ticks:", int(np.asarray(infos.qp_failed).sum()))
