#!/usr/bin/env bash
# The device call of tools/peers/compare_deme.py (its docstring says how to pack and carry Warp,
# deme and the warpdem wheel, and the two calls before this one): carry [".devdeme1",
# ".devwheel/new"], command `SIZES=1e5 bash tools/peers/deme_call.sh` (1e6 in a call of its own:
# ~166,000 steps of each code). Runs one invocation per size (each both codes, one after the other, on this card) and writes under $OUT:
# deme_N/compare_deme.{json,md}, deme_N/{warpdem,deme}.log, run.log.
set -u
source .devdeme1/install.sh || exit 3
[ -f /tmp/site/warp/__init__.py ] || { echo "deme_call.sh: Warp is not unpacked here: make Warp's two calls first" >&2; exit 3; }
python3 -m pip install -q --no-deps --no-index --target /tmp/site_new --upgrade .devwheel/new/*.whl || exit 4
export PYTHONPATH=/tmp/site_deme:/tmp/site_new:/tmp/site PYTHONUNBUFFERED=1
# (the tool puts its tree's root on sys.path: run it from a copy without warpdem/, so that the
# installed wheel, whose warpdem.kernels is mapped, is the one imported)
rm -rf /tmp/g && mkdir -p /tmp/g && cp -r tools scenes /tmp/g/ && cd /tmp/g
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a "$OUT/run.log"
for n in ${SIZES:-1e5}; do
  timeout "${LIMIT:-560}" python3 tools/peers/compare_deme.py --grains "$n" --device cuda:0 ${ARGS:-} \
    --out "$OUT/deme_$n" > "$OUT/deme_$n.log" 2>&1
  echo "$n grains: rc=$? $(date -u +%T)" | tee -a "$OUT/run.log"
  cat "$OUT/deme_$n/compare_deme.md" 2>/dev/null | tee -a "$OUT/run.log"
  tail -5 "$OUT/deme_$n/deme.log" 2>/dev/null | tee -a "$OUT/run.log"
done
