#!/usr/bin/env bash
# MAE-pre-trained vs random frozen encoder, PPO from 64 px pixels (docs/results.md).
# Usage: bash benchmarks/mae_vs_random.sh OUT_DIR ENCODER.safetensors [ITERATIONS]
# ENCODER: our MAE export, e.g. out/quickstart/mae/encoder.safetensors from `mvp quickstart`.
# The random runs use the same architecture with random weights (--encoder-random).
# Order: seed-major, so a stopped sweep still holds complete MAE/random pairs.
set -euo pipefail
out=$1; enc=$2; iters=${3:-80}
mkdir -p "$out"
for seed in 0 1 2; do
  for task in FrankaReach KukaReach; do
    for kind in mae random; do
      run="$out/$task-$kind-s$seed"
      [ -f "$run/summary.json" ] && continue
      extra=(); [ "$kind" = random ] && extra=(--encoder-random)
      resume=(); [ -f "$run/checkpoint.pt" ] && resume=(--resume "$run")
      mvp train --task "$task" --obs pixels --image-size 64 --encoder "$enc" "${extra[@]}" \
        --num-envs 64 --iterations "$iters" --seed "$seed" --run-dir "$run" --no-progress \
        "${resume[@]}"
    done
  done
done
