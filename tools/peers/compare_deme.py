"""warpdem against Chrono DEM-Engine (DEME, the `deme` wheel) on the same drum, the same GPU, one invocation.

    python tools/peers/compare_deme.py --grains 1e6 [--device cuda:0] [--codes warpdem,deme]
        [--rpm 20] [--rest 0.02] [--warm 0.3] [--steps 2000] [--slice 0.02] [--settle-max 1]
        [--synthetic DT] [--out DIR]

The scene, from one description (``reference_table``): the reference drum of the peers' twin
studies, radius 0.1 m, 4 mm grains filling 35 % of it, both codes' Hertz-Mindlin with the same
Young's modulus, Poisson's ratio, restitution and friction (DEME's default model; warpdem's
``normal_model = "hertz"``), an analytic cylinder and two end planes turning with it, gravity
-z, the same time step (warpdem's automatic one for these grains). DEME has no periodic
boundaries, so both drums are capped: a periodic slice ``--slice`` long is settled once by
warpdem, then copies of it are laid along the axis to about ``--grains`` grains, one grain
diameter of room at each cap; both codes start from that bed, the drum turning from t = 0.

Each code runs in its own process (their GPU memory pools apart): ``--rest`` s at rest (the bed's
ends, which the slice's periodic neighbours held, slump into the room at the caps; an unloading
wave runs through the bed), ``--warm`` s of rotation
(DEME's JIT compilation and warpdem's graph capture happen in it), then ``--steps`` steps timed
with the device synchronised before and after the clock (DEME runs its two worker threads on
the one GPU: the time of ``DoDynamicsThenSync`` is what a user waits for). Reported per code:
particle-steps per second, device memory per grain (DEME: its dynamic and kinematic threads'
device usage; warpdem: ``Simulation.memory_report`` and Warp's memory pool's high-water mark),
and the physics at the end: the dynamic angle of repose of the free surface
(``warpdem.analysis.surface.surface_angle`` on both codes' positions), the kinetic energy and the
contacts per grain (DEME's own count). compare_deme.json and compare_deme.md in ``--out``; the
ratio warpdem / DEME of particle-steps per second.

The integrators differ (warpdem's Gear-5, DEME's own): the step is the same, so the cost per step
compares; the physics side by side says whether the two runs are the same flow.

**On the GPU machine** (no package registry; 64 MiB a call): ``bash tools/peers/deme-for-device.sh``
here packs deme and the CUDA 12 libraries it loads into ``.devdeme1`` (~41 MB, one call);
``bash ../shared/tools/warp-for-device.sh`` packs Warp into ``.devwarp1`` and ``.devwarp2``; the
warpdem wheel: ``pip wheel --no-deps --no-build-isolation -w .devwheel/new .``. Then three calls,
back to back: (1) carry [".devwarp1"]: ``mkdir -p /tmp/devwarp && cp .devwarp1/* /tmp/devwarp/``;
(2) carry [".devwarp2"]: ``source .devwarp2/install.sh``; (3) carry [".devdeme1", ".devwheel/new"]:
``bash tools/peers/deme_call.sh`` (installs both, runs the sizes it is given, writes under $OUT).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

DENSITY = 2500.0  # kg/m^3
DIAMETER = 0.004  # m
RADIUS = 0.1  # m, the drum's inner radius
MATERIAL = dict(youngs_modulus=1.0e8, poisson_ratio=0.3, restitution=0.5, friction=0.5)
"""Grains and walls alike. E = 1e8 Pa, a calibration modulus (glass's 63 GPa would take a step ~20
times shorter); the peers' twin drum has e = 0.5, mu = 0.5."""
FILL = 0.35
DRUM_AT_REST = 10
DRUM_FAMILY = 11
"""DEME families of the drum (cylinder and caps): fixed during ``--rest``, then turning."""


