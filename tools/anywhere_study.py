"""The same scenes at the origin and far from it: how much what they measure moves.

    python tools/anywhere_study.py [--code DIR] [--label NAME] [--incline] [--out runs/anywhere]
    python tools/anywhere_study.py --report runs/anywhere/float64.json runs/anywhere/float32.json \\
        --out runs/anywhere

Runs the scenes of tests/test_anywhere.py (two grains stacked on a plane: rest overlaps; an
oblique impact: restitution and rebound spin; a grain sliding to rolling: distance, speed, spin)
at the origin and translated by 10 ... 1e4 m along each axis, and writes each quantity's
relative deviation from the origin's value (NAME.json). ``--incline`` adds the stiff incline of
the same tests (k_n = 1e6 N/m, 1 s) near the origin and at 1e4 m: the steps it spent out of
contact, its acceleration and spin rate against the analytic ones. ``--code DIR`` runs another
checkout's warpdem (its tree put first on sys.path; e.g. the float32 code before issue 18: a
``git worktree`` of it, with ``warpdem/kernels`` linked to its ``kernels/``); the scenes use the
public API only. ``--report`` draws the files given into anywhere.png and anywhere.md (the
largest deviation per distance, each code a line). About 3 minutes per code (10 more with
``--incline``) on one CPU core.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

QUANTITIES = {"stack": ("wall overlap", "pair overlap"), "oblique": ("restitution", "rebound spin", "rebound speed"),
              "sliding": ("distance", "speed", "spin")}


def measure(args) -> dict:
    if args.code:  # (else the installed package)
        sys.path.insert(0, str(Path(args.code).resolve()))
    sys.path.insert(1 if args.code else 0, str(ROOT / "tests"))
    import warpdem  # noqa: F401  (the chosen tree's, imported before the tests' modules)
    from test_anywhere import CASES, DISTANCES, G, incline_run, oblique_rebound, sliding_stop, stack_overlaps

    scenes = dict(stack=stack_overlaps, oblique=oblique_rebound, sliding=sliding_stop)
    origin, refused = {}, {}
    for name, scene in list(scenes.items()):
        try:
            origin[name] = [float(v) for v in scene(np.zeros(3))]
        except Exception as error:  # noqa: BLE001 - an older code refuses what it cannot start (initial overlaps)
            refused[name] = str(error).splitlines()[0]
            del scenes[name]
            print(f"{name}: refused: {refused[name]}", file=sys.stderr, flush=True)
    rows = []
    for axis in range(3):
        for distance in DISTANCES:
            offset = np.eye(3)[axis] * distance
            for name, scene in scenes.items():
                for quantity, got, want in zip(QUANTITIES[name], scene(offset), origin[name]):
                    rows.append(dict(axis="xyz"[axis], distance=distance, scene=name, quantity=quantity,
                                     value=float(got), origin=want, deviation=abs(float(got) / want - 1.0)))
            print(f"{'xyz'[axis]} {distance:g} m: largest deviation "
                  f"{max(r['deviation'] for r in rows if r['distance'] == distance and r['axis'] == 'xyz'[axis]):.2e}",
                  file=sys.stderr, flush=True)
    inclines = []
    if args.incline and not refused:
        for case, (theta_deg, mu, offset) in CASES.items():
            theta = math.radians(theta_deg)
            touching, steps, times, along, spin, radius = incline_run(theta_deg, mu, offset)
            keep = times > 0.02
            a = 2.0 * np.polyfit(times[keep], along[keep], 2)[0]
            spin_rate = np.polyfit(times[keep], spin[keep], 1)[0]
            if "slides" in case:
                want_a, want_spin = G * (math.sin(theta) - mu * math.cos(theta)), 5.0 * mu * G * math.cos(theta) / (2 * radius)
            else:
                want_a = 5.0 / 7.0 * G * math.sin(theta)
                want_spin = want_a / radius
            inclines.append(dict(case=case, steps=steps, steps_out_of_contact=steps - touching,
                                 acceleration_error=a / want_a - 1.0, spin_rate_error=spin_rate / want_spin - 1.0))
            print(f"{case}: {steps - touching} of {steps} steps out of contact, a {inclines[-1]['acceleration_error']:+.2%}"
                  f", spin rate {inclines[-1]['spin_rate_error']:+.2%}", file=sys.stderr, flush=True)
    return dict(label=args.label, code=str(args.code or ROOT), origin=origin, rows=rows, inclines=inclines,
                refused=refused)


def report(paths, out: Path) -> None:
    from warpdem.io.plots import pyplot, save_figure

    results = [json.loads(Path(p).read_text()) for p in paths]
    plt = pyplot()
    figure, ax = plt.subplots(figsize=(6.5, 4.2))
    lines = ["# The same scenes far from the origin", "",
             "Largest relative deviation from the origin's value over the three axes and the eight quantities "
             "(rest overlaps; restitution, rebound spin and speed; sliding distance, speed, spin):", "",
             "| distance (m) | " + " | ".join(r["label"] for r in results) + " |", "|---" * (len(results) + 1) + "|"]
    distances = sorted({row["distance"] for row in results[0]["rows"]})
    worst = {}
    for result in results:
        worst[result["label"]] = [max(r["deviation"] for r in result["rows"] if r["distance"] == d) for d in distances]
        ax.loglog(distances, np.maximum(worst[result["label"]], 1e-9), "o-", label=result["label"])
    for k, d in enumerate(distances):
        lines.append(f"| {d:g} | " + " | ".join(f"{worst[r['label']][k]:.1e}" for r in results) + " |")
    for result in results:
        for name, why in result.get("refused", {}).items():
            lines.append(f"\n{result['label']}: the {name} scene was refused ({why})")
        for incline in result["inclines"]:
            lines.append(f"\n{result['label']}, stiff incline, {incline['case']}: {incline['steps_out_of_contact']} of "
                         f"{incline['steps']} steps out of contact, acceleration {incline['acceleration_error']:+.2%}, "
                         f"spin rate {incline['spin_rate_error']:+.2%} against the analytic values")
    ax.axhline(1e-3, color="k", lw=0.8, ls=":")
    ax.set_xlabel("distance of the scene from the origin (m)")
    ax.set_ylabel("largest relative deviation from the origin")
    ax.legend()
    figure.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    save_figure(figure, out / "anywhere.png")
    (out / "anywhere.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--code", default=None, help="a checkout whose warpdem to run")
    parser.add_argument("--label", default="this code")
    parser.add_argument("--incline", action="store_true")
    parser.add_argument("--report", nargs="+", default=None, metavar="JSON")
    parser.add_argument("--out", default="runs/anywhere")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.report:
        report(args.report, out)
        return 0
    result = measure(args)
    from warpdem.io.files import write_json  # the chosen tree's (measure put it first on sys.path)

    name = "".join(c if c.isalnum() else "_" for c in args.label)
    write_json(out / f"{name}.json", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
