# Issue 21, fourth GPU call (after call 1 of the Warp install; carries [".devwarp2", ".devwheel", ".devextra"]):
# where a pass of the flows spends its time at 1e6 grains (tools/flow_cost.py --profile), and the
# reorder tests on CUDA with the rows' tolerance of the final tree.
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
export PYTHONPATH=/tmp/site
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 21 GPU call 4"
timeout 150 python3 tools/flow_cost.py scenes/rotary_kiln_gpu.toml --device cuda --set drum.length=8.0 \
  --set "inflows.0.mass_rate=0.3" --warm 2000 --steps 2000 --rounds 3 --profile --out $OUT/profile > $OUT/profile.log 2>&1
log "profile rc=$? $(tail -1 $OUT/profile.log)"
timeout 150 python3 -m pytest -q -p no:cacheprovider tests/test_reorder.py -k cuda -rA > $OUT/reorder.log 2>&1
log "reorder cuda rc=$? $(tail -1 $OUT/reorder.log)"
