"""Flow regimes of a rotating drum against the Froude number: angle, active layer, free flight,
grains carried round the wall, the regime, and Mellmann's (2001) ranges.

    python tools/drum_regimes.py [scenes/rotating_drum.toml] [--set KEY=VALUE ...] \\
        [--froude 1e-4,1e-3,...] [--device cuda:0] [--out DIR] [--quick]

Settles the scene's drum once (its first stage, drum at rest), then for every Froude number
Fr = omega^2 R / g starts from that settled bed and turns the drum at omega = sqrt(Fr g / R):
first a spin-up (``--spin-up`` degrees of drum rotation, one revolution more from Fr >= 0.1, at
least 0.2 s), then ``--window`` degrees (at least 0.5 s) in which ``--samples`` snapshots are
measured with ``warpdem.analysis.regimes`` (method and thresholds there). Slow drums run only part of
a revolution: a slumping bed avalanches every few degrees, so 180 degrees hold many avalanches.

Writes drum_regimes.csv/.json (one row per Froude number), angle_vs_froude.png (dynamic angle
with its spread, coloured by regime, Mellmann's ranges above), regime_map.png (the measured
shares and layer thickness against Fr, the measured regimes beside Mellmann's),
cross_sections.png (the last snapshot of each run down the axis, coloured by speed) and
drum_regimes.md (table, comparison with Mellmann, the critical speed, the device).
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from warpdem.engine.device import describe_device, resolve_device  # noqa: E402
from warpdem.analysis.surface import transverse_frame  # noqa: E402
from warpdem.analysis.regimes import (MELLMANN_FROUDE_RANGES, REGIME_RULES, REGIMES, classify_regime,  # noqa: E402
                                  mellmann_regimes, snapshot_measures, summarize)
from warpdem.errors import WarpdemError  # noqa: E402
from warpdem.io.files import write_atomic, write_csv, write_json  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402
from warpdem.run.scene_runs import simulation_for  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402
from scaling import settled_tile, tile_particles  # noqa: E402

FROUDE = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.2, 0.4, 0.7, 1.0, 1.5, 2.5)
QUICK_FROUDE = (1e-2, 2.5)
COLUMNS = ("froude", "omega", "rpm", "regime", "mellmann", "agrees", "angle", "angle_std", "bend", "thickness",
           "thickness_diameters", "surface_speed", "flowing_fraction", "free_flight_share", "thrown_share", "carried_share",
           "bed_share", "snapshots", "simulated_seconds", "wall_seconds")
COLORS = dict(slumping="tab:purple", rolling="tab:blue", cascading="tab:green", cataracting="tab:orange",
              centrifuging="tab:red", slipping="tab:gray")


def _shown(path) -> str:
    """A scene path as the report shows it: relative to the project when inside it."""
    root = Path(__file__).resolve().parents[1]
    try:
        return str(Path(path).resolve().relative_to(root))
    except ValueError:
        return str(path)


def run_point(scene_path, overrides, tile, froude: float, args, log) -> tuple[dict, dict]:
    scene = load_scene(scene_path, overrides)
    tile_particles(scene, tile)
    sim = simulation_for(scene, scene.builder.finalize(args.device or scene.settings.device, check_overlaps=False))
    spec, g = scene.drum.spec, float(np.linalg.norm(scene.settings.gravity))
    omega = math.sqrt(froude * g / spec.radius)
    for wall in scene.drum.rotating_walls:
        sim.set_wall_motion(wall, (0.0, 0.0, 0.0), spec.axis * omega)
    spin_up = math.radians(args.spin_up + (360.0 if froude >= 0.1 else 0.0)) / omega
    window = max(math.radians(args.window) / omega, 0.5)
    started = time.perf_counter()
    sim.step(max(1, int(round(max(spin_up, 0.2) / sim.dt))))
    every = max(1, int(round(window / args.samples / sim.dt)))
    radii = sim.model.initial["radius"]  # (stable-id order, as particle_state)
    snapshots, last = [], None
    for _ in range(args.samples):
        sim.step(every)
        state = sim.particle_state()
        snapshots.append(snapshot_measures(state["position"], state["velocity"], radii, sim.contact_counts(),
                                           spec.axis, scene.settings.gravity, spec.center, omega, spec.radius))
        last = state
    summary = summarize(snapshots, omega, spec.radius)
    regime = classify_regime(summary)
    expected = mellmann_regimes(froude)
    row = dict(froude=froude, omega=omega, rpm=omega * 30.0 / math.pi, regime=regime, mellmann="/".join(expected),
               agrees=regime in expected, thickness_diameters=summary["thickness"] / (2.0 * float(radii.mean())),
               simulated_seconds=sim.time, wall_seconds=time.perf_counter() - started,
               **{k: summary[k] for k in ("angle", "angle_std", "bend", "thickness", "surface_speed", "flowing_fraction",
                                          "free_flight_share", "thrown_share", "carried_share", "bed_share",
                                          "snapshots")})
    log(f"    Fr {froude:<7g} {row['rpm']:7.2f} rpm  {regime:<12} (Mellmann: {row['mellmann']})  angle "
        f"{row['angle']:5.1f} +- {row['angle_std']:4.1f} deg  layer {row['thickness_diameters']:4.1f} d  "
        f"flying {row['free_flight_share']:.3f}  thrown {row['thrown_share']:.3f}  carried {row['carried_share']:.3f}  {row['wall_seconds']:.0f} s")
    picture = dict(position=last["position"], speed=np.linalg.norm(last["velocity"], axis=1), radius=radii,
                   omega=omega, regime=regime)
    row["series"] = {key: [s[key] for s in snapshots] for key in ("angle", "surface_speed", "thickness",
                                                                  "free_flight_share", "thrown_share", "carried_share")}
    return row, picture


def _mellmann_rows(ax) -> list[str]:
    """Mellmann's ranges, one row each (they overlap); returns the row labels, bottom up."""
    names = list(MELLMANN_FROUDE_RANGES)
    for y, name in enumerate(names):
        low, high = MELLMANN_FROUDE_RANGES[name]
        low, high = max(low, 1e-7), min(high, 1e3)
        ax.barh(y, high - low, left=low, height=0.7, color=COLORS[name], alpha=0.45)
    return names


