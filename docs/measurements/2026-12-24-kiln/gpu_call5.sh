# Issue 21, session of 2026-12-24, GPU calls 4-5 (call 3, the Little run, lost its machine; call 4 copies the first
# half of Warp; this one carries [".devwarp2", ".devwheel", ".devextra"]): the flows pass at 1e6 grains after the host
# order became a view of a capacity-sized array (no copy of all N ids per insertion or removal), timed plainly at two
# feed rates, then its parts (each between two synchronisations).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
export PYTHONPATH=/tmp/site
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 21 GPU call 5 of 2026-12-24"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
for rate in 0.3 1.0; do
  timeout 150 python3 tools/flow_cost.py scenes/rotary_kiln_gpu.toml --device cuda --set drum.length=8.0 \
    --set "inflows.0.mass_rate=$rate" --warm 2000 --steps 2000 --rounds 5 --out /tmp/cost_$rate > $OUT/cost_$rate.log 2>&1
  log "flow_cost rate $rate rc=$? $(date -u +%T): $(tail -1 $OUT/cost_$rate.log)"
  cp /tmp/cost_$rate/flow_cost.json $OUT/flow_cost_$rate.json
done
timeout 120 python3 tools/flow_cost.py scenes/rotary_kiln_gpu.toml --device cuda --set drum.length=8.0 \
  --set "inflows.0.mass_rate=0.3" --warm 2000 --steps 2000 --rounds 3 --parts --out /tmp/cost_parts > $OUT/cost_parts.log 2>&1
log "flow_cost parts rc=$? $(date -u +%T)"
cp /tmp/cost_parts/flow_cost.json $OUT/flow_cost_parts_0.3.json
log "done $(date -u +%T)"
