"""warpdem against LAMMPS (gran/hooke/history, serial, one core) on the same rotating drum.

    python tools/peers/compare_lammps.py [--length 0.04] [--warmup 200] [--steps 1000] [--repeat 1] [--out DIR]

Builds scenes/rotating_drum.toml with a smooth cylinder wall (LAMMPS's wall/gran/region cylinder),
writes its initial grains (grid placement and random velocities) as a LAMMPS data file, and runs
both from that state with the same time step, stiffnesses, damping, friction and gravity, the
drum turning from the start: warpdem (gear5 and verlet, Warp's single-threaded CPU backend; and
gear5 with the orientations untracked, as nve/sphere leaves them) and ``lmp`` (Debian's lammps,
serial, nve/sphere, skin 10% of a diameter, neighbour check every step).
Times only the last ``--steps`` steps of each. Reports particle-steps per second and the ratios,
and writes compare_lammps.json into --out.

``--repeat K`` runs K rounds, each LAMMPS and the three warpdem runs back to back (every other
round in the reverse order), and takes each ratio against the LAMMPS run of its own round: on a
shared or throttled machine both codes' speeds drift by tens of percent within a minute, and a
ratio of two runs minutes apart measures the drift. The summary gives each code's median ratio
and range over the rounds.

``--code DIR`` (repeatable) adds, in every round, the same three warpdem runs of another
checkout (its tree first on sys.path, in a process of its own; e.g. the commit before a change),
so that a change is measured before and after in one invocation, each against the same LAMMPS
run: ``--code /path/to/old/checkout --repeat 5``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))  # (timing.py, a sibling tool)

from warpdem.io.files import write_json  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402
from timing import timed_steps  # noqa: E402
from warpdem.engine.simulation import Simulation  # noqa: E402

OTHER_CODE = r"""
import json, sys
code, length, integrator, warmup, steps, track, dt = sys.argv[1:8]
sys.path[:0] = [code, code + "/tools"]
import os
import warpdem
from warpdem import Simulation
if os.path.exists(code + "/warpdem/scene_file.py"):  # a checkout before the package's layers
    from warpdem.scene_file import load_scene
else:
    from warpdem.scene.file import load_scene
from timing import timed_steps
sc = load_scene(code + "/scenes/rotating_drum.toml", [f"drum.length={length}", 'drum.wall="cylinder"',
                                                      'simulation.device="cpu"'])
sim = Simulation(sc.builder.finalize("cpu"), integrator=integrator, dt=float(dt), track_orientation=track == "1")
for wall in sc.drum.rotating_walls:
    sim.set_wall_motion(wall, (0, 0, 0), sc.drum.spec.axis * sc.drum.spec.angular_speed)
seconds = timed_steps(sim, int(warmup), int(steps))
n = sim.model.particle_count
print(json.dumps(dict(particles=n, steps=int(steps), seconds=seconds, particle_steps_per_second=n * int(steps) / seconds,
                      contacts=sim.measure().contacts, warpdem=warpdem.__file__)))
