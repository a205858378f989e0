# Issue 22, 2026-12-24: the GPU call that fitted the 480 s left (a trimmed gpu_call2.sh): the linear
# reference drum at 1,000,100 grains with the code before the issue (old) and with EPSD (new: the
# wheel of 91ef69e, before JKR), then the Hertz drum with model A rolling, new code.
set -u
source .devwarp2/install.sh || exit 3
for v in new old; do python3 -m pip install -q --no-deps --no-index --target /tmp/site_$v --upgrade .devwheel/$v/*.whl; done
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g && cd /tmp/g
drum="--set drum.radius=0.1 --set simulation.device=\"cuda:0\" --tile 0.0508 --warmup 200 --steps 500 --set drum.length=5.08"
for v in new old; do
  PYTHONPATH=/tmp/site_$v:/tmp/site timeout 140 python3 tools/scaling.py scenes/rotating_drum.toml $drum --vary simulation.sort_interval=1000 --out /tmp/lin_$v > $OUT/lin_$v.log 2>&1
  echo "linear $v rc=$? $(date -u +%T)" >> $OUT/run.log; cp /tmp/lin_$v/scaling.json $OUT/lin_$v.json 2>/dev/null
done
PYTHONPATH=/tmp/site_new:/tmp/site timeout 120 python3 tools/scaling.py scenes/hertz_drum.toml $drum --set materials.glass.youngs_modulus=6.3e7 --set materials.steel.youngs_modulus=2e8 --vary simulation.sort_interval=1000 --out /tmp/hz > $OUT/hertz.log 2>&1
echo "hertz rc=$? $(date -u +%T)" >> $OUT/run.log; cp /tmp/hz/scaling.json $OUT/hertz.json 2>/dev/null
nvidia-smi --query-gpu=name,driver_version --format=csv >> $OUT/run.log
