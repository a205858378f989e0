"""warpdem against LIGGGHTS 3.8 (Debian's ``liggghts``) on identical Hertz-Mindlin impacts.

    python tools/peers/compare_liggghts.py [--steps-per-contact 2000] [--out runs/compare_liggghts]
    python tools/peers/compare_liggghts.py --extrapolate DIR_2000 DIR_8000 DIR_32000 [--out DIR]

Two equal spheres meet with a normal and a tangential relative velocity and spins, in LIGGGHTS
(``pair_style gran model hertz tangential history``, its damping from the restitution,
``fix nve/sphere``: velocity Verlet) and in warpdem (``normal_model = "hertz"``, the ``verlet``
integrator, the same time step), then fly apart; the same with rolling resistance
(LIGGGHTS ``rolling_friction cdt`` against warpdem's ``rolling_model = "constant"``), and an
oblique impact on a plane (``fix wall/gran``). Compared: each sphere's velocity and spin after
the contact, to the digits they share (the issue asks 4). Both step a contact in
``--steps-per-contact`` steps, so that neither integrator's step error shows at that precision.
warpdem runs each case twice: with ``tangential_convention = "liggghts"`` (LIGGGHTS' variant of
the tangential spring, the like-for-like comparison) and with its default ("lammps").

Writes compare_liggghts.json and .md (the cases, each quantity from both codes, the relative
difference) into --out; needs ``liggghts`` on the PATH (``apt-get install liggghts``).

Both integrators are first order in the tangential history where a contact sticks and slips
(each takes a step's slip at a different velocity: warpdem's verlet at v + a dt, LIGGGHTS'
nve/sphere at v + a dt / 2), so such quantities converge slowly onto the law. ``--extrapolate``
reads two or three earlier runs' JSON at step counts a factor r apart and extrapolates each
code's value to dt -> 0 (Richardson, order 1: Q_0 = Q_f + (Q_f - Q_c) / (r - 1)); with three
runs it also reports each code's observed order, log(|Q_m - Q_c| / |Q_f - Q_m|) / log r, where
the differences stand above float32 round-off. Writes compare_liggghts_extrapolated.json/.md.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from warpdem import SceneBuilder, Simulation  # noqa: E402
from warpdem.io.files import write_atomic, write_json  # noqa: E402

GLASS = dict(youngs_modulus=6.3e7, poisson_ratio=0.25, density=2500.0)
RADIUS = 0.002

CASES = {
    "pair, e = 0.5, mu = 0.3": dict(wall=False, restitution=0.5, friction=0.3, rolling=0.0,
                                    a=dict(v=(0.5, 0.2, 0.0), w=(0.0, 0.0, 30.0)),
                                    b=dict(v=(-0.5, -0.1, 0.0), w=(0.0, 0.0, -10.0))),
    "pair, e = 0.9, mu = 0.5, rolling cdt 0.1": dict(wall=False, restitution=0.9, friction=0.5, rolling=0.1,
                                                     a=dict(v=(0.3, 0.05, 0.0), w=(0.0, 0.0, 80.0)),
                                                     b=dict(v=(-0.3, 0.0, 0.0), w=(0.0, 0.0, 0.0))),
    "sphere on a plane, 30 deg, e = 0.7, mu = 0.2": dict(wall=True, restitution=0.7, friction=0.2, rolling=0.0,
                                                         a=dict(v=(0.25, -0.433, 0.0), w=(0.0, 0.0, 0.0))),
    # the same two without damping (e = 1): where the codes' tangential caps agree (docstring)
    "pair, e = 1, mu = 0.3": dict(wall=False, restitution=1.0, friction=0.3, rolling=0.0,
                                  a=dict(v=(0.5, 0.2, 0.0), w=(0.0, 0.0, 30.0)),
                                  b=dict(v=(-0.5, -0.1, 0.0), w=(0.0, 0.0, -10.0))),
    "sphere on a plane, 30 deg, e = 1, mu = 0.2": dict(wall=True, restitution=1.0, friction=0.2, rolling=0.0,
                                                       a=dict(v=(0.25, -0.433, 0.0), w=(0.0, 0.0, 0.0))),
}


def hertz_time(wall: bool) -> float:
    """The elastic Hertz contact time (s) of the cases' impacts, taken at 0.5 m/s (the cases'
    speeds are about that). The plane is of the grains' material, so E* is the same for both."""
    e, nu, rho = GLASS["youngs_modulus"], GLASS["poisson_ratio"], GLASS["density"]
    e_star = e / (2 * (1 - nu**2))
    m = rho * 4 / 3 * math.pi * RADIUS**3
    m_star, r_star = (m, RADIUS) if wall else (m / 2, RADIUS / 2)
    return 2.868 * (m_star**2 / (r_star * e_star**2 * 0.5)) ** 0.2


