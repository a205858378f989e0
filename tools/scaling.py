"""Scaling study: run a scene at several sizes (or any --set overrides) and measure speed and memory.

    python tools/scaling.py scenes/rotating_drum.toml --vary drum.length=0.02,0.04,0.08 \\
        [--set simulation.device="cuda"] [--warmup 200] [--steps 500] [--settle] --out runs/scaling

With ``--tile L0`` (a periodic drum; its length, set or varied, a multiple of L0) a slice of length L0 is built
and settled once, and every point is that settled bed repeated along the axis (its length rounded
to a whole number of slices): a dense, representative bed at any size without settling each.
Springs start from zero in the copies; the drum then turns during the warm-up and timed steps.
``--scramble`` shuffles the slice's grains before repeating it: neighbours then sit far apart in
memory, as after a long run's mixing, against the grid order a fresh build keeps (with the
default ``simulation.sort_interval`` the first step reorders them by cell: ``--set
simulation.sort_interval=0`` keeps the mixed order).

For each point: build the scene with that override, step ``--warmup`` steps (compilation, CUDA
graph capture, the bed's first motion) untimed, synchronise the device, then time ``--steps``
steps and synchronise again. With ``--settle`` a staged scene first runs its settle stage and the
drum turns during the timed steps (representative contacts; slower to set up). Records per point:
particles, contacts per particle, steps, seconds per step, particle-steps per second, the device
arrays' bytes (total and per particle, ``Simulation.memory_report``), on CUDA the memory
pool's peak, and the seconds of one reorder by cell (``Simulation.reorder``, after the rest).
``--every-law-rounds R`` then alternates R times the contact kernels of the scene's laws and
those of every law (``Simulation.set_contact_models``; the same results) for ``--steps`` steps
each, in the same process on the same bed: what the code of laws the scene does not use would
cost it (the point's ``every_law`` entry; the median of the rounds' ratios).
Writes scaling.csv, scaling.json and scaling.png (time per step against N with the fitted
exponent, and throughput against N; log-log). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.errors import WarpdemError  # noqa: E402
from warpdem.io.files import write_csv, write_json  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402
from warpdem.scene.file import load_scene, read_scene_table  # noqa: E402
from warpdem.run.scene_runs import simulation_for  # noqa: E402
from timing import timed_steps  # noqa: E402

COLUMNS = ("label", "device", "particles", "contacts_per_particle", "steps", "seconds_per_step",
           "particle_steps_per_second", "bytes_total", "bytes_per_particle", "peak_pool_bytes", "neighbor_skin",
           "steps_per_list_build", "max_speed", "mean_speed", "sort_interval", "sort_curve",
           "seconds_per_reorder")


def settle(scene, sim) -> None:
    """Run a staged scene's first stage if it is a settle stage (the drum at rest)."""
    if not (scene.stages and scene.stages[0].kind == "settle"):
        return
    stage = scene.stages[0]
    peak = 0.0
    while sim.time < stage.max_duration:
        sim.step(max(1, int(scene.settings.output_interval / sim.dt)))
        kinetic = sim.measure().kinetic_total
        peak = max(peak, kinetic)
        if sim.time > stage.min_duration and kinetic < stage.threshold(peak):
            break


def settled_tile(scene_path, overrides, length: float, device: str | None) -> dict:
    """Build and settle a periodic drum slice of ``length`` (m); its particles' host state."""
    scene = load_scene(scene_path, [*overrides, f"drum.length={length!r}"])
    if scene.drum is None or scene.drum.spec.ends != "periodic":
        raise WarpdemError("--tile needs a [drum] with ends = \"periodic\"")
    sim = simulation_for(scene, scene.builder.finalize(device or scene.settings.device))
    settle(scene, sim)
    tile = sim.particle_state()
    tile["length"] = length
    wall = scene.builder.walls[scene.drum.drum_wall]
    tile["wall_sphere_positions"], tile["wall_sphere_radii"] = wall.sphere_positions, wall.sphere_radii
    return tile


