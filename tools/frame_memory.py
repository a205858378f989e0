"""Peak host memory of a staged drum run against its number of trajectory frames.

    python tools/frame_memory.py --particles 1000000 --frames 10 100 --code /path/to/other/checkout

Each run is a fresh process: the rotating drum of scenes/rotating_drum.toml widened and
lengthened to about ``--particles`` grains, one rotate stage with a trajectory frame at every
step for ``--frames`` steps (USD on, no ParaView), then the process's peak resident memory
(VmHWM of /proc/self/status, the whole process: Python, NumPy, Warp's CPU arrays, usd-core) and
tracemalloc's peak (Python and NumPy allocations only). ``--code`` adds runs of another checkout
(its tree first on sys.path; e.g. the code before the runner of stages and writers, which kept
every frame in memory until the end) in the same invocation. Speed is not measured: CPU, one core.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "rotating_drum.toml"
BASE_GRAINS, BASE_RADIUS, BASE_LENGTH = 630, 0.04, 0.02
"""The scene as shipped: its grain count, drum radius and length (m)."""

CHILD = r"""
import json, sys, time, tracemalloc
code, scene, out = sys.argv[1], sys.argv[2], sys.argv[3]
if code:
    sys.path.insert(0, code)
tracemalloc.start()
start = time.perf_counter()
import os
if code and os.path.exists(code + "/warpdem/staged.py"):  # a checkout before the runner of stages and writers
    from warpdem.staged import run_staged as run_scene
    from warpdem.scene_file import load_scene
else:
    from warpdem.run.scene_runs import run_scene
    from warpdem.scene.file import load_scene
result = run_scene(load_scene(scene), out, device="cpu", progress=False, log=lambda s: None)
traced = tracemalloc.get_traced_memory()[1]
status = open("/proc/self/status").read()
hwm = int([l for l in status.splitlines() if l.startswith("VmHWM")][0].split()[1]) * 1024
import pathlib
latest = pathlib.Path(out) / "checkpoints" / "latest.ckpt.npz"
checkpoint = latest.stat().st_size if latest.exists() else None
print(json.dumps(dict(particles=result.simulation.model.particle_count, steps=result.simulation.step_count,
                      frames=result.summary.get("frames"), peak_rss_bytes=hwm, tracemalloc_peak_bytes=traced,
                      checkpoint_bytes=checkpoint,
                      wall_seconds=time.perf_counter() - start, warpdem=sys.modules["warpdem"].__file__)))
"""


def scene_text(particles: int, frames: int, dt: float) -> str:
    """The drum scaled to ``particles`` grains (radius x s, length x s, s^3 = N / N0), with one
    rotate stage of ``frames`` steps and a frame at every step."""
    scale = (particles / BASE_GRAINS) ** (1.0 / 3.0)
    text = SCENE.read_text()
    text = re.sub(r"^radius = [0-9.]+", f"radius = {BASE_RADIUS * scale!r}", text, flags=re.M)
    text = re.sub(r"^length = [0-9.]+", f"length = {BASE_LENGTH * scale!r}", text, flags=re.M)
    text = re.sub(r"^device = .*$", 'device = "cpu"', text, flags=re.M)
    text = re.sub(r"^fps = .*$", f"fps = {1.0 / dt!r}", text, flags=re.M)
    text = re.sub(r"^output_interval = .*$", f"output_interval = {(frames + 1) * dt!r}", text, flags=re.M)
    text = text[: text.index("[[stages]]")] + f'[[stages]]\ntype = "rotate"\nduration = {(frames - 0.5) * dt!r}\n'
    return text


def time_step() -> float:
    from warpdem.run.scene_runs import model_for, simulation_for
    from warpdem.scene.file import load_scene

    scene = load_scene(SCENE, ['simulation.device="cpu"'])
    return simulation_for(scene, model_for(scene, "cpu")).dt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1_000_000)
    parser.add_argument("--frames", type=int, nargs="+", default=[10, 100])
    parser.add_argument("--code", action="append", default=[], help="another checkout to measure too")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    dt = time_step()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        for code in ["", *args.code]:
            for frames in args.frames:
                scene = Path(folder) / f"drum_{frames}.toml"
                scene.write_text(scene_text(args.particles, frames, dt))
                run = subprocess.run([sys.executable, "-c", CHILD, code, str(scene), str(Path(folder) / "out")],
                                     capture_output=True, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
                if run.returncode:
                    sys.exit(f"run failed ({code or 'this checkout'}, {frames} frames):\n{run.stderr[-3000:]}")
                row = dict(json.loads(run.stdout.strip().splitlines()[-1]), code=code or str(ROOT),
                           frames_asked=frames)
                results.append(row)
                print(f"{row['code']}: {row['particles']} grains, {row['frames']} frames: peak RSS "
                      f"{row['peak_rss_bytes'] / 2**30:.2f} GiB, tracemalloc peak "
                      f"{row['tracemalloc_peak_bytes'] / 2**30:.2f} GiB, latest checkpoint "
                      f"{(row['checkpoint_bytes'] or 0) / 2**20:.0f} MiB ({row['wall_seconds']:.0f} s)", flush=True)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "frame_memory.json").write_text(json.dumps(dict(dt=dt, results=results), indent=2) + "\n")


if __name__ == "__main__":
    main()
