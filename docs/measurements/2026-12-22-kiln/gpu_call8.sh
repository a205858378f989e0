# Issue 21, eighth GPU call (after call 1 of the Warp install; carries [".devwarp2", ".devwheel", ".devextra"]):
# the 11,000-grain kiln of call 7 (medium_kiln_overrides.txt) with 25 s sampled at steady state, the RTD
# from the grains fed in its first 20 %: Little's law with a longer horizon than call 7's 10 s.
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
export PYTHONPATH=/tmp/site
overrides=$(cat docs/measurements/2026-12-22-kiln/medium_kiln_overrides.txt)
cd /tmp/g
eval timeout ${POINT_T:-400} python3 tools/kiln_study.py --point rpm=40,inclination=5,mass_rate=0.15 --duration 25 \
  --entered 0.2 --device cuda $overrides --out /tmp/study > $OUT/study.log 2>&1
echo "rc=$? $(date -u +%T)" | tee $OUT/run.log
cp /tmp/study/kiln_study.md /tmp/study/kiln_study.json /tmp/study/profiles.png /tmp/study/holdup.png $OUT/ 2>/dev/null
cp /tmp/study/point-1/rtd.json $OUT/ 2>/dev/null
