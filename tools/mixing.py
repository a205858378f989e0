"""Mixing study of a two-species drum run: Lacey index over time and the radial segregation pattern.

    warpdem run scenes/bidisperse_drum.toml --out runs/bidisperse     # the run (any staged drum)
    python tools/mixing.py runs/bidisperse [--tracer small] [--cell 0.015] [--out DIR]

Reads the run's trajectory.usdc (grain positions per frame, species) and energy.csv (when the
rotate stage began). For every frame: Lacey's index of the tracer species (default: the species
of the smallest grains) in square cells of the drum's cross-section (``warpdem.analysis.segregation``; default
width three largest diameters, cells with fewer than 5 grains left out). Writes mixing.csv,
mixing.png (index against time since the drum started turning; the tracer fraction against the
distance from the bed's centroid at the last frame), segregation.png (the last frame rendered
down the axis, species coloured) and mixing.md (numbers, method, device).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


from warpdem.errors import WarpdemError  # noqa: E402
from warpdem.io.files import write_atomic, write_csv  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402
from warpdem.analysis.segregation import lacey_index, radial_profile  # noqa: E402
from warpdem.io.render import Trajectory, render_trajectory  # noqa: E402


def rotation_start(run: Path) -> float:
    """Time (s) of the first energy row of the rotate stage (0 if there is none)."""
    with open(run / "energy.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            if row.get("stage") == "rotate":
                return float(row["time"])
    return 0.0


def analyse(run: Path, tracer: str | None, cell: float | None) -> dict:
    trajectory = Trajectory(run / "trajectory.usdc")
    species_radius = [float(trajectory.radii[trajectory.species == k].mean()) for k in range(len(trajectory.species_names))]
    if len(species_radius) != 2:
        raise WarpdemError(f"{run / 'trajectory.usdc'}: mixing needs two species, found {len(species_radius)}")
    index = int(np.argmin(species_radius)) if tracer is None else trajectory.species_names.index(tracer) \
        if tracer in trajectory.species_names else None
    if index is None:
        raise WarpdemError(f"--tracer {tracer!r}: the run's species are {', '.join(trajectory.species_names)}")
    is_tracer = trajectory.species == index
    cell = cell or 6.0 * max(species_radius)
    start = rotation_start(run)
    rows = []
    for frame in range(trajectory.frame_count):
        result = lacey_index(trajectory.grain_positions(frame), is_tracer, trajectory.axis, cell,
                             center=np.nan_to_num(trajectory.drum_center))
        rows.append(dict(frame=frame, time=float(trajectory.times[frame]),
                         time_turning=float(trajectory.times[frame]) - start, lacey_index=result["index"],
                         cells=result["cells"], grains_per_cell=result["grains_per_cell"]))
    last = trajectory.grain_positions(trajectory.frame_count - 1)
    profile = radial_profile(last, is_tracer, trajectory.axis, bins=8)
    return dict(trajectory=trajectory, rows=rows, profile=profile, tracer=trajectory.species_names[index],
                fraction=float(is_tracer.mean()), cell=cell, start=start, grains=len(is_tracer))


def plot(path, result) -> None:
    plt = pyplot()
    rows = result["rows"]
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot([r["time_turning"] for r in rows], [r["lacey_index"] for r in rows], "-")
    left.axvline(0.0, color="0.5", ls=":", lw=1)
    left.set_xlabel("time since the drum started turning, s")
    left.set_ylabel(f"Lacey index of '{result['tracer']}'")
    left.set_ylim(min(0.0, min(r["lacey_index"] for r in rows)), 1.1)
    left.grid(True, alpha=0.3)
    edges, fraction = result["profile"]["edges"], result["profile"]["fraction"]
    right.step(1e3 * edges[:-1], fraction, where="post")
    right.axhline(result["fraction"], color="0.5", ls=":", lw=1, label="whole bed")
    right.set_xlabel("distance from the bed's centroid (transverse plane), mm")
    right.set_ylabel(f"fraction of '{result['tracer']}'")
    right.set_title("last frame")
    right.legend()
    right.grid(True, alpha=0.3)
    figure.tight_layout()
    save_figure(figure, path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="output folder of a staged two-species drum run")
    parser.add_argument("--tracer", default=None, help="species whose mixing is measured (default: the smallest)")
    parser.add_argument("--cell", type=float, default=None, help="sampling cell width, m (default 3 largest diameters)")
    parser.add_argument("--out", default=None, help="default: the run folder")
    parser.add_argument("--device", default=None, help="for the picture")
    args = parser.parse_args(argv)
    run = Path(args.run)
    out = Path(args.out) if args.out else run
    try:
        result = analyse(run, args.tracer, args.cell)
    except (WarpdemError, ValueError) as error:
        print(f"mixing: {error}", file=sys.stderr)
        return 2
    write_csv(out / "mixing.csv", result["rows"][0], result["rows"])
    plot(out / "mixing.png", result)
    last = result["trajectory"].frame_count - 1
    with tempfile.TemporaryDirectory() as scratch:
        frames = render_trajectory(run / "trajectory.usdc", scratch, frames=f"{last}:{last + 1}", width=800,
                                   height=800, device=args.device)
        write_atomic(out / "segregation.png", frames[-1].read_bytes())
    summary = {}
    if (run / "summary.json").is_file():
        summary = json.loads((run / "summary.json").read_text())
    rows = result["rows"]
    turning = [r for r in rows if r["time_turning"] >= 0.0]
    lines = [
        "# Mixing\n",
        f"Run: `{run}` ({result['grains']} grains, device {summary.get('device', 'unknown')}); "
        f"tracer '{result['tracer']}' (number fraction {result['fraction']:.3f}); cells {result['cell'] * 1e3:.1f} mm "
        f"wide in the cross-section, >= 5 grains each (about {np.mean([r['grains_per_cell'] for r in rows]):.0f} "
        f"grains per cell). Command: `python tools/mixing.py {run}`.\n",
        "| time turning, s | Lacey index |",
        "| ---: | ---: |",
    ]
    for r in turning[:: max(1, len(turning) // 12)] + turning[-1:]:
        lines.append(f"| {r['time_turning']:.2f} | {r['lacey_index']:.3f} |")
    profile = result["profile"]
    lines += ["", "Radial profile at the last frame (tracer fraction against the distance from the bed's centroid):", "",
              "| from, mm | to, mm | grains | tracer fraction |", "| ---: | ---: | ---: | ---: |"]
    for k in range(len(profile["counts"])):
        lines.append(f"| {1e3 * profile['edges'][k]:.1f} | {1e3 * profile['edges'][k + 1]:.1f} | {profile['counts'][k]} | "
                     f"{profile['fraction'][k]:.3f} |")
    lines += ["", "![index over time and radial profile](mixing.png)", "", "![last frame](segregation.png)", ""]
    write_atomic(out / "mixing.md", "\n".join(lines).encode())
    print(f"mixing: final Lacey index {rows[-1]['lacey_index']:.3f}; outputs in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