def scrambled(tile: dict, seed: int = 0) -> dict:
    """The slice with its grains in a random order (every per-grain array permuted alike)."""
    order = np.random.default_rng(seed).permutation(tile["position"].shape[0])
    per_grain = ("position", "velocity", "angular_velocity", "orientation", "radius", "id", "material")
    return {key: value[order] if key in per_grain else value for key, value in tile.items()}


def tile_particles(scene, tile: dict) -> None:
    """Replace the scene's grains by copies of ``tile`` along its periodic drum axis."""
    spec = scene.drum.spec
    copies = max(1, round(spec.length / tile["length"]))
    if abs(copies * tile["length"] - spec.length) > 1e-9 * spec.length:
        raise WarpdemError(f"drum.length = {spec.length:g} m is not a whole number of {tile['length']:g} m tiles")
    builder = scene.builder
    materials = list(builder.materials)
    builder.clear_particles()
    axis = spec.axis
    offsets = [(k - 0.5 * (copies - 1)) * tile["length"] * axis for k in range(copies)]
    # The wall too: the drum's own rings, spaced to fit the longer length, would not sit where
    # the slice's grains settled against them.
    wall = builder.walls[scene.drum.drum_wall]
    if wall.kind == "spheres":
        wall.sphere_positions = np.concatenate([tile["wall_sphere_positions"] + offset for offset in offsets])
        wall.sphere_radii = np.tile(tile["wall_sphere_radii"], copies)
    shifts = np.asarray(offsets)[:, None, :]  # (copies, 1, 3): all copies in one call per material
    for index in np.unique(tile["material"]):
        members = tile["material"] == index
        repeat = members.sum() * copies
        builder.add_particles(materials[index], np.tile(tile["radius"][members], copies),
                              (tile["position"][members][None, :, :] + shifts).reshape(repeat, 3),
                              velocities=np.tile(tile["velocity"][members], (copies, 1)),
                              angular_velocities=np.tile(tile["angular_velocity"][members], (copies, 1)),
                              label=f"{copies} tiles")


def load_tiled(scene_path, overrides, tile: dict):
    """The scene the overrides describe, its drum filled with copies of ``tile``. The scene is
    built at the tile's length and then stretched (the period and the drum's length): building
    the long drum's own grid of grains, which the copies replace anyway, was over half of the host
    time of a 1e7-grain point."""
    table, _ = read_scene_table(scene_path, overrides)
    length = float(table.get("drum", {}).get("length", tile["length"]))
    scene = load_scene(scene_path, [*overrides, f"drum.length={tile['length']!r}"])
    spec = scene.drum.spec
    spec.length = length
    scene.builder.set_periodic(spec.axis, length, origin=spec.center - 0.5 * length * spec.axis)
    tile_particles(scene, tile)
    return scene


def _progress(start: float, what: str) -> None:
    """One line per stage of a point (a 2e8-grain point spends minutes before its first step)."""
    print(f"      {time.perf_counter() - start:7.1f} s  {what}", file=sys.stderr, flush=True)


def every_law_rounds(sim, steps: int, rounds: int) -> dict:
    """``rounds`` rounds of ``steps`` steps with the contact kernels of the scene's laws and then
    with those of every law (``Simulation.set_contact_models``: the same results), alternating in
    one process on the same bed: what the other laws' code costs this scene."""
    from warpdem.kernels.contact_law import ALL_MODELS  # (here: older checkouts run this tool too)

    own = sim.forces.contact_models
    seconds = {"scene": [], "every_law": []}
    for _ in range(rounds):
        for name, models in (("scene", own), ("every_law", ALL_MODELS)):
            sim.set_contact_models(models)
            seconds[name].append(timed_steps(sim, 0, steps) / steps)
    sim.set_contact_models(own)
    ratios = [b / a for a, b in zip(seconds["scene"], seconds["every_law"])]
    return dict(rounds=rounds, seconds_per_step_scene_laws=seconds["scene"],
                seconds_per_step_every_law=seconds["every_law"], every_law_ratio_median=float(np.median(ratios)),
                every_law_ratios=ratios, scene_contact_models=str(own))


