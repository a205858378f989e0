# Issue 22, 2026-12-24 (fourth session): what gpu_call3.sh did not reach, most needed first.
# Call 1 copies the first half of Warp (`mkdir -p /tmp/devwarp && cp .devwarp1/* /tmp/devwarp/`);
# this one carries [".devwarp2", ".devwheel", ".devextra"] (.devwheel/new and gate.tar built from 6e4d5aa).
# C: CPU against CUDA with every family of laws (tests/test_devices.py), Chung & Ooi quick on CUDA.
# B: EPSD (Hertz drum + EPSD rolling) and JKR drums with the per-law kernels against every law's.
# A: a second round of the linear reference drum, old / head / new alternating.
set -u
source .devwarp2/install.sh || exit 3
for v in old head new; do
  python3 -m pip install -q --no-deps --no-index --target /tmp/site_$v --upgrade .devwheel/$v/*.whl
done
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 22 GPU call 4"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
drum="--set drum.radius=0.1 --set simulation.device=\"cuda:0\" --tile 0.0508 --warmup 200 --steps 500 --set drum.length=5.08"
soft="--set materials.glass.youngs_modulus=6.3e7 --set materials.steel.youngs_modulus=2e8"
epsd="--set materials.glass.rolling_model=\"epsd\" --set materials.steel.rolling_model=\"epsd\""
point() {  # name code scene extra...
  local name=$1 v=$2 scene=$3; shift 3
  PYTHONPATH=/tmp/site_$v:/tmp/site timeout 80 python3 tools/scaling.py scenes/$scene.toml $drum "$@" \
    --vary simulation.sort_interval=1000 --out /tmp/$name > $OUT/$name.log 2>&1
  local rc=$?
  cp /tmp/$name/scaling.json $OUT/$name.json 2>/dev/null
  log "$name rc=$rc $(date -u +%T): $(python3 -c "import json;p=json.load(open('/tmp/$name/scaling.json'))['points'][0];print(p['particles'], round(p['seconds_per_step']*1e3,4), 'ms', round(p['contacts_per_particle'],2), p.get('every_law', {}).get('every_law_ratios', ''))" 2>/dev/null)"
}
PYTHONPATH=/tmp/site_new:/tmp/site timeout 150 python3 -m pytest -q -s -p no:cacheprovider tests/test_devices.py \
  > $OUT/pytest_devices.log 2>&1
log "pytest devices rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_devices.log)"
grep -E "position .* R, kinetic" $OUT/pytest_devices.log | tee -a $OUT/run.log
PYTHONPATH=/tmp/site_new:/tmp/site timeout 60 python3 tools/chung_ooi.py --quick --device cuda:0 --out /tmp/co \
  > $OUT/chung_ooi.log 2>&1
log "chung_ooi rc=$? $(date -u +%T): $(tail -1 $OUT/chung_ooi.log)"
cp /tmp/co/chung_ooi.md /tmp/co/*.png $OUT/ 2>/dev/null
point epsd_new new hertz_drum $soft $epsd --every-law-rounds 5
point jkr_new new cohesive_drum --every-law-rounds 5
for v in old head; do point lin_${v}_2 $v rotating_drum; done
point lin_new_2 new rotating_drum --every-law-rounds 5
log "done $(date -u +%T)"
