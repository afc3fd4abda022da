#!/usr/bin/env bash
# Rebuild a Tiny ImageNet MAE (docs/encoders.md): MAE pre-training on the 50,500 training
# photographs of Tiny ImageNet (202 classes; read in place, never copied: ImageNet's terms), the
# validation shard's first 1,000 images held out for the loss, then the reconstruction figures on
# held-out photographs and on PixMC frames, and the file's SHA-256.
#   MODEL cpu_tiny (default): 64 px, patch 8 -> vit_patch8.mae_tinyimagenet_cpu_tiny
#   MODEL cpu_tiny_p16: 128 px (the photographs upscaled), patch 16, the same 64 tokens
#                       -> vit_patch16.mae_tinyimagenet_cpu_tiny_128
# The run resumes where it stopped when started again with the same OUT_DIR and MODEL
# (`mvp pretrain train --resume`).
# Usage: bash benchmarks/release_mae_tinyimagenet.sh TINY_IMAGENET_DIR OUT_DIR [EPOCHS] [MODEL]
set -euo pipefail
data=$1
out=$2
epochs=${3:-10}
model=${4:-cpu_tiny}
case $model in
  cpu_tiny) size=64; file=mae_tinyimagenet_cpu_tiny; run="$out/mae-cpu_tiny-tinyimagenet" ;;
  cpu_tiny_p16) size=128; file=mae_tinyimagenet_cpu_tiny_128; run="$out/mae-cpu_tiny_p16-tinyimagenet" ;;
  *) echo "MODEL must be cpu_tiny or cpu_tiny_p16, not $model" >&2; exit 2 ;;
esac
if [ -f "$run/checkpoint.pt" ] && [ ! -f "$run/summary.json" ]; then
  mvp pretrain train --resume "$run" --no-progress
elif [ ! -f "$run/summary.json" ]; then
  mvp pretrain train --data "$data/train-*.tar" --val-data "$data/val-0000.tar" --val-images 1000 \
    --tar-images 50500 --model "$model" --image-size "$size" --batch-size 64 --epochs "$epochs" \
    --warmup-epochs 1 --blr 4e-3 --run-dir "$run" --seed 0 --no-progress
fi
bash "$(dirname "$0")/mae_release_figures.sh" "$run" "$data/val-0000.tar" "$out" "$size" "$file"
