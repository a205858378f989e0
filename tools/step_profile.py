"""Where a step's time goes: seconds per step of each kernel (and the hash-grid build) of a scene.

    python tools/step_profile.py scenes/rotating_drum.toml [--set KEY=VALUE ...] [--device cuda:0] \\
        [--tile L0] [--warmup 100] [--steps 50] [--graph] [--out DIR]

Runs the scene's first steps untimed, then ``--steps`` steps without a captured graph so that every
launch is seen: on CUDA through Warp's activity timing (device times of kernels, copies and
memsets), on the CPU by timing each launch (the CPU backend runs them synchronously). The sum is
close to a step's time; a graph replay (tools/scaling.py) saves the launch overheads on top.
With ``--graph`` (CUDA) the steps are replayed from their captured graphs, as a run does, and the
activity timing sees the kernels inside them: the wall time per step beyond the kernels' sum is
what the graph's nodes and conditional branches cost between them.
Writes step_profile.json; prints a table, largest first.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import warp as wp


from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402
from warpdem.run.scene_runs import simulation_for  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scaling import settled_tile, tile_particles  # noqa: E402


def _timed_cpu(sim, steps: int) -> dict[str, float]:
    """Each launch and hash-grid build timed on the host (CPU launches are synchronous)."""
    totals: dict[str, float] = defaultdict(float)
    launch, build = wp.launch, wp.HashGrid.build

    def timed_launch(kernel, *args, **kwargs):
        start = time.perf_counter()
        result = launch(kernel, *args, **kwargs)
        totals[kernel_name(kernel.key)] += time.perf_counter() - start
        return result

    def timed_build(grid, *args, **kwargs):
        start = time.perf_counter()
        result = build(grid, *args, **kwargs)
        totals["hash_grid_build"] += time.perf_counter() - start
        return result

    wp.launch, wp.HashGrid.build = timed_launch, timed_build
    try:
        sim.step(steps)
    finally:
        wp.launch, wp.HashGrid.build = launch, build
    return totals


def kernel_name(name: str) -> str:
    """A kernel's name as its module defines it: a factory's kernel (``make_X__locals__name``)
    by its own name; CUDA's activity names without their hash and ``_cuda_kernel_forward``."""
    name = name.split("__locals__")[-1]
    if name.endswith("_cuda_kernel_forward"):
        name = name[: -len("_cuda_kernel_forward")].rsplit("_", 1)[0]
    return name


def _timed_cuda(sim, steps: int) -> dict[str, float]:
    totals: dict[str, float] = defaultdict(float)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    sim.step(steps)
    for result in wp.timing_end():
        totals[kernel_name(result.name)] += result.elapsed * 1e-3
    return totals


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--device")
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--tile", type=float, default=None, metavar="L0",
                        help="a periodic drum made of settled slices of length L0 (m), as tools/scaling.py --tile")
    parser.add_argument("--graph", action="store_true",
                        help="replay captured graphs (CUDA: kernels inside them timed; CPU: wall time only)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    scene = load_scene(args.scene, args.overrides)
    if args.tile is not None:
        tile_particles(scene, settled_tile(args.scene, args.overrides, args.tile, args.device))
    model = scene.builder.finalize(args.device or scene.settings.device, check_overlaps=args.tile is None)
    sim = simulation_for(scene, model)
    sim.use_graph = sim.use_graph and args.graph
    if scene.drum is not None:
        for wall in scene.drum.rotating_walls:
            sim.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
    sim.step(args.warmup)
    sim.prepare(args.steps)
    wp.synchronize_device(sim.device)
    start = time.perf_counter()
    if sim.device.is_cuda:
        totals = _timed_cuda(sim, args.steps)
    elif sim.use_graph:
        sim.step(args.steps)  # a replay launches nothing from Python: only the wall time is seen
        totals = {}
    else:
        totals = _timed_cpu(sim, args.steps)
    wall = (time.perf_counter() - start) / args.steps
    mode = "graph" if sim.use_graph else "no graph"
    per_step = {name: seconds / args.steps for name, seconds in sorted(totals.items(), key=lambda kv: -kv[1])}
    row = dict(device=describe_device(sim.device), scene=args.scene, overrides=args.overrides,
               particles=model.particle_count, steps=args.steps, graph=sim.use_graph, wall_seconds_per_step=wall,
               measured_seconds_per_step=sum(per_step.values()), seconds_per_step=per_step)
    print(f"{row['device']}: {model.particle_count} particles, {wall * 1e3:.3f} ms per step (wall, {mode}); kernels and copies {sum(per_step.values()) * 1e3:.3f} ms")
    for name, seconds in per_step.items():
        print(f"  {seconds * 1e3:9.4f} ms  {name}")
    if args.out:
        write_json(Path(args.out) / "step_profile.json", row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
