import jax, jax.numpy as jnp, numpy as np, time
jax.config.update("jax_enable_x64", True)
import wbqp_jax as wb
from wbqp_jax import compile_cache as cc
qp = wb.QP(P=np.eye(3), q=np.ones(3), lb=-np.ones(3), ub=np.ones(3))
def t(label, f):
    m = cc.map_usage()[0]; t0 = time.time(); r = f(); jax.block_until_ready(r); print(label, f"{time.time()-t0:.2f}s maps +{cc.map_usage()[0]-m}")
    return r
t("numpy 1st", lambda: wb.solve_qp(qp))
t("numpy 2nd", lambda: wb.solve_qp(qp))
t("jnp", lambda: wb.solve_qp(jax.tree.map(jnp.asarray, qp)))
t("committed", lambda: wb.solve_qp(jax.device_put(qp, jax.devices()[0])))
t("committed again", lambda: wb.solve_qp(jax.device_put(qp, jax.devices()[0])))