def measure(scene_path, overrides, warmup: int, steps: int, settle_first: bool, device: str | None,
            tile: dict | None = None, every_law: int = 0) -> dict:
    start = time.perf_counter()
    scene = load_scene(scene_path, overrides) if tile is None else load_tiled(scene_path, overrides, tile)
    # A settled bed overlaps by its contacts' deflections; the slice passed the check when built.
    model = scene.builder.finalize(device or scene.settings.device, check_overlaps=tile is None)
    _progress(start, f"{model.particle_count} particles on {model.device}")
    sim = simulation_for(scene, model)
    _progress(start, f"simulation ready: {sim.memory_report()['total'] / 1e6:.1f} MB on the device")
    if settle_first and tile is None:
        settle(scene, sim)
    if scene.drum is not None:
        for wall in scene.drum.rotating_walls:
            sim.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
    sim.step(warmup)
    _progress(start, f"{warmup} warm-up steps done; timing {steps}")
    builds = int(sim.neighbors.builds.numpy()[0])
    seconds = timed_steps(sim, 0, steps)
    builds = int(sim.neighbors.builds.numpy()[0]) - builds
    speed = np.linalg.norm(sim.state.velocity.numpy(), axis=1)
    totals = sim.measure()
    variants = every_law_rounds(sim, steps, every_law) if every_law else None
    reorder = time_reorder(sim)
    memory = sim.memory_report()
    peak = wp.get_mempool_used_mem_high(sim.device) if sim.device.is_cuda and wp.is_mempool_enabled(sim.device) else 0
    n = model.particle_count
    return dict(device=describe_device(sim.device), particles=n, contacts_per_particle=(2.0 * totals.particle_contacts + totals.wall_contacts) / n,
                steps=steps, seconds_per_step=seconds / steps, particle_steps_per_second=n * steps / seconds,
                bytes_total=memory["total"], bytes_per_particle=memory["bytes_per_particle"], peak_pool_bytes=peak,
                neighbor_skin=sim.neighbors.skin, steps_per_list_build=steps / max(builds, 1),
                max_speed=float(speed.max()), mean_speed=float(speed.mean()), sort_interval=sim.sort_interval,
                sort_curve=sim.sorter.curve, seconds_per_reorder=reorder, memory=memory,
                **({"every_law": variants} if variants else {}))


def time_reorder(sim) -> float:
    """Wall seconds of one reorder by cell (``Simulation.reorder``, after one untimed that
    compiles its kernels), the device synchronised before and after: its cost per step is this
    over ``sort_interval`` steps. (After the timed steps: it changes only the order.)"""
    sim.reorder()
    wp.synchronize_device(sim.device)
    start = time.perf_counter()
    sim.reorder()
    wp.synchronize_device(sim.device)
    return time.perf_counter() - start