def plot_angle(path, rows, label) -> None:
    plt = pyplot()
    figure, ax = plt.subplots(figsize=(7, 4.2))
    for row in rows:
        if row["regime"] == "centrifuging":
            continue  # no bed, no surface
        ax.errorbar(row["froude"], row["angle"], yerr=row["angle_std"], fmt="o", color=COLORS[row["regime"]],
                    capsize=3)
    for name in REGIMES:
        ax.plot([], [], "o", color=COLORS[name], label=name)
    ax.set_xscale("log")
    ax.set_xlabel("Froude number  omega^2 R / g")
    ax.set_ylabel("dynamic angle of repose (deg)")
    ax.set_title(f"Free-surface angle against Froude number ({label})", fontsize=9)
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.legend(fontsize=7, loc="upper left")
    save_figure(figure, path)


def plot_map(path, rows, label) -> None:
    plt = pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True, gridspec_kw=dict(height_ratios=(3, 1.6)))
    froude = np.array([r["froude"] for r in rows])
    for key, style in (("free_flight_share", "o-"), ("thrown_share", "v-"), ("carried_share", "s-"),
                       ("flowing_fraction", "^-")):
        top.plot(froude, [r[key] for r in rows], style, label=key.replace("_", " "))
    twin = top.twinx()
    twin.plot(froude, [r["thickness_diameters"] for r in rows], "kd--", label="active layer (diameters)")
    twin.set_ylabel("active layer thickness (grain diameters)")
    top.set_ylabel("share / fraction")
    top.set_xscale("log")
    top.legend(fontsize=7, loc="upper left")
    twin.legend(fontsize=7, loc="center left")
    top.set_title(f"Drum regimes against Froude number ({label})", fontsize=9)
    names = _mellmann_rows(bottom)
    for row in rows:  # each run in the row of the regime it was classified as
        bottom.scatter(row["froude"], names.index(row["regime"]), color="k", s=25, zorder=3)
    bottom.set_yticks(range(len(names)), names, fontsize=7)
    bottom.set_ylim(-0.6, len(names) - 0.4)
    bottom.set_title("bars: Mellmann (2001) ranges; dots: the regime measured at each Froude number", fontsize=8)
    bottom.set_xlabel("Froude number  omega^2 R / g")
    bottom.set_xlim(froude.min() / 2, froude.max() * 2)
    save_figure(figure, path)


