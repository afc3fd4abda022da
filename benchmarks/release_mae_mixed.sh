#!/usr/bin/env bash
# Build the MAE on real photographs mixed with in-domain frames (docs/encoders.md; issue "Real
# images", item 4): Tiny ImageNet's 50,500 training photographs (read in place, never copied:
# ImageNet's terms) and 50,500 PixMC v1 wrist frames rendered here, read side by side as two
# sources (half and half through every epoch: docs/pretrain.md, "Several tar sources are
# mixed"), the MAE recipe of the Tiny ImageNet MAE (batch 64, --blr 4e-3, one warm-up epoch,
# seed 0); the photographs' validation shard held out for the loss; then the reconstruction
# figures on held-out photographs and on PixMC frames, and the file's SHA-256.
#   MODEL cpu_tiny (default): 64 px, patch 8 -> vit_patch8.mae_tinyimagenet_pixmc_cpu_tiny
#   MODEL cpu_tiny_p16: 128 px, patch 16 -> vit_patch16.mae_tinyimagenet_pixmc_cpu_tiny_128
# An epoch is both sources once (101,000 images): the default 6 epochs see as many images as the
# Tiny ImageNet MAE's 12 (606,000), the same compute. Started again with the same OUT_DIR and MODEL,
# it keeps the frames it rendered and resumes the pre-training where it stopped.
# Usage: bash benchmarks/release_mae_mixed.sh TINY_IMAGENET_DIR OUT_DIR [EPOCHS] [MODEL]
set -euo pipefail
data=$1
out=$2
epochs=${3:-6}
model=${4:-cpu_tiny}
case $model in
  cpu_tiny) size=64; file=mae_tinyimagenet_pixmc_cpu_tiny ;;
  cpu_tiny_p16) size=128; file=mae_tinyimagenet_pixmc_cpu_tiny_128 ;;
  *) echo "MODEL must be cpu_tiny or cpu_tiny_p16, not $model" >&2; exit 2 ;;
esac
frames="$out/pixmc$size-50k"
run="$out/mae-$model-tinyimagenet-pixmc"
if [ ! -f "$frames/manifest.json" ]; then
  mvp data collect --out "$frames" --frames 50500 --image-size "$size" --seed 0 --no-progress
fi
if [ -f "$run/checkpoint.pt" ] && [ ! -f "$run/summary.json" ]; then
  mvp pretrain train --resume "$run" --no-progress
elif [ ! -f "$run/summary.json" ]; then
  mvp pretrain train --data "$data/train-*.tar" "$frames" --val-data "$data/val-0000.tar" \
    --val-images 1000 --model "$model" --image-size "$size" --batch-size 64 --epochs "$epochs" \
    --warmup-epochs 1 --blr 4e-3 --run-dir "$run" --seed 0 --no-progress
fi
bash "$(dirname "$0")/mae_release_figures.sh" "$run" "$data/val-0000.tar" "$out" "$size" "$file"