def reference_table(length: float, rpm: float, ends: str) -> dict:
    """The warpdem scene table of the drum (``ends``: "periodic" for the slice, "walls" for the capped drum)."""
    material = dict(density=DENSITY, normal_model="hertz", **MATERIAL)
    return {
        "simulation": dict(device="auto", integrator="gear5", dt="auto", gravity=[0.0, 0.0, -9.81],
                           output_interval=0.01, fps=0, seed=11),
        "materials": {"grain": dict(material), "wall": dict(material)},
        "drum": dict(radius=RADIUS, length=length, center=[0.0, 0.0, 0.0], axis=[0.0, 1.0, 0.0], rpm=rpm,
                     material="wall", wall="cylinder", ends=ends, end_caps_rotate=True, fill_fraction=FILL,
                     packing_fraction=0.6, fraction_basis="number", initial_speed=0.05,
                     species=[dict(name="grain", diameter=DIAMETER, fraction=1.0, material="grain")]),
        "stages": [dict(type="settle", relative_kinetic_energy_below=1e-3, min_duration=0.2, max_duration=1.0)],
    }


def _scene(table: dict):
    from warpdem.scene.file import scene_from_table
    return scene_from_table(copy.deepcopy(table), base_dir=ROOT, path=ROOT / "deme_drum.toml")


def settled_slice(length: float, rpm: float, device: str, settle_max: float = 1.0) -> dict:
    """A periodic slice settled at rest by warpdem (for at most ``settle_max`` s): its grains and
    the step both codes take."""
    from scaling import settle
    from warpdem.run.scene_runs import _simulation
    table = reference_table(length, rpm, "periodic")
    table["stages"][0].update(max_duration=settle_max, min_duration=min(0.2, settle_max))
    scene = _scene(table)
    sim = _simulation(scene, device)
    settle(scene, sim)
    state = sim.particle_state()
    return dict(position=state["position"], velocity=state["velocity"], angular_velocity=state["angular_velocity"],
                radius=state["radius"], length=np.float64(length), dt=np.float64(sim.dt))


def laid_out(tile: dict, grains: float) -> dict:
    """Copies of the slice along the axis (y) to about ``grains``, the drum one diameter longer at each cap."""
    n_tile = tile["position"].shape[0]
    copies = max(1, round(grains / n_tile))
    length = float(tile["length"])
    offsets = (np.arange(copies) - 0.5 * (copies - 1)) * length
    position = np.concatenate([tile["position"] + np.array([0.0, dy, 0.0]) for dy in offsets])
    repeat = lambda a: np.tile(a, (copies, 1)) if a.ndim == 2 else np.tile(a, copies)  # noqa: E731
    return dict(position=position, velocity=repeat(tile["velocity"]), angular_velocity=repeat(tile["angular_velocity"]),
                radius=repeat(tile["radius"]), length=copies * length + 2.0 * DIAMETER, dt=float(tile["dt"]),
                copies=copies)


def synthetic_bed(grains: float, dt: float) -> dict:
    """A smoke test's bed without warpdem: grains at rest on a cubic lattice 1.05 diameters apart
    in the drum's lower part, the drum as long as they need (a check that a code runs, not a flow)."""
    pitch = 1.05 * DIAMETER
    u = np.arange(-RADIUS + DIAMETER, RADIUS - DIAMETER, pitch)
    x, z = np.meshgrid(u, u, indexing="ij")
    inside = (x**2 + z**2 < (RADIUS - DIAMETER) ** 2) & (z < -0.2 * RADIUS)
    section = np.column_stack([x[inside], z[inside]])
    layers = max(1, int(math.ceil(grains / len(section))))
    y = (np.arange(layers) - 0.5 * (layers - 1)) * pitch
    position = np.column_stack([np.tile(section[:, 0], layers), np.repeat(y, len(section)),
                                np.tile(section[:, 1], layers)])
    n = len(position)
    return dict(position=position, velocity=np.zeros((n, 3)), angular_velocity=np.zeros((n, 3)),
                radius=np.full(n, 0.5 * DIAMETER), length=layers * pitch + 2.0 * DIAMETER, dt=dt, copies=layers)


def physics(position, velocity, angular_velocity, radius) -> dict:
    """The flow at the end of a run, by the same functions for both codes: the dynamic angle of
    repose, kinetic energy (J), grains' speed."""
    from warpdem.analysis.surface import surface_angle
    mass = DENSITY * 4.0 / 3.0 * math.pi * radius**3
    inertia = 0.4 * mass * radius**2
    kinetic = 0.5 * float(np.sum(mass * np.sum(velocity**2, axis=1)) + np.sum(inertia * np.sum(angular_velocity**2, axis=1)))
    try:
        angle = surface_angle(position, radius, (0.0, 1.0, 0.0), (0.0, 0.0, -9.81))["angle"]
    except ValueError:  # a bed with no surface to fit (e.g. a run too short to lift it)
        angle = math.nan
    return dict(angle_of_repose_deg=abs(angle), kinetic_energy_J=kinetic,
                mean_speed=float(np.mean(np.linalg.norm(velocity, axis=1))))


