"""Issue 18's drum over the contact laws: does gear5 at dt = "auto" settle the bed and give
velocity Verlet's dynamic angle of repose, whatever the tangential damping, restitution and
stiffness ratio; and does the same drum far from the origin give the same angle?

    python tools/drum_contact_study.py [scenes/lammps_drum.toml] [--cases issue|gammas|corners|reduced|standard|full]
        [--integrators gear5,verlet] [--far 0,0,500] [--seeds 3,4,5] [--device cuda:0]
        [--set KEY=VALUE ...] [--no-spread] [--shard K/N] [--out runs/drum_contact_study]
    python tools/drum_contact_study.py --report --out runs/drum_contact_study

Each run loads the scene (default the LAMMPS-style drum, ``scenes/lammps_drum.toml``) with the
case's ``tangential_damping_ratio``, ``restitution`` and ``tangential_stiffness_ratio`` (k_t / k_n)
for its material, dt = "auto" for its integrator, settles it for ``--settle`` s with the drum at
rest (the kinetic energy every 0.02 s: its peak, the first time it falls below 1e-6 of the peak,
and its value at the end), then turns the drum at the scene's rpm: a spin-up of ``--spin-up``
revolutions, then ``--samples`` snapshots over ``--window`` revolutions, each fitted with
``warpdem.analysis.surface.surface_angle`` (the central 60 % of the free surface). Cases:
``issue``, the scene as it is (e = 0.5, k_t/k_n = 2/7, gamma_t/gamma_n = 1/2); ``standard``, that
case and gamma_t/gamma_n in {0, 1/2, 1} x e in {0.3, 0.9} x k_t/k_n in {2/7, 1}; ``full``, e in
{0.3, 0.5, 0.9}; ``gammas``, the three gamma_t at the issue's e and k_t; ``corners``, the four
corners of e and k_t at gamma_t = gamma_n (the fastest tangential modes); ``reduced``, both. Unless
``--no-spread``, the ``issue`` case also runs once per seed with the drum centred at the origin
and at ``--far`` (the run-to-run spread, and the position's effect on it), with gear5.

Every run writes its own JSON under OUT/runs (atomically: a study cut short keeps what it has;
a run whose file exists is skipped, so a study resumes, and so is one that another process has
claimed (its ``.running`` file: remove those a killed study left); several processes may share
the runs (on one GPU), or take every N-th of them from the K-th (``--shard K/N``). ``--report`` gathers them into
drum_contact_study.csv, .json, .md and .png (kinetic energy during the settle, angle per case).
Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np


from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.analysis.surface import surface_angle  # noqa: E402
from warpdem.io.files import write_csv, write_json  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402
from warpdem.run.runner import turn_drum  # noqa: E402
from warpdem.run.scene_runs import model_for, simulation_for  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ISSUE_CASE = (0.5, 2.0 / 7.0, 0.5)  # restitution, k_t / k_n, gamma_t / gamma_n
SETTLED = 1e-6
"""The settle passes when the kinetic energy falls below this fraction of its peak."""
COLUMNS = ("integrator", "restitution", "k_t_ratio", "damping_ratio", "center", "seed", "particles", "dt",
           "steps_per_contact", "peak_kinetic", "final_kinetic", "final_ratio", "settled_at", "angle", "angle_std",
           "wall_seconds")


def cases(kind: str) -> list[tuple[float, float, float]]:
    if kind == "issue":
        return [ISSUE_CASE]
    if kind == "gammas":  # the three gamma_t at the issue's e and k_t
        return [ISSUE_CASE, (0.5, 2.0 / 7.0, 0.0), (0.5, 2.0 / 7.0, 1.0)]
    corners = [(e, kt, 1.0) for e in (0.3, 0.9) for kt in (2.0 / 7.0, 1.0)]
    if kind == "corners":  # e and k_t at their extremes, at the largest gamma_t
        return corners
    if kind == "reduced":  # every gamma_t at the issue's e and k_t, and the corners
        return cases("gammas") + corners
    restitutions = (0.3, 0.9) if kind == "standard" else (0.3, 0.5, 0.9)
    grid = list(itertools.product(restitutions, (2.0 / 7.0, 1.0), (0.0, 0.5, 1.0)))
    return [ISSUE_CASE] + [case for case in grid if case != ISSUE_CASE]


def run_name(integrator, case, center, seed) -> str:
    e, kt, gt = case
    return (f"{integrator}_e{e:g}_kt{kt:.3f}_gt{gt:g}_c{'_'.join(f'{c:g}' for c in center)}_s{seed}")


def one_run(args, integrator: str, case, center, seed: int, log) -> dict:
    e, kt, gt = case
    sets = list(args.set) + [f"simulation.integrator=\"{integrator}\"", "simulation.dt=\"auto\"", f"simulation.seed={seed}",
            f"drum.center=[{center[0]}, {center[1]}, {center[2]}]"]
    for name, material in load_scene(args.scene, args.set).builder.materials.items():
        sets += [f"materials.{name}.restitution={e}", f"materials.{name}.tangential_damping_ratio={gt}",
                 f"materials.{name}.tangential_stiffness={kt * material.normal_stiffness}"]
    scene = load_scene(args.scene, sets)
    device = args.device or scene.settings.device
    sim = simulation_for(scene, model_for(scene, device))
    spec = scene.drum.spec
    started = time.perf_counter()
    frame = max(1, int(round(0.02 / sim.dt)))
    times, kinetic = [], []
    while sim.time < args.settle - 0.5 * frame * sim.dt:
        sim.step(frame)
        times.append(sim.time)
        kinetic.append(sim.measure().kinetic_total)
    kinetic = np.array(kinetic)
    peak = float(kinetic.max())
    below = np.flatnonzero(kinetic < SETTLED * peak)
    turn_drum(sim, scene.drum)
    revolution = 2.0 * math.pi / spec.angular_speed
    sim.step(max(1, int(round(args.spin_up * revolution / sim.dt))))
    every = max(1, int(round(args.window * revolution / args.samples / sim.dt)))
    radii = sim.model.initial["radius"]
    angles = []
    for _ in range(args.samples):
        sim.step(every)
        state = sim.particle_state()
        fit = surface_angle(state["position"], radii, spec.axis, scene.settings.gravity, spec.center)
        angles.append(abs(fit["angle"]))
    row = dict(integrator=integrator, restitution=e, k_t_ratio=kt, damping_ratio=gt,
               center=" ".join(f"{c:g}" for c in center), seed=seed, particles=sim.model.particle_count, dt=sim.dt,
               steps_per_contact=sim.steps_per_contact, peak_kinetic=peak, final_kinetic=float(kinetic[-1]),
               final_ratio=float(kinetic[-1] / peak), settled_at=float(times[below[0]]) if below.size else math.nan,
               angle=float(np.mean(angles)), angle_std=float(np.std(angles)),
               wall_seconds=time.perf_counter() - started, device=describe_device(sim.device),
               settle_times=times, settle_kinetic=kinetic.tolist(), angles=angles)
    log(f"{run_name(integrator, case, center, seed)}: dt {sim.dt:.3g} ({sim.steps_per_contact:.0f} per contact), "
        f"KE {peak:.2e} -> {kinetic[-1]:.2e} J (ratio {row['final_ratio']:.1e}, below {SETTLED:g} at "
        f"{row['settled_at']:.2f} s), angle {row['angle']:.1f} +- {row['angle_std']:.1f} deg, "
        f"{row['wall_seconds']:.0f} s")
    return row


def planned(args) -> list[tuple]:
    integrators = args.integrators.split(",")
    origin = (0.0, 0.0, 0.0)
    far = tuple(float(v) for v in args.far.split(","))
    seeds = [int(s) for s in args.seeds.split(",")]
    runs = [(integrator, case, origin, seeds[0]) for case in cases(args.cases) for integrator in integrators]
    if not args.no_spread:
        runs += [("gear5", ISSUE_CASE, center, seed) for seed in seeds for center in (origin, far)]
    unique = []
    for run in runs:
        if run not in unique:
            unique.append(run)
    return unique


def late_peak(row, seconds: float = 0.3) -> float:
    """The largest kinetic energy over the peak in the settle's last ``seconds``."""
    times, kinetic = np.array(row["settle_times"]), np.array(row["settle_kinetic"])
    return float(kinetic[times >= times[-1] - seconds].max() / row["peak_kinetic"])


