# Issue 23, 2026-12-25: the drum's statistics over its whole run (settle, 2 revolutions) on one
# GPU: two one-process runs and two 2-rank runs (the ranks sharing the card), compared by
# tools/ranks_statistics.py (kinetic energy, contacts per grain, dynamic angle of repose).
# Calls A and B as in ../2026-12-24-scale-out/gpu_call.sh; then the vtk wheel (140 MB, split in
# three: `split -b 47M -d -a 1 vtk-9.7.2-cp312-*.whl part` into .vtkp1/.vtkp2/.vtkp3), one call a
# part (carry [".vtkpK"]: cp .vtkpK/* /tmp/vtkparts/), the last joining and installing them:
#   cat /tmp/vtkparts/vtkpart[012] > /tmp/vtk-9.7.2-cp312-cp312-manylinux2014_x86_64.manylinux_2_17_x86_64.whl &&
#   python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site_vtk /tmp/vtk-*.whl
# This call: carry [".devwarp2", ".devwheel/new", ".devextra"] (the wheel and gate.tar of this commit).
set -u
source .devwarp2/install.sh || exit 3
python3 -m pip install -q --no-deps --no-index --target /tmp/site_new --upgrade .devwheel/new/*.whl || exit 4
export PYTHONPATH=/tmp/site_new:/tmp/site_mpi:/tmp/site:/tmp/site_vtk PYTHONUNBUFFERED=1
export MPIEXEC=/tmp/site_mpi/bin/mpiexec
lib=$(ls -d /tmp/mpich/mpich-*.data/data/lib)
export MPI4PY_MPIABI=mpich MPI4PY_LIBMPI=$lib/libmpi.so.12 LD_LIBRARY_PATH=$lib:$lib/mpich:${LD_LIBRARY_PATH:-}
chmod +x /tmp/site_mpi/bin/* 2>/dev/null
mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g && cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 23 GPU call 2 (statistics)"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
common="--device cuda:0 --vtk --quiet --set simulation.usd=false"
for k in a b; do
  timeout 120 python3 -m warpdem run scenes/rotating_drum.toml --out /tmp/one_$k $common > $OUT/one_$k.log 2>&1
  log "one process $k rc=$? $(date -u +%T)"
  timeout 200 python3 -m warpdem run scenes/rotating_drum.toml --ranks 2 --out /tmp/two_$k $common > $OUT/two_$k.log 2>&1
  log "2 ranks $k rc=$? $(date -u +%T)"
done
python3 tools/ranks_statistics.py /tmp/one_a /tmp/one_b /tmp/two_a /tmp/two_b --out $OUT 2>&1 | tee -a $OUT/run.log
log "done $(date -u +%T)"
