#!/usr/bin/env bash
# One device call for issue 6 on the capture-step env: DAgger from the step rule (`train.imitate`), PPO
# fine-tuning from that warm start (`train.jax_ppo --resume`, the critic fitted first), then selection among
# the imitated policy and the PPO snapshots on selection pushes and a held-out report against the scripted
# targets (`train.select`).
#   bash scripts/gpu_imitate_finetune.sh OUT PPO_SECONDS EPISODES [IMITATION_ROUNDS]
# (on the device: run after installing the carried wheels; see benchmarks/RESULTS.md "GPU commands")
set -euo pipefail
out=${1:?output folder}; budget=${2:-150}; episodes=${3:-512}; rounds=${4:-8}
env_id=wbqp/HumanoidBalanceStep-v0
push=(--push-impulse 20 45 --push-first 0.5 1.0 --push-interval 1e6 1e6)
quiet() { grep -v -i "warp\|UserWarning" | tail -"$1"; }
python3 -m train.imitate --env "$env_id" --expert step_reflex --rounds "$rounds" --num-envs 1024 --rollout-length 32 \
    --batch-size 2048 "${push[@]}" --float32 --out "$out/bc" 2>&1 | quiet 4
python3 -m train.jax_ppo --env "$env_id" --num-envs 4096 --rollout-length 32 --epochs 4 --minibatches 16 \
    --learning-rate 1e-4 --gae-lambda 0.97 --gamma 0.995 --reward-scale 0.1 --time-budget "$budget" \
    --iterations 100000 "${push[@]}" --float32 --snapshot-every 3 --checkpoint-every 60 --critic-warmup 6 \
    --resume "$out/bc/params.pkl" --out "$out/ppo" 2>&1 | quiet 25
cp "$out/bc/params.pkl" "$out/ppo/snapshots/it0000.pkl"  # the imitated policy competes in the selection
python3 -m train.select --env "$env_id" --snapshots "$out/ppo/snapshots" --episodes "$episodes" --float32 \
    --out "$out/select" 2>&1 | quiet 8