"""


def scene(length: float):
    return load_scene(ROOT / "scenes" / "rotating_drum.toml",
                      [f"drum.length={length}", 'drum.wall="cylinder"', 'simulation.device="cpu"'])


def warpdem_rate(length, integrator, warmup, steps, track_orientation=True) -> tuple[dict, Simulation]:
    sc = scene(length)
    sim = Simulation(sc.builder.finalize("cpu"), integrator=integrator, dt=reference_dt(length),
                     track_orientation=track_orientation)
    for wall in sc.drum.rotating_walls:
        sim.set_wall_motion(wall, (0, 0, 0), sc.drum.spec.axis * sc.drum.spec.angular_speed)
    seconds = timed_steps(sim, warmup, steps)
    n = sim.model.particle_count
    code = f"warpdem {integrator}" + ("" if track_orientation else " (orientations untracked, as LAMMPS)")
    return dict(code=code, particles=n, steps=steps, seconds=seconds,
                particle_steps_per_second=n * steps / seconds, contacts=sim.measure().contacts), sim


_DT = {}


def reference_dt(length):
    """The gear5 auto time step of the scene (both codes use it)."""
    if length not in _DT:
        _DT[length] = Simulation(scene(length).builder.finalize("cpu")).dt
    return _DT[length]


def other_rate(code: str, length, integrator, warmup, steps, track_orientation=True) -> dict:
    """``warpdem_rate`` of another checkout, in a process of its own."""
    run = subprocess.run([sys.executable, "-c", OTHER_CODE, code, str(length), integrator, str(warmup), str(steps),
                          "1" if track_orientation else "0", repr(reference_dt(length))], capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"warpdem of {code} failed:\n{run.stderr[-3000:]}")
    label = f"{code}: warpdem {integrator}" + ("" if track_orientation else " (orientations untracked, as LAMMPS)")
    return dict(json.loads(run.stdout.strip().splitlines()[-1]), code=label)


def lammps_rate(length, warmup, steps, workdir: Path, ranks: int = 1) -> dict:
    """LAMMPS's particle-steps per second on the drum, on ``ranks`` MPI processes (Debian's
    Open MPI ``mpirun``; LAMMPS's own spatial decomposition) or serial."""
    sc = scene(length)
    model = sc.builder.finalize("cpu")
    spec = sc.drum.spec
    x = model.initial["position"]
    v = model.initial["velocity"]
    r = model.initial["radius"]
    n = len(r)
    density = sc.builder.materials["glass"].density
    pair = model.pair("glass", "glass")
    wall_pair = model.pair("glass", spec.material)
    mass = density * 4.0 / 3.0 * np.pi * r[0] ** 3
    gamma_pair = pair.normal_damping_at(r[0] / 2, mass / 2)
    gamma_wall = wall_pair.normal_damping_at(r[0], mass)
    lo = -spec.radius * 1.05
    lines = [f"warpdem drum, {n} grains", "", f"{n} atoms", "1 atom types", "",
             f"{lo} {-lo} xlo xhi", f"{-spec.length / 2} {spec.length / 2} ylo yhi", f"{lo} {-lo} zlo zhi", "",
             "Atoms # sphere", ""]
    lines += [f"{i + 1} 1 {2 * r[i]} {density} {x[i, 0]} {x[i, 1]} {x[i, 2]}" for i in range(n)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {v[i, 0]} {v[i, 1]} {v[i, 2]} 0 0 0" for i in range(n)]
    data = workdir / "drum.data"
    data.write_text("\n".join(lines) + "\n")
    variables = dict(datafile=str(data), kn=pair.normal_stiffness, kt=pair.tangential_stiffness_at(r[0] / 2),
                     gamman=gamma_pair, gamman_wall=gamma_wall, gammat=0.0, xmu=pair.friction, skin=0.2 * r[0],
                     dt=reference_dt(length), omega=spec.angular_speed, R=spec.radius, warmup=warmup, steps=steps)
    command = ["lmp", "-in", str(Path(__file__).with_name("drum.in")), "-log", str(workdir / "log.lammps")]
    if ranks > 1:  # Debian's Open MPI launcher, which lmp is built against (not a venv's MPICH mpirun)
        mpirun = os.environ.get("LAMMPS_MPIRUN") or ("/usr/bin/mpirun" if os.path.exists("/usr/bin/mpirun")
                                                     else shutil.which("mpirun"))
        command = [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(ranks)] + command
    for key, value in variables.items():
        command += ["-var", key, str(value)]
    result = subprocess.run(command, capture_output=True, text=True, cwd=workdir)
    if result.returncode != 0:
        raise RuntimeError(f"lmp failed:\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    loops = re.findall(rf"Loop time of ([0-9.eE+-]+) on {ranks} procs for (\d+) steps with (\d+) atoms", result.stdout)
    seconds, counted, atoms = float(loops[-1][0]), int(loops[-1][1]), int(loops[-1][2])
    label = "serial" if ranks == 1 else f"{ranks} MPI ranks"
    return dict(code=f"LAMMPS gran/hooke/history ({label})", particles=atoms, steps=counted, seconds=seconds,
                particle_steps_per_second=atoms * counted / seconds, version=result.stdout.splitlines()[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--length", type=float, default=0.04)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=1, help="rounds of all runs, ratios taken within each round")
    parser.add_argument("--out", default=".")
    parser.add_argument("--code", action="append", default=[], help="another checkout to time in every round too")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    if shutil.which("lmp") is None:
        print("compare_lammps: no lmp on PATH (Debian: apt-get install lammps)", file=sys.stderr)
        return 1
    codes = [("gear5", True), ("verlet", True), ("gear5", False)]  # (False: orientations untracked, as LAMMPS)
    codes = [(None, *c) for c in codes] + [(other, *c) for other in args.code for c in codes]
    rows, summary = [], {}
    with tempfile.TemporaryDirectory() as work:
        for round_ in range(args.repeat):
            runs = [None] + codes if round_ % 2 == 0 else codes[::-1] + [None]
            results = {}
            for code in runs:
                if code is None:
                    results[code] = lammps_rate(args.length, args.warmup, args.steps, Path(work))
                elif code[0] is None:
                    results[code] = warpdem_rate(args.length, code[1], args.warmup, args.steps,
                                                 track_orientation=code[2])[0]
                else:
                    results[code] = other_rate(code[0], args.length, code[1], args.warmup, args.steps,
                                               track_orientation=code[2])
            base = results[None]["particle_steps_per_second"]
            for code in [None] + codes:
                row = dict(results[code], round=round_, ratio_to_lammps=results[code]["particle_steps_per_second"] / base)
                rows.append(row)
                summary.setdefault(row["code"], []).append(row["ratio_to_lammps"])
                print(json.dumps(row), flush=True)
    summary = {code: dict(median=float(np.median(r)), low=min(r), high=max(r), rounds=len(r)) for code, r in summary.items()}
    if args.repeat > 1:
        for code, s in summary.items():
            print(f"{code}: ratio to LAMMPS median {s['median']:.3f} (range {s['low']:.3f}-{s['high']:.3f}, "
                  f"{s['rounds']} rounds)", flush=True)
    write_json(Path(args.out) / "compare_lammps.json", dict(length=args.length, dt=reference_dt(args.length), rows=rows,
                                                            repeat=args.repeat, ratio_summary=summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
