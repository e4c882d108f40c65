"""Which level of the float32 cascade fails under pushes, and when (relative to the fall)?"""
import json, os, sys
import jax
jax.config.update("jax_enable_x64", False)
jax.config.update("jax_default_matmul_precision", "highest")
from wbqp_jax.compile_cache import enable_compilation_cache; enable_compilation_cache(1.0)
import numpy as np
from wbqp_jax.robots import load_humanoid
from wbqp_jax.control.behaviours import run_behaviour, push_grid

robot = load_humanoid()
mags = [float(m) for m in sys.argv[1:]] or [25.0, 35.0]
dirs = [0.0, 90.0, 180.0, 270.0]
pushes, grid = push_grid(mags, dirs)
# CAP=50 python which_level.py 25 35: the same controller with InteriorPoint(max_iter=50); unset, the default
# controller (float32: 20 iterations, `control.controller.default_solver`)
ctrl = None
if os.environ.get("CAP"):
    from wbqp_jax.control.behaviours import BALANCE_GAINS, Balance, balance_levels
    from wbqp_jax.control.controller import WholeBodyController
    from wbqp_jax.qp.solvers import InteriorPoint

    ctrl = WholeBodyController.create(robot, balance=Balance(), gains=BALANCE_GAINS, levels=balance_levels(robot),
                                      solver=InteriorPoint(max_iter=int(os.environ["CAP"])))
r = run_behaviour("push", robot, batch=len(grid), pushes=pushes, duration=2.0, ctrl=ctrl)
info, o = r.info, r.outcome
status = np.asarray(info.status)          # (lanes, ticks, K)
fb = np.asarray(info.fallback)
failed = np.asarray(info.qp_failed)
it = np.asarray(info.iterations)
t = np.asarray(r.log.t[0])
out = []
for i, (m, d) in enumerate(grid):
    fails = np.nonzero(failed[i])[0]
    row = {"impulse": m, "dir": d, "survived": bool(o.survived[i]), "fall_time": float(o.fall_time[i]),
           "fail_rate": float(failed[i].mean()), "n_fail": int(len(fails)),
           "first_fail_t": float(t[fails[0]]) if len(fails) else None,
           "fails_before_fall": int(np.sum(t[fails] < o.fall_time[i])),
           "fallback_by_level": fb[i].sum(axis=0).tolist(),
           "nonsolved_by_level": (status[i] != 0).sum(axis=0).tolist(),
           "status_codes": sorted(set(status[i][status[i] != 0].tolist())),
           "at_cap_by_level": (it[i] >= it.max()).sum(axis=0).tolist()}
    out.append(row)
    print(json.dumps(row), flush=True)
