# Issue 23, 2026-12-24: two MPI ranks sharing one GPU (correctness, the exchange's cost).
# Call A: carry [".devwarp1"]: mkdir -p /tmp/devwarp && cp .devwarp1/* /tmp/devwarp/
# Call B: carry [".whl"] (mpi4py 4.1.2 cp312 and mpich 5.0.2 wheels); pip --target leaves out the
# MPICH wheel's lib/ (its data files), which mpi4py must load instead of the image's own Open MPI:
#   python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site_mpi .whl/*.whl &&
#   python3 -c "import zipfile, glob; z = zipfile.ZipFile(glob.glob('.whl/mpich-*.whl')[0]); [z.extract(n, '/tmp/mpich') for n in z.namelist() if '/data/lib/' in n]"
# Call C (this script): carry [".devwarp2", ".devwheel/new", ".devextra"] (the wheel and gate.tar of this commit).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site_new --upgrade .devwheel/new/*.whl || exit 4
export PYTHONPATH=/tmp/site_new:/tmp/site_mpi:/tmp/site PYTHONUNBUFFERED=1
export MPIEXEC=/tmp/site_mpi/bin/mpiexec
# The first call found the image's Open MPI under mpi4py (each rank alone, "rank 0 of 1"): MPICH's own.
lib=$(ls -d /tmp/mpich/mpich-*.data/data/lib)
export MPI4PY_MPIABI=mpich MPI4PY_LIBMPI=$lib/libmpi.so.12 LD_LIBRARY_PATH=$lib:$lib/mpich:${LD_LIBRARY_PATH:-}
chmod +x /tmp/site_mpi/bin/* 2>/dev/null
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g && cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 23 GPU call"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
timeout 60 $MPIEXEC -n 2 python3 -c "from mpi4py import MPI; c = MPI.COMM_WORLD; print('rank', c.rank, 'of', c.size, MPI.Get_library_version().splitlines()[0])" 2>&1 | tee -a $OUT/run.log
mkdir -p $OUT/check
PYTHONPATH=/tmp/g/tests:$PYTHONPATH timeout 240 $MPIEXEC -n 2 python3 tests/mpi_distributed_check.py $OUT/check cuda:0 > $OUT/check.log 2>&1
log "check rc=$? $(date -u +%T)"; cat $OUT/check/distributed.txt | tee -a $OUT/run.log
for n in 160000 1000000; do
  timeout 200 python3 tools/ranks_benchmark.py --device cuda:0 --grains $n --steps 300 --rounds 2 --out /tmp/bench_$n > $OUT/bench_$n.log 2>&1
  log "bench $n rc=$? $(date -u +%T)"; cp /tmp/bench_$n/ranks_benchmark.json $OUT/bench_$n.json 2>/dev/null
  grep -E "round|speedup|bitwise|largest" $OUT/bench_$n.log | tee -a $OUT/run.log
done
log "done $(date -u +%T)"
