#!/usr/bin/env bash
# Pack DEM-Engine's Python wheel (deme) and the CUDA 12 wheels it loads for the GPU machine, which
# reaches no package registry and takes at most 64 MiB a call (the working tree, ~14 MB, included).
#
#   bash tools/peers/deme-for-device.sh        (from the project root; a few minutes)
#
# It downloads deme (for the device's Python, DEME_PYTHON, default 3.12) and its `cuda12` extra
# (nvidia-cuda-runtime/-nvrtc/-nvcc/-cccl-cu12 12.8, nvidia-curand-cu12 10.3.9: ~240 MB of wheels),
# keeps what deme's loader (deme/_cuda.py) and its JIT compiler read -- libcudart, libnvrtc and its
# builtins, the headers of all five, their dist-info (the loader finds them by distribution name) --
# and drops the rest (libcurand, nvcc's binaries and NVVM, NVRTC's .alt copies, static libraries),
# then writes one xz archive split into parts of 44 MiB, one ignored folder each: .devdeme1,
# .devdeme2, ... The last folder holds install.sh. On the device, one call per part, back to back
# (the machine stays warm ~30 s after a call; /tmp lasts while it does):
#   call k (k < last):  carry [".devdemeK"],  command:  mkdir -p /tmp/devdeme && cp .devdemeK/* /tmp/devdeme/
#   last call:          carry [".devdemeN", ...], command:  source .devdemeN/install.sh && python3 ...
# install.sh unpacks into /tmp/site_deme and puts it on PYTHONPATH (`import deme` works there).
# Warp's own two calls (../shared/tools/warp-for-device.sh) come before or after; see
# tools/peers/compare_deme.py for the whole sequence.
set -euo pipefail
DEME_VERSION="${DEME_VERSION:-3.0.19}"
DEME_PYTHON="${DEME_PYTHON:-3.12}"
PART_SIZE="${PART_SIZE:-44M}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p .git/info
rm -rf .devdeme[0-9]*
python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$DEME_PYTHON" --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 -d "$work" "deme==$DEME_VERSION"
python3 -m pip download -q --no-deps -d "$work" "nvidia-cuda-runtime-cu12>=12.8,<12.9" \
  "nvidia-cuda-nvrtc-cu12>=12.8,<12.9" "nvidia-cuda-nvcc-cu12>=12.8,<12.9" "nvidia-cuda-cccl-cu12>=12.8,<12.9" \
  "nvidia-curand-cu12>=10.3.9,<10.3.10"
mkdir "$work/x"
for wheel in "$work"/*.whl; do (cd "$work/x" && unzip -q -o "$wheel"); done
(cd "$work/x" && rm -rf nvidia/curand/lib/libcurand.so* nvidia/cuda_nvcc/bin nvidia/cuda_nvcc/nvvm \
  nvidia/cuda_nvrtc/lib/*.alt.* && find . -name '*.a' -delete && find . -name __pycache__ -prune -exec rm -rf {} +)
tar -C "$work/x" -cf - . | xz -T0 -9 > "$work/deme.tar.xz"
split -b "$PART_SIZE" -d "$work/deme.tar.xz" "$work/deme.tar.xz.part"
parts=("$work"/deme.tar.xz.part*)
k=0
for part in "${parts[@]}"; do
  k=$((k + 1))
  grep -qxF "/.devdeme$k/" .git/info/exclude 2>/dev/null || echo "/.devdeme$k/" >> .git/info/exclude
  mkdir -p ".devdeme$k" && mv "$part" ".devdeme$k/"
done
cat > ".devdeme$k/install.sh" <<'INNER'
# source me on the device machine: unpacks deme and its CUDA 12 libraries into /tmp/site_deme
_here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ ! -d /tmp/site_deme/deme ]; then
  mkdir -p /tmp/devdeme && cp "$_here"/deme.tar.xz.part* /tmp/devdeme/
  if ! cat /tmp/devdeme/deme.tar.xz.part* | xz -t 2>/dev/null; then
    echo "install.sh: parts of deme are missing on this machine ($(ls /tmp/devdeme | tr '\n' ' ')): make the earlier calls again (tools/peers/deme-for-device.sh)" >&2
    return 3 2>/dev/null || exit 3
  fi
  mkdir -p /tmp/site_deme
  cat /tmp/devdeme/deme.tar.xz.part* | xz -d | tar -C /tmp/site_deme -xf -
fi
export PYTHONPATH="/tmp/site_deme${PYTHONPATH:+:$PYTHONPATH}"
python3 -c "import deme; print('deme', deme.__version__, 'ready')"
INNER
du -sh .devdeme[0-9]*
