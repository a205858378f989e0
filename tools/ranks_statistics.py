"""The statistics of drum runs side by side: one process against MPI ranks, over their rotate stage.

    python tools/ranks_statistics.py RUN [RUN ...] [--out DIR] [--from-time T]
    python tools/ranks_statistics.py runs/kiln_one runs/kiln_two      # kilns (mass.csv) too

Each RUN is an output folder of `warpdem run SCENE --vtk` (one process) or `warpdem run SCENE
--ranks N --vtk` (its frames a piece a rank, merged by id here). Over the rotate stage (or from
``--from-time`` on) it takes, per run: the kinetic energy and the contacts per grain of every
energy row (mean and standard deviation), and the dynamic angle of repose of every ParaView
frame (``warpdem.analysis.surface.surface_angle`` of the grain centres, mean and standard
deviation). Where runs are not bitwise alike (on a GPU the atomic additions make a flowing bed
chaotic) these are what must agree: the differences between a one-process run and a run on
ranks are compared with those between two runs of the same kind. A kiln (a run with mass.csv)
adds its hold-up (kg, mean and standard deviation of the rows), the feed it took (kg/s), the
mean residence time counting the grains still inside (rtd.json) and Little's ratio (that mean
over hold-up / feed); contacts per grain are per grain inside at each row; without a ParaView
series the angle is left out. Writes ranks_statistics.json and ranks_statistics.png (the angle,
or the hold-up, and the kinetic energy of every run over time) into --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def frames(folder: Path) -> list[tuple[float, list[Path]]]:
    """(time, grain files) of every frame of a run's trajectory.pvd, in time order."""
    found: dict[float, list[Path]] = {}
    text = (folder / "trajectory.pvd").read_text()
    for time, name in re.findall(r'timestep="([^"]+)" part="\d+" name="grains[^"]*" file="([^"]+)"', text):
        found.setdefault(float(time), []).append(folder / name)
    return sorted(found.items())


def run_statistics(folder: Path, from_time: float | None) -> dict:
    from warpdem.analysis.surface import surface_angle
    from warpdem.io.vtk import read_polydata

    summary = json.loads((folder / "summary.json").read_text())
    drum = summary.get("drum") or {}
    if not drum:
        raise SystemExit(f"ranks_statistics: {folder}: not a drum run (summary.json has no drum)")
    rows = list(csv.DictReader((folder / "energy.csv").open()))
    if from_time is None:
        rotate = [float(r["time"]) for r in rows if r.get("stage") == "rotate"]
        from_time = min(rotate) if rotate else 0.0
    kept = [r for r in rows if float(r["time"]) >= from_time]
    kiln = {}
    grains = np.full(len(kept), float(summary["particles"]))
    if (folder / "mass.csv").exists():
        mass = {int(r["step"]): r for r in csv.DictReader((folder / "mass.csv").open())}
        books = [mass[int(r["step"])] for r in kept]
        grains = np.array([float(b["inside"]) for b in books])
        hold_up = np.array([float(b["inside_kg"]) for b in books])
        span = float(books[-1]["time"]) - float(books[0]["time"])
        feed = (float(books[-1]["inserted_kg"]) - float(books[0]["inserted_kg"])) / span
        residence = json.loads((folder / "rtd.json").read_text())["counting_grains_inside"]["mean"]
        kiln = dict(hold_up_kg_mean=float(hold_up.mean()), hold_up_kg_std=float(hold_up.std()), feed_kg_s=feed,
                    residence_time_mean=float(residence), little_ratio=float(residence / (hold_up.mean() / feed)),
                    fed=int(books[-1]["inserted"]), discharged=int(books[-1]["removed"]))
    kinetic = np.array([float(r["kinetic_total"]) for r in kept])
    contacts = np.array([float(r["contacts"]) for r in kept]) / grains
    angles, times = [], []
    gravity = np.array(summary.get("settings", {}).get("gravity") or (0.0, 0.0, -9.81), np.float64)
    for time, files in frames(folder) if (folder / "trajectory.pvd").exists() else []:
        if time < from_time:
            continue
        parts = [read_polydata(f) for f in files]
        position = np.concatenate([p["points"] for p in parts])
        radius = np.concatenate([p["radius"] for p in parts])
        angles.append(surface_angle(position, radius, drum["axis"], gravity, drum["center"])["angle"])
        times.append(time)
    return dict(folder=str(folder), ranks=summary.get("ranks", 1), steps=summary["steps"], from_time=from_time,
                kinetic_mean=float(kinetic.mean()), kinetic_std=float(kinetic.std()), kinetic_rows=len(kinetic),
                contacts_per_grain_mean=float(contacts.mean()), contacts_per_grain_std=float(contacts.std()),
                angle_mean=float(np.mean(angles)) if angles else None,
                angle_std=float(np.std(angles)) if angles else None, angle_frames=len(angles), **kiln,
                series=dict(time=times, angle=angles, energy_time=[float(r["time"]) for r in kept],
                            kinetic=kinetic.tolist(), hold_up=hold_up.tolist() if kiln else []))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out", default="runs/ranks_statistics")
    parser.add_argument("--from-time", type=float, help="s (default: the rotate stage's start)")
    args = parser.parse_args(argv)
    runs = [run_statistics(Path(folder), args.from_time) for folder in args.runs]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = [{k: v for k, v in r.items() if k != "series"} for r in runs]
    from warpdem.io.files import write_json

    write_json(out / "ranks_statistics.json", dict(runs=table, series={r["folder"]: r["series"] for r in runs}))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r in runs:
        label = f"{Path(r['folder']).name} ({r['ranks']} rank{'s' if r['ranks'] > 1 else ''})"
        if r["angle_frames"]:
            top.plot(r["series"]["time"], r["series"]["angle"], label=label)
        else:
            top.plot(r["series"]["energy_time"], r["series"]["hold_up"], label=label)
        bottom.plot(r["series"]["energy_time"], r["series"]["kinetic"], label=label)
    top.set_ylabel("dynamic angle of repose (deg)" if runs[0]["angle_frames"] else "hold-up (kg)")
    bottom.set_ylabel("kinetic energy (J)")
    bottom.set_xlabel("time (s)")
    top.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(out / "ranks_statistics.png", dpi=120)
    for r in table:
        angle = f", angle {r['angle_mean']:.2f} +- {r['angle_std']:.2f} deg ({r['angle_frames']} frames)" \
            if r["angle_frames"] else ""
        kiln = f", hold-up {r['hold_up_kg_mean']:.4g} +- {r['hold_up_kg_std']:.2g} kg, feed {r['feed_kg_s']:.4g} " \
               f"kg/s, mean residence {r['residence_time_mean']:.4g} s, Little {r['little_ratio']:.3f}" \
            if "hold_up_kg_mean" in r else ""
        print(f"{r['folder']}: {r['ranks']} rank(s), KE {r['kinetic_mean']:.4g} +- {r['kinetic_std']:.2g} J, "
              f"contacts/grain {r['contacts_per_grain_mean']:.3f} +- {r['contacts_per_grain_std']:.2g}{angle}{kiln}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
