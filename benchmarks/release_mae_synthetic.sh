#!/usr/bin/env bash
# Rebuild the released encoder `vit_patch8.mae_synthetic_cpu_tiny` (docs/encoders.md): the
# in-domain encoder's recipe (cpu_tiny, 64 px, 1,500 steps of batch 64) on 7,680 synthetic
# images of PIL shapes instead of PixMC frames; the "generic images" point of the CPU-scale
# encoder comparisons. ~6 minutes on 2 CPU cores.
# Usage: bash benchmarks/release_mae_synthetic.sh OUT_DIR
set -euo pipefail
out=$1
mvp data synthetic --out "$out/synthetic64" --count 7680 --image-size 64 --seed 0
mvp pretrain train --data "$out/synthetic64" --model cpu_tiny --batch-size 64 --steps 1500 \
  --warmup-epochs 1 --blr 4e-3 --run-dir "$out/mae-cpu_tiny-synthetic" --seed 0
sha256sum "$out/mae-cpu_tiny-synthetic/encoder.safetensors"
echo "copy it to src/mvp/encoders/released/mae_synthetic_cpu_tiny.safetensors and set its"
echo "sha256 in src/mvp/encoders/weights.py"
