"""warpdem against LIGGGHTS 3.8 (Debian's ``liggghts``) on the same Hertz-Mindlin rotating drum:
the dynamic angle of repose.

    python tools/peers/liggghts_drum.py [--spin-up 1] [--revolutions 6] [--samples 120] [--out runs/liggghts_drum]

The drum of scenes/hertz_drum.toml, softened to a CPU's reach and closed: glass grains of 4 mm
(E = 10 MPa, nu = 0.22, e = 0.9, mu = 0.4, model A rolling resistance mu_r = 0.05; the wall of
the same material), a smooth cylinder of radius 0.05 m and 0.03 m long between two flat end
walls at rest, turning at 30 rpm. warpdem places the grains (its grid placement and random
velocities) and writes them as a LIGGGHTS data file, and both codes run from that state with
the drum turning from the start, the same time step and velocity Verlet: LIGGGHTS (``pair_style
gran model hertz tangential history rolling_friction cdt``, the cylinder a mesh of
``--facets`` facets turned by ``fix move/mesh``, ``fix wall/gran`` planes for the ends,
``fix nve/sphere``; deck ``liggghts_drum.in``) and warpdem (``integrator = "verlet"``, the
analytic cylinder) twice: with ``tangential_convention = "liggghts"`` (LIGGGHTS' variant of the
tangential spring: like for like) and with its default ("lammps").

After ``--spin-up`` revolutions, ``--samples`` snapshots over ``--revolutions`` more, each code's
free surface fitted the same way (``warpdem.analysis.surface.surface_angle``). Writes
liggghts_drum.json and .md (the angle of each code, mean, standard deviation and standard error,
and the difference of the means) and liggghts_drum.png (the angle over time; the last beds side
by side) into --out; needs ``liggghts`` on the PATH (``apt-get install liggghts``). About 15
minutes on two CPU cores (LIGGGHTS runs beside warpdem); two revolutions resolve the angle to
about 0.5 deg, six to about 0.2 (docs/validation.md).
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from warpdem import Simulation  # noqa: E402
from warpdem.analysis.surface import surface_angle  # noqa: E402
from warpdem.io.files import write_atomic, write_json  # noqa: E402
from warpdem.run.runner import turn_drum  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402

OVERRIDES = ['simulation.device="cpu"', "drum.radius=0.05", "drum.length=0.03", 'drum.wall="cylinder"',
             'drum.ends="walls"', 'drum.material="glass"', "drum.rpm=30.0", "materials.glass.youngs_modulus=1.0e7",
             "materials.glass.rolling_friction=0.05"]


def scene(convention: str):
    return load_scene(ROOT / "scenes" / "hertz_drum.toml",
                      [*OVERRIDES, *(f'materials.{name}.tangential_convention="{convention}"'
                                    for name in ("glass", "steel"))])


def cylinder_mesh(radius: float, y0: float, y1: float, facets: int) -> str:
    """An ASCII STL of a cylinder of ``radius`` along y from y0 to y1 (m): ``facets`` quads round,
    two triangles each, the normals inwards."""
    angles = 2.0 * np.pi * np.arange(facets + 1) / facets
    x, z = radius * np.cos(angles), radius * np.sin(angles)
    lines = ["solid drum"]
    for k in range(facets):
        a0, a1 = (x[k], y0, z[k]), (x[k + 1], y0, z[k + 1])
        b0, b1 = (x[k], y1, z[k]), (x[k + 1], y1, z[k + 1])
        middle = 0.5 * (angles[k] + angles[k + 1])
        normal = (-math.cos(middle), 0.0, -math.sin(middle))
        for triangle in ((a0, a1, b1), (a0, b1, b0)):
            lines.append(f"facet normal {normal[0]:.9e} {normal[1]:.9e} {normal[2]:.9e}")
            lines.append("outer loop")
            lines += [f"vertex {p[0]:.12e} {p[1]:.12e} {p[2]:.12e}" for p in triangle]
            lines += ["endloop", "endfacet"]
    lines.append("endsolid drum")
    return "\n".join(lines) + "\n"


def start_liggghts(sc, dt: float, spin_up: int, every: int, sampled: int, facets: int, work: Path):
    """Writes the data and mesh files and starts ``liggghts`` on the deck (returns the process)."""
    model = sc.builder.finalize("cpu", check_overlaps=False)
    spec = sc.drum.spec
    glass = sc.builder.materials["glass"]
    x, v, r = (np.asarray(model.initial[key], dtype=np.float64).tolist() for key in ("position", "velocity", "radius"))
    n = len(r)
    box = 1.05 * spec.radius
    lines = [f"warpdem drum, {n} grains", "", f"{n} atoms", "1 atom types", "",
             f"{-box} {box} xlo xhi", f"{-0.5 * spec.length - 1e-3} {0.5 * spec.length + 1e-3} ylo yhi",
             f"{-box} {box} zlo zhi", "", "Atoms", ""]
    lines += [f"{i + 1} 1 {2 * r[i]!r} {glass.density!r} {x[i][0]!r} {x[i][1]!r} {x[i][2]!r}" for i in range(n)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {v[i][0]!r} {v[i][1]!r} {v[i][2]!r} 0 0 0" for i in range(n)]
    (work / "drum.data").write_text("\n".join(lines) + "\n")
    (work / "drum.stl").write_text(cylinder_mesh(spec.radius, -0.5 * spec.length - 1e-3, 0.5 * spec.length + 1e-3,
                                                 facets))
    variables = dict(datafile="drum.data", mesh="drum.stl", dumpfile="snapshots.dump", skin=0.4 * max(r),
                     E=glass.youngs_modulus, nu=glass.poisson_ratio, e=glass.restitution, mu=glass.friction,
                     mu_r=glass.rolling_friction, dt=repr(dt), period=repr(2.0 * math.pi / spec.angular_speed),
                     front=repr(-0.5 * spec.length), back=repr(0.5 * spec.length), every=every, spinup=spin_up,
                     sampled=sampled)
    command = ["liggghts", "-in", str(Path(__file__).with_name("liggghts_drum.in")), "-echo", "none", "-log",
               "log.liggghts"]
    for key, value in variables.items():
        command += ["-var", key, str(value)]
    return subprocess.Popen(command, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def liggghts_snapshots(path: Path) -> list[dict]:
    """The dump's snapshots: (timestep, positions (N, 3), radii (N,)), sorted by id."""
    snapshots, lines, k = [], path.read_text().splitlines(), 0
    while k < len(lines):
        if lines[k].startswith("ITEM: TIMESTEP"):
            step = int(lines[k + 1])
            count = int(lines[k + 3])
            rows = np.array([line.split() for line in lines[k + 9:k + 9 + count]], dtype=np.float64)
            rows = rows[np.argsort(rows[:, 0])]
            snapshots.append(dict(step=step, position=rows[:, 1:4], radius=rows[:, 4]))
            k += 9 + count
        else:
            k += 1
    return snapshots


