# Issue 18's GPU measurements, in device calls after the two-call Warp install of
# `bash ../shared/tools/warp-for-device.sh` (call 1 copies .devwarp1). Carry [".devwarp2", ".devwheel",
# ".oldcode"] (.devwheel: `pip wheel --no-deps .` of this checkout; .oldcode: warpdem/, kernels/,
# tools/ and scenes/ of 9cd5b2c, the code before the issue). Command:
#   PART=a bash docs/measurements/2026-12-18-h100-float64/gpu_call.sh   (CUDA tests; the drum over contact laws)
#   PART=b bash ...                                                    (Warp's example; 1M and 20M before/after)
#   PART=c bash ...                                                    (2e8 grains: the memory aim)
#   PART=x bash ...   (one call: CUDA tests, then 1M and 20M before/after while time is left)
#   PART=d bash ...   (the LAMMPS-style drum's e x k_t corners, gear5 against verlet)
# A scaling point that would start after DEADLINE seconds is skipped (logged), so files come back.
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
export PYTHONPATH=/tmp/site
ln -sfn ../kernels warpdem/kernels   # tools put their tree on sys.path; its warpdem/ has no kernels
ln -sfn ../kernels .oldcode/warpdem/kernels
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) part ${PART:-a} code ${REV:-?}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
scal() { tree=$1; name=$2; shift 2; if [ $SECONDS -gt ${DEADLINE:-480} ]; then log "$name skipped: past ${DEADLINE:-480} s"; return; fi
  (cd $tree && timeout ${T:-150} python3 tools/scaling.py scenes/rotating_drum.toml --set drum.radius=0.1 --set simulation.device='"cuda:0"' --tile 0.0508 "$@" --out /tmp/r/$name > $OUT/$name.log 2>&1)
  log "$name rc=$? $(date -u +%T)"; grep "particles:" $OUT/$name.log | tee -a $OUT/run.log; cp /tmp/r/$name/scaling.json $OUT/$name.json 2>/dev/null; }
NEW=$PWD; OLD=$PWD/.oldcode
case "${PART:-a}" in
a)
  timeout 240 python3 -m pytest -q -p no:cacheprovider tests -k cuda -rA > $OUT/pytest_cuda.log 2>&1 &
  for k in 0 1 2; do  # three processes share the GPU: a 4,275-grain step leaves it mostly idle
    timeout ${T:-530} python3 tools/drum_contact_study.py --cases reduced --seeds 3,4 --device cuda:0 \
      --spin-up 0.2 --window 0.2 --shard $k/3 --out $OUT/drum > $OUT/drum_$k.log 2>&1 &
  done
  wait
  log "pytest -k cuda: $(tail -1 $OUT/pytest_cuda.log)"; cat $OUT/drum_*.log | grep -v Warp | tee -a $OUT/run.log
  python3 tools/drum_contact_study.py --report --out $OUT/drum > $OUT/drum_report.log 2>&1; log "report rc=$?" ;;
b)
  timeout 90 python3 tools/peers/compare_warp_example.py --device cuda:0 > $OUT/warp_example.log 2>&1
  log "warp example rc=$? $(date -u +%T)"; tail -4 $OUT/warp_example.log | tee -a $OUT/run.log
  for i in 1 2; do
    scal $NEW new_1M_$i --set drum.length=5.08 --warmup 200 --steps 500
    scal $OLD old_1M_$i --set drum.length=5.08 --warmup 200 --steps 500
  done
  scal $NEW new_20M --set drum.length=101.6 --warmup 50 --steps 200
  scal $OLD old_20M --set drum.length=101.6 --warmup 50 --steps 200 ;;
x)
  timeout 150 python3 -m pytest -q -p no:cacheprovider tests -k cuda -rA > $OUT/pytest_cuda.log 2>&1
  log "pytest -k cuda rc=$? $(date -u +%T): $(tail -1 $OUT/pytest_cuda.log)"
  DEADLINE=${DEADLINE:-330}
  scal $NEW new_1M --set drum.length=5.08 --warmup 200 --steps 500
  scal $OLD old_1M --set drum.length=5.08 --warmup 200 --steps 500
  scal $NEW new_20M --set drum.length=101.6 --warmup 50 --steps 200
  scal $OLD old_20M --set drum.length=101.6 --warmup 50 --steps 200 ;;
d)
  for k in 0 1 2; do  # three processes share the GPU: a 4,275-grain step leaves it mostly idle
    timeout ${T:-530} python3 tools/drum_contact_study.py --cases corners --no-spread --seeds 3 --device cuda:0 \
      --spin-up 0.2 --window 0.2 --out $OUT/drum > $OUT/drum_$k.log 2>&1 &
  done
  wait
  cat $OUT/drum_*.log | grep -v Warp | tee -a $OUT/run.log ;;
c)
  (while true; do echo "$(date -u +%T) $(nvidia-smi --query-gpu=memory.used --format=csv,noheader)" >> $OUT/mem.log; sleep 10; done) &
  T=560 scal $NEW new_2e8 --set drum.length=1016 --warmup 20 --steps 50
  kill %1 ;;
esac
log "done $(date -u +%T)"
