# Issue 21 on a GPU, after the two-call Warp install of `bash ../shared/tools/warp-for-device.sh`
# (call 1 copies .devwarp1 to /tmp/devwarp). Call 2 carries [".devwarp2", ".devwheel", ".devextra"]
# (.devwheel: `pip wheel --no-deps .`; .devextra/gate.tar: scenes, tools, tests of the same tree) and runs
#   bash docs/measurements/2026-12-22-kiln/gpu_call.sh
# The CUDA tests (the gated kernels compile and run), the kiln's flows on CUDA, and what feeding and
# discharging cost a 1e6-grain kiln's step (tools/flow_cost.py: with and without the flows, paired).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
export PYTHONPATH=/tmp/site
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g && cp -r pyproject.toml README.md /tmp/g/ 2>/dev/null
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 21 GPU call"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
timeout ${TEST_T:-200} python3 -m pytest -q -p no:cacheprovider tests -k "cuda" -rA > $OUT/pytest_cuda.log 2>&1
log "pytest cuda rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_cuda.log)"
timeout ${KILN_T:-120} python3 -m warpdem.cli run scenes/rotary_kiln.toml --device cuda --quiet --out $OUT/kiln_cuda \
  --set stages.1.window=0.2 --set stages.1.min_duration=0.2 --set stages.1.tolerance=0.9 --set stages.2.duration=1.0 \
  > $OUT/kiln_cuda.log 2>&1
log "kiln on cuda rc=$? $(date -u +%T): $(tail -1 $OUT/kiln_cuda/mass.csv 2>/dev/null)"
for length in ${LENGTHS:-8.0}; do
  timeout ${COST_T:-240} python3 tools/flow_cost.py scenes/rotary_kiln_gpu.toml --device cuda --set drum.length=$length \
    --set "inflows.0.mass_rate=${RATE:-1.0}" --warm 2000 --steps 2000 --rounds 5 --out $OUT/cost_$length \
    > $OUT/cost_$length.log 2>&1
  log "flow_cost length $length rc=$? $(date -u +%T): $(tail -1 $OUT/cost_$length.log)"
done
log "done $(date -u +%T)"
