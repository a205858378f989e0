"""A drum whose wall is an STL mesh against the same drum with the analytic cylinder: the
dynamic angle of repose of issue 18's drum (the LAMMPS/LIGGGHTS twin: R = 0.1 m, 4 mm grains,
k_n = 1000 N/m, e = 0.5, mu = 0.5, 10 rpm) with each wall, over several seeds.

    python tools/mesh_drum_study.py [--facets 200] [--seeds 3,4,5] [--integrator gear5] [--device cuda:0]
        [--processes 6] [--out runs/mesh_drum]
    python tools/mesh_drum_study.py --report --out runs/mesh_drum

The tool writes the wall as a binary STL (``warpdem.scene.meshes.drum_tube``: a tube of
``--facets`` flat facets, its edges on the radius, 4 grain radii past both ends of the periodic
slice), written and read back with trimesh as a user's file would be, and runs
``tools/drum_contact_study.py --cases issue`` on ``scenes/lammps_drum.toml`` twice: as it is
(``wall = "cylinder"``), and with ``--set drum.wall="mesh" --set drum.wall_file=...`` (the STL
wall turning with the drum), each seed a run: settle 1.5 s at rest, 0.25 revolution of spin-up,
then the angle from 10 snapshots over 0.25 revolution (``warpdem.analysis.surface``). The runs
go to ``OUT/cylinder`` and ``OUT/stl`` (``--processes`` of them at once, shards of the study, on
one GPU or the CPU's cores). ``--report`` writes mesh_drum.json, .md and .png: the angle per seed
and wall, each wall's mean and spread, and the difference of the means.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warpdem.io.files import write_json  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402

WALLS = ("cylinder", "stl")


def write_tube(path: Path, facets: int) -> None:
    """The drum's wall as a binary STL, in the scene's coordinates (drum.center, axis y)."""
    import trimesh

    from warpdem.scene.drum import drum_frame
    from warpdem.scene.file import load_scene
    from warpdem.scene.meshes import drum_tube

    scene = load_scene(ROOT / "scenes" / "lammps_drum.toml")
    spec = scene.drum.spec
    up, side = drum_frame(spec.axis, np.asarray(scene.settings.gravity))
    r_max = max(s.diameter for s in spec.species) / 2.0
    half = 0.5 * spec.length + 4.0 * r_max
    vertices, triangles = drum_tube(spec.center, spec.axis, up, side, spec.radius, -half, half, facets)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(trimesh.exchange.stl.export_stl(trimesh.Trimesh(vertices, triangles, process=False)))


def run(args) -> int:
    out = Path(args.out)
    stl = out / f"drum_{args.facets}_facets.stl"
    write_tube(stl, args.facets)
    # (the issue case once per seed, at the origin: drum_contact_study's spread runs with --far there)
    common = [sys.executable, str(ROOT / "tools" / "drum_contact_study.py"), "--cases", "issue", "--far", "0,0,0",
              "--integrators", args.integrator, "--seeds", args.seeds]
    if args.device:
        common += ["--device", args.device]
    for key in ("settle", "spin_up", "window", "samples"):
        if getattr(args, key) is not None:
            common += [f"--{key.replace('_', '-')}", str(getattr(args, key))]
    jobs = {"cylinder": [], "stl": ["--set", 'drum.wall="mesh"', "--set", f'drum.wall_file="{stl.resolve()}"']}
    seeds = len(args.seeds.split(","))
    per_wall = max(1, min(seeds, args.processes // 2))
    processes = []
    for wall, extra in jobs.items():
        for k in range(per_wall):
            log = open(out / f"{wall}_{k}.log", "w")
            processes.append(subprocess.Popen(common + extra + ["--shard", f"{k}/{per_wall}", "--out",
                                                                str(out / wall)], stdout=log, stderr=log))
    codes = [p.wait() for p in processes]
    report(out)
    return max(codes)


def report(out: Path) -> None:
    rows = {}
    for wall in WALLS:
        rows[wall] = sorted((json.loads(p.read_text()) for p in (out / wall / "runs").glob("*.json")),
                            key=lambda r: r["seed"])
    summary = dict(walls={})
    for wall, runs in rows.items():
        angles = [r["angle"] for r in runs]
        summary["walls"][wall] = dict(
            seeds=[r["seed"] for r in runs], angles=angles, snapshot_spread=[r["angle_std"] for r in runs],
            mean=statistics.mean(angles) if angles else None,
            spread=(max(angles) - min(angles)) if angles else None, particles=[r["particles"] for r in runs],
            dt=[r["dt"] for r in runs], wall_seconds=[r["wall_seconds"] for r in runs],
            device=runs[0]["device"] if runs else None)
    means = [summary["walls"][w]["mean"] for w in WALLS]
    summary["stl_minus_cylinder"] = means[1] - means[0] if None not in means else None
    write_json(out / "mesh_drum.json", summary)
    lines = ["| wall | seeds | angle per seed (deg) | mean (deg) | range over seeds (deg) |",
             "| --- | --- | --- | ---: | ---: |"]
    for wall in WALLS:
        s = summary["walls"][wall]
        if s["mean"] is None:
            continue
        lines.append(f"| {wall} | {', '.join(map(str, s['seeds']))} | "
                     f"{', '.join(f'{a:.2f}' for a in s['angles'])} | {s['mean']:.2f} | {s['spread']:.2f} |")
    if summary["stl_minus_cylinder"] is not None:
        lines.append(f"\nSTL mean - cylinder mean: {summary['stl_minus_cylinder']:+.2f} deg")
    (out / "mesh_drum.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for k, wall in enumerate(WALLS):
        s = summary["walls"][wall]
        if s["mean"] is None:
            continue
        ax.errorbar(np.full(len(s["angles"]), k) + np.linspace(-0.1, 0.1, len(s["angles"])), s["angles"],
                    yerr=s["snapshot_spread"], fmt="o", capsize=3, label=f"{wall}: mean {s['mean']:.2f} deg")
        ax.hlines(s["mean"], k - 0.25, k + 0.25, color="k")
    ax.set_xticks(range(len(WALLS)), ["analytic cylinder", "STL mesh"])
    ax.set_ylabel("dynamic angle of repose (deg)")
    ax.set_title("issue 18's drum, 10 rpm: each seed (snapshot spread)")
    ax.legend(fontsize=8)
    save_figure(fig, out / "mesh_drum.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--facets", type=int, default=200)
    parser.add_argument("--seeds", default="3,4,5")
    parser.add_argument("--integrator", default="gear5")
    parser.add_argument("--device", default=None)
    parser.add_argument("--processes", type=int, default=6)
    parser.add_argument("--settle", type=float, default=None, help="s (drum_contact_study's default: 1.5)")
    parser.add_argument("--spin-up", type=float, default=None, help="revolutions (default 0.25)")
    parser.add_argument("--window", type=float, default=None, help="revolutions (default 0.25)")
    parser.add_argument("--samples", type=int, default=None, help="snapshots (default 10)")
    parser.add_argument("--report", action="store_true")
    parser.add_argument("--out", default="runs/mesh_drum")
    args = parser.parse_args(argv)
    if args.report:
        report(Path(args.out))
        return 0
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
