#!/usr/bin/env bash
# The paper's central comparison at CPU scale (docs/results.md, "From pixels"): PPO from 64 px
# wrist pixels (PixMC v1, 256 envs x 32 steps x 200 iterations = 1.6 M env steps, the paper's
# other settings) through three frozen encoders of one architecture (cpu_tiny): our MAE on
# in-domain frames (the released vit_patch8.mae_pixmc_cpu_tiny), the same MAE recipe on synthetic
# images, and random weights. Each run is evaluated and its record written to docs/runs as soon
# as it ends; a stopped sweep continues where it stopped (finished runs are skipped, killed ones
# resumed). Order: seed-major, so a stopped sweep still holds complete seeds.
# Usage: bash benchmarks/encoder_ranking.sh OUT_DIR [SEEDS] [TASKS]
set -euo pipefail
out=$1; seeds=${2:-"0 1 2"}; tasks=${3:-"FrankaReach KukaReach"}
mkdir -p "$out"
synthetic="$out/mae-cpu_tiny-synthetic/encoder.safetensors"
if [ ! -f "$synthetic" ]; then
  mvp data synthetic --out "$out/synthetic64" --count 7680 --size 64 --seed 0
  mvp pretrain train --data "$out/synthetic64" --model cpu_tiny --batch-size 64 --steps 1500 \
    --warmup-epochs 1 --blr 4e-3 --run-dir "$out/mae-cpu_tiny-synthetic" --seed 0 --no-progress
fi
for seed in $seeds; do
  for task in $tasks; do
    for kind in maepixmc maesynthetic random; do
      run="$out/$task-v1-pixels-$kind-s$seed"
      if [ ! -f "$run/summary.json" ]; then
        if [ -f "$run/checkpoint.pt" ]; then
          mvp train --resume "$run" --no-progress
        else
          case $kind in
            maepixmc) enc=(--encoder vit_patch8.mae_pixmc_cpu_tiny) ;;
            maesynthetic) enc=(--encoder "$synthetic") ;;
            random) enc=(--encoder vit_patch8.mae_pixmc_cpu_tiny --encoder-random) ;;
          esac
          mvp train --task "$task" --obs pixels --image-size 64 "${enc[@]}" --num-envs 256 \
            --iterations 200 --seed "$seed" --run-dir "$run" --no-progress
        fi
      fi
      [ -f "$run/eval.json" ] || mvp eval --run "$run" --episodes 200
      python -c "from mvp.rl.records import write_record as w; w('$run', 'docs/runs/$(basename "$run").json')"
    done
  done
done
