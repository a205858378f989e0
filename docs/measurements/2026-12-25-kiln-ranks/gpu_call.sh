# Issue 23, 2026-12-25: the kiln over 2 MPI ranks sharing one GPU, against one process.
# Calls A and B as in ../2026-12-24-scale-out/gpu_call.sh (Warp, then the mpi4py and MPICH
# wheels); this call C: carry [".devwarp2", ".devwheel/new", ".devextra"] (the wheel and
# gate.tar of this commit: `pip wheel -q --no-deps --no-build-isolation -w .devwheel/new .`,
# `tar -cf .devextra/gate.tar --exclude=__pycache__ tools scenes tests`).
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
log "$(date -u) issue 23 GPU call (kiln on ranks)"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
# the kiln of tests/test_ranks_run.py (0.2 s, 86 flows passes), then 2 s of the scene's kiln
short="--set inflows.0.start=0.0 --set stages.0.duration=0.08 --set stages.1.min_duration=0.08 --set stages.1.window=0.08 --set stages.1.tolerance=1.0 --set stages.2.duration=0.04 --set simulation.output_interval=0.01 --device cuda:0 --quiet --set simulation.usd=false"
longer="--set stages.1.min_duration=1.0 --set stages.1.window=1.0 --set stages.1.tolerance=1.0 --set stages.2.duration=1.0 --device cuda:0 --quiet --set simulation.usd=false"
for label in short longer; do
  opts=${!label}
  timeout 200 python3 -m warpdem run scenes/rotary_kiln.toml --out /tmp/one_$label $opts > $OUT/one_$label.log 2>&1
  log "$label one process rc=$? $(date -u +%T)"
  timeout 250 python3 -m warpdem run scenes/rotary_kiln.toml --ranks 2 --out /tmp/two_$label $opts > $OUT/two_$label.log 2>&1
  log "$label 2 ranks rc=$? $(date -u +%T)"
  for run in one two; do
    mkdir -p $OUT/${run}_$label && cp /tmp/${run}_$label/{mass.csv,rtd.json,summary.json,energy.csv} $OUT/${run}_$label/ 2>/dev/null
  done
  python3 tools/ranks_statistics.py /tmp/one_$label /tmp/two_$label --out $OUT/stat_$label 2>&1 | tail -2 | tee -a $OUT/run.log
done
log "done $(date -u +%T)"