def plot_sections(path, rows, pictures, axis, gravity, center, drum_radius) -> None:
    plt = pyplot()
    columns = min(5, len(rows))
    lines = math.ceil(len(rows) / columns)
    figure, axes = plt.subplots(lines, columns, figsize=(2.4 * columns, 2.5 * lines), squeeze=False)
    side, up = transverse_frame(axis, gravity)
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, row, picture in zip(axes.flat, rows, pictures):
        relative = picture["position"] - np.asarray(center)
        scale = max(picture["omega"] * drum_radius, 1e-9)
        ax.scatter(relative @ side, relative @ up, s=4, c=np.clip(picture["speed"] / scale, 0, 3), cmap="viridis",
                   vmin=0, vmax=3)
        ax.add_patch(plt.Circle((0, 0), drum_radius, fill=False, lw=0.8))
        ax.set_aspect("equal")
        ax.set_xlim(-1.05 * drum_radius, 1.05 * drum_radius)
        ax.set_ylim(-1.05 * drum_radius, 1.05 * drum_radius)
        ax.set_title(f"Fr {row['froude']:g}: {row['regime']}", fontsize=8)
    figure.suptitle("Last snapshot of each run down the axis (colour: speed / wall speed, 0-3)", fontsize=9)
    save_figure(figure, path)


