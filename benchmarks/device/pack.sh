#!/usr/bin/env bash
# Prepare, on a machine with network access to the package registries, what the GPU-readiness
# check (check.sh) needs on a bare GPU machine that has none: wheels of the Python packages such
# a machine lacks (for its Python 3.12), the GL loader libraries, and the robot models, packed
# into .device/ (ignored by git), under the 64 MiB a call may carry with the working tree.
# Usage: MENAGERIE_ROOT=/path/to/menagerie bash benchmarks/device/pack.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${MENAGERIE_ROOT:?point MENAGERIE_ROOT at the robot models (franka_emika_panda, kuka_iiwa_14, wonik_allegro)}"
grep -qxF '/.device/' .git/info/exclude 2>/dev/null || echo '/.device/' >> .git/info/exclude
rm -rf .device && mkdir -p .device/whl .device/gl
# mujoco's own wheel is the Python layer; mujoco-core holds the compiled bindings (its viewer,
# mujoco-studio, is not needed headless).
mj=$(python3 -c 'import mujoco; print(mujoco.__version__)')
# What the GPU image lacks (its package list: torch, timm, tensorboard, safetensors, imageio, tqdm,
# matplotlib, rich, absl-py, etils, cloudpickle, typing-extensions are there). av and
# imageio-ffmpeg (video files) are left behind: the check writes no video.
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .device/whl \
  "mujoco==$mj" "mujoco-core==$mj" glfw pyopengl \
  gymnasium farama-notifications tyro docstring-parser typeguard shtab fast-simplification \
  moderngl glcontext
# The GL loaders (libEGL with glvnd), unpacked there before anything renders.
o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
mkdir -p /tmp/amd64/partial
apt-get $o update -qq
(cd .device/gl && apt-get $o download -qq libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)
# The robot models, compressed (their meshes are text: about a quarter of their 39 MB).
tar -C "$MENAGERIE_ROOT" -cJf .device/menagerie.tar.xz franka_emika_panda kuka_iiwa_14 wonik_allegro
du -sh .device/* | sed 's/^/packed: /'
tracked=$(git ls-files -z | xargs -0 du -cb 2>/dev/null | tail -1 | cut -f1)
packed=$(du -sb .device | cut -f1)
echo "travels: $(( (tracked + packed) / 1048576 )) MiB of 64 (the tracked tree and .device)"
