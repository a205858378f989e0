# Issue 21, second GPU call (after call 1 of the Warp install; carries [".devwarp2", ".devwheel", ".devextra"],
# .devextra/old: the wheel of 6b70d78, the code before this issue, and before.tar its tests):
# the reorder test that failed on CUDA in call 1, with the code before and after; then the flows'
# cost at 1e6 grains after the inflow's placement was bounded per pass (one launch per pass).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
python3 -m pip install -q --no-deps --no-index --target /tmp/site_old .devextra/old/*.whl
mkdir -p /tmp/g /tmp/b && tar -xf .devextra/gate.tar -C /tmp/g && tar -xf .devextra/before.tar -C /tmp/b
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 21 GPU call 2"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
K="sorted_run_equals or sorted_run_matches or reorder"
(cd /tmp/b && PYTHONPATH=/tmp/site_old:/tmp/site timeout 150 python3 -m pytest -q -p no:cacheprovider tests/test_reorder.py -k cuda -rA > $OUT/reorder_before.log 2>&1)
log "reorder tests, code before: rc=$? $(tail -1 $OUT/reorder_before.log)"
(cd /tmp/g && PYTHONPATH=/tmp/site timeout 150 python3 -m pytest -q -p no:cacheprovider tests/test_reorder.py -k cuda -rA > $OUT/reorder_after.log 2>&1)
log "reorder tests, code after: rc=$? $(tail -1 $OUT/reorder_after.log)"
cd /tmp/g
export PYTHONPATH=/tmp/site
for length in ${LENGTHS:-8.0}; do
  timeout ${COST_T:-200} python3 tools/flow_cost.py scenes/rotary_kiln_gpu.toml --device cuda --set drum.length=$length \
    --set "inflows.0.mass_rate=${RATE:-1.0}" --warm 2000 --steps 2000 --rounds 5 --out $OUT/cost_$length \
    > $OUT/cost_$length.log 2>&1
  log "flow_cost length $length rc=$? $(date -u +%T): $(tail -1 $OUT/cost_$length.log)"
done
log "done $(date -u +%T)"
