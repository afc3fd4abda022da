#!/usr/bin/env bash
# Rebuild the released encoder `vit_patch16.mae_pixmc_cpu_tiny_128` (docs/encoders.md): 7,680
# in-domain wrist frames at 128 px from the eight PixMC v1 tasks, then 1,500 steps of MAE
# pre-training of the cpu_tiny_p16 preset (cpu_tiny's widths, patch 16: the same 64 tokens as
# cpu_tiny at 64 px), then the reconstruction figure and the file's SHA-256.
# Usage: bash benchmarks/release_mae_pixmc128.sh OUT_DIR
set -euo pipefail
out=$1
mvp data collect --out "$out/frames128" --frames 7680 --image-size 128 --seed 0
mvp data collect --out "$out/heldout128" --frames 512 --image-size 128 --seed 7919
mvp pretrain train --data "$out/frames128" --val-data "$out/heldout128" --val-images 512 \
  --model cpu_tiny_p16 --batch-size 64 --steps 1500 --warmup-epochs 1 --blr 4e-3 \
  --run-dir "$out/mae-cpu_tiny_p16-pixmc128" --seed 0 --no-progress
mvp pretrain visualize --run "$out/mae-cpu_tiny_p16-pixmc128" --images "$out/heldout128" \
  --out "$out/mae-cpu_tiny_p16-pixmc128/reconstructions.png" --num-images 16 --columns 4
sha256sum "$out/mae-cpu_tiny_p16-pixmc128/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/mae_pixmc_cpu_tiny_128.safetensors and set its sha256"
echo "in src/mvp/encoders/weights.py"
