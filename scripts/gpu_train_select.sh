#!/usr/bin/env bash
# One device call for issue 6: train the pure-JAX PPO over the QP layer with snapshots, then pick the best
# snapshot on selection pushes and report it against the scripted targets on held-out pushes.
#   bash scripts/gpu_train_select.sh OUT TRAIN_SECONDS EPISODES [RESUME_PARAMS_PKL] [ENV_ID]
# With RESUME_PARAMS_PKL (pass "" for none), training continues that checkpoint (policy, value, Adam state,
# obs normalizer). ENV_ID defaults to wbqp/HumanoidBalance-v0 (wbqp/HumanoidBalanceStep-v0: capture steps).
# (on the device: run after installing the carried wheels; see benchmarks/RESULTS.md "GPU commands")
set -euo pipefail
out=${1:?output folder}; budget=${2:-160}; episodes=${3:-512}; resume=()
if [[ -n "${4:-}" ]]; then resume=(--resume "$4"); fi
env_id=${5:-wbqp/HumanoidBalance-v0}
python3 -m train.jax_ppo --env "$env_id" --num-envs 4096 --rollout-length 32 --epochs 4 --minibatches 16 --learning-rate 5e-4 \
    --gae-lambda 0.97 --gamma 0.995 --reward-scale 0.1 --log-std-init -1.5 --time-budget "$budget" \
    --iterations 100000 --push-impulse 20 45 --push-first 0.5 1.0 --push-interval 1e6 1e6 --float32 \
    --snapshot-every 3 --checkpoint-every 60 "${resume[@]}" --out "$out/ppo" 2>&1 | grep -v -i "warp\|UserWarning" | tail -25
python3 -m train.select --env "$env_id" --snapshots "$out/ppo/snapshots" --episodes "$episodes" --float32 --out "$out/select" \
    2>&1 | grep -v -i "warp\|UserWarning" | tail -8
