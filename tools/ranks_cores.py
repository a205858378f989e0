"""One process against N MPI ranks on the CPU cores of one machine: slabs, and boxes cut across.

    python tools/ranks_cores.py [--grains 160000] [--bed-x 40] [--ranks 2 4 8] [--steps 200]
                                [--rounds 2] [--out runs/ranks_cores]

The bed of ``tools/ranks_benchmark.py`` (a box of grains on a lattice 1 micron apart, pressing
together under gravity at 0.01 m/s in random directions: a speed measurement, not a physical
study), ``--bed-x`` grains long along x and as wide along y as ``--grains`` needs. For each rank
count it runs the bed in slabs along x (``decomposition="slabs"``) and as ``"auto"`` cuts it
(slabs while their halos copy at most 10 % of their grains, else a grid of boxes across y too:
``warpdem.engine.decomposition.choose_grid``), each in its own ``mpiexec -n N``, alternating
with one plain process (``plain``: one Simulation, graphs of many steps) in every round.
Reported: ms per step (the median over the rounds), the speed-up over plain and the efficiency
(speed-up / N), the boxes and the ghosts of rank 0, and whether the final centres are bitwise
those of the 1-rank run (they must be on a CPU). Writes ``ranks_cores.json`` and
``ranks_cores.png`` into ``--out``. Needs mpi4py and mpiexec (``.[mpi]``) and as many cores as
the largest N (on fewer, the ranks share cores and the figures say nothing of scaling).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))


def worker(args) -> int:
    import warp as wp

    wp.config.quiet = True
    from ranks_benchmark import DT, SKIN, bed

    from warpdem import Simulation
    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    if args.code == "plain":
        sim = Simulation(bed(args.grains, args.bed_x).finalize("cpu"), dt=DT, neighbor_skin=SKIN, sort_interval=0)
        sim.step(args.warmup)
        sim.prepare(args.steps)
        start = time.perf_counter()
        sim.step(args.steps)
        seconds = time.perf_counter() - start
        print(json.dumps(dict(code="plain", ms_per_step=1e3 * seconds / args.steps)))
        return 0
    if args.ranks > 1:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    else:
        comm = LocalComm()
    run = DistributedSimulation(bed(args.grains, args.bed_x), comm, device="cpu", dt=DT, neighbor_skin=SKIN,
                                grid=args.code)
    run.step(args.warmup)
    if comm.Get_size() > 1:
        comm.Barrier()
    start = time.perf_counter()
    run.step(args.steps)
    if comm.Get_size() > 1:
        comm.Barrier()
    seconds = time.perf_counter() - start
    state = run.gather_state()
    if run.rank == 0:
        np.save(args.positions, state["position"])
        print(json.dumps(dict(code=args.code, ranks=run.size, ms_per_step=1e3 * seconds / args.steps,
                              boxes=list(run.decomposition.shape), cuts=run.decomposition.text(),
                              owned=int(len(run.owned_rows)), ghosts=int(len(run.global_rows) - len(run.owned_rows)),
                              halo_rebuilds=run.refreshes)))
    return 0


def planned_grid(args, ranks: int) -> tuple:
    """The boxes ``decomposition="auto"`` makes of the bed on ``ranks`` ranks, as the run decides
    (``choose_grid`` over the extents of the bed's walls along x and y; the reach 2 R plus the
    halos' default skin, a diameter)."""
    from ranks_benchmark import R, bed

    from warpdem.engine.decomposition import choose_grid

    walls = [w for w in bed(args.grains, args.bed_x).walls if w.kind == "plane"]
    spans = []
    for axis in (0, 1):
        at = sorted(float(w.point[axis]) for w in walls if abs(float(w.direction[axis])) == 1.0)
        spans.append((at[-1] - at[0], False))
    return choose_grid(ranks, spans, 4.0 * R)


def plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    ranks = [1] + report["ranks"]
    for code, style in (("slabs", "o-"), ("auto", "s-")):
        speedups = [report["median_ms_per_step"]["plain"] / report["median_ms_per_step"][f"{n} {code}"]
                    for n in report["ranks"]]
        boxes = [report["runs"][f"{n} {code}"]["grid"] for n in report["ranks"]]
        left.plot(ranks, [1.0] + speedups, style, label=f"decomposition = \"{code}\"")
        for n, s, b in zip(report["ranks"], speedups, boxes):
            left.annotate(" x ".join(map(str, b)), (n, s), textcoords="offset points", xytext=(4, -12), fontsize=8)
        right.plot(report["ranks"], [s / n for s, n in zip(speedups, report["ranks"])], style, label=code)
    left.plot(ranks, ranks, "k:", label="ideal")
    left.set_xlabel("MPI ranks (one CPU core each)")
    left.set_ylabel("speed-up over one plain process")
    left.legend()
    right.set_xlabel("MPI ranks")
    right.set_ylabel("efficiency (speed-up / ranks)")
    right.set_ylim(0, 1.1)
    right.legend()
    fig.suptitle(f"{report['grains']:,} grains, bed {report['bed_x']} grains along x ({report['machine']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grains", type=int, default=160000)
    parser.add_argument("--bed-x", type=int, default=40, help="grains along x (the cut axis)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default="runs/ranks_cores")
    parser.add_argument("--replot", metavar="JSON", help="only draw ranks_cores.png again from a ranks_cores.json")
    parser.add_argument("--code", help=argparse.SUPPRESS)
    parser.add_argument("--positions", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.code:
        args.ranks = int(os.environ.get("PMI_SIZE", os.environ.get("OMPI_COMM_WORLD_SIZE", "1")))
        return worker(args)
    if args.replot:
        plot(json.loads(Path(args.replot).read_text()), Path(args.replot).with_suffix(".png"))
        return 0
    from warpdem.engine.halo import find_mpiexec

    mpiexec = find_mpiexec()
    if not mpiexec:
        print("ranks_cores: no mpiexec beside this Python or on the PATH (pip install -e '.[mpi]')", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix="ranks_cores_"))
    common = ["--grains", str(args.grains), "--bed-x", str(args.bed_x), "--steps", str(args.steps), "--warmup",
              str(args.warmup)]
    codes = [("plain", 1), ("slabs", 1)]
    for n in args.ranks:
        codes.append(("slabs", n))
        if planned_grid(args, n) != (n, 1):  # ("auto" in slabs too: the same run, not run twice)
            codes.append(("auto", n))
    times: dict[str, list] = {}
    runs: dict[str, dict] = {}
    for round_index in range(args.rounds):
        for code, ranks in codes:
            label = "plain" if code == "plain" else f"{ranks} {code}"
            positions = scratch / f"{label.replace(' ', '_')}.npy"
            command = [sys.executable, __file__, "--code", code, "--positions", str(positions), *common]
            if ranks > 1:
                command = [mpiexec, "-n", str(ranks), *command]
            result = subprocess.run(command, capture_output=True, text=True, timeout=3600)
            if result.returncode != 0:
                print(result.stdout[-2000:] + result.stderr[-2000:], file=sys.stderr)
                return 1
            row = json.loads(result.stdout.strip().splitlines()[-1])
            if code != "plain":  # (boxes along x, across y)
                row["grid"] = list(planned_grid(args, ranks) if code == "auto" else (ranks, 1))
            times.setdefault(label, []).append(row["ms_per_step"])
            runs[label] = row
            print(f"round {round_index + 1}/{args.rounds} {label}: {row['ms_per_step']:.2f} ms per step"
                  + (f" (boxes {row['grid']}, {row['ghosts']} ghosts on rank 0)" if "grid" in row else ""),
                  file=sys.stderr, flush=True)
        write_report(args, out, scratch, times, runs)
    report = write_report(args, out, scratch, times, runs)
    try:
        plot(report, out / "ranks_cores.png")
    except ImportError:  # (a machine without matplotlib: --replot the JSON elsewhere)
        print("ranks_cores: no matplotlib here: draw the plot with --replot ranks_cores.json", file=sys.stderr)
    print(json.dumps(dict(median_ms_per_step=report["median_ms_per_step"],
                          speedup_over_plain=report["speedup_over_plain"],
                          grid={k: v.get("grid") for k, v in runs.items()},
                          bitwise={k: v.get("positions_bitwise_1_rank") for k, v in runs.items()}), indent=1))
    return 0


def write_report(args, out: Path, scratch: Path, times: dict, runs: dict) -> dict:
    """ranks_cores.json from the rounds so far (written after each: a run cut short keeps them)."""
    times, runs = dict(times), {k: dict(v) for k, v in runs.items()}
    one = np.load(scratch / "1_slabs.npy")
    for label in runs:
        if label != "plain":
            runs[label]["positions_bitwise_1_rank"] = bool(np.array_equal(np.load(scratch / f"{label.replace(' ', '_')}.npy"),
                                                                          one))
    for n in args.ranks:
        if f"{n} auto" not in times:
            times[f"{n} auto"], runs[f"{n} auto"] = times[f"{n} slabs"], dict(runs[f"{n} slabs"], code="auto")
    median = {label: statistics.median(values) for label, values in times.items()}
    report = dict(grains=args.grains, bed_x=args.bed_x, ranks=args.ranks, steps=args.steps, rounds=args.rounds,
                  machine=f"{os.cpu_count()} CPU cores", rounds_done=len(times["plain"]), ms_per_step=times, median_ms_per_step=median,
                  speedup_over_plain={label: median["plain"] / m for label, m in median.items()},
                  runs=runs)
    (out / "ranks_cores.json").write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    raise SystemExit(main())