def run_warpdem(convention: str, dt: float, spin_up: int, every: int, samples: int, log) -> dict:
    sc = scene(convention)
    sim = Simulation(sc.builder.finalize("cpu", check_overlaps=False), integrator="verlet", dt=dt,
                     event_correction=False)
    spec = sc.drum.spec
    turn_drum(sim, sc.drum)
    started = time.perf_counter()
    sim.step(spin_up)
    angles, last = [], None
    for k in range(samples):
        sim.step(every)
        last = sim.particle_state()
        angles.append(surface_angle(last["position"], last["radius"], spec.axis, sc.settings.gravity,
                                    spec.center)["angle"])
    log(f"  warpdem ({convention}): {time.perf_counter() - started:.0f} s")
    return dict(angles=angles, position=last["position"], radius=last["radius"])


def summary(angles) -> dict:
    a = np.abs(np.asarray(angles))
    return dict(mean=float(a.mean()), std=float(a.std(ddof=1)), standard_error=float(a.std(ddof=1) / math.sqrt(len(a))),
                samples=len(a))


def plot(runs: dict, times: np.ndarray, spec, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 1 + len(runs), figsize=(4.2 * (1 + len(runs)), 3.8))
    for label, run in runs.items():
        axes[0].plot(times, np.abs(run["angles"]), marker=".", label=label)
    axes[0].set_xlabel("time since the drum started (s)")
    axes[0].set_ylabel("dynamic angle of repose (deg)")
    axes[0].legend(fontsize=7)
    side = np.array([1.0, 0.0, 0.0])
    for ax, (label, run) in zip(axes[1:], runs.items()):
        x = run["position"]
        ax.scatter(x @ side, x[:, 2], s=4, c=x[:, 1], cmap="viridis")
        circle = np.linspace(0.0, 2.0 * np.pi, 200)
        ax.plot(spec.radius * np.cos(circle), spec.radius * np.sin(circle), color="gray", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(out / "liggghts_drum.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spin-up", type=float, default=1.0, help="revolutions before the first sample")
    parser.add_argument("--revolutions", type=float, default=6.0, help="revolutions sampled")
    parser.add_argument("--samples", type=int, default=120)
    parser.add_argument("--facets", type=int, default=720, help="facets round LIGGGHTS' cylinder mesh")
    parser.add_argument("--out", default="runs/liggghts_drum")
    args = parser.parse_args(argv)
    if shutil.which("liggghts") is None:
        print("liggghts_drum: no liggghts on the PATH (apt-get install liggghts)", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = lambda message: print(message, file=sys.stderr, flush=True)  # noqa: E731
    sc = scene("liggghts")
    spec = sc.drum.spec
    dt = Simulation(sc.builder.finalize("cpu", check_overlaps=False), integrator="verlet").dt
    revolution = 2.0 * math.pi / spec.angular_speed
    every = max(1, int(round(args.revolutions * revolution / args.samples / dt)))
    spin_up = every * max(1, int(round(args.spin_up * revolution / (every * dt))))
    log(f"liggghts_drum: {sc.builder.particle_count} grains, dt {dt:.3g} s, {spin_up + every * args.samples} steps")
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        process = start_liggghts(sc, dt, spin_up, every, every * args.samples, args.facets, Path(work))
        runs = {"warpdem, tangential_convention = liggghts": run_warpdem("liggghts", dt, spin_up, every, args.samples, log),
                "warpdem, default (lammps)": run_warpdem("lammps", dt, spin_up, every, args.samples, log)}
        output, _ = process.communicate()
        if process.returncode != 0:
            log_text = (Path(work) / "log.liggghts").read_text() if (Path(work) / "log.liggghts").exists() else ""
            raise RuntimeError(f"liggghts failed ({process.returncode}):\n{log_text[-3000:]}\n{output[-3000:]}")
        snapshots = [s for s in liggghts_snapshots(Path(work) / "snapshots.dump") if s["step"] > spin_up]
        log(f"  LIGGGHTS done: {time.perf_counter() - started:.0f} s after the start")
    if len(snapshots) != args.samples:
        raise RuntimeError(f"LIGGGHTS wrote {len(snapshots)} snapshots after the spin-up, expected {args.samples}")
    theirs = [surface_angle(s["position"], s["radius"], spec.axis, sc.settings.gravity, spec.center)["angle"]
              for s in snapshots]
    runs = {f"LIGGGHTS 3.8 ({args.facets}-facet mesh)": dict(angles=theirs, position=snapshots[-1]["position"],
                                                              radius=snapshots[-1]["radius"]), **runs}
    labels = list(runs)
    rows = {label: summary(run["angles"]) for label, run in runs.items()}
    reference = rows[labels[0]]
    lines = [f"{sc.builder.particle_count} grains, dt {dt:.4g} s, {args.spin_up:g} revolutions of spin-up, "
             f"{args.samples} snapshots over {args.revolutions:g} revolutions", "",
             "| code | angle (deg, mean) | sd | standard error | mean - LIGGGHTS's (deg) |", "|---|---:|---:|---:|---:|"]
    for label in labels:
        row = rows[label]
        row["difference"] = row["mean"] - reference["mean"]
        lines.append(f"| {label} | {row['mean']:.2f} | {row['std']:.2f} | {row['standard_error']:.2f} | "
                     f"{row['difference']:+.2f} |")
    times = (spin_up + every * np.arange(1, args.samples + 1)) * dt
    write_json(out / "liggghts_drum.json", dict(particles=sc.builder.particle_count, dt=dt, spin_up_steps=spin_up,
                                               every=every, facets=args.facets, overrides=OVERRIDES, codes=rows,
                                               angles={label: list(map(float, run["angles"])) for label, run in
                                                       runs.items()}, times=times.tolist()))
    write_atomic(out / "liggghts_drum.md", ("\n".join(lines) + "\n").encode())
    plot(runs, times, spec, out)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
