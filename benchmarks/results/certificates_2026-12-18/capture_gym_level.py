"""Capture the Gym humanoid controller's level QPs at tick T and re-solve them (ours vs Clarabel)."""
import sys, pickle, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import _robot_fixtures as fx
from _qp_fixtures import clarabel_solve
import wbqp_jax as wb
from wbqp_jax.control import controller as C
from wbqp_jax.control import sim
from wbqp_jax.hierarchy import solve_hierarchy, level_problem
T = int(sys.argv[1]) if len(sys.argv) > 1 else 2
robot = fx.ROBOTS["gym_humanoid"]()
ctrl = C.WholeBodyController.create(robot, torso_body="torso")
d0 = sim.initial_data(robot, robot.standing_qpos(robot.keyframe_qpos()))
pol = lambda s, d, x: C.controller_step(ctrl, s, d, ctrl.hold_targets(d))
f = jax.jit(lambda d0: sim.simulate(robot, d0, pol, ctrl.init(d0), None, n_ticks=T, control_every=5))
dT, _, _, _ = f(d0)

def inputs(d):
    """(terms, tasks, weights) exactly as `controller_step` hands them to `solve_hierarchy`: record that call."""
    seen = {}

    def record(stack, terms, tasks, weights=None, layout=None):
        seen.update(terms=terms, tasks=tasks, weights=weights)
        return solve_hierarchy(stack, terms, tasks, weights, layout)

    C.solve_hierarchy, original = record, C.solve_hierarchy
    try:
        C.controller_step(ctrl, ctrl.init(d), d, ctrl.hold_targets(d))
    finally:
        C.solve_hierarchy = original
    return seen["terms"], seen["tasks"], seen["weights"]

terms, tasks, weights = inputs(dT)
sol = jax.jit(lambda t, k, w: solve_hierarchy(ctrl.stack, t, k, w))(terms, tasks, weights)
print("tick", T, "status", np.asarray(sol.status), "its", np.asarray(sol.iterations))
stack = ctrl.stack
qps = []
for k in range(stack.n_levels):
    qp = jax.jit(lambda t, kk, w, pins, k=k: level_problem(stack, t, kk, k, pins, w))(terms, tasks, weights, list(sol.pinned[:k]))
    qp = jax.tree.map(np.asarray, qp)
    qps.append(qp)
    s = wb.solve_qp(qp, solver=stack.resolve(np.float64).solver)
    s200 = wb.solve_qp(qp, solver=wb.InteriorPoint(max_iter=300))
    x, obj, st = clarabel_solve(qp)
    print(f"L{k}: ours {wb.Status(int(s.status)).name} {int(s.iterations)} its | cap300 {wb.Status(int(s200.status)).name} {int(s200.iterations)} its rp {float(s200.primal_residual):.2e} | Clarabel {st} obj {obj}")
pickle.dump(qps, open(f"gym_T{T}.pkl", "wb"))
