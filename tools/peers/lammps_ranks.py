"""warpdem and LAMMPS on the same drum, each on one process and on N MPI ranks.

    python tools/peers/lammps_ranks.py [--length 0.32] [--ranks 2] [--warmup 200] [--steps 1000]
                                        [--rounds 3] [--codes lammps,warpdem] [--out DIR]

The drum of ``tools/peers/compare_lammps.py`` (scenes/rotating_drum.toml with a smooth cylinder,
LAMMPS ``gran/hooke/history`` on the same grains, time step, stiffnesses and damping, turning
from the start), timed over its last ``--steps`` steps in four runs a round, alternating:
LAMMPS serial and on ``--ranks`` processes (Debian's Open MPI ``mpirun``, LAMMPS's own spatial
decomposition), warpdem's plain Simulation (gear5) and ``DistributedSimulation`` on ``--ranks``
MPI ranks (the MPICH wheel's ``mpiexec``, slabs along the drum's axis). Reports each run's
particle-steps per second, each code's speed-up from its ranks, and warpdem's ratios to LAMMPS;
writes lammps_ranks.json into --out. ``--codes warpdem`` leaves LAMMPS out (warpdem's speed-up
from its ranks alone, e.g. at 40k and 160k grains where LAMMPS' runs would double the time). A speed measurement on a physical run (the drum turns;
every warpdem rank rebuilds its halos as grains move, which the JSON counts).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))


def worker(args) -> int:
    """One warpdem run under mpiexec (``--worker``): every rank prints nothing but rank 0."""
    import warp as wp

    wp.config.quiet = True
    from mpi4py import MPI

    import compare_lammps
    from warpdem.engine.distributed import DistributedSimulation

    comm = MPI.COMM_WORLD
    scene = compare_lammps.scene(args.length)
    dt = compare_lammps.reference_dt(args.length)
    run = DistributedSimulation(scene.builder, comm, axis=scene.drum.spec.axis, dt=dt)
    for wall in scene.drum.rotating_walls:
        run.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
    run.step(args.warmup)
    comm.Barrier()
    start = time.perf_counter()
    run.step(args.steps)
    comm.Barrier()
    seconds = time.perf_counter() - start
    rebuilds = comm.gather(run.refreshes, root=0)
    if comm.Get_rank() == 0:
        n = run.global_count
        print(json.dumps(dict(code=f"warpdem gear5 ({comm.Get_size()} MPI ranks)", particles=n, steps=args.steps,
                              seconds=seconds, particle_steps_per_second=n * args.steps / seconds,
                              halo_rebuilds=rebuilds)))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--length", type=float, default=0.32)
    parser.add_argument("--ranks", type=int, default=2)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--codes", default="lammps,warpdem", help="comma-separated: lammps, warpdem")
    parser.add_argument("--out", default="runs/lammps_ranks")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args)
    import compare_lammps

    codes = {c.strip() for c in args.codes.split(",") if c.strip()}
    if not codes or not codes <= {"lammps", "warpdem"}:
        print(f"lammps_ranks: --codes {args.codes!r}: allowed are lammps and warpdem, comma-separated", file=sys.stderr)
        return 2
    if "lammps" in codes and (shutil.which("lmp") is None or shutil.which("mpirun") is None):
        print("lammps_ranks: needs lmp and mpirun on the PATH (Debian: apt-get install lammps)", file=sys.stderr)
        return 2
    from warpdem.engine.halo import find_mpiexec

    mpiexec = find_mpiexec()
    if not mpiexec:
        print("lammps_ranks: no mpiexec beside this Python or on the PATH (pip install -e '.[mpi]', or set MPIEXEC)",
              file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for round_index in range(args.rounds):
            runs = [run for run in ("lammps 1", "lammps N", "warpdem 1", "warpdem N") if run.split()[0] in codes]
            if round_index % 2:
                runs.reverse()
            for which in runs:
                if which.startswith("lammps"):
                    ranks = 1 if which.endswith("1") else args.ranks
                    row = compare_lammps.lammps_rate(args.length, args.warmup, args.steps, Path(work), ranks=ranks)
                elif which == "warpdem 1":
                    row = compare_lammps.warpdem_rate(args.length, "gear5", args.warmup, args.steps)[0]
                    row["code"] = "warpdem gear5 (one process)"
                else:
                    command = [mpiexec, "-n", str(args.ranks), sys.executable, __file__, "--worker", "--length",
                               str(args.length), "--warmup", str(args.warmup), "--steps", str(args.steps)]
                    result = subprocess.run(command, capture_output=True, text=True, timeout=3600)
                    if result.returncode != 0:
                        print(result.stdout[-2000:] + result.stderr[-2000:], file=sys.stderr)
                        return 1
                    row = json.loads(result.stdout.strip().splitlines()[-1])
                row["round"] = round_index
                rows.append(row)
                print(f"round {round_index + 1}/{args.rounds} {row['code']}: "
                      f"{row['particle_steps_per_second']:.4g} particle-steps/s", file=sys.stderr)
    rate = {}
    for row in rows:
        rate.setdefault(row["code"], []).append(row["particle_steps_per_second"])
    median = {code: statistics.median(values) for code, values in rate.items()}
    def named(prefix):
        return next((median[c] for c in median if c.startswith(prefix)), None)

    l1, ln = named("LAMMPS gran/hooke/history (serial)"), named("LAMMPS gran/hooke/history (" + str(args.ranks))
    w1, wn = named("warpdem gear5 (one process)"), named("warpdem gear5 (" + str(args.ranks))
    ratio = (lambda a, b: a / b if a is not None and b is not None else None)
    report = dict(length=args.length, ranks=args.ranks, steps=args.steps, rounds=args.rounds, rows=rows,
                  median_particle_steps_per_second=median, lammps_speedup_from_ranks=ratio(ln, l1),
                  warpdem_speedup_from_ranks=ratio(wn, w1), warpdem_to_lammps_one_process=ratio(w1, l1),
                  warpdem_to_lammps_ranks=ratio(wn, ln))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "lammps_ranks.json").write_text(json.dumps(report, indent=1))
    print(json.dumps({k: v for k, v in report.items() if k != "rows"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
