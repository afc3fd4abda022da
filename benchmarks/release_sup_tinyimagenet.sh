#!/usr/bin/env bash
# Build the supervised twin of a Tiny ImageNet MAE (docs/pretrain.md, "Supervised pre-training";
# docs/encoders.md): the same ViT trained to classify the 202 classes of Tiny ImageNet's 50,500
# training photographs (read in place, never copied: ImageNet's terms), cross-entropy with label
# smoothing 0.1, random resized crops and flips, validation top-1 on the 10,100 validation
# photographs every epoch; then the file's SHA-256.
#   MODEL cpu_tiny (default): 64 px, patch 8 -> vit_patch8.sup_tinyimagenet_cpu_tiny
#   MODEL cpu_tiny_p16: 128 px (the photographs upscaled), patch 16, the same 64 tokens
#                       -> vit_patch16.sup_tinyimagenet_cpu_tiny_128
# The run resumes where it stopped when started again with the same OUT_DIR and MODEL (its last
# finished epoch: `mvp pretrain supervised --resume`).
# Usage: bash benchmarks/release_sup_tinyimagenet.sh TINY_IMAGENET_DIR OUT_DIR [EPOCHS] [MODEL]
set -euo pipefail
data=$1
out=$2
epochs=${3:-12}
model=${4:-cpu_tiny}
case $model in
  cpu_tiny) size=64; file=sup_tinyimagenet_cpu_tiny; name=vit_patch8.sup_tinyimagenet_cpu_tiny ;;
  cpu_tiny_p16) size=128; file=sup_tinyimagenet_cpu_tiny_128; name=vit_patch16.sup_tinyimagenet_cpu_tiny_128 ;;
  *) echo "MODEL must be cpu_tiny or cpu_tiny_p16, not $model" >&2; exit 2 ;;
esac
run="$out/sup-$model-tinyimagenet"
if [ -f "$run/summary.json" ]; then
  echo "$run finished already"
elif [ -f "$run/checkpoint.pt" ]; then
  mvp pretrain supervised --resume "$run" --no-progress
else
  mvp pretrain supervised --data "$data/train-*.tar" --val-data "$data/val-0000.tar" \
    --labels "$data/labels.tsv" --tar-images 50500 --model "$model" --image-size "$size" \
    --epochs "$epochs" --warmup-epochs 1 --batch-size 128 --run-dir "$run" --seed 0 --no-progress
fi
sha256sum "$run/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/$file.safetensors and register"
echo "$name with its sha256 in src/mvp/encoders/weights.py"
