# The GPU call this session could not make (the machine was taken back). From the repository root, after the two-call Warp install of `bash ../shared/tools/warp-for-device.sh` and a wheel in .devwheel/: a device call carrying [".devwarp2", ".devwheel"] with command `bash docs/measurements/2026-12-17-h100-reorder/next_gpu_call.sh`.
set -u
source .devwarp2/install.sh
python3 -m pip install -q --no-deps --no-index --target /tmp/site --upgrade .devwheel/*.whl
export PYTHONPATH=/tmp/site
ln -sfn ../kernels warpdem/kernels
date -u | tee $OUT/run.log
timeout 90 python3 -m pytest -q -p no:cacheprovider tests/test_reorder.py -k cuda > $OUT/pytest_reorder_cuda.log 2>&1; echo "pytest reorder rc=$?" | tee -a $OUT/run.log; tail -2 $OUT/pytest_reorder_cuda.log | tee -a $OUT/run.log
scal() { name=$1; shift; timeout ${T:-200} python3 tools/scaling.py scenes/rotating_drum.toml --set drum.radius=0.1 --set simulation.device='"cuda:0"' --tile 0.0508 "$@" --out /tmp/r/$name > $OUT/$name.log 2>&1; echo "$name rc=$? $(date -u +%T)" | tee -a $OUT/run.log; grep "particles:" $OUT/$name.log | tee -a $OUT/run.log; cp /tmp/r/$name/scaling.json $OUT/$name.json; }
M="--warmup 200 --steps 500 --set drum.length=5.08"
T=100 scal ordered_1M_b $M --vary simulation.sort_interval=1000,0,1000,0
T=100 scal ordered_1M_curves $M --set simulation.sort_interval=1000 --vary 'simulation.sort_curve="morton","rows","morton","rows"'
T=100 scal scrambled_1M_curves $M --scramble --set simulation.sort_interval=1000 --vary 'simulation.sort_curve="morton","rows","morton","rows"'
timeout 200 python3 -m pytest -q -p no:cacheprovider tests -k cuda > $OUT/pytest_cuda.log 2>&1; echo "pytest cuda rc=$?" | tee -a $OUT/run.log; tail -5 $OUT/pytest_cuda.log | tee -a $OUT/run.log
