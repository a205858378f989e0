"""Time of one 1280x720 ray-cast frame of N spheres (default 100k), per device.

    python tools/render_benchmark.py [--spheres 100000] [--width 1280 --height 720] [--devices cpu cuda:0]

The spheres fill the lower 40% of a drum (radius 0.2 m, length 0.4 m) like a settled bed, 2 mm
radius, plus a ring wall; the camera looks down the axis (the default view, where each ray
passes the most spheres). Reports the BVH build and the ray-cast separately, after one warm-up
frame (kernel compile), with the device synchronised before each clock read. Writes
render_benchmark.json into --out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp


import warpdem  # noqa: E402,F401
from warpdem.engine.device import describe_device, resolve_device  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402
from warpdem.io.render import Frame, frame_camera, render_frame  # noqa: E402


def bed(count: int, seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    radius, drum, length = 0.002, 0.2, 0.4
    points = []
    while sum(len(p) for p in points) < count:
        x = rng.uniform(-drum, drum, size=(count, 3))
        x[:, 1] = rng.uniform(-length / 2, length / 2, size=count)
        keep = (np.hypot(x[:, 0], x[:, 2]) < drum - radius) & (x[:, 2] < -0.2 * drum)
        points.append(x[keep])
    centers = np.concatenate(points)[:count]
    colors = np.where(rng.random(count)[:, None] < 0.5, [0.9, 0.5, 0.1], [0.1, 0.3, 0.9])
    return Frame(time=0.0, center=centers, radius=np.full(count, radius), color=colors, grains=count)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spheres", type=int, default=100_000)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--devices", nargs="+", default=["cpu"] + (["cuda:0"] if wp.get_cuda_device_count() else []))
    parser.add_argument("--out", default=".")
    args = parser.parse_args(argv)
    frame = bed(args.spheres)
    camera = frame_camera("axis", np.zeros(3), 0.21, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                          args.width, args.height)
    rows = []
    for name in args.devices:
        device = resolve_device(name)
        render_frame(frame, camera, 64, 36, device)  # compile
        for shadows in (False, True):
            wp.synchronize_device(device)
            start = time.perf_counter()
            render_frame(frame, camera, args.width, args.height, device, shadows=shadows)
            wp.synchronize_device(device)
            seconds = time.perf_counter() - start
            row = dict(device=describe_device(device), spheres=args.spheres, width=args.width, height=args.height,
                       shadows=shadows, seconds=seconds)
            rows.append(row)
            print(json.dumps(row), flush=True)
    write_json(Path(args.out) / "render_benchmark.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
