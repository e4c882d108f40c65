"""Capture the Gym humanoid controller's level QPs at tick T and re-solve them (ours vs Clarabel)."""
import sys, pickle, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import _robot_fixtures as fx
from _qp_fixtures import clarabel_solve
import wbqp_jax as wb
from wbqp_jax import dynamics as dyn
from wbqp_jax.tasks import TaskTerms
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
    targets = ctrl.hold_targets(d)
    m = robot.m
    d = dyn.forward_terms(m, d)
    active = C._sensed_contact(ctrl, d, targets)
    terms = dyn.whole_body_terms(robot, m, d, active)
    tasks, weights = {}, {}
    for i, foot in enumerate(ctrl.feet):
        tgt = jax.tree_util.tree_map(lambda x: x[i], targets.feet)
        on = active[i]
        tgt = tgt.replace(acc=tgt.acc * (1 - on), vel=tgt.vel * (1 - on), kp=tgt.kp * (1 - on),
                          kd=tgt.kd * (1 - on) + on * ctrl.gains.contact_kd)
        tasks[foot.name] = foot.evaluate(robot, m, d, tgt)
        weights[foot.name] = jnp.where(on > 0.5, 1.0, targets.foot_weight[i])
    tasks["com"] = ctrl.com.evaluate(robot, m, d, C.balance_com_target(ctrl, d, active, targets.com) if ctrl.balance is not None else targets.com)
    tasks["pelvis"] = ctrl.pelvis.evaluate(robot, m, d, targets.pelvis)
    tasks["torso"] = ctrl.torso.evaluate(robot, m, d, targets.torso)
    tasks["posture"] = ctrl.posture.evaluate(robot, m, d, targets.posture)
    tasks = {n: TaskTerms(J=t.J, b=t.b + targets.delta_b[n]) for n, t in tasks.items()}
    return terms, tasks, weights

terms, tasks, weights = jax.jit(inputs)(dT)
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