def report(path, rows, meta) -> None:
    out = io.StringIO()
    out.write(f"# Drum regimes against the Froude number\n\nDevice: {meta['device']}. Command: `{meta['command']}`.\n"
              f"Scene: `{meta['scene']}` {' '.join(meta['overrides'])}: drum radius {meta['radius']:g} m, "
              f"{meta['particles']} grains of {meta['diameter'] * 1e3:g} mm, fill {meta['fill']:g}, friction "
              f"{meta['friction']}, wall {meta['wall']}. Each run starts from the same settled bed; snapshots over "
              f"{meta['window']:g} degrees of rotation after a spin-up (see the tool's docstring; measures and "
              f"thresholds: `warpdem/analysis/regimes.py`, {REGIME_RULES}).\n\n")
    out.write("| Fr | rpm | regime | Mellmann 2001 | angle (deg) | bend (deg) | active layer (d) | surface flowing "
              "| free flight | thrown | carried |\n| ---: | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for r in rows:
        bed = r["regime"] != "centrifuging"  # a centrifuged ring has no free surface to measure
        angle = f"{r['angle']:.1f} +- {r['angle_std']:.1f}" if bed else "-"
        bend = f"{r['bend']:.1f}" if bed else "-"
        out.write(f"| {r['froude']:g} | {r['rpm']:.2f} | {r['regime']} | {r['mellmann']} | {angle} | {bend} | "
                  f"{r['thickness_diameters']:.1f} | "
                  f"{r['flowing_fraction']:.2f} | {r['free_flight_share']:.3f} | {r['thrown_share']:.3f} | "
                  f"{r['carried_share']:.3f} |\n")
    agree = sum(r["agrees"] for r in rows)
    out.write(f"\nMeasured regime inside Mellmann's range(s) for its Froude number: {agree} of {len(rows)}.\n")
    centrifuging = [r["froude"] for r in rows if r["regime"] == "centrifuging"]
    out.write("\nCritical speed: omega_c = sqrt(g / R) is Fr = 1. " + (
        f"Here centrifuging is first classified at Fr = {min(centrifuging):g}." if centrifuging else
        "No run centrifuged.") + "\n")
    write_atomic(path, out.getvalue().encode())


def merge_reports(folders, out: Path, argv) -> int:
    """Rows of earlier runs of the same scene (their own cross-section pictures stay with them)."""
    import json

    documents = []
    for folder in folders:
        try:
            documents.append(json.loads((folder / "drum_regimes.json").read_text()))
        except (OSError, ValueError) as error:
            print(f"error: {folder / 'drum_regimes.json'}: {error}", file=sys.stderr)
            return 2
    rows = sorted((row for d in documents for row in d["rows"]), key=lambda r: r["froude"])
    for row in rows:
        row["regime"] = classify_regime(row)
        row["agrees"] = row["regime"] in mellmann_regimes(row["froude"])
    meta = dict(documents[0], command="python tools/drum_regimes.py " + " ".join(argv or sys.argv[1:]),
                merged=[str(f) for f in folders])
    meta.pop("rows", None)
    meta["device"] = " + ".join(sorted({d["device"] for d in documents}))
    write_csv(out / "drum_regimes.csv", COLUMNS, rows)
    write_json(out / "drum_regimes.json", dict(meta, rules=REGIME_RULES, rows=rows))
    plot_angle(out / "angle_vs_froude.png", rows, meta["device"])
    plot_map(out / "regime_map.png", rows, meta["device"])
    report(out / "drum_regimes.md", rows, meta)
    print(f"outputs in {out}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene", nargs="?", default=str(Path(__file__).resolve().parents[1] / "scenes" /
                                                        "rotating_drum.toml"))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--froude", default=None, help="comma-separated Froude numbers")
    parser.add_argument("--spin-up", type=float, default=90.0, help="degrees of rotation before measuring")
    parser.add_argument("--window", type=float, default=180.0, help="degrees of rotation measured")
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--device", default=None)
    parser.add_argument("--out", default="runs/drum_regimes")
    parser.add_argument("--quick", action="store_true", help="two Froude numbers, short windows (CI)")
    parser.add_argument("--report-from", nargs="+", metavar="DIR", default=None,
                        help="no runs: merge the drum_regimes.json of earlier runs (e.g. two device calls), "
                             "classify them again with the current rules and write the tables and plots")
    args = parser.parse_args(argv)
    if args.report_from:
        return merge_reports([Path(d) for d in args.report_from], Path(args.out), argv)
    if args.quick:
        args.spin_up, args.window, args.samples = 20.0, 30.0, 4
    froude = QUICK_FROUDE if args.quick else FROUDE
    if args.froude:
        try:
            froude = tuple(float(f) for f in args.froude.split(","))
        except ValueError:
            raise SystemExit(f"--froude {args.froude!r}: must be comma-separated numbers") from None
        if not all(f > 0 for f in froude):
            raise SystemExit("--froude: every Froude number must be > 0")
    overrides = list(args.set) + ([f'simulation.device="{args.device}"'] if args.device else [])
    log = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    try:
        scene = load_scene(args.scene, overrides)
        if scene.drum is None:
            raise WarpdemError(f"{args.scene}: drum_regimes needs a scene with a [drum]")
        log(f"settling the drum ({scene.drum.spec.radius:g} m radius) once ...")
        tile = settled_tile(args.scene, overrides, scene.drum.spec.length, args.device)
        rows, pictures = [], []
        for k, fr in enumerate(froude):
            log(f"[{k + 1}/{len(froude)}] Fr = {fr:g}")
            row, picture = run_point(args.scene, overrides, tile, fr, args, log)
            rows.append(row)
            pictures.append(picture)
    except WarpdemError as error:
        log(f"error: {error}")
        return 2
    out = Path(args.out)
    spec = scene.drum.spec
    device = resolve_device(args.device or scene.settings.device)
    material = scene.builder.materials[spec.species[0].material]
    meta = dict(device=describe_device(device), command="python tools/drum_regimes.py " + " ".join(argv or sys.argv[1:]),
                scene=_shown(args.scene), overrides=overrides, radius=spec.radius, particles=len(tile["radius"]),
                diameter=2.0 * float(np.mean(tile["radius"])), fill=spec.fill_fraction,
                friction=material.friction, wall=spec.wall, window=args.window)
    write_csv(out / "drum_regimes.csv", COLUMNS, rows)
    write_json(out / "drum_regimes.json", dict(meta, rules=REGIME_RULES, rows=rows))
    plot_angle(out / "angle_vs_froude.png", rows, meta["device"])
    plot_map(out / "regime_map.png", rows, meta["device"])
    plot_sections(out / "cross_sections.png", rows, pictures, spec.axis, scene.settings.gravity, spec.center, spec.radius)
    report(out / "drum_regimes.md", rows, meta)
    log(f"outputs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
