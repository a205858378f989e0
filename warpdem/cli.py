"""Command line: ``warpdem run SCENE.toml [--out DIR] [--device D] [--set section.key=value ...]`` and
``warpdem resume CHECKPOINT [--out DIR] [--device D] [--set ...]`` (both over MPI ranks with
``--ranks N`` or under ``mpiexec -n N``: ``warpdem.run.ranks``) and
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
    command.add_argument("--ranks", type=int, metavar="N",
                         help="run over N MPI ranks (slabs along the drum's axis; starts mpiexec itself; the same "
                              "as mpiexec -n N warpdem ...)")
    command.add_argument("--vtk", action="store_true",
                         help="also write a ParaView series (trajectory.pvd, vtk/*.vtp): simulation.vtk = true")


def _parser() -> argparse.ArgumentParser:
    from warpdem import __version__

    parser = argparse.ArgumentParser(prog="warpdem", description="Discrete element simulations of spheres on NVIDIA Warp.")
    parser.add_argument("--version", action="version", version=f"warpdem {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run a scene file: energy.csv, state.npz, summary.json, plots, a USD "
                                          "trajectory, checkpoints (and with --vtk a ParaView series)")
    run.add_argument("scene", help="scene file (TOML), e.g. scenes/rotating_drum.toml")
    _run_options(run, "output folder (default: runs/<scene name>)",
                 "override a scene value, TOML syntax, e.g. --set simulation.duration=0.5 (repeatable)")
    resume = commands.add_parser("resume", help="continue a run from a checkpoint")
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
    from warpdem.engine.device import resolve_device
    from warpdem.errors import SceneError

    try:
        resolve_device(device)
    except SceneError as error:
        raise SceneError(error.message, key="--device") from None


def _without_ranks(argv: list[str]) -> list[str]:
    """The command line less its ``--ranks N`` (the relaunched processes run under mpiexec)."""
    out, skip = [], False
    for k, arg in enumerate(argv):
        if skip:
            skip = False
        elif arg == "--ranks":
            skip = True
        elif not arg.startswith("--ranks="):
            out.append(arg)
    return out


def _over_ranks(args) -> int:
    """``run``/``resume`` on the ranks of the MPI launcher that started this process (or, for a
    checkpoint of a run over ranks, on this one process)."""
    from warpdem.run import ranks

    if args.command == "run":
        from warpdem.scene.file import load_scene

        overrides = list(args.overrides) + (["simulation.vtk=true"] if args.vtk else [])
        scene = load_scene(args.scene, overrides, device=args.device)
        out = Path(args.out) if args.out else Path("runs") / Path(args.scene).stem
        ranks.run_scene_on_ranks(scene, out, device=args.device, progress=not args.quiet)
    else:
        if args.vtk:
            from warpdem.errors import SceneError

            raise SceneError("--vtk cannot be added on resume: a run resumes with the writers it started with",
                             key="--vtk")
        ranks.resume_on_ranks(args.checkpoint, out_dir=args.out, device=args.device, overrides=args.overrides,
                              progress=not args.quiet)
    return 0


def main(argv=None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(raw)
    from warpdem.errors import SceneError, SimulationError

    rank_prefix = ""
    try:
        if args.command in ("run", "resume"):
            from warpdem.run.ranks import is_ranks_checkpoint, launched_ranks, relaunch

            launched = launched_ranks()
            if args.ranks is not None and launched == 1 and (args.ranks > 1 or args.ranks < 1):
                return relaunch(args.ranks, _without_ranks(raw))
            if args.device is not None:
                _check_device(args.device)
            if launched > 1 or (args.command == "resume" and is_ranks_checkpoint(args.checkpoint)):
                if launched > 1:
                    from warpdem.run.ranks import world

                    rank_prefix = f" (rank {world().Get_rank()} of {launched})"
                return _over_ranks(args)
        if args.command == "run":
            from warpdem.io.files import prepare_output_folder
            from warpdem.run.scene_runs import run_scene
            from warpdem.scene.file import load_scene

            overrides = list(args.overrides) + (["simulation.vtk=true"] if args.vtk else [])
            if args.device is not None:
                _check_device(args.device)
            scene = load_scene(args.scene, overrides, device=args.device)
            out = prepare_output_folder(Path(args.out) if args.out else Path("runs") / Path(args.scene).stem,
                                        key="--out")
            run_scene(scene, out, device=args.device, progress=not args.quiet)
        elif args.command == "render":
            from warpdem.io.render import render_trajectory

            if args.device is not None:
                _check_device(args.device)
            from warpdem.io.files import prepare_output_folder

            out = prepare_output_folder(Path(args.out) if args.out else Path(args.trajectory).parent / "frames",
                                        key="--out")

            def show(done, total, path):
                if not args.quiet:
                    print(f"rendered {done}/{total}: {path}", file=sys.stderr)

            render_trajectory(args.trajectory, out, frames=args.frames, width=args.width, height=args.height,
                              camera=args.camera, color_by=args.color_by, gif=args.gif, device=args.device,
                              shadows=not args.no_shadows, progress=show)
        elif args.command == "resume":
            from warpdem.run.scene_runs import resume_run

            if args.device is not None:
                _check_device(args.device)
            if args.vtk:
                raise SceneError("--vtk cannot be added on resume: a run resumes with the writers it started with",
                                 key="--vtk")
            resume_run(args.checkpoint, out_dir=args.out, device=args.device, overrides=args.overrides,
                       progress=not args.quiet)
        return 0
    except SceneError as error:
        if error.file is None and args.command == "run" and error.key not in ("--device", "--set", "--out", "--ranks",
                                                                              "--vtk", "mpi4py"):
            error = error.located(file=args.scene)
        _line(f"warpdem: error{rank_prefix}: {error}")
        return EXIT_BAD_INPUT
    except SimulationError as error:
        # (on ranks every rank stops alike: the engine agrees on its stops before raising them)
        _line(f"warpdem: run stopped{rank_prefix}: {error}")
        return EXIT_RUN_FAILED
    except KeyboardInterrupt:
        print("warpdem: interrupted", file=sys.stderr)
        return 130
    except Exception:
        if not rank_prefix:
            raise
        # A fault on one rank alone (a bug): the traceback, then every rank stopped (the others
        # would wait for this one in their next exchange).
        import traceback

        _line(f"warpdem: failed{rank_prefix}:\n{traceback.format_exc()}")
        from warpdem.run.ranks import world

        world().Abort(EXIT_RUN_FAILED)
        return EXIT_RUN_FAILED


def _line(text: str) -> None:
    """One message on stderr in one write (the ranks' lines interleave whole under mpiexec)."""
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


if __name__ == "__main__":
    sys.exit(main())