def plot(path, rows) -> float:
    plt = pyplot()
    n = np.array([r["particles"] for r in rows], dtype=float)
    t = np.array([r["seconds_per_step"] for r in rows])
    exponent = float(np.polyfit(np.log(n), np.log(t), 1)[0]) if len(rows) > 1 else float("nan")
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.loglog(n, t, "o-", label=f"measured (fit: t ~ N^{exponent:.2f})")
    left.set_xlabel("particles N")
    left.set_ylabel("seconds per step")
    left.grid(True, which="both", alpha=0.3)
    left.legend()
    right.loglog(n, [r["particle_steps_per_second"] for r in rows], "s-")
    right.set_xlabel("particles N")
    right.set_ylabel("particle-steps per second")
    right.grid(True, which="both", alpha=0.3)
    figure.suptitle(f"{rows[0]['device']}")
    figure.tight_layout()
    save_figure(figure, path, dpi=110)
    return exponent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene")
    parser.add_argument("--vary", required=True, metavar="KEY=V1,V2,...", help="the override that sets each point")
    parser.add_argument("--set", dest="overrides", action="append", default=[], help="fixed overrides")
    parser.add_argument("--device")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--settle", action="store_true")
    parser.add_argument("--tile", type=float, default=None, metavar="L0",
                        help="settle one periodic drum slice of length L0 (m) and repeat it to each drum.length")
    parser.add_argument("--scramble", action="store_true",
                        help="with --tile: shuffle the slice's grains before repeating it, the order a long run's "
                             "mixing leaves (neighbours far apart in memory) instead of the build's grid order")
    parser.add_argument("--sort-curve", choices=("morton", "rows"), default=None,
                        help="the order of the cells a reorder by cell (simulation.sort_interval) puts the grains "
                             "in: the same as --set simulation.sort_curve=... (default: the scene's, rows)")
    parser.add_argument("--every-law-rounds", type=int, default=0, metavar="R",
                        help="after each point's timing, R rounds alternating the contact kernels of the scene's laws "
                             "and of every law (same results): the cost of the other laws' code")
    parser.add_argument("--out", default="runs/scaling")
    args = parser.parse_args(argv)
    if args.sort_curve:
        args.overrides.append(f'simulation.sort_curve="{args.sort_curve}"')
    key, _, values = args.vary.partition("=")
    if not key or not values:
        print("scaling: --vary needs KEY=V1,V2,...", file=sys.stderr)
        return 2
    rows = []
    out = Path(args.out)
    tile = None
    if args.tile is not None:
        print(f"settling a {args.tile:g} m slice to repeat ...", file=sys.stderr, flush=True)
        try:
            tile = settled_tile(args.scene, args.overrides, args.tile, args.device)
        except WarpdemError as error:
            print(f"scaling: {error}", file=sys.stderr)
            return 2
        print(f"    {tile['position'].shape[0]} grains per slice", file=sys.stderr, flush=True)
        if args.scramble:
            tile = scrambled(tile)
    elif args.scramble:
        print("scaling: --scramble needs --tile", file=sys.stderr)
        return 2
    for k, value in enumerate(values.split(",")):
        label = f"{key}={value}"
        print(f"[{k + 1}/{len(values.split(','))}] {label} ...", file=sys.stderr, flush=True)
        try:
            row = measure(args.scene, [*args.overrides, label], args.warmup, args.steps, args.settle, args.device, tile,
                          args.every_law_rounds)
        except WarpdemError as error:
            print(f"scaling: {label}: {error}", file=sys.stderr)
            return 2
        row["label"] = label
        rows.append(row)
        # Written after every point (atomically), so that a sweep cut short keeps what it measured.
        write_csv(out / "scaling.csv", COLUMNS, rows)
        print(f"    {row['particles']} particles: {row['seconds_per_step'] * 1e3:.3f} ms/step, "
              f"{row['particle_steps_per_second']:.3g} particle-steps/s, {row['bytes_per_particle']:.0f} B/particle, "
              f"{row['steps_per_list_build']:.1f} steps per list build, fastest grain {row['max_speed']:.3g} m/s",
              file=sys.stderr, flush=True)
        if "every_law" in row:
            print(f"    every law's kernels against the scene's: {row['every_law']['every_law_ratio_median']:.3f} "
                  f"(median of {args.every_law_rounds} rounds)", file=sys.stderr, flush=True)
    exponent = plot(out / "scaling.png", rows)
    write_json(out / "scaling.json", dict(scene=args.scene, vary=args.vary, overrides=args.overrides, warmup=args.warmup,
                                          steps=args.steps, tile=args.tile, scramble=args.scramble,
                                          fitted_exponent=exponent, points=rows))
    print(f"fitted exponent of time per step: {exponent:.3f}; outputs in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
