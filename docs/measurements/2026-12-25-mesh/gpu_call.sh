# Issue 24, 2026-12-25: mesh walls on the GPU. Call A: carry [".devwarp1"], command
# `mkdir -p /tmp/devwarp && cp .devwarp1/* /tmp/devwarp/`; call B (this script): carry
# [".devwarp2", ".devwheel/new"] (the warpdem wheel of this commit and trimesh's:
# `pip wheel -q --no-deps --no-build-isolation -w .devwheel/new .`,
# `pip download -q --no-deps trimesh -d .devwheel/new`). Runs, in one call:
#   1. mesh against plane on CUDA (a grain's impact on a floor of 200 triangles; the two must agree);
#   2. tools/mesh_drum_study.py: the STL drum against the analytic cylinder, 3 seeds each, six
#      processes sharing the GPU;
#   3. tools/mesh_cost.py at ~1M grains with a lifter mesh of ~1e5 triangles (with / without).
#   4. (PART=near) 3 again, with the contact kernel over the list of grains near a mesh (01542a8),
#      then tools/mesh_cost.py --compare wall: the same drum without lifters, its wall a turning
#      tube of 628 facets x 80 rings (100,480 triangles) against the analytic cylinder.
#   5. (PART=probe) mesh_kernel_probe.py: the contact kernel of 3 launched alone in thread layouts
#      (near list sorted / shuffled, one thread per near grain, blocks of 64/128, launch sizes) and
#      BVH builds, the triangles per grain's query box, and (NCU=1) one launch under ncu (Nsight
#      Compute) where the machine lets it read the counters.
# PART=study runs 1 and 2; PART=cost runs 3; PART=near 4; PART=probe 5 (no carry needed on the same
# warm machine).
set -u
[ -d .devwarp2 ] && { source .devwarp2/install.sh || exit 3; }
[ -d .devwheel/new ] && { python3 -m pip install -q --no-deps --no-index --target /tmp/site_new --upgrade \
  .devwheel/new/*.whl || exit 4; }
export PYTHONPATH=/tmp/site_new:/tmp/site PYTHONUNBUFFERED=1
# (the tools put their folder's parent on sys.path: run them from a copy without warpdem/, so that
# the installed wheel, whose warpdem.kernels is mapped, is the one imported)
rm -rf /tmp/g && mkdir -p /tmp/g && cp -r tools scenes docs /tmp/g/ && cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 24 device call, part ${PART:-study}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
if [ "${PART:-study}" = study ]; then
python3 docs/measurements/2026-12-25-mesh/mesh_vs_plane.py > $OUT/mesh_vs_plane.txt 2>&1
log "mesh vs plane rc=$? $(date -u +%T)"; tail -4 $OUT/mesh_vs_plane.txt | tee -a $OUT/run.log
timeout ${STUDY_LIMIT:-420} python3 tools/mesh_drum_study.py --device cuda:0 --processes 6 --out /tmp/mesh_drum \
  > $OUT/mesh_drum.log 2>&1
log "mesh drum rc=$? $(date -u +%T)"; cat /tmp/mesh_drum/mesh_drum.md | tee -a $OUT/run.log
mkdir -p $OUT/mesh_drum && cp /tmp/mesh_drum/mesh_drum.json /tmp/mesh_drum/mesh_drum.png $OUT/mesh_drum/ 2>/dev/null
elif [ "${PART}" = near ]; then
DRUM="--set drum.radius=0.2 --set drum.length=2.2"
timeout ${LIFTERS_LIMIT:-270} python3 tools/mesh_cost.py --device cuda:0 --segments 1042 $DRUM --set drum.lifters.count=12 \
  --set drum.lifters.height=0.03 --set drum.lifters.thickness=0.006 --settle ${SETTLE:-20000} --warm 4000 --steps 2000 \
  --rounds ${ROUNDS:-3} --out $OUT/cost_lifters > $OUT/cost_lifters.log 2>&1
log "lifters rc=$? $(date -u +%T)"; tail -5 $OUT/cost_lifters.log | tee -a $OUT/run.log
[ "${WALL:-1}" = 1 ] && timeout ${WALL_LIMIT:-270} python3 tools/mesh_cost.py --device cuda:0 --compare wall --facets 628 --segments 80 $DRUM \
  --settle 20000 --warm 4000 --steps 2000 --rounds 3 --out $OUT/cost_wall > $OUT/cost_wall.log 2>&1
log "wall rc=$? $(date -u +%T)"; tail -5 $OUT/cost_wall.log | tee -a $OUT/run.log
elif [ "${PART}" = probe ]; then
log "kernel $(uname -r); ncu: $(command -v ncu)"
PROBE=docs/measurements/2026-12-25-mesh/mesh_kernel_probe.py
if [ "${NCU:-0}" = 1 ]; then
timeout 330 ncu --clock-control none --profile-from-start off -k regex:mesh_wall_contact_forces --launch-count 1 \
  --section LaunchStats --section Occupancy --section SpeedOfLight --section WarpStateStats \
  --section SchedulerStats --section MemoryWorkloadAnalysis --section SourceCounters -o $OUT/mesh_contact \
  python3 $PROBE $OUT/probe --profile > $OUT/probe.log 2>&1
log "probe under ncu rc=$? $(date -u +%T)"; tail -3 $OUT/probe.log | tee -a $OUT/run.log
fi
[ -f $OUT/probe/probe.json ] || { timeout ${PROBE_LIMIT:-200} python3 $PROBE $OUT/probe >> $OUT/probe.log 2>&1;
  log "probe alone rc=$? $(date -u +%T)"; cat $OUT/probe/probe.json | tee -a $OUT/run.log; }
[ -f $OUT/mesh_contact.ncu-rep ] && ncu --import $OUT/mesh_contact.ncu-rep --page details > $OUT/ncu_details.txt 2>&1
[ -f $OUT/ncu_details.txt ] && grep -E "Registers|Occupancy|Duration|Stall|Warp Cycles|Block Limit|Shared Memory|L1/TEX Hit|L2 Hit|Issued" $OUT/ncu_details.txt | head -40 | tee -a $OUT/run.log
else
timeout ${COST_LIMIT:-500} python3 tools/mesh_cost.py --device cuda:0 --segments 1042 --set drum.radius=0.2 \
  --set drum.length=2.2 --set drum.lifters.count=12 --set drum.lifters.height=0.03 \
  --set drum.lifters.thickness=0.006 --settle ${SETTLE:-20000} --warm 4000 --steps 2000 --rounds ${ROUNDS:-3} --out $OUT/cost \
  > $OUT/cost.log 2>&1
log "mesh cost rc=$? $(date -u +%T)"; tail -5 $OUT/cost.log | tee -a $OUT/run.log
fi
log "done $(date -u +%T)"
