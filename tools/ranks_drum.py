"""A rotating drum on N MPI ranks against one plain Simulation: the same run, the same numbers.

    mpiexec -n 2 python tools/ranks_drum.py [SCENE] [--settle 2000] [--rotate 4000] [--every 200]
                                            [--out runs/ranks_drum]

The scene's drum (default ``scenes/rotating_drum.toml``: 2,520 glass grains in a periodic
slice) is cut as ``simulation.decomposition`` says (``warpdem.engine.distributed``; the
slice's slabs would be thin, so by default it is cut across, from wall to wall); it settles for
``--settle`` steps, then turns for ``--rotate``; rank 0 runs the same steps in one plain
Simulation (same dt, no reorder by cell). Every ``--every`` steps both record the kinetic energy
and the contacts per grain. Writes ``ranks_drum.csv`` (the two series), ``ranks_drum.json``
(the largest difference of the centres at the end and over the first ``--every`` steps, the
series' means over the turning half, their ratios, the halo rebuilds) and ``ranks_drum.png``.
On the CPU the two runs are bitwise the same for as long as the sums keep one order; a GPU's
atomic additions in another order make them drift apart, as chaos does, and only the statistics
must then agree.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(ROOT / "scenes" / "rotating_drum.toml"))
    parser.add_argument("--settle", type=int, default=2000)
    parser.add_argument("--rotate", type=int, default=4000)
    parser.add_argument("--every", type=int, default=200)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="runs/ranks_drum")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scene overrides, as warpdem run's (e.g. drum.length=0.32)")
    parser.add_argument("--halo-skin", type=float, default=None,
                        help="the halos' skin, m (default: twice the lists'); larger rebuilds less often")
    parser.add_argument("--rebuild", choices=["in-place", "anew"], default="in-place",
                        help="halo rebuilds in each rank's Simulation (default) or making it anew from records")
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    from mpi4py import MPI

    from warpdem.scene.file import load_scene

    comm = MPI.COMM_WORLD
    from warpdem.errors import SceneError

    try:
        scene = load_scene(args.scene, args.set)
        if scene.drum is None:
            raise SceneError(f"{args.scene} has no [drum]: this tool turns a drum", key="drum")
        return run_drum(args, comm, scene)
    except SceneError as error:  # the same on every rank (the scene and the decomposition are): one line each
        print(f"ranks_drum: rank {comm.Get_rank()}: {error}", file=sys.stderr)
        return 2


def run_drum(args, comm, scene) -> int:
    from warpdem import Simulation
    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.scene.file import load_scene

    rank = comm.Get_rank()
    drum = scene.drum
    axis = np.asarray(drum.spec.axis, dtype=np.float64)
    omega = axis * drum.spec.angular_speed
    reference = None
    if rank == 0:  # one plain run of the whole scene: the reference and the time step
        reference = Simulation(load_scene(args.scene, scene.overrides).builder.finalize(args.device), sort_interval=0)
        dt = reference.dt
    dt = comm.bcast(dt if rank == 0 else None, root=0)
    run = DistributedSimulation(scene.builder, comm, axis=axis, device=args.device, dt=dt, halo_skin=args.halo_skin,
                                grid=scene.settings.decomposition)
    run.migrate_in_place = args.rebuild == "in-place"
    rows, started = [], time.perf_counter()
    clock = {"ranks": 0.0, "one": 0.0}  # seconds in the two runs' steps (the turning phase)
    first = None
    for phase, steps in (("settle", args.settle), ("rotate", args.rotate)):
        if phase == "rotate":
            for wall in drum.rotating_walls:
                run.set_wall_motion(wall, (0.0, 0.0, 0.0), omega)
                if rank == 0:
                    reference.set_wall_motion(wall, (0.0, 0.0, 0.0), omega)
        for _ in range(steps // args.every):
            comm.Barrier()
            tick = time.perf_counter()
            run.step(args.every)
            comm.Barrier()
            if phase == "rotate":
                clock["ranks"] += time.perf_counter() - tick
            mine = run.totals()
            got = run.gather_state()
            if rank != 0:
                continue
            tick = time.perf_counter()
            reference.step(args.every)
            if phase == "rotate":
                clock["one"] += time.perf_counter() - tick
            totals = reference.measure()
            want = reference.state.position.numpy()
            difference = float(np.abs(got["position"] - want).max())
            if first is None:
                first = difference
            rows.append(dict(step=reference.step_count, phase=phase, kinetic_ranks=mine["kinetic"],
                             kinetic_one=totals.kinetic_total,
                             contacts_per_grain_ranks=2.0 * mine["contacts"] / mine["grains"],
                             contacts_per_grain_one=2.0 * (totals.particle_contacts + totals.wall_contacts)
                             / reference.particle_count, largest_difference_m=difference))
            print(f"step {reference.step_count}: kinetic {mine['kinetic']:.4g} / {totals.kinetic_total:.4g} J, "
                  f"centres within {difference:.3g} m", file=sys.stderr)
    refreshes = comm.gather(run.refreshes, root=0)
    refresh_seconds = comm.gather(run.refresh_seconds, root=0)
    if rank != 0:
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    turning = [r for r in rows if r["phase"] == "rotate"][len([r for r in rows if r["phase"] == "rotate"]) // 2:]
    mean = {key: float(np.mean([r[key] for r in turning])) for key in
            ("kinetic_ranks", "kinetic_one", "contacts_per_grain_ranks", "contacts_per_grain_one")}
    report = dict(scene=args.scene, ranks=comm.Get_size(), grains=run.global_count, dt=dt, settle=args.settle,
                  rotate=args.rotate, halo_rebuilds=refreshes, rebuild=args.rebuild,
                  ms_per_rebuild=[1e3 * t / max(1, n) for t, n in zip(refresh_seconds, refreshes)],
                  boxes=list(run.decomposition.shape), cuts=run.decomposition.text(),
                  seconds=time.perf_counter() - started,
                  halo_skin=run.halo_skin, turning_ms_per_step=dict(ranks=1e3 * clock["ranks"] / args.rotate,
                                                                    one_process=1e3 * clock["one"] / args.rotate),
                  turning_speedup=clock["one"] / clock["ranks"],
                  largest_difference_first_m=first, largest_difference_end_m=rows[-1]["largest_difference_m"],
                  turning_half_means=mean, kinetic_ratio=mean["kinetic_ranks"] / mean["kinetic_one"],
                  contacts_ratio=mean["contacts_per_grain_ranks"] / mean["contacts_per_grain_one"])
    (out / "ranks_drum.json").write_text(json.dumps(report, indent=1))
    lines = [",".join(rows[0])] + [",".join(str(r[k]) for k in rows[0]) for r in rows]
    (out / "ranks_drum.csv").write_text("\n".join(lines) + "\n")
    plot(rows, out / "ranks_drum.png", comm.Get_size())
    print(json.dumps(report, indent=1))
    return 0


def plot(rows, path: Path, ranks: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    step = [r["step"] for r in rows]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    top.semilogy(step, [r["kinetic_one"] for r in rows], "-", label="one process")
    top.semilogy(step, [r["kinetic_ranks"] for r in rows], "o", ms=3, label=f"{ranks} ranks")
    top.set_ylabel("kinetic energy (J)")
    top.legend()
    bottom.plot(step, [r["contacts_per_grain_one"] for r in rows], "-", label="one process")
    bottom.plot(step, [r["contacts_per_grain_ranks"] for r in rows], "o", ms=3, label=f"{ranks} ranks")
    bottom.set_ylabel("contacts per grain")
    bottom.set_xlabel("step")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


if __name__ == "__main__":
    raise SystemExit(main())
