"""Steps per second of the box scene over particle counts on one device (a first look; the
scaling study of issue 5 supersedes it).

    python tools/throughput.py --device cuda:0 --particles 10000 100000 1000000 --steps 500
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_devices import box_scene  # noqa: E402
from timing import timed_steps  # noqa: E402
from warpdem import Simulation  # noqa: E402
from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--device", default="auto")
    parser.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    rows = []
    for n in args.particles:
        sim = Simulation(box_scene(n).finalize(None if args.device == "auto" else args.device))
        seconds = timed_steps(sim, args.steps, args.steps)  # warm-up as long: the bed starts falling
        row = dict(device=describe_device(sim.device), particles=sim.model.particle_count, steps=args.steps,
                   seconds_per_step=seconds / args.steps,
                   particle_steps_per_second=sim.model.particle_count * args.steps / seconds,
                   neighbor_entries=sim.neighbors.capacity, contacts=sim.measure().contacts)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        write_json(Path(args.out) / "throughput.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
