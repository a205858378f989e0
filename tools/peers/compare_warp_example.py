"""warpdem against Warp's own DEM example (warp/examples/core/example_dem.py) at the same N and device.

    python tools/peers/compare_warp_example.py [--device cpu|cuda:0] [--frames 2]

The example: 65,536 spheres (a 32 x 64 x 32 block) on a ground plane, linear contact with a
friction cap and cohesion, semi-implicit Euler, the hash grid rebuilt once per frame of 64
substeps (a captured graph, on the CPU too with Warp 1.19). It does far less physics than warpdem (no tangential history,
no rotation, no walls but a plane, no Gear rows, a grid per 64 steps). warpdem: the box scene of
tools/compare_devices.py at the same N with gear5 and with euler. Both are timed after a warm-up
frame, the device synchronised around the clock; reports particle-steps per second and the
ratio, and writes compare_warp_example.json into --out.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import sys
import time
from pathlib import Path

import warp as wp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from warpdem.engine.device import graphs_supported  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402

def load_example():
    path = Path(wp.__file__).parent / "examples" / "core" / "example_dem.py"
    spec = importlib.util.spec_from_file_location("warp_example_dem", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _NoCapture:
    """Stand-in for wp.ScopedCapture where the CPU has no graphs (Warp < 1.19; the example captures in __init__)."""

    graph = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def example_rate(device: str, frames: int) -> dict:
    module = load_example()
    with wp.ScopedDevice(device):
        # The example captures its substeps as a graph; a Warp without CPU capture gets a stand-in.
        capture = graphs_supported(device)
        original = module.wp.ScopedCapture
        if not capture:
            module.wp.ScopedCapture = lambda *a, **k: _NoCapture()
        try:
            example = module.Example(stage_path=None)
        finally:
            module.wp.ScopedCapture = original
        if not capture:
            example.use_graph_capture = False
        timer = module.wp.ScopedTimer
        module.wp.ScopedTimer = lambda *a, **k: contextlib.nullcontext()
        try:
            example.step()  # warm-up (compile)
            wp.synchronize_device(device)
            start = time.perf_counter()
            for _ in range(frames):
                example.step()
            wp.synchronize_device(device)
            seconds = time.perf_counter() - start
        finally:
            module.wp.ScopedTimer = timer
        n = len(example.x)
        steps = frames * example.sim_substeps
    return dict(code="warp example_dem", particles=n, steps=steps, seconds=seconds,
                particle_steps_per_second=n * steps / seconds)


def warpdem_rate(device: str, particles: int, steps: int, integrator: str) -> dict:
    from compare_devices import box_scene
    from timing import timed_steps
    from warpdem import Simulation

    sim = Simulation(box_scene(particles).finalize(device), integrator=integrator)
    seconds = timed_steps(sim, 20, steps)
    n = sim.model.particle_count
    return dict(code=f"warpdem {integrator}", particles=n, steps=steps, seconds=seconds,
                particle_steps_per_second=n * steps / seconds)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--frames", type=int, default=2)
    parser.add_argument("--out", default=".")
    args = parser.parse_args(argv)
    base = example_rate(args.device, args.frames)
    rows = [base]
    for integrator in ("gear5", "euler"):
        rows.append(warpdem_rate(args.device, base["particles"], base["steps"], integrator))
    for row in rows:
        row["device"] = args.device
        row["ratio_to_example"] = row["particle_steps_per_second"] / base["particle_steps_per_second"]
        print(json.dumps(row), flush=True)
    write_json(Path(args.out) / "compare_warp_example.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
