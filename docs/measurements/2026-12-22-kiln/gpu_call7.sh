# Issue 21, seventh GPU call (after call 1 of the Warp install; carries [".devwarp2", ".devwheel", ".devextra"]):
# a kiln larger than the CPU's (R = 0.08 m, L = 0.3 m, 4 mm grains, ~10,800 grains at the start:
# medium_kiln_overrides.txt) at steady state, without and with a 3 cm dam, against Saeman's and
# Sullivan's models and Little's law (tools/kiln_study.py), one point per process.
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
export PYTHONPATH=/tmp/site
overrides=$(cat docs/measurements/2026-12-22-kiln/medium_kiln_overrides.txt)
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 21 GPU call 7"
k=0
for point in "rpm=40,inclination=5,mass_rate=0.15" "rpm=40,inclination=5,mass_rate=0.15,dam_height=0.03"; do
  k=$((k + 1))
  eval timeout ${POINT_T:-270} python3 tools/kiln_study.py --point $point --duration ${DURATION:-10} --entered 0.3 \
    --device cuda $overrides --out /tmp/study_$k > $OUT/study_$k.log 2>&1
  log "point $k ($point) rc=$? $(date -u +%T): $(grep hold-up $OUT/study_$k.log | tail -1)"
  mkdir -p $OUT/study_$k && cp /tmp/study_$k/kiln_study.* /tmp/study_$k/*.png $OUT/study_$k/ 2>/dev/null
  cp /tmp/study_$k/point-1/mass.csv /tmp/study_$k/point-1/rtd.json /tmp/study_$k/point-1/summary.json $OUT/study_$k/ 2>/dev/null
done
log "done $(date -u +%T)"
