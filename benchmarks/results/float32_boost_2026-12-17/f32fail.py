import sys, time
import jax
if sys.argv[1] == "64":
    jax.config.update("jax_enable_x64", True)
from wbqp_jax.compile_cache import enable_compilation_cache
enable_compilation_cache(0.5)
import numpy as np
from wbqp_jax.control import behaviours as B
from wbqp_jax.demo import _load_robot
robot = _load_robot("humanoid30")
mag = float(sys.argv[2])
pushes, _ = B.push_grid([mag], (0.0, 90.0, 180.0, 270.0))
t = time.time()
r = B.run_behaviour("push", robot, controller="qp", batch=4, pushes=pushes, duration=2.0)
info = r.info
print("float", sys.argv[1], "mag", mag, f"{time.time()-t:.0f} s", "survived", r.outcome.survived.tolist(),
      "qp fail rate", np.round(r.outcome.qp_failure_rate, 3).tolist())
fb = np.asarray(info.fallback)  # (lanes, ticks, K)
st = np.asarray(info.status); it = np.asarray(info.iterations)
print("shape", fb.shape, "fallback rate per level", fb.mean((0, 1)).round(3).tolist())
for k in range(fb.shape[-1]):
    vals, cnt = np.unique(st[..., k][fb[..., k]], return_counts=True)
    print(" level", k, "fallback statuses", dict(zip(vals.tolist(), cnt.tolist())), "iters mean", it[..., k].mean().round(2), "max", it[..., k].max())
for f in ("primal_residual", "dual_residual"):
    if hasattr(info, f):
        v = np.asarray(getattr(info, f))
        print(f, "at fallback per level", [np.round(np.percentile(v[..., k][fb[..., k]], [50, 90]), 5).tolist() if fb[..., k].any() else None for k in range(fb.shape[-1])])
ticks = np.where(fb.any(-1))
print("fallback ticks per lane (first, count):", [(int(ticks[1][ticks[0]==l].min()) if (ticks[0]==l).any() else None, int((ticks[0]==l).sum())) for l in range(fb.shape[0])])
print("n ticks", fb.shape[1], "dt", r.dt)
print("fields", [f for f in dir(info) if not f.startswith('_')])
