# Issue 21, session of 2026-12-24, GPU call 3 (on the warm machine of call 2: Warp and warpdem in /tmp/site):
# Little's law on the 11,000-grain kiln of 2026-12-22 (medium_kiln_overrides.txt): 40 s sampled at steady state,
# the RTD of the grains fed in its first 5 s followed for 35 s more (seven mean residence times), those still
# inside counted (warpdem.analysis.kiln.cohort_residence), and where the slow grains are.
set -u
export PYTHONPATH=/tmp/site
overrides=$(cat docs/measurements/2026-12-22-kiln/medium_kiln_overrides.txt)
cd /tmp/g
eval timeout ${POINT_T:-560} python3 tools/kiln_study.py --point rpm=40,inclination=5,mass_rate=0.15 --duration 40 \
  --entered 0.125 --device cuda $overrides --out /tmp/study > $OUT/study.log 2>&1
echo "rc=$? $(date -u +%T)" | tee $OUT/run.log
cp /tmp/study/kiln_study.md /tmp/study/kiln_study.json /tmp/study/profiles.png /tmp/study/holdup.png $OUT/ 2>/dev/null
(cd /tmp/study/point-1 && tar -cJf $OUT/point-1.tar.xz $(ls | grep -v -e '\.usd' -e checkpoint) 2>/dev/null)
