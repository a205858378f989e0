# Issue 19's GPU measurements, after the two-call Warp install of `bash ../shared/tools/warp-for-device.sh`
# (call 1 copies .devwarp1 to /tmp/devwarp; call 2 carries [".devusd"] and copies it to /tmp/devusd).
# Call 3 carries [".devwarp2", ".devwheel", ".oldcode"] (.devwheel: `pip wheel --no-deps .` of this
# checkout; .oldcode: warpdem/, kernels/, tools/, scenes/ of e351bf0, the code before the issue) and runs
#   bash docs/measurements/2026-12-18-runner/gpu_call.sh
# CUDA tests of this checkout, then the 1M-grain drum (tools/scaling.py, a settled slice tiled to
# 5.08 m) new / old / new / old on the same warm GPU.
set -u
source .devwarp2/install.sh || exit 3
[ -d /tmp/devusd ] && python3 -m pip install -q --no-deps --no-index --target /tmp/site /tmp/devusd/*.whl  # (optional)
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
export PYTHONPATH=/tmp/site
ln -sfn ../kernels warpdem/kernels   # (tools may put their tree on sys.path; its warpdem/ has no kernels)
ln -sfn ../kernels .oldcode/warpdem/kernels
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 19 GPU call"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
timeout ${TEST_T:-200} python3 -m pytest -q -p no:cacheprovider tests -k cuda -rA > $OUT/pytest_cuda.log 2>&1
log "pytest -k cuda rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_cuda.log)"
scal() { tree=$1; name=$2; shift 2; if [ $SECONDS -gt ${DEADLINE:-470} ]; then log "$name skipped: past ${DEADLINE:-470} s"; return; fi
  (cd $tree && timeout ${T:-120} python3 tools/scaling.py scenes/rotating_drum.toml --set drum.radius=0.1 --set simulation.device='"cuda:0"' --tile 0.0508 "$@" --out /tmp/r/$name > $OUT/$name.log 2>&1)
  log "$name rc=$? $(date -u +%T)"; grep "particles:" $OUT/$name.log | tee -a $OUT/run.log; cp /tmp/r/$name/scaling.json $OUT/$name.json 2>/dev/null; }
for i in 1 2; do
  scal $PWD new_1M_$i --set drum.length=5.08 --warmup 200 --steps 500
  scal $PWD/.oldcode old_1M_$i --set drum.length=5.08 --warmup 200 --steps 500
done
log "done $(date -u +%T)"
