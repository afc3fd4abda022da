#!/usr/bin/env bash
# The end of a photograph MAE's release (release_mae_tinyimagenet.sh, release_mae_mixed.sh): the
# reconstruction figures on held-out photographs and on PixMC frames it has never seen, then the
# encoder file's SHA-256 and where it goes.
# Usage: bash benchmarks/mae_release_figures.sh RUN_DIR PHOTOS OUT_DIR IMAGE_SIZE RELEASED_NAME
set -euo pipefail
run=$1
photos=$2
out=$3
size=$4
file=$5
mvp pretrain visualize --run "$run" --images "$photos" \
  --out "$run/reconstructions.png" --num-images 16 --columns 4
mvp data collect --out "$out/heldout$size" --frames 16 --seed 7919 --image-size "$size" \
  --tasks FrankaReach KukaReach FrankaPick KukaCabinet
mvp pretrain visualize --run "$run" --images "$out/heldout$size" \
  --out "$run/reconstructions_pixmc.png" --num-images 16 --columns 4
sha256sum "$run/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/$file.safetensors and set its"
echo "sha256 in src/mvp/encoders/weights.py"
