"""Device memory bandwidth from a device-to-device copy: the ceiling a step's memory traffic meets.

    python tools/bandwidth.py [--device cuda:0] [--mib 1024] [--repeats 20] [--out DIR]

Copies an array of ``--mib`` MiB into another ``--repeats`` times after one untimed copy, the
device synchronised around the clock; reports bytes moved per second counting the read and the
write (2 x size per copy), as the vendors' STREAM-like copy numbers do. Writes bandwidth.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import warp as wp


from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402


def copy_bandwidth(device, mebibytes: int, repeats: int) -> dict:
    words = mebibytes * (1 << 20) // 4
    source = wp.ones(words, dtype=wp.float32, device=device)
    target = wp.zeros(words, dtype=wp.float32, device=device)
    wp.copy(target, source)
    wp.synchronize_device(device)
    start = time.perf_counter()
    for _ in range(repeats):
        wp.copy(target, source)
    wp.synchronize_device(device)
    seconds = time.perf_counter() - start
    moved = 2.0 * words * 4 * repeats
    return dict(device=describe_device(wp.get_device(device)), mebibytes=mebibytes, repeats=repeats,
                seconds_per_copy=seconds / repeats, bytes_per_second=moved / seconds)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    parser.add_argument("--mib", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    wp.init()
    row = copy_bandwidth(args.device or wp.get_preferred_device(), args.mib, args.repeats)
    print(json.dumps(row))
    if args.out:
        write_json(Path(args.out) / "bandwidth.json", row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
