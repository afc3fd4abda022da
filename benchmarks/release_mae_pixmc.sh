#!/usr/bin/env bash
# Rebuild the released encoder `vit_patch8.mae_pixmc_cpu_tiny` (docs/encoders.md): 7,680
# in-domain wrist frames from the eight PixMC v1 tasks, then 1,500 steps of MAE pre-training of
# the cpu_tiny preset, then the file and its SHA-256. ~7 minutes on 2 CPU cores.
# Usage: bash benchmarks/release_mae_pixmc.sh OUT_DIR
set -euo pipefail
out=$1
mvp data collect --out "$out/frames64" --frames 7680 --image-size 64 --seed 0
mvp pretrain train --data "$out/frames64" --model cpu_tiny --batch-size 64 --steps 1500 \
  --warmup-epochs 1 --blr 4e-3 --run-dir "$out/mae-cpu_tiny-pixmc" --seed 0
mvp data collect --out "$out/heldout64" --frames 16 --seed 7919 \
  --tasks FrankaReach KukaReach FrankaPick KukaCabinet
mvp pretrain visualize --run "$out/mae-cpu_tiny-pixmc" --images "$out/heldout64" \
  --out "$out/mae-cpu_tiny-pixmc/reconstructions.png" --num-images 16 --columns 4
sha256sum "$out/mae-cpu_tiny-pixmc/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/mae_pixmc_cpu_tiny.safetensors and set its sha256"
echo "in src/mvp/encoders/weights.py"
