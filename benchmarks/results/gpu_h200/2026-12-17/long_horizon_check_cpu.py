"""Do the 12 episodes the learned policy 'saves' at 1.5 s stay up to 3 s? (CPU, float32)"""
import sys, json, time
sys.path.insert(0, "/work/main")
import numpy as np
from train._runtime import configure_jax
configure_jax(float32=True)
from train.evaluate import EvalConfig, sweep_config, load_policy
from envs.batched import BatchedRunner
seeds = [int(s) for s in sys.argv[1].split(",")]
steps = int(sys.argv[2])
cfg = EvalConfig(episodes=len(seeds), episode_length=steps)
out = {}
for spec in ["/work/main/benchmarks/results/gpu_h200/2026-12-17/ppo2_params.pkl", "scripted"]:
    runner = BatchedRunner(sweep_config(cfg), len(seeds))
    obs = runner.reset(seeds)
    pol = load_policy(spec, runner.env.action_size)
    fell = np.full(len(seeds), -1); imp = np.zeros(len(seeds)); t0 = time.time()
    for k in range(steps):
        h = runner.step(pol(obs)); obs = h.obs
        imp = np.maximum(imp, h.push_impulse)
        newly = h.terminated & (fell < 0); fell[newly] = k + 1
        if k % 50 == 0: print(spec[-12:], k, round(time.time() - t0, 1), flush=True)
    out[spec] = dict(fell=fell.tolist(), impulse=imp.round(1).tolist())
    print(spec, "fall step (-1 = up at the end):", fell.tolist(), "impulse", imp.round(1).tolist(), flush=True)
json.dump(out, open("/tmp/probe/long_eval.json", "w"))