def positions(case):
    gap = 1e-6
    if case["wall"]:
        return [(0.0, RADIUS + gap, 0.0)]
    return [(-(RADIUS + gap / 2), 0.0, 0.0), (RADIUS + gap / 2, 0.0, 0.0)]


def run_warpdem(case, dt: float, steps: int, convention: str) -> np.ndarray:
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    rolling = dict(rolling_model="constant", rolling_friction=case["rolling"]) if case["rolling"] else {}
    b.add_material("glass", normal_model="hertz", restitution=case["restitution"], friction=case["friction"],
                   tangential_convention=convention, **GLASS, **rolling)
    bodies = [case["a"]] + ([] if case["wall"] else [case["b"]])
    for x, body in zip(positions(case), bodies):
        b.add_particle("glass", RADIUS, x, velocity=body["v"], angular_velocity=body["w"])
    if case["wall"]:
        b.add_plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), "glass")
    sim = Simulation(b.finalize("cpu"), integrator="verlet", dt=dt, event_correction=False, track_orientation=False)
    sim.step(steps)
    state = sim.particle_state()
    return np.concatenate([state["velocity"], state["angular_velocity"]], axis=1).astype(np.float64)


DECK = """
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
region domain block -0.05 0.05 -0.05 0.05 -0.05 0.05 units box
create_box 1 domain
neighbor 0.0005 bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype {E}
fix m2 all property/global poissonsRatio peratomtype {nu}
fix m3 all property/global coefficientRestitution peratomtypepair 1 {e}
fix m4 all property/global coefficientFriction peratomtypepair 1 {mu}
fix m5 all property/global coefficientRollingFriction peratomtypepair 1 {mu_r}
pair_style gran model hertz tangential history {rolling}
pair_coeff * *
{wall}
timestep {dt}
{atoms}
fix integrate all nve/sphere
run {steps}
{prints}
"""


def run_liggghts(case, dt: float, steps: int, work: Path) -> np.ndarray:
    bodies = [case["a"]] + ([] if case["wall"] else [case["b"]])
    atoms = []
    for k, (x, body) in enumerate(zip(positions(case), bodies), start=1):
        atoms.append(f"create_atoms 1 single {x[0]:.17g} {x[1]:.17g} {x[2]:.17g}")
        atoms.append(f"set atom {k} diameter {2 * RADIUS:.17g} density {GLASS['density']:.17g} "
                     f"vx {body['v'][0]:.17g} vy {body['v'][1]:.17g} vz {body['v'][2]:.17g} "
                     f"omegax {body['w'][0]:.17g} omegay {body['w'][1]:.17g} omegaz {body['w'][2]:.17g}")
    wall = ("fix floor all wall/gran model hertz tangential history {} primitive type 1 yplane 0.0".format(
        "rolling_friction cdt" if case["rolling"] else "") if case["wall"] else "")
    prints = []
    for k in range(1, len(bodies) + 1):
        for q in ("vx", "vy", "vz", "omegax", "omegay", "omegaz"):
            prints.append(f"variable {q}{k} equal {q}[{k}]")
        prints.append(f'print "ATOM {k} ' + " ".join(f"${{{q}{k}}}" for q in ("vx", "vy", "vz", "omegax", "omegay",
                                                                              "omegaz")) + '"')
    deck = DECK.format(E=GLASS["youngs_modulus"], nu=GLASS["poisson_ratio"], e=case["restitution"],
                       mu=case["friction"], mu_r=case["rolling"], rolling="rolling_friction cdt" if case["rolling"]
                       else "", wall=wall, dt=dt, atoms="\n".join(atoms), steps=steps, prints="\n".join(prints))
    (work / "in.impact").write_text(deck)
    result = subprocess.run(["liggghts", "-in", "in.impact", "-echo", "none", "-log", "log.impact"], cwd=work,
                            capture_output=True, text=True, timeout=600)
    if result.returncode != 0:
        raise RuntimeError(f"liggghts failed ({result.returncode}): {result.stdout[-2000:]}{result.stderr[-2000:]}")
    rows = [line.split()[2:] for line in result.stdout.splitlines() if re.match(r"^ATOM \d+ ", line)]
    return np.array(rows, dtype=np.float64)