def run_warpdem(bed: dict, rpm: float, rest: float, warm: float, steps: int, device: str) -> dict:
    import warp as wp
    from timing import timed_steps
    from warpdem.run.scene_runs import _simulation
    table = reference_table(bed["length"], rpm, "walls")
    table["simulation"]["dt"] = bed["dt"]
    scene = _scene(table)
    builder = scene.builder
    material = list(builder.materials)[0]
    builder.clear_particles()
    builder.add_particles(material, bed["radius"], bed["position"], velocities=bed["velocity"],
                          angular_velocities=bed["angular_velocity"], label="settled slices")
    started = time.perf_counter()
    sim = _simulation(scene, device)
    built = time.perf_counter() - started
    spec = scene.drum.spec
    sim.step(int(round(rest / sim.dt)))  # at rest: the bed's ends, free now, slump into the caps' room
    for wall in scene.drum.rotating_walls:
        sim.set_wall_motion(wall, angular_velocity=spec.axis * spec.angular_speed)
    warm_steps = int(round(warm / sim.dt))
    seconds = timed_steps(sim, warm_steps, steps)
    n = sim.particle_count
    totals = sim.measure()
    state = sim.particle_state()
    memory = sim.memory_report()
    high = getattr(wp, "get_mempool_used_mem_high", None)
    pool_high = int(high(sim.device)) if high is not None and sim.device.is_cuda else None
    return dict(code="warpdem (gear5)", particles=n, steps=steps, seconds=seconds,
                particle_steps_per_second=n * steps / seconds, dt=sim.dt, build_seconds=built,
                bytes_per_grain=memory["bytes_per_particle"],
                pool_high_bytes_per_grain=pool_high / n if pool_high else None,
                contacts_per_grain=(totals.particle_contacts * 2 + totals.wall_contacts) / n,
                **physics(state["position"], state["velocity"], state["angular_velocity"], state["radius"]))


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _deme_arrays(tracker, n: int, names: tuple[str, ...]) -> list[np.ndarray]:
    """(n, 3) host arrays of the tracker's owners: through torch's CUDA memory where torch loads
    beside DEME's CUDA 12 libraries (a Python list of 1e7 triples costs seconds), else DEME's lists."""
    try:
        import torch
        out = []
        for name in names:
            buffer = torch.empty((n, 3), dtype=torch.float32, device="cuda:0")
            getattr(tracker, f"{name}ToDevice")(buffer.data_ptr(), n, 0)
            torch.cuda.synchronize()
            out.append(buffer.cpu().numpy().astype(np.float64))
        return out
    except Exception:  # no torch, or one that does not load beside DEME's CUDA: the lists
        return [np.asarray(getattr(tracker, name)(), dtype=np.float64) for name in names]


