import sys, dataclasses
sys.path.insert(0, "tests")
import jax; jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp, numpy as np
import wbqp_jax.qp.interior_point as ipm
from _qp_fixtures import wbc_batch, planted
from wbqp_jax import Status
from wbqp_jax.qp import InteriorPoint, solve_qp
orig = ipm._params
f32 = lambda qp: jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a, qp)
for form in ("full", "reduced"):
    qp = f32(wbc_batch(43, 64, form))
    for boost in (1e-5, 1e-6):
        ipm._params = lambda cfg, dtype, b=boost: dataclasses.replace(orig(cfg, dtype), boost=b)
        for kkt in ("schur", "normal"):
            s = jax.jit(jax.vmap(lambda p: solve_qp(p, InteriorPoint(kkt=kkt))))(qp)
            it = np.asarray(s.iterations); st = np.asarray(s.status)
            print(f"{form:8s} boost {boost:.0e} {kkt:6s} solved {np.mean(st==0):.3f} statuses {np.unique(st).tolist()} iters median {np.median(it)} max {it.max()}", flush=True)
