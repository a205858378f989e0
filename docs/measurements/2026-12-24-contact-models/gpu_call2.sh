# Issue 22, 2026-12-24: the cost of the contact models on the GPU, one call (after call 1 copied
# the first half of Warp; this one carries [".devwarp2", ".devwheel", ".devextra"]).
# .devwheel/old: the code before issue 22 (a5354a4); .devwheel/new: this session's.
# A: the linear reference drum (radius 0.1 m, 1,000,100 grains, tiled settled slices), old and new
#    code alternating, twice: does the Hertz/rolling/cohesion branch slow the linear law?
# B: the same drum with Hertz-Mindlin and constant rolling resistance (hertz_drum.toml at radius
#    0.1 m, its modulus lowered 1000x so that the slice settles in seconds: the per-step cost
#    does not depend on the modulus), then with EPSD rolling (a rolling spring per contact).
# C: the Chung & Ooi quick tests and the CUDA tests on the device.
set -u
source .devwarp2/install.sh || exit 3
for v in new old; do
  python3 -m pip install -q --no-deps --no-index --target /tmp/site_$v --upgrade .devwheel/$v/*.whl
done
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 22 GPU call 2 of 2026-12-24"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
drum="--set drum.radius=0.1 --set simulation.device=\"cuda:0\" --tile 0.0508 --warmup 200 --steps 500 --set drum.length=5.08"
for round in 1 2; do
  for v in old new; do
    PYTHONPATH=/tmp/site_$v:/tmp/site timeout 170 python3 tools/scaling.py scenes/rotating_drum.toml $drum \
      --vary simulation.sort_interval=1000 --out /tmp/lin_${v}_$round > $OUT/lin_${v}_$round.log 2>&1
    log "linear $v round $round rc=$? $(date -u +%T): $(grep -o 'particle_steps_per_second[^,]*' /tmp/lin_${v}_$round/scaling.json | head -1)"
    cp /tmp/lin_${v}_$round/scaling.json $OUT/lin_${v}_$round.json
  done
done
PYTHONPATH=/tmp/site_new:/tmp/site timeout 200 python3 tools/scaling.py scenes/hertz_drum.toml $drum \
  --set materials.glass.youngs_modulus=6.3e7 --set materials.steel.youngs_modulus=2e8 \
  --vary simulation.sort_interval=1000 --out /tmp/hertz > $OUT/hertz.log 2>&1
log "hertz rc=$? $(date -u +%T)"
cp /tmp/hertz/scaling.json $OUT/hertz.json
PYTHONPATH=/tmp/site_new:/tmp/site timeout 200 python3 tools/scaling.py scenes/hertz_drum.toml $drum \
  --set materials.glass.youngs_modulus=6.3e7 --set materials.steel.youngs_modulus=2e8 \
  --set 'materials.glass.rolling_model="epsd"' --set 'materials.steel.rolling_model="epsd"' \
  --vary simulation.sort_interval=1000 --out /tmp/hertz_epsd > $OUT/hertz_epsd.log 2>&1
log "hertz epsd rc=$? $(date -u +%T)"
cp /tmp/hertz_epsd/scaling.json $OUT/hertz_epsd.json
PYTHONPATH=/tmp/site_new:/tmp/site timeout 120 python3 tools/chung_ooi.py --quick --device cuda:0 --out /tmp/co > $OUT/chung_ooi.log 2>&1
log "chung_ooi rc=$? $(date -u +%T): $(tail -1 $OUT/chung_ooi.log)"
cp /tmp/co/chung_ooi.md $OUT/
PYTHONPATH=/tmp/site_new:/tmp/site timeout 150 python3 -m pytest -q -p no:cacheprovider tests -k "cuda" > $OUT/pytest_cuda.log 2>&1
log "pytest cuda rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_cuda.log)"
log "done $(date -u +%T)"
