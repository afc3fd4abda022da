#!/usr/bin/env bash
# The GPU-readiness check on a bare GPU machine without network (docs/benchmarks.md): installs
# what benchmarks/device/pack.sh packed into .device/, then runs check.py, which writes
# $OUT/device_check.json. About 5-8 minutes on one H100.
# Usage (through the device tool, carrying .device): bash benchmarks/device/check.sh
#        here, as a dry run on the CPU:                bash benchmarks/device/check.sh --cpu
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${OUT:-out}
if [ "${1:-}" != "--cpu" ]; then
  [ -d .device ] || { echo "no .device/: run benchmarks/device/pack.sh first and carry .device"; exit 2; }
  for f in .device/gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site .device/whl/*.whl
  mkdir -p /tmp/menagerie && tar -C /tmp/menagerie -xJf .device/menagerie.tar.xz
  export PYTHONPATH=/tmp/site:$PWD/src MENAGERIE_ROOT=/tmp/menagerie MUJOCO_GL=egl
  # NVIDIA's EGL vendor file, where glvnd would otherwise fall back to Mesa's CPU rasteriser.
  for f in /usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json \
           /usr/share/glvnd/egl_vendor.d/10_nvidia.json; do
    if [ -f "$f" ]; then export __EGL_VENDOR_LIBRARY_FILENAMES=$f; break; fi
  done
  export MUJOCO_EGL_DEVICE_ID=${MUJOCO_EGL_DEVICE_ID:-0}
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
  PYTHONUNBUFFERED=1 python3 benchmarks/device/check.py --out "$out/device_check.json"
else
  PYTHONUNBUFFERED=1 python3 benchmarks/device/check.py --cpu --out "$out/device_check_cpu.json"
fi
