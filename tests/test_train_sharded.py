"""The sharded (data-parallel) PPO iteration equals the unsharded one, on 4 fake CPU devices.

Runs in a subprocess because the device count is fixed when XLA starts
(`XLA_FLAGS=--xla_force_host_platform_device_count=4`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = r"""
import json, os, sys
import jax
jax.config.update("jax_enable_x64", True)
from wbqp_jax.compile_cache import enable_compilation_cache
enable_compilation_cache(0.5)
import numpy as np
from jax.sharding import Mesh
sys.path.insert(0, os.environ["WBQP_ROOT"])
from tests._env_fixtures import TINY_PD
from envs.factory import make_env, replicated_robot
from train.jax_ppo import JaxPPOConfig, make_train

assert len(jax.devices()) == 4, jax.devices()
cfg = JaxPPOConfig(num_envs=4, rollout_length=4, epochs=1, minibatches=2, hidden=(16,))
results = {}
for name, mesh in (("plain", None), ("sharded", Mesh(np.asarray(jax.devices()), ("data",)))):
    env = make_env(TINY_PD, replicated_robot(mesh) if mesh is not None else None)
    init, iteration = make_train(env, cfg, mesh)
    ts = init(jax.random.PRNGKey(0))
    ts, m = iteration(ts)
    results[name] = (jax.device_get(ts.params), jax.device_get(m), jax.device_get(ts.env_states.obs))
    if mesh is not None:
        results["n_shards"] = len(ts.env_states.obs.sharding.device_set)
        results["shard_rows"] = sorted({s.data.shape[0] for s in ts.env_states.obs.addressable_shards})
p_err = max(float(np.max(np.abs(a - b))) for a, b in zip(jax.tree.leaves(results["plain"][0]),
                                                         jax.tree.leaves(results["sharded"][0])))
o_err = float(np.max(np.abs(results["plain"][2] - results["sharded"][2])))
# relative to the metric's size: losses are O(10-100) and round-off of the sharded reductions scales with them
plain_m, sharded_m = results["plain"][1], results["sharded"][1]
m_err = max(abs(float(plain_m[k]) - float(sharded_m[k])) / max(1.0, abs(float(plain_m[k]))) for k in plain_m)
print("RESULT" + json.dumps({"param_err": p_err, "obs_err": o_err, "metric_err": m_err,
                             "n_shards": results["n_shards"], "shard_rows": results["shard_rows"]}))
"""


@pytest.mark.timeout(2400)  # two compiles of the PPO iteration in a subprocess
def test_sharded_ppo_iteration_equals_unsharded_on_4_fake_devices():
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env.update(
        XLA_FLAGS="--xla_force_host_platform_device_count=4",
        JAX_PLATFORMS="cpu",
        WBQP_ROOT=str(root),
    )
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, cwd=root, capture_output=True, text=True,
                          timeout=2300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")][-1]
    r = json.loads(line[len("RESULT"):])
    assert r["n_shards"] == 4 and r["shard_rows"] == [1]  # one env per device: really sharded
    assert r["obs_err"] < 1e-9, r
    assert r["param_err"] < 1e-9, r
    assert r["metric_err"] < 1e-8, r  # relative (absolute below 1)
