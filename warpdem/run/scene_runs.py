"""Scene files through the runner: the same Run, stages and writers a Python script builds.

    scene = load_scene("scenes/rotating_drum.toml")
    result = run_scene(scene, "runs/rotating_drum")
    resume_run("runs/rotating_drum/checkpoints/latest.ckpt.npz")      # after an interruption

A scene's writers come from its ``[simulation]`` table: energy.csv every ``output_interval``
(also the interval of the run's checks), state.npz, summary.json, plots, a USD trajectory at
``fps`` (default: one frame per output interval; ``usd = false`` leaves it out), a ParaView
series with ``vtk = true`` (or ``warpdem run --vtk``), checkpoints every
``checkpoint_interval`` seconds of wall time and at each stage's end.
"""

from __future__ import annotations

from pathlib import Path

from warpdem.engine.device import resolve_device
from warpdem.engine.simulation import Simulation
from warpdem.errors import SceneError
from warpdem.io.files import prepare_output_folder
from warpdem.run.checkpoint import load_checkpoint
from warpdem.run.runner import Run, RunResult, log_to_stderr
from warpdem.run.writers import Checkpoints, EnergyCsv, Plots, StateFile, Summary, UsdTrajectory, VtkSeries


def model_for(scene, device):
    """The scene finalized onto ``device`` with its ``[simulation]`` checks (initial overlaps)."""
    return scene.builder.finalize(device, max_initial_overlap=scene.settings.max_initial_overlap)


def simulation_for(scene, model) -> Simulation:
    """The scene's ``[simulation]`` settings applied to a finalized model."""
    return Simulation(model, **scene.settings.simulation_options(), max_particles=scene.builder.limits.max_particles)


BUILD_NOTICE_PARTICLES = 1_000_000
"""Scenes of this many grains or more say so before the model is built (a minute per ~1e7 on a CPU)."""


def _simulation(scene, device: str | None, log=None) -> Simulation:
    """The scene on ``device`` (default: its own), with its settings."""
    device = resolve_device(device or scene.settings.device)
    if log is not None and scene.builder.particle_count >= BUILD_NOTICE_PARTICLES:
        log(f"building {scene.builder.particle_count:,} grains and {scene.builder.wall_sphere_count:,} wall spheres "
            f"on {device.alias} (initial overlaps, cell tables; Ctrl-C stops)")
    return simulation_for(scene, model_for(scene, device))


def scene_writers(scene) -> list:
    """The writers a scene file's ``[simulation]`` table asks for (module docstring)."""
    s = scene.settings
    frames = dict(fps=s.fps) if s.fps > 0 else dict(every=s.output_interval)
    writers = [EnergyCsv(every=s.output_interval), StateFile(), Summary(), Plots()]
    if s.usd:
        writers.append(UsdTrajectory(**frames))
    if s.vtk:
        writers.append(VtkSeries(**frames))
    if scene.builder.inflows or scene.builder.outflows:
        from warpdem.run.flow_writers import FlowBooks

        writers.append(FlowBooks(every=s.output_interval))
    writers.append(Checkpoints(every_seconds=s.checkpoint_interval))
    return writers


def scene_run(scene, sim: Simulation, device_request=None, progress: bool = True, log=None) -> Run:
    """The Run of a scene file: its stages and writers around ``sim``."""
    title = Path(scene.path).stem if scene.path else "run"
    return Run(sim, scene.stages, scene_writers(scene), check_every=scene.settings.output_interval, title=title,
               scene=scene, device_request=device_request or scene.settings.device, progress=progress, log=log,
               limits=scene.builder.limits)


def run_scene(scene, out_dir, device: str | None = None, progress: bool = True, log=None,
              interrupt_after_step: int | None = None) -> RunResult:
    """Run a scene from its initial state and write its outputs into ``out_dir``."""
    return scene_run(scene, _simulation(scene, device, (log or log_to_stderr) if progress else None), device,
                     progress, log).execute(
        out_dir, interrupt_after_step=interrupt_after_step)


RESUME_SETTABLE = ("stages.N.KEY (any stage setting but its type)", "simulation.duration (a plain scene's one stage)",
                   "simulation.checkpoint_interval")
"""What ``warpdem resume --set`` may change: how the run goes on, never the scene it runs."""


def check_resume_override(text: str) -> None:
    """Refuse a resume's ``--set`` that would change the scene (its grains, materials, walls, dt)."""
    from warpdem.scene.file import parse_override

    path, _ = parse_override(text)
    if path in (["simulation", "checkpoint_interval"], ["simulation", "duration"]):
        return
    if len(path) == 3 and path[0] == "stages" and isinstance(path[1], int) and isinstance(path[2], str) \
            and path[2] != "type":
        return
    raise SceneError(f"--set {text}: a resume continues the same scene, so only {', '.join(RESUME_SETTABLE)} can "
                     "change; to change the physics, start a new run from the checkpoint's state (its run's "
                     "state.npz) with simulation.initial_state", key="--set")


def scene_from_progress(meta: dict, overrides, device, checkpoint):
    """The scene a checkpoint's run read (its text, folder and overrides as the checkpoint
    recorded them, then ``overrides``), a clear error when the record is damaged."""
    from warpdem.io.inputs import parse_toml
    from warpdem.scene.file import apply_overrides, scene_from_table

    if not isinstance(meta.get("scene_path"), str) or not isinstance(meta.get("scene_dir"), str) or not all(
            isinstance(o, str) for o in meta.get("overrides", [])):
        raise SceneError("damaged checkpoint: its scene record is missing or of the wrong kind", file=str(checkpoint))
    try:
        table = parse_toml(meta["scene_text"], file=str(checkpoint))
    except SceneError as error:
        raise SceneError(f"damaged checkpoint: the scene text it holds does not parse ({error.message})",
                         file=str(checkpoint)) from None
    all_overrides = list(meta.get("overrides", [])) + list(overrides or [])
    try:
        apply_overrides(table, all_overrides)
        scene = scene_from_table(table, base_dir=Path(meta["scene_dir"]), path=Path(meta["scene_path"]),
                                 device=device)
    except SceneError as error:
        raise error.located(file=meta["scene_path"]) from None
    scene.text, scene.overrides = meta["scene_text"], tuple(all_overrides)
    return scene


def resume_run(checkpoint, out_dir=None, device: str | None = None, overrides=(), progress: bool = True, log=None,
               interrupt_after_step: int | None = None) -> RunResult:
    """Continue a scene file's run from a checkpoint (bit-identical to an uninterrupted run on the CPU)."""
    meta, _ = load_checkpoint(checkpoint)
    if not meta.get("scene_text"):
        raise SceneError("this checkpoint comes from a run built in Python, not read from a scene file, so "
                         "`warpdem resume` cannot rebuild it: rebuild the same simulation, stages and writers "
                         "in Python and call Run.execute(out_dir, resume_from=checkpoint)", file=str(checkpoint))
    for text in overrides or ():
        check_resume_override(text)
    device = device or meta.get("device")
    scene = scene_from_progress(meta, overrides, device, checkpoint)
    out = prepare_output_folder(out_dir or meta["out_dir"], key="--out")
    run = scene_run(scene, _simulation(scene, device, (log or log_to_stderr) if progress else None), device,
                    progress, log)
    return run.execute(out, resume_from=checkpoint, interrupt_after_step=interrupt_after_step)
