"""CPU against CUDA on one many-particle scene: same steps, then the differences.

    python tools/compare_devices.py [--particles 8000] [--steps 200 1000] [--out DIR]

Builds a box of spheres falling and colliding (box_fill at a larger size), runs it on the CPU
and on cuda:0 from the same initial state, and reports after each step count: the largest
position and velocity differences (relative to the radius and the largest speed), the kinetic
energies and the contact counts on both devices, and the throughput of each (particle-steps/s,
device synchronised before the clock is read). Writes compare_devices.json into --out.

The two devices run the same kernels in the same order (the hash grid's stable sort fixes the
neighbour order), but the CUDA compiler contracts a*b+c into fused multiply-adds and uses its
own sqrt/division rounding, so the results agree to float32 round-off at first and then drift
apart as collisions amplify differences (granular flow is chaotic): compare early steps
pointwise and late steps statistically.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import warpdem  # noqa: E402
from warpdem import SceneBuilder, Simulation  # noqa: E402
from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402


def box_scene(particles: int, seed: int = 1, material: dict | None = None) -> SceneBuilder:
    """``material``: the grains' and walls' material keys instead of the default linear glass's."""
    side = max(2, round(particles ** (1.0 / 3.0)))
    radius, spacing = 0.002, 0.0042
    rng = np.random.default_rng(seed)
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("glass", **(material or dict(density=2500.0, normal_stiffness=2e3, poisson_ratio=0.25,
                                                restitution=0.6, friction=0.4)))
    axis = spacing * (np.arange(side) - (side - 1) / 2)
    grid = np.stack(np.meshgrid(axis, axis, spacing * np.arange(side) + 0.005, indexing="ij"), -1).reshape(-1, 3)
    directions = rng.normal(size=grid.shape)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    b.add_particles("glass", radius, grid, velocities=0.1 * directions)
    half = spacing * side / 2 + 0.003
    b.add_plane((0, 0, 0), (0, 0, 1), "glass")
    for axis_index in range(2):
        for sign in (-1.0, 1.0):
            point, normal = np.zeros(3), np.zeros(3)
            point[axis_index], normal[axis_index] = sign * half, -sign
            b.add_plane(point, normal, "glass")
    return b


def run(builder: SceneBuilder, device: str, checkpoints: list[int]) -> dict:
    sim = Simulation(builder.finalize(device))
    sim.step(5)  # compile and warm up (and capture a graph) before the clock
    wp.synchronize_device(sim.device)
    out, done, seconds = {}, 5, 0.0
    for target in checkpoints:
        sim.prepare(target - done)  # capture this leg's graph before the clock
        start = time.perf_counter()
        sim.step(target - done)
        wp.synchronize_device(sim.device)
        seconds += time.perf_counter() - start
        done = target
        totals = sim.measure()
        out[target] = dict(position=sim.particle_array("position").astype(np.float64),  # (by id: each device
                           velocity=sim.particle_array("velocity").astype(np.float64),  # may reorder its own way)
                           kinetic=totals.kinetic_total, contacts=totals.contacts, seconds=seconds)
    out["device"] = describe_device(sim.device)
    out["dt"] = sim.dt
    out["particles"] = sim.model.particle_count
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=8000)
    parser.add_argument("--steps", type=int, nargs="+", default=[200, 1000, 4000])
    parser.add_argument("--out", default=".")
    args = parser.parse_args(argv)
    if wp.get_cuda_device_count() == 0:
        print("compare_devices: no CUDA device here; nothing to compare", file=sys.stderr)
        return 1
    builder = box_scene(args.particles)
    cpu, cuda = run(builder, "cpu", args.steps), run(builder, "cuda:0", args.steps)
    radius, report = 0.002, dict(particles=cpu["particles"], dt=cpu["dt"], cpu=cpu["device"], cuda=cuda["device"],
                                 warp=wp.config.version, warpdem=warpdem.__version__, points=[])
    for steps in args.steps:
        a, b = cpu[steps], cuda[steps]
        speed = max(np.abs(a["velocity"]).max(), 1e-30)
        point = dict(steps=steps, max_position_difference_over_radius=float(np.abs(a["position"] - b["position"]).max() / radius),
                     max_velocity_difference_over_max_speed=float(np.abs(a["velocity"] - b["velocity"]).max() / speed),
                     kinetic_cpu=a["kinetic"], kinetic_cuda=b["kinetic"],
                     kinetic_relative_difference=abs(a["kinetic"] - b["kinetic"]) / max(a["kinetic"], 1e-300),
                     contacts_cpu=a["contacts"], contacts_cuda=b["contacts"],
                     cpu_particle_steps_per_second=cpu["particles"] * (steps - 5) / a["seconds"],
                     cuda_particle_steps_per_second=cuda["particles"] * (steps - 5) / b["seconds"])
        point["cuda_over_cpu_speed"] = point["cuda_particle_steps_per_second"] / point["cpu_particle_steps_per_second"]
        report["points"].append(point)
        print(json.dumps(point))
    out = Path(args.out)
    write_json(out / "compare_devices.json", report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
