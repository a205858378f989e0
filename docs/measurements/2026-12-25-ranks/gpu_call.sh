# Issue 23, 2026-12-25: `warpdem run --ranks 2` on one GPU, the drum benchmark on two ranks sharing it.
# Calls A and B as in ../2026-12-24-scale-out/gpu_call.sh (Warp, then the mpi4py and MPICH wheels);
# call C (this script): carry [".devwarp2", ".devwheel/new", ".devextra"] (the wheel and gate.tar of this commit).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site_new --upgrade .devwheel/new/*.whl || exit 4
export PYTHONPATH=/tmp/site_new:/tmp/site_mpi:/tmp/site PYTHONUNBUFFERED=1
export MPIEXEC=/tmp/site_mpi/bin/mpiexec
lib=$(ls -d /tmp/mpich/mpich-*.data/data/lib)
export MPI4PY_MPIABI=mpich MPI4PY_LIBMPI=$lib/libmpi.so.12 LD_LIBRARY_PATH=$lib:$lib/mpich:${LD_LIBRARY_PATH:-}
chmod +x /tmp/site_mpi/bin/* 2>/dev/null
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g && cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 23 GPU call (ranks CLI)"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
mkdir -p $OUT/check
PYTHONPATH=/tmp/g/tests:$PYTHONPATH timeout 240 $MPIEXEC -n 2 python3 tests/mpi_distributed_check.py $OUT/check cuda:0 > $OUT/check.log 2>&1
log "check rc=$? $(date -u +%T)"; cat $OUT/check/distributed.txt | tee -a $OUT/run.log
short="--set stages.1.revolutions=0.1 --device cuda:0 --quiet"
timeout 150 python3 -m warpdem run scenes/rotating_drum.toml --ranks 2 --out /tmp/cli2 $short > $OUT/cli2.log 2>&1
log "cli 2 ranks rc=$? $(date -u +%T)"
timeout 150 python3 -m warpdem run scenes/rotating_drum.toml --out /tmp/cli1 $short --set simulation.usd=false > $OUT/cli1.log 2>&1
log "cli 1 process rc=$? $(date -u +%T)"
python3 - <<'PY' 2>&1 | tee -a $OUT/run.log
import csv, glob, json, os
import numpy as np
out = os.environ["OUT"]
parts = [np.load(f) for f in sorted(glob.glob("/tmp/cli2/state/rank-*.npz"))]
ids = np.concatenate([p["id"] for p in parts]); pos = np.concatenate([p["position"] for p in parts])[np.argsort(ids)]
one = np.load("/tmp/cli1/state.npz")
rows1 = {r["step"]: float(r["kinetic_total"]) for r in csv.DictReader(open("/tmp/cli1/energy.csv"))}
rows2 = {r["step"]: float(r["kinetic_total"]) for r in csv.DictReader(open("/tmp/cli2/energy.csv"))}
last = max(rows2, key=int)
report = dict(grains=len(ids), ids_once=bool(np.array_equal(np.sort(ids), np.arange(len(one["id"])))),
              largest_position_difference_m=float(np.abs(pos - one["position"]).max()),
              kinetic_end=[rows1.get(last), rows2[last]], summary=json.load(open("/tmp/cli2/summary.json")))
json.dump(report, open(out + "/cli_compare.json", "w"), indent=1)
print({k: v for k, v in report.items() if k != "summary"})
PY
for n in 161280; do
  timeout 330 python3 tools/ranks_benchmark.py --scene drum --device cuda:0 --grains $n --settle 7000 --steps 500 --rounds 2 --out /tmp/bench_$n > $OUT/bench_$n.log 2>&1
  log "drum bench $n rc=$? $(date -u +%T)"; cp /tmp/bench_$n/ranks_benchmark.json $OUT/bench_$n.json 2>/dev/null
  grep -E "round|speedup|bitwise|largest|ceiling|exchange_ms" $OUT/bench_$n.log | tee -a $OUT/run.log
done
log "done $(date -u +%T)"
