"""The level-2 QP of Pinning.EQUALITY with an exactly repeated COM task (single support): rank, Clarabel / PIQP,
our interior point; writes tests/data/equality_pins_duplicate_row_level.npz:  python equality_level_qp.py"""
import sys
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests"))
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from _hierarchy_fixtures import humanoid_cascade_inputs, humanoid_cascade_setup, humanoid_cascade_state, reference_solve
from wbqp_jax.hierarchy import Stack, solve_hierarchy, Pinning, level_problem
from wbqp_jax.tasks import TaskTerms
from wbqp_jax import solve_qp, InteriorPoint
robot, tasks, levels = humanoid_cascade_setup()
qpos0, qvel0, offsets = humanoid_cascade_state(robot)
levels = (levels[0], levels[1] + ("com_dup",), levels[2], levels[3])
terms, tt, w = jax.jit(lambda a: humanoid_cascade_inputs(robot, tasks, qpos0, qvel0, a, offsets))(jnp.asarray((1.0, 0.0)))
tt = {**tt, "com_dup": TaskTerms(J=tt["com"].J, b=tt["com"].b)}
st = Stack(levels, pinning=Pinning.EQUALITY)
s = jax.jit(lambda a, b, c: solve_hierarchy(st, a, b, c))(terms, tt, w)
print("status", s.status, "tau at limits", int(np.sum(np.minimum(np.abs(s.tau - terms.tau_max), np.abs(s.tau - terms.tau_min)) < 1e-6)))
qp = level_problem(st, terms, tt, 2, s.pinned[:2], w)
print("A", qp.A.shape, "rank", np.linalg.matrix_rank(np.asarray(qp.A)), "C", None if qp.C is None else qp.C.shape)
for name in ("clarabel", "piqp"):
    try:
        x = reference_solve(qp, name, tol=1e-9); print(name, "ok", float(0.5 * x @ qp.P @ x + qp.q @ x))
    except Exception as e:
        print(name, "failed", str(e)[:200])
results = []
for solver in (InteriorPoint(), InteriorPoint(max_iter=200), InteriorPoint(eliminate_equalities=True)):
    r = jax.jit(lambda q: solve_qp(q, solver=solver))(qp)
    results.append(r)
    print(solver.__class__.__name__, r.status, r.iterations, r.primal_residual, float(0.5 * r.x @ qp.P @ r.x + qp.q @ r.x) if np.all(np.isfinite(np.asarray(r.x))) else None)
xc = np.asarray(reference_solve(qp, "clarabel", tol=1e-9))
A, b = np.asarray(qp.A), np.asarray(qp.b)
print("clarabel |Ax-b|", np.max(np.abs(A @ xc - b)), "ours (default)", np.max(np.abs(A @ np.asarray(results[0].x) - b)))
xl = np.linalg.lstsq(A, b, rcond=None)[0]
print("lstsq residual", np.max(np.abs(A @ xl - b)), "row norms min", np.min(np.linalg.norm(A, axis=1)[np.linalg.norm(A, axis=1) > 0]))
res = A @ xc - b; i = np.argsort(-np.abs(res))[:6]; print("worst rows", i, res[i])
np.savez_compressed(str(__import__("pathlib").Path(__file__).resolve().parents[3] / "tests" / "data" / "equality_pins_duplicate_row_level.npz"),
                    **{k: np.asarray(getattr(qp, k)) for k in ("P", "q", "A", "b", "C", "l", "u", "lb", "ub") if getattr(qp, k) is not None})
print("saved", [k for k in ("P", "q", "A", "b", "C", "l", "u", "lb", "ub") if getattr(qp, k) is not None])
