# Issue 23, 2026-12-25: the second cut direction on a machine with many cores, and on its GPU.
# Calls A and B as in ../2026-12-24-scale-out/gpu_call.sh (Warp, then the mpi4py and MPICH
# wheels); this call C: carry [".devwarp2", ".devwheel/new", ".devextra"] (the wheel and
# gate.tar of this commit: `pip wheel -q --no-deps --no-build-isolation -w .devwheel/new .`,
# `tar -cf .devextra/gate.tar --exclude=__pycache__ tools scenes tests`). PART=check: the 2 x 2
# boxes of tests/mpi_distributed_check.py --grid on 4 ranks, on the CPU (4 real cores) and on the
# GPU (4 ranks sharing it); PART=cores: tools/ranks_cores.py on the CPU cores (the same carry,
# or none on the same warm machine).
set -u
[ -d .devwarp2 ] && { source .devwarp2/install.sh || exit 3; }
if [ -d .devwheel/new ]; then
  python3 -m pip install -q --no-deps --no-index --target /tmp/site_new --upgrade .devwheel/new/*.whl || exit 4
  rm -rf /tmp/g && mkdir -p /tmp/g && tar -xf .devextra/gate.tar -C /tmp/g
fi
export PYTHONPATH=/tmp/site_new:/tmp/site_mpi:/tmp/site PYTHONUNBUFFERED=1
export MPIEXEC=/tmp/site_mpi/bin/mpiexec
lib=$(ls -d /tmp/mpich/mpich-*.data/data/lib)
export MPI4PY_MPIABI=mpich MPI4PY_LIBMPI=$lib/libmpi.so.12 LD_LIBRARY_PATH=$lib:$lib/mpich:${LD_LIBRARY_PATH:-}
chmod +x /tmp/site_mpi/bin/* 2>/dev/null
cd /tmp/g
log() { echo "$*" | tee -a $OUT/run.log; }
log "$(date -u) issue 23 device call, part ${PART:-check}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a $OUT/run.log
log "cpus: $(nproc); $(lscpu | grep -E 'Model name|Thread|Core' | tr -s ' ' | tr '\n' ';')"
if [ "${PART:-check}" = check ]; then
  for device in cpu cuda:0; do
    mkdir -p $OUT/grid_$device
    PYTHONPATH=/tmp/g/tests:$PYTHONPATH timeout 250 $MPIEXEC -n 4 python3 tests/mpi_distributed_check.py $OUT/grid_$device $device --grid > $OUT/grid_$device.log 2>&1
    log "grid check on $device rc=$? $(date -u +%T)"; cat $OUT/grid_$device/distributed.txt | tee -a $OUT/run.log
  done
else
  timeout ${CORES_LIMIT:-540} python3 tools/ranks_cores.py --grains 160000 --bed-x 16 --ranks 2 4 8 --steps 200 --rounds 3 --out $OUT/cores > $OUT/cores.log 2>&1
  log "cores rc=$? $(date -u +%T)"; grep round $OUT/cores.log | tee -a $OUT/run.log
fi
log "done $(date -u +%T)"
