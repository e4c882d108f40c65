import sys, time, dataclasses
import jax
from wbqp_jax.compile_cache import enable_compilation_cache
enable_compilation_cache(0.5)
import numpy as np
from wbqp_jax import hierarchy as H
reg, regf, pin = float(sys.argv[1]), float(sys.argv[2]), (None if sys.argv[3] == "none" else float(sys.argv[3]))
orig = H.Stack.resolve
def resolve(self, dtype):
    s = orig(self, dtype)
    if np.dtype(dtype) == np.float64:
        return s
    R = H.Regularization
    s = dataclasses.replace(s, reg=R(tau=reg, qdd=reg, lam=reg), reg_final=R(tau=regf, qdd=regf, lam=regf))
    return s if pin is None else dataclasses.replace(s, pin_tol=pin)
H.Stack.resolve = resolve
from wbqp_jax.control.sweep import push_sweep
from wbqp_jax.demo import _load_robot
robot = _load_robot("humanoid30")
t = time.time()
r = push_sweep(robot, "qp", magnitudes=[15.0, 20.0])
print("reg", reg, "reg_final", regf, "pin", pin, "survived", r.survived.tolist(), "qp fail", np.round(r.qp_failure_rate, 3).tolist(),
      "tau viol", np.round(r.torque_violation, 3).tolist(), f"{time.time()-t:.0f} s", flush=True)
