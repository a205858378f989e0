"""One process against two MPI ranks on the same bed: ms per step, alternating rounds.

    python tools/ranks_benchmark.py [--grains 40000] [--steps 300] [--rounds 3] [--out runs/ranks_benchmark]

A box of grains on a lattice 1 micron apart, a slow random velocity each (0.01 m/s: the bed
presses together under gravity and the grains stay within half the skin of where they began,
as a distributed run without migration needs), cut in two along x. Three codes per round, in
separate processes, alternating: ``plain`` (one Simulation as a user runs it: graphs of many
steps, the reorder off as in the others), ``1 rank`` (``DistributedSimulation`` on one process:
a graph a step, the host between two) and ``2 ranks`` (``mpiexec -n 2``; on a GPU both share it). Reported: the median ms
per step of each, and the speed-ups of 2 ranks over each one-process code. A speed measurement
on a bed at rest, not a physical study; the grains' final positions of ``1 rank`` and ``2 ranks``
are compared too (they must agree: bitwise on the CPU). Needs mpi4py and mpiexec (``.[mpi]``).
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

R, DT, SKIN = 0.002, 5e-6, 0.0004


def bed(grains: int):
    from warpdem import SceneBuilder

    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.4)
    ny, nz = 25, 20
    nx = max(2, int(round(grains / (ny * nz))))
    spacing = 2 * R + 1e-6
    half = np.array([nx, ny, nz]) * spacing / 2.0
    b.add_plane((0, 0, 0), (0, 0, 1), "m")
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            point, normal = np.zeros(3), np.zeros(3)
            point[axis], normal[axis] = sign * (half[axis] + 1e-4), -sign
            b.add_plane(point, normal, "m")
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    centres = (grid + 0.5) * spacing - [half[0], half[1], 0.5 * spacing - R - 1e-6]
    directions = np.random.default_rng(7).normal(size=centres.shape)
    b.add_particles("m", R, centres, velocities=0.01 * directions / np.linalg.norm(directions, axis=1, keepdims=True))
    return b


def worker(args) -> int:
    import warp as wp

    wp.config.quiet = True
    from warpdem import Simulation

    if args.code == "plain":
        sim = Simulation(bed(args.grains).finalize(args.device), dt=DT, neighbor_skin=SKIN, sort_interval=0)
        sim.step(args.warmup)
        sim.prepare(args.steps)  # capture the timed run's graphs outside the clock
        wp.synchronize()
        start = time.perf_counter()
        sim.step(args.steps)
        wp.synchronize()
        seconds = time.perf_counter() - start
        print(json.dumps(dict(code="plain", grains=sim.particle_count, ms_per_step=1e3 * seconds / args.steps)))
        return 0
    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    if args.code == "2 ranks":
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    else:
        comm = LocalComm()
    run = DistributedSimulation(bed(args.grains), comm, device=args.device, dt=DT, neighbor_skin=SKIN)
    run.step(args.warmup)
    if comm.Get_size() > 1:
        comm.Barrier()
    wp.synchronize()
    start = time.perf_counter()
    run.step(args.steps)
    wp.synchronize()
    seconds = time.perf_counter() - start
    state = run.gather_state()
    if comm.Get_rank() == 0:
        np.save(args.positions, state["position"])
        print(json.dumps(dict(code=args.code, grains=run.global_count, ms_per_step=1e3 * seconds / args.steps,
                              owned=[int(len(run.owned_rows))], ghosts=int(len(run.global_rows) - len(run.owned_rows)))))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grains", type=int, default=40000)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default="runs/ranks_benchmark")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda:0 (both ranks then share that GPU)")
    parser.add_argument("--code", choices=["plain", "1 rank", "2 ranks"], help=argparse.SUPPRESS)
    parser.add_argument("--positions", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.code:
        return worker(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from warpdem.engine.halo import find_mpiexec

    mpiexec = find_mpiexec()
    if not mpiexec:
        print("ranks_benchmark: no mpiexec beside this Python or on the PATH (pip install -e '.[mpi]', or set MPIEXEC)",
              file=sys.stderr)
        return 2
    times: dict[str, list[float]] = {"plain": [], "1 rank": [], "2 ranks": []}
    final = {}
    common = ["--grains", str(args.grains), "--steps", str(args.steps), "--warmup", str(args.warmup), "--device",
              args.device]
    scratch = Path(tempfile.mkdtemp(prefix="ranks_benchmark_"))  # the final positions: compared, not kept
    for round_index in range(args.rounds):
        for code in times:
            positions = scratch / f"positions_{code.replace(' ', '_')}.npy"
            command = [sys.executable, __file__, "--code", code, "--positions", str(positions), *common]
            if code == "2 ranks":
                command = [mpiexec, "-n", "2", *command]
            result = subprocess.run(command, capture_output=True, text=True, timeout=3600)
            if result.returncode != 0:
                print(result.stdout[-2000:] + result.stderr[-2000:], file=sys.stderr)
                return 1
            row = json.loads(result.stdout.strip().splitlines()[-1])
            times[code].append(row["ms_per_step"])
            final[code] = row
            print(f"round {round_index + 1}/{args.rounds} {code}: {row['ms_per_step']:.3f} ms per step", file=sys.stderr)
    one = np.load(scratch / "positions_1_rank.npy")
    two = np.load(scratch / "positions_2_ranks.npy")
    shutil.rmtree(scratch, ignore_errors=True)
    median = {code: statistics.median(values) for code, values in times.items()}
    report = dict(device=args.device, grains=final["plain"]["grains"], steps=args.steps, rounds=args.rounds, ms_per_step=times,
                  median_ms_per_step=median, speedup_over_plain=median["plain"] / median["2 ranks"],
                  speedup_over_one_rank=median["1 rank"] / median["2 ranks"], ghosts_on_rank_0=final["2 ranks"]["ghosts"],
                  positions_bitwise=bool(np.array_equal(one, two)), largest_difference_m=float(np.abs(one - two).max()))
    (out / "ranks_benchmark.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
