# Issue 20 on a GPU, after the two-call Warp install of `bash ../shared/tools/warp-for-device.sh`
# (call 1 copies .devwarp1 to /tmp/devwarp; call 2 carries [".devusd"] and copies it to /tmp/devusd).
# Call 3 carries [".devwarp2", ".devwheel"] (.devwheel: `pip wheel --no-deps .` of this checkout) and runs
#   bash docs/measurements/2026-12-18-hardening/gpu_call.sh
# Refusals on CUDA (the device-memory budget from the card, the host budget at 600 B per grain),
# a valid run with no driver chatter, and the CUDA tests of the suite.
set -u
source .devwarp2/install.sh || exit 3
[ -d /tmp/devusd ] && python3 -m pip install -q --no-deps --no-index --target /tmp/site /tmp/devusd/*.whl
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
export PYTHONPATH=/tmp/site
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 20 GPU call"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
case_() { name=$1; shift; timeout 120 python3 -m warpdem.cli "$@" --quiet --out /tmp/r/$name > /dev/null 2> $OUT/$name.err
  log "$name: exit $? lines $(wc -l < $OUT/$name.err): $(head -c 400 $OUT/$name.err)"; }
case_ max_memory run scenes/box_fill.toml --device cuda --set simulation.max_memory=1e6
case_ lattice_3e8 run scenes/box_fill.toml --device cuda --set 'lattices.0.counts=[1000,1000,300]'
case_ lattice_1e8 run scenes/box_fill.toml --device cuda --set 'lattices.0.counts=[1000,1000,100]' --set simulation.max_memory=2e10
case_ steps run scenes/pair_impact.toml --device cuda --set simulation.min_steps_per_contact=1e12
case_ valid_pair run scenes/pair_impact.toml --device cuda
case_ valid_auto run scenes/pair_impact.toml --device auto
case_ drum_10m run scenes/rotating_drum.toml --device cuda --set drum.radius=10.0
timeout ${TEST_T:-240} python3 -m pytest -q -p no:cacheprovider tests -k "cuda or refusal_is_one_line" -rA > $OUT/pytest_cuda.log 2>&1
log "pytest rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_cuda.log)"
log "done $(date -u +%T)"
