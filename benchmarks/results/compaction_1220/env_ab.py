"""CPU A/B of the QP-layer env with the solver's compaction off / on (one setting per process).

    python benchmarks/results/compaction_1220/env_ab.py COMPACTION BATCH [--float32]

Patches `control.controller.default_solver` to the same settings with `compaction=COMPACTION`, then
runs `benchmarks/env_steps.py`'s `measure` (random actions, same-step autoreset, 5 policy steps a call).
"""
import dataclasses
import json
import sys

sys.path.insert(0, "benchmarks")
comp, batch, f32 = float(sys.argv[1]), int(sys.argv[2]), "--float32" in sys.argv
import jax  # noqa: E402

jax.config.update("jax_enable_x64", not f32)
from wbqp_jax.control import controller  # noqa: E402

base = controller.default_solver
controller.default_solver = lambda dtype: dataclasses.replace(base(dtype), compaction=comp)
import env_steps  # noqa: E402

row = env_steps.measure("qp", batch, steps=5, repeats=3, episode_length=300)
print(json.dumps({"compaction": comp, "float32": f32, **row}))
