# The GPU checks issue 5 still needs, as one device call (after the two-call Warp install of
# `bash ../shared/tools/warp-for-device.sh`): carry [".devwarp2", ".devwheel"], command
# `REV=<this checkout's short revision> DEADLINE=400 bash docs/measurements/2026-12-17-h100-checks/gpu_call.sh` (.devwheel/ holds
# `pip wheel --no-deps .` of this checkout). Most important first; a scaling point that would
# start after DEADLINE seconds is skipped (logged), so the call returns its files in time.
set -u
source .devwarp2/install.sh
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
export PYTHONPATH=/tmp/site
ln -sfn ../kernels warpdem/kernels   # tools put the checkout on sys.path; its warpdem/ has no kernels
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) code ${REV:-?}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
# 1. every CUDA test: CPU/CUDA agreement, the reorder's tests (a sorted run against an unsorted
#    one compared to the last bits on CUDA since 2026-12-17)
timeout 200 python3 -m pytest -q -p no:cacheprovider tests -k cuda -rA > $OUT/pytest_cuda.log 2>&1
log "pytest -k cuda rc=$? $(date -u +%T)"; tail -3 $OUT/pytest_cuda.log | tee -a $OUT/run.log
# 2. scaling points, 1,000,100 grains (settled slices of the reference drum), one process each
scal() { tree=$1; name=$2; shift 2; if [ $SECONDS -gt ${DEADLINE:-400} ]; then log "$name skipped: past ${DEADLINE:-400} s"; return; fi; (cd $tree && timeout ${T:-100} python3 tools/scaling.py scenes/rotating_drum.toml --set drum.radius=0.1 --set simulation.device='"cuda:0"' --tile 0.0508 --warmup 200 --steps 500 --set drum.length=5.08 "$@" --out /tmp/r/$name > $OUT/$name.log 2>&1); log "$name rc=$? $(date -u +%T)"; grep "particles:" $OUT/$name.log | tee -a $OUT/run.log; cp /tmp/r/$name/scaling.json $OUT/$name.json 2>/dev/null; }
NEW=$PWD
scal $NEW fresh_sorted_unsorted --vary simulation.sort_interval=1000,0,1000,0
scal $NEW scrambled_curves --scramble --set simulation.sort_interval=1000 --vary 'simulation.sort_curve="morton","rows","morton","rows"'
# 3. the sign-bit mask of kernels/indexing.py on CUDA too (PTX 3-22 % shorter per kernel,
#    tools/ptx_diff.py): a copy of the checkout with it, against the checkout, alternating processes
mkdir -p /tmp/masked && cp -r kernels warpdem tools scenes /tmp/masked/ && ln -sfn ../kernels /tmp/masked/warpdem/kernels
python3 - <<'PY'
from pathlib import Path
p = Path("/tmp/masked/kernels/indexing.py"); s = p.read_text()
p.write_text(s.replace("#if defined(__CUDA_ARCH__)\n    return index;", "#if defined(__CUDA_ARCH__)\n    return index & 0x7fffffff;", 1))
PY
grep -c "return index & 0x7fffffff" /tmp/masked/kernels/indexing.py | sed 's/^/masked copies: /' | tee -a $OUT/run.log
for i in 1 2 3; do
  scal $NEW identity_$i --vary simulation.sort_interval=0,0
  scal /tmp/masked masked_$i --vary simulation.sort_interval=0,0
done
log "done $(date -u +%T)"
