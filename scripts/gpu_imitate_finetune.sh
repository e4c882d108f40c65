#!/usr/bin/env bash
# One device call for issue 6 on the capture-step env: DAgger from the step rule (`train.imitate`), PPO
# fine-tuning from that warm start (`train.jax_ppo --resume`, the critic fitted first), then selection among
# the imitated policy and the PPO snapshots on selection pushes and a held-out report against the scripted
# targets (`train.select`).
#   bash scripts/gpu_imitate_finetune.sh OUT PPO_SECONDS EPISODES [IMITATION_ROUNDS] [IMITATION_ENVS]
# PPO_SECONDS=0 skips the fine-tuning: the imitated policy alone is reported (issue 8's wall-clock to the
# push-recovery result). Each stage's wall-clock (compiles included) goes to OUT/wall_clock.txt.
# (on the device: run after installing the carried wheels; see benchmarks/RESULTS.md "GPU commands")
set -euo pipefail
out=${1:?output folder}; budget=${2:-150}; episodes=${3:-512}; rounds=${4:-8}; envs=${5:-1024}
env_id=wbqp/HumanoidBalanceStep-v0
push=(--push-impulse 20 45 --push-first 0.5 1.0 --push-interval 1e6 1e6)
quiet() { grep -v -i "warp\|UserWarning" | tail -"$1"; }
mkdir -p "$out"
t0=$(date +%s)
stage() { echo "$1 $(( $(date +%s) - t0 )) s" | tee -a "$out/wall_clock.txt"; }
python3 -m train.imitate --env "$env_id" --expert step_reflex --rounds "$rounds" --num-envs "$envs" --rollout-length 32 \
    --batch-size 2048 "${push[@]}" --float32 --out "$out/bc" 2>&1 | quiet 4
stage imitation
mkdir -p "$out/ppo/snapshots"
if [ "$budget" -gt 0 ]; then
  python3 -m train.jax_ppo --env "$env_id" --num-envs 4096 --rollout-length 32 --epochs 4 --minibatches 16 \
      --learning-rate 1e-4 --gae-lambda 0.97 --gamma 0.995 --reward-scale 0.1 --time-budget "$budget" \
      --iterations 100000 "${push[@]}" --float32 --snapshot-every 3 --checkpoint-every 60 --critic-warmup 6 \
      --resume "$out/bc/params.pkl" --out "$out/ppo" 2>&1 | quiet 25
  stage ppo
fi
cp "$out/bc/params.pkl" "$out/ppo/snapshots/it0000.pkl"  # the imitated policy competes in the selection
python3 -m train.select --env "$env_id" --snapshots "$out/ppo/snapshots" --episodes "$episodes" --float32 \
    --out "$out/select" 2>&1 | quiet 8
stage select