def run_deme(bed: dict, rpm: float, rest: float, warm: float, steps: int) -> dict:
    import deme
    omega = rpm * 2.0 * math.pi / 60.0
    n = bed["position"].shape[0]
    length = bed["length"]
    solver = deme.DEMSolver()
    solver.SetVerbosity("ERROR")
    solver.SetNoForceRecord(True)
    properties = {"E": MATERIAL["youngs_modulus"], "nu": MATERIAL["poisson_ratio"], "CoR": MATERIAL["restitution"],
                  "mu": MATERIAL["friction"], "Crr": 0.0}
    grain_material = solver.LoadMaterial(dict(properties))
    wall_material = solver.LoadMaterial(dict(properties))
    solver.UseFrictionalHertzianModel()
    r = float(bed["radius"][0])
    template = solver.LoadSphereType(DENSITY * 4.0 / 3.0 * math.pi * r**3, r, grain_material)
    drum = solver.AddExternalObject()
    drum.AddCylinder([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], RADIUS, wall_material, False)  # False: inward, grains inside
    drum.AddPlane([0.0, -0.5 * length, 0.0], [0.0, 1.0, 0.0], wall_material)
    drum.AddPlane([0.0, 0.5 * length, 0.0], [0.0, -1.0, 0.0], wall_material)
    drum.SetFamily(DRUM_AT_REST)
    solver.SetFamilyFixed(DRUM_AT_REST)
    solver.SetFamilyPrescribedAngVel(DRUM_FAMILY, "0", repr(omega), "0")
    batch = solver.AddClumps(template, bed["position"].tolist())
    batch.SetVel(bed["velocity"].tolist())
    tracker = solver.Track(batch)
    margin = 1.2 * RADIUS
    solver.InstructBoxDomainDimension((-margin, margin), (-0.5 * length - 0.01, 0.5 * length + 0.01), (-margin, margin))
    solver.InstructBoxDomainBoundingBC("none", wall_material)
    solver.SetGravitationalAcceleration([0.0, 0.0, -9.81])
    solver.SetInitTimeStep(bed["dt"])
    # DEME's contact margins do not count an analytic object's turning: its surface speed, as the
    # DEME demos of turning drums set
    solver.SetExpandSafetyAdder(omega * RADIUS)
    solver.SetMaxVelocity(5.0)
    _say(f"deme {deme.__version__}: {n:,} grains loaded; Initialize (JIT compilation)")
    started = time.perf_counter()
    solver.Initialize()
    built = time.perf_counter() - started
    _say(f"initialized in {built:.1f} s; {rest:g} s at rest, {warm:g} s turning, then {steps} steps timed")
    if rest > 0:
        solver.DoDynamicsThenSync(rest)
    solver.ChangeFamily(DRUM_AT_REST, DRUM_FAMILY)
    solver.DoDynamicsThenSync(warm)
    started = time.perf_counter()
    solver.DoDynamicsThenSync(steps * bed["dt"])
    seconds = time.perf_counter() - started
    _say(f"timed: {seconds:.3f} s for {steps} steps")
    position, velocity, angular_velocity = _deme_arrays(tracker, n, ("Positions", "Velocities",
                                                                     "AngularVelocitiesGlobal"))
    device_bytes = solver.GetDeviceMemUsageDynamic() + solver.GetDeviceMemUsageKinematic()
    solver.ShowTimingStats()
    return dict(code=f"DEME {deme.__version__} (frictional Hertz)", particles=n, steps=steps, seconds=seconds,
                particle_steps_per_second=n * steps / seconds, dt=bed["dt"], build_seconds=built,
                bytes_per_grain=device_bytes / n, pool_high_bytes_per_grain=None,
                contacts_per_grain=float(solver.GetAvgSphContacts()),
                **physics(position, velocity, angular_velocity, np.asarray(bed["radius"], dtype=np.float64)))


