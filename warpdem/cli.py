"""Command line: ``warpdem run SCENE.toml [--out DIR] [--device D] [--set section.key=value ...]`` and
``warpdem resume CHECKPOINT [--out DIR] [--device D] [--set ...]`` and
``warpdem render TRAJECTORY.usd [--out DIR] [--frames a:b:step] [--camera ...] [--gif FILE] ...``.

Bad input (scene file, --set, device) prints one line naming the file, the key and what is
allowed, and exits with code 2; a run that cannot go on exits with code 1; no tracebacks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 1


def _run_options(command, out_help: str, set_help: str) -> None:
    command.add_argument("--out", help=out_help)
    command.add_argument("--device", help='"auto", "cpu", "cuda" or "cuda:N" (overrides simulation.device)')
    command.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                         help=set_help)
    command.add_argument("--quiet", action="store_true", help="no progress lines")


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="warpdem", description="Discrete element simulations of spheres on NVIDIA Warp.")
    parser.add_argument("--version", action="version", version=f"warpdem {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run a scene file and write energy.csv, state.npz, summary.json")
    run.add_argument("scene", help="scene file (TOML), e.g. scenes/rotating_drum.toml")
    _run_options(run, "output folder (default: runs/<scene name>)",
                 "override a scene value, TOML syntax, e.g. --set simulation.duration=0.5 (repeatable)")
    resume = commands.add_parser("resume", help="continue a staged run from a checkpoint")
    resume.add_argument("checkpoint", help="e.g. runs/rotating_drum/checkpoints/latest.ckpt.npz")
    _run_options(resume, "output folder (default: the original run's)",
                 "change a stage setting, e.g. --set stages.0.max_duration=3 (the scene must stay the same)")
    render = commands.add_parser("render", help="ray-cast PNG frames (and a GIF) of a USD trajectory")
    render.add_argument("trajectory", help="e.g. runs/rotating_drum/trajectory.usdc")
    render.add_argument("--out", help="folder for frame_NNNNN.png (default: frames/ beside the trajectory)")
    render.add_argument("--frames", help="a:b:step (Python slice of the frame numbers) or one frame")
    render.add_argument("--width", type=int, default=1280)
    render.add_argument("--height", type=int, default=720)
    render.add_argument("--camera", default="axis", help="axis (default: down the drum axis), side, iso, or x,y,z")
    render.add_argument("--color-by", default="species", help="species (default), speed or id")
    render.add_argument("--gif", help="also write an animated GIF here")
    render.add_argument("--device", help='"auto", "cpu", "cuda" or "cuda:N" (default: auto)')
    render.add_argument("--no-shadows", action="store_true")
    render.add_argument("--quiet", action="store_true")
    return parser


def _check_device(device: str) -> None:
    from .device import resolve_device
    from .errors import SceneError

    try:
        resolve_device(device)
    except SceneError as error:
        raise SceneError(error.message, key="--device") from None


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from .errors import SceneError, SimulationError

    try:
        if args.command == "run":
            from .run import run_scene
            from .scene_file import load_scene

            scene = load_scene(args.scene, args.overrides)
            if args.device is not None:
                _check_device(args.device)
            out = Path(args.out) if args.out else Path("runs") / Path(args.scene).stem
            if scene.stages:
                from .staged import run_staged

                run_staged(scene, out, device=args.device, progress=not args.quiet)
            else:
                run_scene(scene, out, device=args.device, progress=not args.quiet)
        elif args.command == "render":
            from .render import render_trajectory

            if args.device is not None:
                _check_device(args.device)
            out = Path(args.out) if args.out else Path(args.trajectory).parent / "frames"

            def show(done, total, path):
                if not args.quiet:
                    print(f"rendered {done}/{total}: {path}", file=sys.stderr)

            render_trajectory(args.trajectory, out, frames=args.frames, width=args.width, height=args.height,
                              camera=args.camera, color_by=args.color_by, gif=args.gif, device=args.device,
                              shadows=not args.no_shadows, progress=show)
        elif args.command == "resume":
            from .staged import resume_run

            if args.device is not None:
                _check_device(args.device)
            resume_run(args.checkpoint, out_dir=args.out, device=args.device, overrides=args.overrides,
                       progress=not args.quiet)
        return 0
    except SceneError as error:
        if error.file is None and args.command == "run" and error.key not in ("--device", "--set"):
            error = error.located(file=args.scene)
        print(f"warpdem: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SimulationError as error:
        print(f"warpdem: run stopped: {error}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except KeyboardInterrupt:
        print("warpdem: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
