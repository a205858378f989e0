# Issue 23, 2026-12-24: run right after gpu_call.sh on the same warm machine (it reuses /tmp/site*,
# /tmp/mpich and /tmp/g). (1) the 1-rank code against itself on the 160k bed: the GPU's own
# run-to-run spread; (2) where the 2-rank step's time goes when both ranks share the GPU.
export PYTHONPATH=/tmp/site_new:/tmp/site_mpi:/tmp/site:/tmp/g/tools PYTHONUNBUFFERED=1
lib=$(ls -d /tmp/mpich/mpich-*.data/data/lib)
export MPI4PY_MPIABI=mpich MPI4PY_LIBMPI=$lib/libmpi.so.12 LD_LIBRARY_PATH=$lib:$lib/mpich
cd /tmp/g
for k in 1 2; do
  timeout 100 python3 tools/ranks_benchmark.py --code "1 rank" --device cuda:0 --grains 160000 --steps 300 --warmup 20 \
    --positions /tmp/rep_$k.npy | tail -1
done
python3 -c "
import numpy as np; a = np.load('/tmp/rep_1.npy'); b = np.load('/tmp/rep_2.npy')
print('1 rank against itself: largest difference', np.abs(a - b).max(), 'bitwise', np.array_equal(a, b))"
cat > /tmp/prof.py <<'PY'
import sys, time
import warp as wp; wp.config.quiet = True
from mpi4py import MPI
import ranks_benchmark as rb
from warpdem.engine.distributed import DistributedSimulation
comm = MPI.COMM_WORLD
n = int(sys.argv[1])
run = DistributedSimulation(rb.bed(n), comm, dt=rb.DT, neighbor_skin=rb.SKIN, device="cuda:0")
spent = {}
def wrap(obj, name, key):
    orig = getattr(obj, name)
    def timed(*a, **k):
        t = time.perf_counter(); r = orig(*a, **k); spent[key] = spent.get(key, 0.0) + time.perf_counter() - t; return r
    setattr(obj, name, timed)
wrap(run, "_swap", "exchange (sync, copies, MPI)")
wrap(run, "_agreed_motion", "check every 10 steps")
run.step(20); wp.synchronize(); spent.clear(); comm.Barrier()
t = time.perf_counter(); run.step(300); wp.synchronize(); total = time.perf_counter() - t
print(n, "rank", comm.rank, "ms/step %.3f" % (1e3*total/300), {k: round(1e3*v/300, 3) for k, v in spent.items()},
      "ghosts", len(run.global_rows) - len(run.owned_rows), flush=True)
PY
for n in 160000 1000000; do timeout 120 /tmp/site_mpi/bin/mpiexec -n 2 python3 /tmp/prof.py $n; done
# Printed on one H100 (2026-12-24 22:53-22:54 UTC):
# {"code": "1 rank", "grains": 160000, "ms_per_step": 0.16917, ...} and 0.16906
# 1 rank against itself: largest difference 2.18e-06 bitwise False
# 160000 rank 0 ms/step 0.891 {'exchange (sync, copies, MPI)': 0.747, 'check every 10 steps': 0.066} ghosts 500
# 1000000 rank 0 ms/step 1.301 {'exchange (sync, copies, MPI)': 1.139, 'check every 10 steps': 0.087} ghosts 500