def report(out: Path) -> None:
    rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    if not rows:
        raise SystemExit(f"{out / 'runs'}: no runs to report")
    write_csv(out / "drum_contact_study.csv", COLUMNS, rows)
    origin = [r for r in rows if r["center"] == "0 0 0"]
    first_seed = min(r["seed"] for r in origin)  # the grid's runs (other seeds: the spread)
    lines = ["# Issue 18's drum over the contact laws", "",
             f"Device: {rows[0]['device']}; {rows[0]['particles']} grains. KE: the kinetic energy over its peak "
             f"during the settle (its first time below {SETTLED:g}; at the end of the settle; the largest of "
             "its last 0.3 s, which would grow if the bed heated).", "",
             "| e | k_t/k_n | gamma_t/gamma_n | gear5 spc | below at (s) | KE end | KE last 0.3 s | gear5 angle | "
             "verlet spc | below at (s) | KE end | KE last 0.3 s | verlet angle | difference |", "|" + "---|" * 14]
    verdicts = []
    keyed = {(r["integrator"], r["restitution"], r["k_t_ratio"], r["damping_ratio"]): r
             for r in origin if r["seed"] == first_seed}
    for (integrator, e, kt, gt), gear in sorted(keyed.items()):
        if integrator != "gear5":
            continue
        verlet = keyed.get(("verlet", e, kt, gt))
        difference = gear["angle"] - verlet["angle"] if verlet else math.nan
        verdicts.append(math.isfinite(gear["settled_at"]) and abs(difference) <= 1.0)
        lines.append(f"| {e:g} | {kt:.3f} | {gt:g} | {gear['steps_per_contact']:.0f} | {gear['settled_at']:.2f} | "
                     f"{gear['final_ratio']:.1e} | {late_peak(gear):.1e} | {gear['angle']:.2f} +- "
                     f"{gear['angle_std']:.2f} | "
                     + (f"{verlet['steps_per_contact']:.0f} | {verlet['settled_at']:.2f} | {verlet['final_ratio']:.1e} | "
                        f"{late_peak(verlet):.1e} | {verlet['angle']:.2f} +- {verlet['angle_std']:.2f} | "
                        f"{difference:+.2f} |" if verlet else "- | - | - | - | - | - |"))
    lines += ["", f"gear5 falls below {SETTLED:g} of its peak within the settle and agrees with Verlet within 1 deg "
              f"in {sum(verdicts)} of {len(verdicts)} cases.", ""]
    issue = [r for r in rows if (r["restitution"], r["k_t_ratio"], r["damping_ratio"]) == tuple(ISSUE_CASE)]
    if issue:
        lines += ["The issue's case, every run (integrator, seed, drum centre):", "",
                  "| centre (m) | integrator | seed | angle (deg) |", "|---|---|---|---|"]
        lines += [f"| {r['center']} | {r['integrator']} | {r['seed']} | {r['angle']:.2f} +- {r['angle_std']:.2f} |"
                  for r in sorted(issue, key=lambda r: (r["center"], r["integrator"], r["seed"]))]
        at_origin = [r["angle"] for r in issue if r["center"] == "0 0 0"]
        lines.append(f"\nAt the origin: mean {np.mean(at_origin):.2f} deg, run-to-run spread (max - min) "
                     f"{np.ptp(at_origin):.2f} deg over {len(at_origin)} runs (seeds and integrators).")
        for center in sorted({r["center"] for r in issue} - {"0 0 0"}):
            values = [r["angle"] for r in issue if r["center"] == center]
            lines.append(f"Centred at ({center}) m: {', '.join(f'{v:.2f}' for v in values)} deg, "
                         f"{np.mean(values) - np.mean(at_origin):+.2f} deg from the origin's mean.")
    (out / "drum_contact_study.md").write_text("\n".join(lines) + "\n")
    write_json(out / "drum_contact_study.json", dict(rows=rows))
    plt = pyplot()
    figure, (settle, angle) = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in origin:
        style = "-" if r["integrator"] == "gear5" else ":"
        settle.semilogy(r["settle_times"], np.array(r["settle_kinetic"]) / r["peak_kinetic"], style, lw=0.8,
                        label=f"{r['integrator']} e{r['restitution']:g} kt{r['k_t_ratio']:.2f} gt{r['damping_ratio']:g}"
                              + ("" if r["seed"] == first_seed else f" seed {r['seed']}"))
    settle.axhline(SETTLED, color="k", lw=0.8)
    settle.legend(fontsize=6)
    settle.set_xlabel("time (s)")
    settle.set_ylabel("kinetic energy / peak (gear5 solid, verlet dotted)")
    labels = []
    for k, (integrator, e, kt, gt) in enumerate(sorted({(r["integrator"], r["restitution"], r["k_t_ratio"],
                                                          r["damping_ratio"]) for r in origin})):
        r = keyed.get((integrator, e, kt, gt))
        if r is None:
            continue
        angle.errorbar(len(labels), r["angle"], yerr=r["angle_std"], fmt="o" if integrator == "gear5" else "s",
                       color="tab:blue" if integrator == "gear5" else "tab:orange")
        labels.append(f"{integrator[0]} e{e:g} kt{kt:.2f} gt{gt:g}")
    angle.set_xticks(range(len(labels)), labels, rotation=90, fontsize=6)
    angle.set_ylabel("dynamic angle of repose (deg)")
    figure.tight_layout()
    save_figure(figure, out / "drum_contact_study.png")
    print("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scene", nargs="?", default=str(ROOT / "scenes" / "lammps_drum.toml"))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scene override")
    parser.add_argument("--cases", default="standard", choices=("issue", "gammas", "corners", "reduced", "standard", "full"))
    parser.add_argument("--integrators", default="gear5,verlet")
    parser.add_argument("--far", default="0,0,500", help="the far drum centre, m")
    parser.add_argument("--seeds", default="3,4,5")
    parser.add_argument("--no-spread", action="store_true", help="no runs at other seeds and at --far")
    parser.add_argument("--settle", type=float, default=1.5, help="s")
    parser.add_argument("--spin-up", type=float, default=0.25, help="revolutions")
    parser.add_argument("--window", type=float, default=0.25, help="revolutions")
    parser.add_argument("--samples", type=int, default=10)
    parser.add_argument("--device", default=None)
    parser.add_argument("--shard", default="0/1", help="K/N: every N-th run from the K-th")
    parser.add_argument("--report", action="store_true")
    parser.add_argument("--out", default="runs/drum_contact_study")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.report:
        report(out)
        return 0
    (out / "runs").mkdir(parents=True, exist_ok=True)
    shard, shards = (int(v) for v in args.shard.split("/"))
    runs = planned(args)[shard::shards]
    log = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    log(f"{len(runs)} runs in this shard")
    for integrator, case, center, seed in runs:
        path = out / "runs" / f"{run_name(integrator, case, center, seed)}.json"
        claim = path.with_suffix(".running")
        try:  # a run another process has taken (or finished) is skipped
            if path.exists():
                continue
            os.close(os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            continue
        write_json(path, one_run(args, integrator, case, center, seed, log))
        claim.unlink()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
