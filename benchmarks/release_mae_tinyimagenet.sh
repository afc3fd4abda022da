#!/usr/bin/env bash
# Rebuild the released encoder `vit_patch8.mae_tinyimagenet_cpu_tiny` (docs/encoders.md): MAE
# pre-training of the cpu_tiny preset (64 px, patch 8) on the 50,500 training photographs of
# Tiny ImageNet (202 classes; read in place, never copied: ImageNet's terms), the validation
# shard's first 1,000 images held out for the loss, then the reconstruction figures on held-out
# photographs and on PixMC frames, and the file's SHA-256.
# Usage: bash benchmarks/release_mae_tinyimagenet.sh TINY_IMAGENET_DIR OUT_DIR [EPOCHS]
set -euo pipefail
data=$1
out=$2
epochs=${3:-10}
mvp pretrain train --data "$data/train-*.tar" --val-data "$data/val-0000.tar" --val-images 1000 \
  --tar-images 50500 --model cpu_tiny --batch-size 64 --epochs "$epochs" --warmup-epochs 1 \
  --blr 4e-3 --run-dir "$out/mae-cpu_tiny-tinyimagenet" --seed 0 --no-progress
mvp pretrain visualize --run "$out/mae-cpu_tiny-tinyimagenet" --images "$data/val-0000.tar" \
  --out "$out/mae-cpu_tiny-tinyimagenet/reconstructions.png" --num-images 16 --columns 4
mvp data collect --out "$out/heldout64" --frames 16 --seed 7919 \
  --tasks FrankaReach KukaReach FrankaPick KukaCabinet
mvp pretrain visualize --run "$out/mae-cpu_tiny-tinyimagenet" --images "$out/heldout64" \
  --out "$out/mae-cpu_tiny-tinyimagenet/reconstructions_pixmc.png" --num-images 16 --columns 4
sha256sum "$out/mae-cpu_tiny-tinyimagenet/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/mae_tinyimagenet_cpu_tiny.safetensors and set its"
echo "sha256 in src/mvp/encoders/weights.py"
