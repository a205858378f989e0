# Issue 21, fifth and sixth GPU calls (the fifth met an illegal address: entering rows kept stale stash rows, fixed) (after call 1 of the Warp install; carries [".devwarp2", ".devwheel", ".devextra"]):
# the CUDA tests of the final tree, and the flows cost at 1e6 grains after the pass was made lighter (entering rows in one launch, the lists of a removal built by the next step, the leaving rows listed on the device), with the inflow test against
# the bed limited to the grains near its region, each pass timed (tools/flow_cost.py).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
export PYTHONPATH=/tmp/site
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 21 GPU call 6"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
for length in ${LENGTHS:-8.0}; do
  for rate in ${RATES:-0.3 1.0}; do
    timeout ${COST_T:-150} python3 tools/flow_cost.py scenes/rotary_kiln_gpu.toml --device cuda --set drum.length=$length \
      --set "inflows.0.mass_rate=$rate" --warm 2000 --steps 2000 --rounds 5 --out $OUT/cost_${length}_$rate \
      > $OUT/cost_${length}_$rate.log 2>&1
    log "flow_cost length $length rate $rate rc=$? $(date -u +%T): $(tail -1 $OUT/cost_${length}_$rate.log)"
  done
done
timeout ${TEST_T:-200} python3 -m pytest -q -p no:cacheprovider tests -k "cuda" -rA > $OUT/pytest_cuda.log 2>&1
log "pytest cuda rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_cuda.log)"
log "done $(date -u +%T)"
