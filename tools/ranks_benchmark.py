"""One process against two MPI ranks on the same bed or drum: ms per step, alternating rounds.

    python tools/ranks_benchmark.py [--scene bed|drum] [--grains 40000] [--steps 300] [--rounds 3]
                                    [--settle 7000] [--out runs/ranks_benchmark]
                                    [--bed-x NX] [--decomposition auto|slabs] [--with-slabs]

``--scene bed`` (default): a box of grains on a lattice 1 micron apart, a slow random velocity
each (0.01 m/s: the bed presses together under gravity and stays where it began), cut in two
along x (``--bed-x NX``: NX grains long along x and as wide along y as ``--grains`` needs, where
slabs along x would be thin and ``--decomposition auto`` cuts across y instead; ``--with-slabs``
times slabs along x beside it). ``--scene drum``: the drum of ``tools/peers/compare_lammps.py``
(scenes/rotating_drum.toml with a smooth cylinder, 30 rpm, its gear5 time step), as long as
``--grains`` needs (10,080 grains in 0.32 m), cut along its axis; it turns ``--settle`` steps in
two ranks first (the grains fall from their grid and form a turning bed; untimed; kept in --out
for the next invocation) and every code resumes from that checkpoint, so the timed steps are a drum at its steady turning, with the
halos rebuilt as grains drift along the axis. Three codes per round, in separate processes,
alternating: ``plain`` (one Simulation as a user runs it: graphs of many steps, the reorder off
as in the others), ``1 rank`` (``DistributedSimulation`` on one process: a graph a step, the
host between two) and ``2 ranks`` (``mpiexec -n 2``; on a GPU both share it). Reported: the
median ms per step of each, and the speed-ups of 2 ranks over each one-process code. The bed is
a speed measurement, not a physical study; the drum is a physical run. The grains' final
positions of ``1 rank`` and ``2 ranks`` are compared too (they must agree: bitwise on the CPU). The drum adds
a control of the machine itself, whose cores share the memory and the last cache: the drum of
half the length (half the grains, settled the same way) in one process alone (``half alone``)
and in two independent processes at once (``2 halves at once``, no communication): their ratio
is what a second process costs the first here, and ``2 ranks`` against ``2 halves at once`` is
the price of the decomposition itself (the exchange, the ghosts, the waits).
Needs mpi4py and mpiexec (``.[mpi]``).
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


def bed(grains: int, along_x: int | None = None):
    """The bed: 25 grains across y and 20 high, as long along x as ``grains`` needs; or
    ``along_x`` grains along x and as wide along y as ``grains`` needs (a short, wide bed whose
    slabs along x would be thin: where a run cuts across too)."""
    from warpdem import SceneBuilder

    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.4)
    ny, nz = 25, 20
    nx = max(2, int(round(grains / (ny * nz))))
    if along_x is not None:
        nx = int(along_x)
        ny = max(2, int(round(grains / (nx * nz))))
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

    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    if args.scene == "drum":
        return drum_worker(args)
    if args.code == "plain":
        sim = Simulation(bed(args.grains, args.bed_x).finalize(args.device), dt=DT, neighbor_skin=SKIN, sort_interval=0)
        sim.step(args.warmup)
        sim.prepare(args.steps)  # capture the timed run's graphs outside the clock
        wp.synchronize()
        start = time.perf_counter()
        sim.step(args.steps)
        wp.synchronize()
        seconds = time.perf_counter() - start
        print(json.dumps(dict(code="plain", grains=sim.particle_count, ms_per_step=1e3 * seconds / args.steps)))
        return 0
    if args.code in ("2 ranks", "2 ranks, slabs"):
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    else:
        comm = LocalComm()
    grid = "slabs" if args.code == "2 ranks, slabs" else args.decomposition
    run = DistributedSimulation(bed(args.grains, args.bed_x), comm, device=args.device, dt=DT, neighbor_skin=SKIN,
                                grid=grid)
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
                              owned=[int(len(run.owned_rows))], ghosts=int(len(run.global_rows) - len(run.owned_rows)),
                              boxes=list(run.decomposition.shape), cuts=run.decomposition.text())))
    return 0


def drum_scene(grains: int):
    """The compare_lammps drum long enough for about ``grains`` grains, and its time step."""
    sys.path.insert(0, str(ROOT / "tools" / "peers"))
    import compare_lammps

    length = round(0.32 * grains / 10080, 4)
    return compare_lammps.scene(length), compare_lammps.reference_dt(length)


def drum_worker(args) -> int:
    """``--scene drum``: ``settle`` turns the drum in one process and writes the checkpoint the
    other codes resume from; ``plain`` steps the resumed one-process Simulation itself (graphs of
    many steps), ``1 rank`` / ``2 ranks`` the DistributedSimulation."""
    import warp as wp

    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    half = args.code in ("half alone", "2 halves at once")
    scene, dt = drum_scene(args.grains // 2 if half else args.grains)
    if half:
        args.checkpoint = args.half_checkpoint
    if args.code in ("settle", "settle half"):
        if args.code == "settle half":
            scene, dt = drum_scene(args.grains // 2)
            args.checkpoint = args.half_checkpoint
        from mpi4py import MPI

        run = DistributedSimulation(scene.builder, MPI.COMM_WORLD, axis=scene.drum.spec.axis, device=args.device,
                                    dt=dt)
        for wall in scene.drum.rotating_walls:
            run.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
        for done in range(0, args.settle, 1000):
            run.step(min(1000, args.settle - done))
            kinetic = run.totals()["kinetic"]
            if run.rank == 0:
                print(f"settling: {done + min(1000, args.settle - done)}/{args.settle} steps, kinetic {kinetic:.4g} J",
                      file=sys.stderr, flush=True)
        run.write_checkpoint(args.checkpoint)
        if run.rank == 0:
            print(json.dumps(dict(code="settle", grains=run.global_count)))
        return 0
    if args.code == "2 ranks":
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    else:
        comm = LocalComm()
    run = DistributedSimulation.resume(scene.builder, comm, args.checkpoint, axis=scene.drum.spec.axis,
                                       device=args.device)
    plain = args.code in ("plain", "half alone", "2 halves at once")
    stepper = run.sim if plain else run
    stepper.step(args.warmup)
    if plain:
        run.sim.prepare(args.steps)
    if comm.Get_size() > 1:
        comm.Barrier()
    if args.code == "2 halves at once":  # (two processes, each its own drum: start them together)
        from mpi4py import MPI

        MPI.COMM_WORLD.Barrier()
    wp.synchronize()
    start = time.perf_counter()
    stepper.step(args.steps)
    wp.synchronize()
    seconds = time.perf_counter() - start
    if args.code == "2 halves at once":
        from mpi4py import MPI

        slowest = MPI.COMM_WORLD.allreduce(seconds, op=MPI.MAX)
        if MPI.COMM_WORLD.Get_rank() == 0:
            print(json.dumps(dict(code=args.code, grains=run.global_count, ms_per_step=1e3 * slowest / args.steps)))
        return 0
    refreshes = comm.gather(run.refreshes, root=0) if comm.Get_size() > 1 else [run.refreshes]
    state = run.gather_state() if not plain else dict(position=run.sim.state.position.numpy())
    contacts = run.totals()["contacts"] if not plain else None  # (every rank: an all-reduce)
    if comm.Get_rank() == 0:
        np.save(args.positions, state["position"])
        print(json.dumps(dict(code=args.code, grains=run.global_count, ms_per_step=1e3 * seconds / args.steps,
                              owned=[int(len(run.owned_rows))], ghosts=int(len(run.global_rows) - len(run.owned_rows)),
                              halo_rebuilds=refreshes, contacts=contacts)))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", choices=["bed", "drum"], default="bed")
    parser.add_argument("--settle", type=int, default=7000, help="drum: steps turning before the timed codes")
    parser.add_argument("--grains", type=int, default=40000)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default="runs/ranks_benchmark")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda:0 (both ranks then share that GPU)")
    parser.add_argument("--bed-x", type=int, default=None,
                        help="bed: grains along x (the cut axis), the bed as wide along y as --grains needs")
    parser.add_argument("--decomposition", default="auto", choices=["auto", "slabs"],
                        help="bed: how 2 ranks cut it (warpdem.engine.decomposition.choose_grid)")
    parser.add_argument("--with-slabs", action="store_true",
                        help="bed: also time 2 ranks in slabs along x (\"2 ranks, slabs\") beside --decomposition's")
    parser.add_argument("--code", choices=["plain", "1 rank", "2 ranks", "2 ranks, slabs", "half alone",
                                           "2 halves at once", "settle", "settle half"], help=argparse.SUPPRESS)
    parser.add_argument("--half-checkpoint", help=argparse.SUPPRESS)
    parser.add_argument("--checkpoint", help=argparse.SUPPRESS)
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
    if args.scene == "drum":
        times["half alone"] = []
        times["2 halves at once"] = []
    elif args.with_slabs:
        times["2 ranks, slabs"] = []
    final = {}
    scratch = Path(tempfile.mkdtemp(prefix="ranks_benchmark_"))  # the final positions: compared, not kept
    # The settled drum is kept in --out and used again by the next invocation of the same size
    # and settle (deterministic on the CPU: the same state).
    settled = out / f"settled_{args.grains}_{args.settle}_{args.device.replace(':', '')}"
    common = ["--scene", args.scene, "--grains", str(args.grains), "--steps", str(args.steps), "--warmup",
              str(args.warmup), "--device", args.device, "--settle", str(args.settle), "--checkpoint", str(settled),
              "--decomposition", args.decomposition] + (["--bed-x", str(args.bed_x)] if args.bed_x else [])
    settled_half = out / f"settled_{args.grains // 2}_{args.settle}_{args.device.replace(':', '')}"
    common += ["--half-checkpoint", str(settled_half)]
    for code, folder in (("settle", settled), ("settle half", settled_half)):
        if args.scene == "drum" and not list(folder.glob("rank-*-of-*.npz")):
            result = subprocess.run([mpiexec, "-n", "2", sys.executable, __file__, "--code", code, *common],
                                    stdout=subprocess.PIPE, text=True, timeout=7200)
            if result.returncode != 0:
                print(result.stdout[-2000:], file=sys.stderr)
                return 1
    for round_index in range(args.rounds):
        for code in times:
            positions = scratch / f"positions_{code.replace(' ', '_').replace(',', '')}.npy"
            command = [sys.executable, __file__, "--code", code, "--positions", str(positions), *common]
            if code in ("2 ranks", "2 ranks, slabs", "2 halves at once"):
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
    median = {code: statistics.median(values) for code, values in times.items()}
    report = dict(scene=args.scene, settle=args.settle if args.scene == "drum" else None, device=args.device,
                  grains=final["plain"]["grains"], halo_rebuilds=final["2 ranks"].get("halo_rebuilds"),
                  contacts=final["2 ranks"].get("contacts"), steps=args.steps, rounds=args.rounds, ms_per_step=times,
                  median_ms_per_step=median, speedup_over_plain=median["plain"] / median["2 ranks"],
                  speedup_over_one_rank=median["1 rank"] / median["2 ranks"], ghosts_on_rank_0=final["2 ranks"]["ghosts"],
                  positions_bitwise=bool(np.array_equal(one, two)), largest_difference_m=float(np.abs(one - two).max()))
    report["boxes"] = final["2 ranks"].get("boxes")
    report["cuts"] = final["2 ranks"].get("cuts")
    if "2 ranks, slabs" in median:
        report["slabs_speedup_over_plain"] = median["plain"] / median["2 ranks, slabs"]
        report["ghosts_on_rank_0_in_slabs"] = final["2 ranks, slabs"]["ghosts"]
        report["slabs_positions_bitwise"] = bool(np.array_equal(one, np.load(scratch / "positions_2_ranks_slabs.npy")))
    if "2 halves at once" in median:
        # what a second process costs the first on this machine, and what two could gain at most
        report["second_process_slowdown"] = median["2 halves at once"] / median["half alone"]
        report["machine_ceiling_over_plain"] = median["plain"] / median["2 halves at once"]
        report["decomposition_ms_per_step"] = median["2 ranks"] - median["2 halves at once"]
    shutil.rmtree(scratch, ignore_errors=True)
    (out / "ranks_benchmark.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
