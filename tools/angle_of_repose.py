"""The static angle of repose of a heap, from a run's final state (``warpdem.analysis.heap``).

    warpdem run scenes/angle_of_repose.toml --out runs/angle_of_repose
    python tools/angle_of_repose.py runs/angle_of_repose [--floor 0.0015]
    python tools/angle_of_repose.py RUN_A RUN_B RUN_C --floor 0.0015 --values 0.1,0.2,0.3 --sweep-out DIR

Writes ``angle_of_repose.json`` (the angle, its spread over 8 azimuthal sectors, the heap's foot
and height) and ``angle_of_repose.png`` (the surface profile with the fit, and the heap seen from
above) into the run's folder. The floor is at ``--floor`` (m, default 0; 0.0015 for the scene's
floor of spheres, whose tops are there). With several runs and ``--values``, also ``sweep.json`` and ``sweep.png``
(the angle against the swept quantity) into ``--sweep-out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpdem.analysis.heap import INNER, OUTER, heap_angle  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402
from warpdem.errors import SceneError  # noqa: E402
from warpdem.io.inputs import read_npz  # noqa: E402


def analyse(run: Path, floor: float):
    """The heap of one run: (HeapAngle, state); writes angle_of_repose.json and .png there."""
    state = read_npz(run / "state.npz", what="run's final state", key="state.npz",
                     hint=" (run: warpdem run scenes/angle_of_repose.toml --out RUN_DIR)")
    try:
        heap = heap_angle(state["position"], state["radius"], floor_height=floor)
    except ValueError as error:
        raise SceneError(str(error), key="state.npz", file=str(run / "state.npz")) from None
    write_json(run / "angle_of_repose.json", dict(
        angle_deg=heap.angle_deg, spread_deg=heap.spread_deg, sector_angles_deg=heap.sector_angles_deg,
        foot_radius_m=heap.foot_radius, height_m=heap.height, grains=int(state["radius"].shape[0]),
        time_s=float(state["time"]), fitted_span=[INNER, OUTER]))
    plot(heap, state, run / "angle_of_repose.png")
    print(f"angle of repose {heap.angle_deg:.2f} deg (sectors: spread {heap.spread_deg:.2f} deg), heap "
          f"{heap.height * 1e3:.1f} mm high, foot at {heap.foot_radius * 1e3:.1f} mm: {run / 'angle_of_repose.json'}")
    return heap


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders (their state.npz)")
    parser.add_argument("--floor", type=float, default=0.0, help="the floor's height, m (default 0)")
    parser.add_argument("--values", help="a sweep: the swept value of each run, comma-separated (with --sweep-out)")
    parser.add_argument("--label", default="rolling friction mu_r", help="the swept quantity's name")
    parser.add_argument("--sweep-out", help="folder for sweep.json and sweep.png")
    args = parser.parse_args(argv)
    values = [float(v) for v in args.values.split(",")] if args.values else None
    if values is not None and (len(values) != len(args.runs) or not args.sweep_out):
        print(f"angle_of_repose: --values: give one value per run ({len(args.runs)}) and --sweep-out",
              file=sys.stderr)
        return 2
    try:
        heaps = [analyse(Path(run), args.floor) for run in args.runs]
    except SceneError as error:
        print(f"angle_of_repose: {error}", file=sys.stderr)
        return 2
    if values is not None:
        out = Path(args.sweep_out)
        rows = [dict(value=v, run=str(run), angle_deg=h.angle_deg, spread_deg=h.spread_deg, height_m=h.height)
                for v, run, h in zip(values, args.runs, heaps)]
        write_json(out / "sweep.json", dict(label=args.label, points=rows))
        plot_sweep(rows, args.label, out / "sweep.png")
        print(f"sweep: {out / 'sweep.json'}, {out / 'sweep.png'}")
    return 0


def plot_sweep(rows, label: str, path: Path) -> None:
    from warpdem.io.plots import pyplot, save_figure

    plt = pyplot()
    figure, ax = plt.subplots(figsize=(5, 4))
    ax.errorbar([r["value"] for r in rows], [r["angle_deg"] for r in rows], yerr=[r["spread_deg"] for r in rows],
                fmt="o-", capsize=3)
    ax.set_xlabel(label)
    ax.set_ylabel("static angle of repose (deg; bars: spread over 8 sectors)")
    save_figure(figure, path)


def plot(heap, state, path: Path) -> None:
    from warpdem.io.plots import pyplot, save_figure

    plt = pyplot()
    figure, (profile, above) = plt.subplots(1, 2, figsize=(11, 4.5))
    r, z = heap.rings
    profile.plot(r * 1e3, z * 1e3, "o", ms=3, label="surface (top grain of each ring)")
    span = np.linspace(INNER * heap.foot_radius, OUTER * heap.foot_radius, 2)
    slope, intercept = heap.fit
    profile.plot(span * 1e3, (slope * span + intercept) * 1e3, "-", lw=2,
                 label=f"fit: {heap.angle_deg:.1f} deg")
    profile.axvline(heap.foot_radius * 1e3, color="0.5", ls=":", label="foot")
    profile.set_xlabel("distance from the heap's axis (mm)")
    profile.set_ylabel("height (mm)")
    profile.set_xlim(0.0, 1.6 * heap.foot_radius * 1e3)
    profile.set_ylim(0.0, 1.4 * heap.height * 1e3)
    profile.set_aspect("equal")
    profile.legend(fontsize=8, loc="upper right")
    x = state["position"]
    above.scatter(x[:, 0] * 1e3, x[:, 1] * 1e3, s=2, c=x[:, 2], cmap="viridis")
    above.set_aspect("equal")
    above.set_xlabel("x (mm)")
    above.set_ylabel("y (mm)")
    above.set_title(f"sector angles {min(heap.sector_angles_deg):.1f}-{max(heap.sector_angles_deg):.1f} deg")
    save_figure(figure, path)


if __name__ == "__main__":
    raise SystemExit(main())
