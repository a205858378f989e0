"""A flighted drum over its rotation speed: how much of the bed its lifters hold, how much is in
the air, and the shape of the curtain the lifters shower.

    python tools/flighted_drum.py [scenes/flighted_drum.toml] [--rpm 10,20,30,40] [--set KEY=VALUE ...]
        [--spin-up 0.5] [--window 0.5] [--samples 12] [--device cpu] [--out runs/flighted_drum]
    python tools/flighted_drum.py --report --out runs/flighted_drum

For each speed the scene's drum settles at rest (its first stage's min_duration), turns ``--spin-up`` revolutions, then
``--samples`` snapshots over ``--window`` revolutions give, per snapshot:

* **held in the flights**: grains in a lifter's pocket: within the lifter's height (plus a grain
  diameter) of the wall, on the lifter's leading side within the angle the height subtends there,
  above the drum's centre (a lifter that has risen out of the bed), and moving with the wall (their
  velocity within 25 % of omega R of the wall's there);
* **airborne**: grains with no contact at that step (the curtain, and grains bouncing on the bed);
* the positions of the airborne grains in the cross-section, summed over the snapshots: the
  curtain's shape (an image per speed).

Each speed's numbers go to OUT/rpm_N.json as it ends (a sweep cut short keeps them); then
flighted_drum.json and flighted_drum.png: the shares against the speed (and the Froude number
omega^2 R / g), and the curtains. A physical run: every speed is a full simulation of the scene.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warpdem.io.files import write_json  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402
from warpdem.run.runner import turn_drum  # noqa: E402
from warpdem.run.scene_runs import model_for, simulation_for  # noqa: E402
from warpdem.scene.drum import drum_frame  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402

BINS = 80


def held_in_flights(position, velocity, spec, up, side, angle: float) -> np.ndarray:
    """Which grains a lifter holds (module docstring), with the drum turned by ``angle`` (rad)."""
    lifters = spec.lifters
    offset = position - spec.center
    across = offset - np.outer(offset @ spec.axis, spec.axis)
    rho = np.linalg.norm(across, axis=1)
    # From up, towards axis x up: the way the wall moves at the top for omega > 0 (the lifters'
    # tangential, warpdem.scene.meshes.lifter_meshes); lifter k then sits at 2 pi k / count + angle.
    phi = np.arctan2(-(across @ side), across @ up)
    omega = spec.angular_speed
    wall_velocity = np.cross(omega * spec.axis, across)
    with_wall = np.linalg.norm(velocity - wall_velocity, axis=1) < 0.25 * abs(omega) * spec.radius
    diameter = max(s.diameter for s in spec.species)
    pocket = (lifters["height"] + diameter) / spec.radius  # the angle the height subtends at the wall
    near_wall = rho > spec.radius - lifters["height"] - diameter
    lead = 1.0 if omega >= 0 else -1.0
    in_pocket = np.zeros(len(position), dtype=bool)
    for k in range(lifters["count"]):
        face = angle + 2.0 * math.pi * k / lifters["count"] + lead * 0.5 * lifters["thickness"] / spec.radius
        ahead = lead * ((phi - face + math.pi) % (2.0 * math.pi) - math.pi)
        in_pocket |= (ahead > 0) & (ahead < pocket)
    above = across @ up > 0.0
    return near_wall & in_pocket & above & with_wall


def one_speed(args, rpm: float) -> dict:
    scene = load_scene(args.scene, [*args.set, f"drum.rpm={rpm}"])
    sim = simulation_for(scene, model_for(scene, args.device or scene.settings.device))
    spec = scene.drum.spec
    up, side = drum_frame(spec.axis, np.asarray(scene.settings.gravity))
    started = time.perf_counter()
    settle = scene.stages[0]
    sim.step(sim.steps_for(getattr(settle, "min_duration", 0.2) or 0.2))
    turn_drum(sim, scene.drum, True)
    revolution = 2.0 * math.pi / abs(spec.angular_speed)
    start_time = sim.time
    sim.step(sim.steps_for(args.spin_up * revolution))
    every = max(1, sim.steps_for(args.window * revolution / args.samples))
    held, airborne = [], []
    curtain = np.zeros((BINS, BINS))
    edges = np.linspace(-spec.radius, spec.radius, BINS + 1)
    bed = np.zeros((BINS, BINS))
    for _ in range(args.samples):
        sim.step(every)
        state = sim.particle_state()
        angle = spec.angular_speed * (sim.time - start_time)
        counts = sim.contact_counts()  # (by stable id, as particle_state)
        flying = counts == 0
        in_flights = held_in_flights(state["position"], state["velocity"], spec, up, side, angle)
        held.append(float(in_flights.mean()))
        airborne.append(float(flying.mean()))
        offset = state["position"] - spec.center
        x, z = offset @ side, offset @ up
        curtain += np.histogram2d(z[flying], x[flying], bins=[edges, edges])[0]
        bed += np.histogram2d(z, x, bins=[edges, edges])[0]
    g = float(np.linalg.norm(scene.settings.gravity))
    row = dict(rpm=rpm, froude=spec.angular_speed ** 2 * spec.radius / g, grains=sim.particle_count,
               held=float(np.mean(held)), held_std=float(np.std(held)), airborne=float(np.mean(airborne)),
               airborne_std=float(np.std(airborne)), samples=args.samples, dt=sim.dt,
               wall_seconds=time.perf_counter() - started, curtain=curtain.tolist(), bed=bed.tolist(),
               radius=spec.radius, lifters=spec.lifters, device=str(sim.device))
    print(f"{rpm:g} rpm (Fr {row['froude']:.3f}): held in flights {100 * row['held']:.1f} %, airborne "
          f"{100 * row['airborne']:.1f} % ({row['wall_seconds']:.0f} s)", file=sys.stderr, flush=True)
    return row


def report(out: Path) -> None:
    rows = sorted((json.loads(p.read_text()) for p in out.glob("rpm_*.json")), key=lambda r: r["rpm"])
    if not rows:
        print(f"{out}: no rpm_*.json yet", file=sys.stderr)
        return
    write_json(out / "flighted_drum.json", [{k: v for k, v in r.items() if k not in ("curtain", "bed")} for r in rows])
    plt = pyplot()
    fig = plt.figure(figsize=(3.0 * (len(rows) + 1.4), 3.4))
    grid = fig.add_gridspec(1, len(rows) + 1, width_ratios=[1.4] + [1.0] * len(rows))
    ax = fig.add_subplot(grid[0])
    rpm = [r["rpm"] for r in rows]
    ax.errorbar(rpm, [100 * r["held"] for r in rows], yerr=[100 * r["held_std"] for r in rows], marker="o",
                capsize=3, label="held in the flights")
    ax.errorbar(rpm, [100 * r["airborne"] for r in rows], yerr=[100 * r["airborne_std"] for r in rows],
                marker="s", capsize=3, label="airborne (no contact)")
    ax.set_xlabel("drum speed (rpm)")
    ax.set_ylabel("share of the bed (%)")
    ax.legend(fontsize=8)
    top = ax.secondary_xaxis("top", functions=(lambda n, r=rows[0]["radius"]: (2 * np.pi * n / 60) ** 2 * r / 9.81,
                                               lambda f, r=rows[0]["radius"]: 60 * np.sqrt(np.maximum(f, 0) * 9.81 / r)
                                               / (2 * np.pi)))
    top.set_xlabel("Froude number")
    for k, r in enumerate(rows):
        axis = fig.add_subplot(grid[k + 1])
        radius = r["radius"]
        extent = [-radius, radius, -radius, radius]
        axis.imshow(np.log1p(np.asarray(r["bed"])), origin="lower", extent=extent, cmap="Greys", alpha=0.5)
        curtain = np.ma.masked_equal(np.asarray(r["curtain"]), 0)
        axis.imshow(curtain, origin="lower", extent=extent, cmap="plasma")
        axis.add_patch(plt.Circle((0, 0), radius, fill=False, color="k", lw=0.8))
        axis.set_title(f"{r['rpm']:g} rpm: curtain", fontsize=9)
        axis.set_xticks([])
        axis.set_yticks([])
    save_figure(fig, out / "flighted_drum.png")
    for r in rows:
        print(f"{r['rpm']:g} rpm, Fr {r['froude']:.3f}: held {100 * r['held']:.1f} +- {100 * r['held_std']:.1f} %, "
              f"airborne {100 * r['airborne']:.1f} +- {100 * r['airborne_std']:.1f} %")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(ROOT / "scenes" / "flighted_drum.toml"))
    parser.add_argument("--rpm", default="10,20,30,40")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--spin-up", type=float, default=0.5, help="revolutions")
    parser.add_argument("--window", type=float, default=0.5, help="revolutions")
    parser.add_argument("--samples", type=int, default=12)
    parser.add_argument("--device", default=None)
    parser.add_argument("--report", action="store_true")
    parser.add_argument("--out", default="runs/flighted_drum")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if not args.report:
        out.mkdir(parents=True, exist_ok=True)
        for rpm in (float(v) for v in args.rpm.split(",")):
            write_json(out / f"rpm_{rpm:g}.json", one_speed(args, rpm))
    report(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
