import sys, time
import jax
from wbqp_jax.compile_cache import enable_compilation_cache
enable_compilation_cache(0.5)
import numpy as np
from wbqp_jax.control import controller as C
from wbqp_jax import InteriorPoint
max_iter = int(sys.argv[1]); tol = None if sys.argv[2] == "none" else float(sys.argv[2])
orig = C.default_solver
def patched(dtype):
    if np.dtype(dtype) == np.float64:
        return orig(dtype)
    return InteriorPoint(max_iter=max_iter) if tol is None else InteriorPoint(max_iter=max_iter, tol=tol)
C.default_solver = patched
from wbqp_jax.control.sweep import push_sweep
from wbqp_jax.demo import _load_robot
robot = _load_robot("humanoid30")
t = time.time()
r = push_sweep(robot, "qp", magnitudes=[15.0, 20.0])
print("max_iter", max_iter, "tol", tol, "survived", r.survived.tolist(), "qp fail", np.round(r.qp_failure_rate, 3).tolist(),
      "tau viol", np.round(r.torque_violation, 3).tolist(), f"{time.time()-t:.0f} s", flush=True)
