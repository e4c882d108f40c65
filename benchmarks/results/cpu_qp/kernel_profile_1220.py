import time, jax, jax.numpy as jnp, numpy as np, glob, gzip, json, collections, sys
jax.config.update("jax_enable_x64", True)
from wbqp_jax.qp.problems import wbc_level
from wbqp_jax.qp import solve_qp, InteriorPoint
form=sys.argv[1]; k=int(sys.argv[2])
qp=wbc_level(np.random.default_rng(0), form)
f=jax.jit(lambda qp: solve_qp(qp, InteriorPoint(tol=1e-6, max_iter=k)))
jax.block_until_ready(f(qp))
for _ in range(50): jax.block_until_ready(f(qp))
import shutil; shutil.rmtree("/tmp/trace", ignore_errors=True)
with jax.profiler.trace("/tmp/trace"):
    for _ in range(20): jax.block_until_ready(f(qp))
fn=glob.glob("/tmp/trace/**/*.trace.json.gz", recursive=True)[0]
ev=json.load(gzip.open(fn))["traceEvents"]
agg=collections.defaultdict(float); cnt=collections.Counter()
for e in ev:
    if e.get("ph")=="X":
        agg[e["name"]]+=e["dur"]; cnt[e["name"]]+=1
tot=sorted(agg.items(), key=lambda x:-x[1])
for n,d in tot[:45]: print(f"{d/20:9.1f} us  x{cnt[n]/20:5.1f}  {n[:110]}")
skip=("$","ThunkExecutor","Pjit","Common","DevicePut","Allocate","Transpose::","PythonRef","ParseArg","while")
leaf=[(n,d) for n,d in agg.items() if not n.startswith(skip)]
print("leaf ops per call:", sum(cnt[n] for n,_ in leaf)/20, "sum us:", sum(d for _,d in leaf)/20)
# per-thread busy time
th=collections.defaultdict(float)
for e in ev:
    if e.get("ph")=="X" and not e["name"].startswith(skip): th[(e["pid"],e["tid"])]+=e["dur"]
print({k:round(v/20) for k,v in th.items()})
import re
typ=collections.Counter(); tdur=collections.defaultdict(float)
for n,_ in leaf:
    t=re.sub(r"\.\d+$","",n); typ[t]+=cnt[n]/20; tdur[t]+=agg[n]/20
for t,c in typ.most_common(40): print(f"{c:7.1f} {tdur[t]:8.1f}us  {t}")
