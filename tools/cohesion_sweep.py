"""The cohesive drum over its surface energy: dynamic angle and unevenness of the bed's surface.

    python tools/cohesion_sweep.py [scenes/cohesive_drum.toml] [--values 0.001,0.5,1,1.5] \\
        [--revolutions 1] [--samples 20] [--set KEY=VALUE ...] [--device cpu] [--out runs/cohesion_sweep] [--quick]

For each work of adhesion w (J/m^2: ``--material``'s ``surface_energy``, the grains' by default;
the scene's pair entries, such as the wall's, stay as they are) the drum is settled (the scene's first stage), turned for one revolution to lose its start, then
measured over ``--revolutions`` more at ``--samples`` snapshots: the free surface's angle and
its residual about the fitted line over the chord (``warpdem.analysis.surface.surface_angle``;
a flat rolling bed ~0.02-0.04, a clumping one more), mean and spread. The Bond number is
the pull-off 3/2 pi w R* of two mean grains over a grain's weight.

Writes cohesion_sweep.csv, .json and .png (angle and residual against w, the Bond number on top)
and a snapshot of the last bed at each w (cohesion_sweep_beds.png).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scaling import settle  # noqa: E402
from warpdem.analysis.surface import surface_angle, transverse_frame  # noqa: E402
from warpdem.io.files import write_csv, write_json  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402
from warpdem.run.runner import turn_drum  # noqa: E402
from warpdem.run.scene_runs import simulation_for  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "cohesive_drum.toml"
COLUMNS = ("surface_energy", "bond_number", "angle_deg", "angle_std_deg", "residual", "residual_std", "samples",
           "particles", "wall_seconds")


def run_point(scene_path, w: float, args, log) -> tuple[dict, dict]:
    names = [args.material] if args.material else [s.material for s in load_scene(scene_path).drum.spec.species]
    scene = load_scene(scene_path, [*args.overrides, *(f"materials.{name}.surface_energy={w!r}" for name in set(names))])
    sim = simulation_for(scene, scene.builder.finalize(args.device, check_overlaps=False))
    started = time.perf_counter()
    settle(scene, sim)
    spec = scene.drum.spec
    turn_drum(sim, scene.drum)
    revolution = 2.0 * math.pi / spec.angular_speed
    sim.step(max(1, int(round(args.spin_up * revolution / sim.dt))))
    every = max(1, int(round(args.revolutions * revolution / args.samples / sim.dt)))
    radii = sim.model.initial["radius"]
    angles, residuals, last = [], [], None
    for _ in range(args.samples):
        sim.step(every)
        state = sim.particle_state()
        fit = surface_angle(state["position"], radii, spec.axis, scene.settings.gravity, spec.center)
        angles.append(abs(fit["angle"]))
        residuals.append(fit["relative_residual"])
        last = state
    r_mean = float(radii.mean())
    mass = scene.builder.materials[sorted(set(names))[0]].density * 4.0 / 3.0 * math.pi * r_mean**3
    bond = 1.5 * math.pi * w * (r_mean / 2.0) / (mass * float(np.linalg.norm(scene.settings.gravity)))
    row = dict(surface_energy=w, bond_number=bond, angle_deg=float(np.mean(angles)), angle_std_deg=float(np.std(angles)),
               residual=float(np.mean(residuals)), residual_std=float(np.std(residuals)), samples=args.samples,
               particles=sim.model.particle_count, wall_seconds=time.perf_counter() - started)
    log(f"  w = {w:g} J/m^2 (Bond {bond:.2f}): angle {row['angle_deg']:.1f} +- {row['angle_std_deg']:.1f} deg, "
        f"residual {row['residual']:.3f} +- {row['residual_std']:.3f}, {row['wall_seconds']:.0f} s")
    return row, dict(position=last["position"], radius=radii, spec=spec, gravity=scene.settings.gravity)


def plot(rows, beds, out: Path) -> None:
    plt = pyplot()
    figure, (angle_ax, residual_ax) = plt.subplots(1, 2, figsize=(10, 4))
    w = [r["surface_energy"] for r in rows]
    angle_ax.errorbar(w, [r["angle_deg"] for r in rows], yerr=[r["angle_std_deg"] for r in rows], fmt="o-")
    angle_ax.set_xlabel("surface energy w (J/m$^2$)")
    angle_ax.set_ylabel("dynamic angle of repose (deg)")
    residual_ax.errorbar(w, [r["residual"] for r in rows], yerr=[r["residual_std"] for r in rows], fmt="s-",
                         color="C1")
    residual_ax.set_xlabel("surface energy w (J/m$^2$)")
    residual_ax.set_ylabel("surface residual / chord (unevenness)")
    for ax in (angle_ax, residual_ax):
        top = ax.secondary_xaxis("top", functions=(lambda x, k=rows[-1]["bond_number"] / max(w[-1], 1e-12): x * k,
                                                   lambda b, k=rows[-1]["bond_number"] / max(w[-1], 1e-12): b / k))
        top.set_xlabel("Bond number")
    save_figure(figure, out / "cohesion_sweep.png")
    figure, axes = plt.subplots(1, len(beds), figsize=(3.2 * len(beds), 3.4), squeeze=False)
    for ax, row, bed in zip(axes[0], rows, beds):
        side, up = transverse_frame(bed["spec"].axis, bed["gravity"])
        relative = bed["position"] - bed["spec"].center
        ax.scatter(relative @ side, relative @ up, s=4, c="C5")
        ax.add_patch(plt.Circle((0, 0), bed["spec"].radius, fill=False, color="0.3"))
        ax.set_aspect("equal")
        ax.set_title(f"w = {row['surface_energy']:g} J/m$^2$", fontsize=9)
        ax.axis("off")
    save_figure(figure, out / "cohesion_sweep_beds.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(DEFAULT_SCENE))
    parser.add_argument("--values", default="0.001,0.5,1.0,1.5", help="surface energies w, J/m^2")
    parser.add_argument("--spin-up", type=float, default=1.0, help="revolutions before measuring")
    parser.add_argument("--revolutions", type=float, default=1.0, help="revolutions measured")
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--material", help="the material whose surface_energy is swept (default: the drum's grains')")
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE",
                        help="scene overrides, as for warpdem run")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="runs/cohesion_sweep")
    parser.add_argument("--quick", action="store_true", help="two points, a few snapshots (a smoke test)")
    args = parser.parse_args(argv)
    if args.quick:
        args.values, args.spin_up, args.revolutions, args.samples = "0.001,1.5", 0.02, 0.02, 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, beds = [], []
    print(f"cohesion sweep of {args.scene} on {args.device}", file=sys.stderr)
    for w in (float(v) for v in args.values.split(",")):
        row, bed = run_point(args.scene, w, args, lambda line: print(line, file=sys.stderr, flush=True))
        rows.append(row)
        beds.append(bed)
    write_csv(out / "cohesion_sweep.csv", COLUMNS, rows)
    write_json(out / "cohesion_sweep.json", dict(scene=str(args.scene), device=args.device, points=rows))
    plot(rows, beds, out)
    print(f"outputs in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