def observed_order(coarse: float, middle: float, fine: float, ratio: float, scale: float):
    """The convergence order three runs show, or None where their differences are round-off."""
    first, second = abs(middle - coarse), abs(fine - middle)
    if min(first, second) < 1e-6 * scale:  # float32 state: differences below this are noise
        return None
    return math.log(first / second) / math.log(ratio)


def extrapolate(folders: list[Path], out: Path) -> int:
    """Richardson-extrapolate each code's impacts to dt -> 0 from runs at several step counts."""
    runs = []
    for folder in folders:
        path = folder / "compare_liggghts.json"
        if not path.is_file():
            print(f"compare_liggghts: {path}: no such file (run this tool with --out {folder} first)",
                  file=sys.stderr)
            return 2
        runs.append(json.loads(path.read_text()))
    runs.sort(key=lambda run: run["steps_per_contact"])
    steps = [run["steps_per_contact"] for run in runs]
    ratios = {round(b / a, 6) for a, b in zip(steps, steps[1:])}
    if len(runs) < 2 or len(ratios) != 1 or min(ratios) <= 1.0:
        print(f"compare_liggghts: --extrapolate needs 2 or 3 runs at step counts a constant factor apart, got "
              f"{steps}", file=sys.stderr)
        return 2
    ratio = ratios.pop()
    keys = [(r["case"], r["sphere"], r["quantity"]) for r in runs[-1]["rows"]]
    by_key = [{(r["case"], r["sphere"], r["quantity"]): r for r in run["rows"]} for run in runs]
    report = []
    lines = [f"Extrapolated to dt -> 0 (order 1) from {', '.join(f'{s:g}' for s in steps)} steps a contact; "
             "warpdem with `tangential_convention = \"liggghts\"`.", "",
             "| case | sphere | quantity | LIGGGHTS, finest | extrapolated | observed order | warpdem, finest | "
             "extrapolated | observed order | relative difference, finest | extrapolated |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in keys:
        rows = [table.get(key) for table in by_key]
        if any(row is None for row in rows):
            continue
        entry = dict(case=key[0], sphere=key[1], quantity=key[2])
        cells = []
        scale = max(abs(rows[-1]["liggghts"]), 1e-9 if key[2].startswith("v") else 1e-6)
        for code in ("liggghts", "warpdem"):
            values = [row[code] for row in rows]
            limit = values[-1] + (values[-1] - values[-2]) / (ratio - 1.0)
            order = observed_order(*values[-3:], ratio, scale) if len(values) >= 3 else None
            entry[code] = dict(values=values, extrapolated=limit, observed_order=order)
            cells += [f"{values[-1]:.7g}", f"{limit:.7g}", "-" if order is None else f"{order:.2f}"]
        finest = abs(entry["warpdem"]["values"][-1] - entry["liggghts"]["values"][-1]) / scale
        limit_difference = abs(entry["warpdem"]["extrapolated"] - entry["liggghts"]["extrapolated"]) / scale
        entry.update(relative_difference_finest=finest, relative_difference_extrapolated=limit_difference)
        report.append(entry)
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(cells[:3]) + " | " + " | ".join(cells[3:])
                     + f" | {finest:.1e} | {limit_difference:.1e} |")
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "compare_liggghts_extrapolated.json", dict(steps_per_contact=steps, ratio=ratio, rows=report))
    write_atomic(out / "compare_liggghts_extrapolated.md", ("\n".join(lines) + "\n").encode())
    worst = max(r["relative_difference_extrapolated"] for r in report)
    worst_finest = max(r["relative_difference_finest"] for r in report)
    print(f"{len(report)} quantities: worst relative difference {worst_finest:.2e} at {steps[-1]:g} steps a contact, "
          f"{worst:.2e} extrapolated to dt -> 0: {out / 'compare_liggghts_extrapolated.md'}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps-per-contact", type=float, default=2000.0)
    parser.add_argument("--out", default=None, help="default runs/compare_liggghts")
    parser.add_argument("--extrapolate", nargs="+", metavar="DIR", default=None,
                        help="earlier runs' folders (2 or 3, step counts a constant factor apart): "
                             "extrapolate to dt -> 0 instead of running")
    args = parser.parse_args(argv)
    if args.extrapolate:
        return extrapolate([Path(f) for f in args.extrapolate], Path(args.out or args.extrapolate[-1]))
    args.out = args.out or "runs/compare_liggghts"
    if shutil.which("liggghts") is None:
        print("compare_liggghts: no liggghts on the PATH (apt-get install liggghts)", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = []
    lines = ["| case | sphere | quantity | LIGGGHTS | warpdem, `tangential_convention = \"liggghts\"` | relative "
             "difference | warpdem, default (`\"lammps\"`) | relative difference |", "|---|---|---|---|---|---|---|---|"]
    for name, case in CASES.items():
        contact = hertz_time(case["wall"])
        dt = contact / args.steps_per_contact
        steps = int(3.0 * contact / dt) + int(2e-6 / 0.2 / dt)  # the contact, and the approach across the gap
        with tempfile.TemporaryDirectory() as work:
            theirs = run_liggghts(case, dt, steps, Path(work))
        same = run_warpdem(case, dt, steps, "liggghts")
        default = run_warpdem(case, dt, steps, "lammps")
        for k in range(len(same)):
            for q, name_q in enumerate(("v_x", "v_y", "v_z", "w_x", "w_y", "w_z")):
                a, b, c = float(theirs[k, q]), float(same[k, q]), float(default[k, q])
                scale = max(abs(a), 1e-9 if q < 3 else 1e-6)
                if abs(a) < 1e-12 and abs(b) < 1e-12:
                    continue
                diff, diff_default = abs(b - a) / scale, abs(c - a) / scale
                report.append(dict(case=name, sphere=k, quantity=name_q, liggghts=a, warpdem=b, relative_difference=diff,
                                   warpdem_default=c, relative_difference_default=diff_default))
                lines.append(f"| {name} | {k} | {name_q} | {a:.7g} | {b:.7g} | {diff:.1e} | {c:.7g} | {diff_default:.1e} |")
        print(f"{name}: dt {dt:.3g} s, {steps} steps", file=sys.stderr)
    write_json(out / "compare_liggghts.json", dict(steps_per_contact=args.steps_per_contact, rows=report))
    write_atomic(out / "compare_liggghts.md", ("\n".join(lines) + "\n").encode())
    worst = max(r["relative_difference"] for r in report)
    worst_default = max(r["relative_difference_default"] for r in report)
    print(f"{len(report)} quantities, worst relative difference {worst:.2e} in LIGGGHTS' tangential convention, "
          f"{worst_default:.2e} in warpdem's default: {out / 'compare_liggghts.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
