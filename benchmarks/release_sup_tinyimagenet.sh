#!/usr/bin/env bash
# Build the supervised twin of `vit_patch8.mae_tinyimagenet_cpu_tiny` (docs/pretrain.md,
# "Supervised pre-training"): the same cpu_tiny ViT (64 px, patch 8) trained to classify the 202
# classes of Tiny ImageNet's 50,500 training photographs (read in place, never copied:
# ImageNet's terms), cross-entropy with label smoothing 0.1, random resized crops and flips,
# validation top-1 on the 10,100 validation photographs every epoch; then the file's SHA-256.
# The run resumes where it stopped when started again with the same OUT_DIR (its last finished
# epoch: `mvp pretrain supervised --resume`).
# Usage: bash benchmarks/release_sup_tinyimagenet.sh TINY_IMAGENET_DIR OUT_DIR [EPOCHS]
set -euo pipefail
data=$1
out=$2
epochs=${3:-12}
run="$out/sup-cpu_tiny-tinyimagenet"
if [ -f "$run/checkpoint.pt" ]; then
  mvp pretrain supervised --resume "$run" --no-progress
else
  mvp pretrain supervised --data "$data/train-*.tar" --val-data "$data/val-0000.tar" \
    --labels "$data/labels.tsv" --tar-images 50500 --model cpu_tiny --epochs "$epochs" \
    --warmup-epochs 1 --batch-size 128 --run-dir "$run" --seed 0 --no-progress
fi
sha256sum "$run/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/sup_tinyimagenet_cpu_tiny.safetensors and register"
echo "vit_patch8.sup_tinyimagenet_cpu_tiny with its sha256 in src/mvp/encoders/weights.py"