def child(args) -> int:
    data = np.load(args.child_bed)
    bed = {key: data[key] for key in data.files}
    bed.update(length=float(bed["length"]), dt=float(bed["dt"]))
    if args.child == "warpdem":
        row = run_warpdem(bed, args.rpm, args.rest, args.warm, args.steps, args.device)
    else:
        row = run_deme(bed, args.rpm, args.rest, args.warm, args.steps)
    print("RESULT " + json.dumps(row), flush=True)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grains", type=float, required=True, help="about this many grains (copies of the slice)")
    parser.add_argument("--device", default="cuda:0", help="warpdem's device (DEME always takes the first GPU)")
    parser.add_argument("--codes", default="warpdem,deme")
    parser.add_argument("--rpm", type=float, default=20.0)
    parser.add_argument("--rest", type=float, default=0.02, help="s at rest first (the bed's ends slump)")
    parser.add_argument("--warm", type=float, default=0.3, help="s of rotation before the clock")
    parser.add_argument("--steps", type=int, default=2000, help="steps timed")
    parser.add_argument("--slice", type=float, default=0.02, help="m: the settled periodic slice copied along the axis")
    parser.add_argument("--synthetic", type=float, default=0.0, metavar="DT",
                        help="a smoke test: a lattice of grains at rest (no warpdem settling), this step (s)")
    parser.add_argument("--settle-max", type=float, default=1.0, help="s: the slice's settling at most")
    parser.add_argument("--out", default="runs/compare_deme")
    parser.add_argument("--child", choices=("warpdem", "deme"), help=argparse.SUPPRESS)
    parser.add_argument("--child-bed", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child(args)
    codes = [c.strip() for c in args.codes.split(",") if c.strip()]
    unknown = sorted(set(codes) - {"warpdem", "deme"})
    if unknown or not codes:
        parser.error(f"--codes {args.codes!r}: allowed are warpdem and deme, comma-separated")
    if not (args.grains >= 1 and args.steps >= 1 and args.warm >= 0 and args.rest >= 0 and args.slice > 2 * DIAMETER
            and args.settle_max > 0 and args.rpm > 0 and args.synthetic >= 0):
        parser.error("allowed: --grains >= 1, --steps >= 1, --warm >= 0, --rest >= 0, --rpm > 0, --settle-max > 0 "
                     "and --slice > two grain diameters (0.008 m)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if args.synthetic:
        bed = synthetic_bed(args.grains, args.synthetic)
        print(f"synthetic bed (a smoke test): {bed['position'].shape[0]:,} grains, dt = {bed['dt']:.4g} s",
              file=sys.stderr, flush=True)
    else:
        tile = settled_slice(args.slice, args.rpm, args.device, args.settle_max)
        bed = laid_out(tile, args.grains)
        print(f"slice of {tile['position'].shape[0]} grains settled in {time.perf_counter() - started:.0f} s "
              f"(dt = {bed['dt']:.4g} s); {bed['copies']} copies: {bed['position'].shape[0]:,} grains in a drum "
              f"{bed['length']:.3f} m long", file=sys.stderr, flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as work:
        bed_file = Path(work) / "bed.npz"
        np.savez(bed_file, **{k: np.asarray(v) for k, v in bed.items()})
        for code in codes:
            command = [sys.executable, str(Path(__file__).resolve()), "--grains", str(args.grains), "--child", code,
                       "--child-bed", str(bed_file), "--device", args.device, "--rpm", str(args.rpm), "--rest",
                       str(args.rest), "--warm", str(args.warm), "--steps", str(args.steps)]
            log = out / f"{code}.log"
            with open(log, "w") as stream:  # (streamed: a run cut short leaves what it got to)
                run = subprocess.run(command, stdout=stream, stderr=subprocess.STDOUT, text=True)
            text = log.read_text(errors="replace")
            results = [line[len("RESULT "):] for line in text.splitlines() if line.startswith("RESULT ")]
            if run.returncode != 0 or not results:
                print(f"compare_deme: {code} failed (exit {run.returncode}); its log: {log}\n{text[-1500:]}",
                      file=sys.stderr)
                rows.append(dict(code=code, failed=True, exit=run.returncode))
                continue
            rows.append(json.loads(results[-1]))
            print(json.dumps(rows[-1]), flush=True)
    rates = {row["code"].split()[0]: row["particle_steps_per_second"] for row in rows if not row.get("failed")}
    ratio = rates["warpdem"] / rates["DEME"] if {"warpdem", "DEME"} <= set(rates) else None
    from warpdem.engine.device import describe_device
    from warpdem.io.files import write_atomic, write_json
    report = dict(grains=bed["position"].shape[0], copies=bed["copies"], drum_length=bed["length"], dt=bed["dt"],
                  rpm=args.rpm, rest=args.rest, warm=args.warm, steps=args.steps, material=MATERIAL, device=describe_device(args.device),
                  date=time.strftime("%Y-%m-%d"), rows=rows, warpdem_over_deme=ratio)
    write_json(out / "compare_deme.json", report)
    lines = [f"{report['grains']:,} grains, {report['device']}, {report['date']}: dt = {bed['dt']:.4g} s, "
             f"{args.rpm:g} rpm, {args.steps} steps timed after {args.rest:g} s at rest and {args.warm:g} s turning", "",
             "| code | particle-steps/s | B per grain | angle (deg) | KE (J) | contacts per grain |",
             "|---|---|---|---|---|---|"]
    for row in rows:
        if row.get("failed"):
            lines.append(f"| {row['code']} | failed (exit {row['exit']}) | | | | |")
        else:
            lines.append(f"| {row['code']} | {row['particle_steps_per_second']:.4g} | {row['bytes_per_grain']:.0f} | "
                         f"{row['angle_of_repose_deg']:.1f} | {row['kinetic_energy_J']:.4g} | "
                         f"{row['contacts_per_grain']:.2f} |")
    if ratio is not None:
        lines += ["", f"warpdem / DEME: {ratio:.2f}x particle-steps per second"]
    write_atomic(out / "compare_deme.md", ("\n".join(lines) + "\n").encode())
    print("\n".join(lines))
    return 0 if not any(row.get("failed") for row in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
