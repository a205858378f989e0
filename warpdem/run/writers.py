"""Writers of a run: each with its trigger, each carrying what it needs to resume in a checkpoint.

    EnergyCsv(every=0.01)          energy.csv (one row per trigger; stages named)
    StateFile()                    state.npz at the end (``warpdem.io.files.STATE_ARRAYS``)
    Summary()                      summary.json at the end (and when a run stops early)
    Plots()                        energy.png, and for a drum snapshot.png, at the end
    UsdTrajectory(fps=25)          trajectory.usdc, frame by frame (``warpdem.io.usd.TrajectoryFile``)
    VtkSeries(fps=25)              trajectory.pvd + vtk/*.vtp for ParaView (``warpdem.io.vtk``)
    Checkpoints(every_seconds=600) checkpoints/latest.ckpt.npz and one per stage end

A trigger is ``every`` simulated seconds (rounded to whole steps, counted from step 0),
``every_steps``, or ``fps`` frames per simulated second; ``at_stage_end`` adds the last step of
each stage. A writer is called by the runner (``warpdem.run.runner.Run``) as ``start`` (a fresh
run), ``resume`` (its checkpointed ``progress``), ``write`` (its trigger fired), ``poll`` (at
every check: wall-clock work), ``stage_end`` and ``finish``.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from warpdem.errors import SceneError
from warpdem.io.files import write_energy_csv, write_json, write_state_npz
from warpdem.scene import validate
from warpdem.scene.drum import DEFAULT_COLORS, parse_color

CSV_FLUSH_SECONDS = 10.0
"""Wall time between rewrites of energy.csv during a run (it is complete at each stage's end)."""


class Writer:
    """Base of the writers: a trigger and hooks that do nothing."""

    order = 0
    """Writers run in this order at one step (checkpoints last, so that they see the others' progress)."""
    unit = "writes"
    """What one trigger writes, for messages (frames, rows)."""
    disk_factor = 0.0
    """Bytes on disk per trigger and grain, in units of ``limits.BYTES_PER_FRAME_GRAIN`` (0: no per-grain output)."""
    keeps_bad_state = False
    """Whether ``finish`` runs when the state went bad (energy.csv and summary.json do; the state,
    the plots, trajectories and checkpoints do not)."""

    def __init__(self, every: float | None = None, every_steps: int | None = None, fps: float | None = None,
                 at_stage_end: bool = False):
        given = [k for k, v in (("every", every), ("every_steps", every_steps), ("fps", fps)) if v is not None]
        if len(given) > 1:
            raise SceneError(f"give one of every (s), every_steps or fps, not {' and '.join(given)}", key=given[1])
        self.every = validate.positive(every, "every", "s") if every is not None else None
        self.every_steps = validate.integer(every_steps, "every_steps", low=1) if every_steps is not None else None
        self.fps = validate.positive(fps, "fps", "frames per simulated second") if fps is not None else None
        self.at_stage_end = bool(at_stage_end)
        self.period = 0
        """Steps between triggers (0: none), set by ``bind``."""

    def bind(self, run) -> None:
        """Fix the trigger in steps for the run's dt (an unset trigger takes the run's check interval)."""
        dt = run.sim.dt
        if self.every_steps is not None:
            self.period = self.every_steps
        elif self.every is not None:
            self.period = max(1, int(round(self.every / dt)))
        elif self.fps is not None:
            self.period = max(1, int(round(1.0 / (self.fps * dt))))
        else:
            self.period = self.default_period(run)

    def default_period(self, run) -> int:
        return 0

    def start(self, run) -> None:
        """A fresh run begins (step 0 counts as a trigger for periodic writers)."""

    def resume(self, run, progress: dict) -> None:
        """A run continues from a checkpoint holding this writer's ``progress()``."""

    def write(self, run) -> None:
        """The trigger fired at the current step."""

    def poll(self, run, now: float) -> None:
        """At every check of the run (``now``: ``time.perf_counter()``)."""

    def stage_end(self, run, stage) -> None:
        """``stage`` just ended (``run.stage_index`` already names the next one); writers with
        ``at_stage_end`` were asked to ``write`` just before (a write is done once per step)."""

    def finish(self, run, complete: bool) -> None:
        """The run ended (``complete``) or stopped early."""

    def progress(self) -> dict:
        """What a checkpoint keeps of this writer (JSON)."""
        return {}

    def summary(self) -> dict:
        """What this writer adds to summary.json."""
        return {}


class EnergyCsv(Writer):
    """energy.csv: one row of ``Totals`` per trigger (default: the run's check interval), the
    stage's name last; rewritten atomically every CSV_FLUSH_SECONDS and at each stage's end."""

    unit = "energy rows"
    keeps_bad_state = True

    def __init__(self, every: float | None = None, every_steps: int | None = None, file: str = "energy.csv"):
        super().__init__(every=every, every_steps=every_steps, at_stage_end=True)
        self.file = file
        self.rows: list[dict] = []
        self.last_flush = time.perf_counter()

    def default_period(self, run) -> int:
        return run.check_steps

    def start(self, run) -> None:
        self.write(run)

    def resume(self, run, progress: dict) -> None:
        self.rows = list(progress["rows"])

    def write(self, run) -> None:
        if self.rows and self.rows[-1]["step"] == run.sim.step_count:
            return
        self.rows.append(dict(run.totals().row(), stage=run.stage_name))

    def poll(self, run, now: float) -> None:
        if now - self.last_flush > CSV_FLUSH_SECONDS:
            self.flush(run)

    def flush(self, run) -> None:
        write_energy_csv(run.out_dir / self.file, self.rows)
        self.last_flush = time.perf_counter()

    def stage_end(self, run, stage) -> None:
        self.flush(run)

    def finish(self, run, complete: bool) -> None:
        self.flush(run)

    def progress(self) -> dict:
        return dict(rows=self.rows)

    def summary(self) -> dict:
        if not self.rows:
            return {}
        last = self.rows[-1]
        return dict(final_kinetic_total=last["kinetic_total"], final_contacts=last["contacts"])


class StateFile(Writer):
    """state.npz at the end of the run (and when it stops early): the grains by stable id, the
    materials' names, a drum's species, the touching contacts and their springs."""

    def __init__(self, file: str = "state.npz"):
        super().__init__()
        self.file = file

    def finish(self, run, complete: bool) -> None:
        write_state_npz(run.out_dir / self.file, run.state_arrays())


class Summary(Writer):
    """summary.json at the end (``complete`` false when the run stopped early)."""

    order = 1
    keeps_bad_state = True

    def __init__(self, file: str = "summary.json"):
        super().__init__()
        self.file = file

    def finish(self, run, complete: bool) -> None:
        summary = run.summary(complete)
        for writer in run.writers:
            summary.update(writer.summary())
        run.last_summary = summary
        write_json(run.out_dir / self.file, summary)


class Plots(Writer):
    """energy.png (from the run's EnergyCsv) and, for a drum, snapshot.png (the bed down the axis)."""

    def finish(self, run, complete: bool) -> None:
        from warpdem.io.plots import bed_snapshot, energy_plot

        energy = next((w for w in run.writers if isinstance(w, EnergyCsv)), None)
        if energy is not None and energy.rows:
            energy_plot(run.out_dir / "energy.png", energy.rows, title=f"{run.title}: total kinetic energy")
        drum = run.drum
        if drum is None:
            return
        from warpdem.scene.drum import drum_frame

        sim, spec = run.sim, drum.spec
        state = run.host_state()
        up, _ = drum_frame(spec.axis, np.asarray(sim.model.gravity))
        n = sim.model.particle_count
        species = drum.species_of(state, sim.model.material_names, sim.model.has_flows)
        meshes = []
        if any(wall.kind == "mesh" for wall in sim.model.walls):
            centers, rotations = run.wall_poses()
            for w, wall in enumerate(sim.model.walls):
                if wall.kind == "mesh":
                    meshes.append(wall.posed_vertices(centers[w], rotations[w])[wall.mesh.faces])
        bed_snapshot(run.out_dir / "snapshot.png", state["position"], state["radius"], species,
                     drum.species_colors(n), drum.species_names(n), spec.center, spec.axis, up, spec.radius,
                     sim.wall_sphere_positions() if sim.model.wall_sphere_count else None,
                     sim.model.wall_sphere_radius.numpy() if sim.model.wall_sphere_count else 0.0,
                     title=f"{run.title} at t = {sim.time:.3g} s", mesh_triangles=meshes)


class UsdTrajectory(Writer):
    """trajectory.usdc, appended frame by frame (default: one frame per check of the run) and at
    each stage's end; positions relative to the drum's centre (or the bed's centre)."""

    unit = "frames"
    disk_factor = 1.0

    def __init__(self, fps: float | None = None, every: float | None = None, every_steps: int | None = None,
                 file: str = "trajectory.usdc"):
        super().__init__(every=every, every_steps=every_steps, fps=fps, at_stage_end=True)
        self.file = file
        self.out = None

    def default_period(self, run) -> int:
        return run.check_steps

    def _open(self, run, frames: int = 0, times=()) -> None:
        from warpdem.io.usd import TrajectoryFile

        sim, model, drum = run.sim, run.sim.model, run.drum
        if sim.flows is not None:
            raise SceneError("the USD trajectory keeps one set of grains for all its frames, and this scene feeds and "
                             "discharges grains: set simulation.usd = false (the ParaView series, simulation.vtk, "
                             "and exits.csv follow every grain)", key="simulation.usd")
        state = run.host_state()
        if drum is not None:
            n = model.particle_count
            species, names, colors = drum.grain_species(n), drum.species_names(n), drum.species_colors(n)
        else:
            species, names = state["material"], model.material_names
            colors = [parse_color(DEFAULT_COLORS[k % len(DEFAULT_COLORS)], "color") for k in range(len(names))]
        wall_positions = wall_radii = None
        if drum is not None and model.wall_sphere_count:
            wall_positions, wall_radii = model.wall_sphere_position.numpy(), model.wall_sphere_radius.numpy()
        self.out = TrajectoryFile(
            run.out_dir / self.file, radii=state["radius"], ids=state["id"], species_index=species,
            species_names=names, species_colors=colors, fps=1.0 / (self.period * sim.dt), gravity=model.gravity,
            parameters=run.parameters(), origin=run.frame_origin, wall_sphere_positions=wall_positions,
            wall_sphere_radii=wall_radii, wall_center_initial=drum.spec.center if drum is not None else None,
            meshes=[dict(points=w.mesh.vertices - w.rotation_center, triangles=w.mesh.faces, label=w.label)
                    for w in model.walls if w.kind == "mesh"],
            frames=frames, times=times)

    def start(self, run) -> None:
        self._open(run)
        self.write(run)

    def resume(self, run, progress: dict) -> None:
        _copy_outputs(run, [self.file, Path(self.file).stem + ".frames"])
        self._open(run, frames=int(progress["frames"]), times=progress["times"])

    def write(self, run) -> None:
        if self.out.times and self.out.times[-1] == run.sim.time:
            return
        sim = run.sim
        position = run.host_state()["position"]
        center = rotation = None
        if self.out.has_drum:
            center, rotation = run.drum_pose()
        mesh_poses = []
        if self.out.meshes:
            centers, rotations = run.wall_poses()
            mesh_poses = [(centers[w], rotations[w]) for w, wall in enumerate(sim.model.walls) if wall.kind == "mesh"]
        self.out.append(sim.time, (position - run.frame_origin).astype(np.float32),
                        run.host_state()["orientation"], center, rotation, mesh_poses)

    def progress(self) -> dict:
        return dict(frames=self.out.frame_count, times=self.out.times)

    def summary(self) -> dict:
        return dict(frames=self.out.frame_count if self.out else 0,
                    fps=self.out.fps if self.out else None)


class VtkSeries(Writer):
    """ParaView: trajectory.pvd (a collection of the frames with their times) and one compressed
    binary .vtp per frame and dataset under vtk/ (``warpdem.io.vtk``), at each trigger and stage end."""

    unit = "frames"
    disk_factor = 5.0
    """A ParaView frame holds float64 points and more fields: ~100 B per grain (docs/performance.md)."""

    def __init__(self, fps: float | None = None, every: float | None = None, every_steps: int | None = None,
                 file: str = "trajectory.pvd"):
        super().__init__(every=every, every_steps=every_steps, fps=fps, at_stage_end=True)
        self.file = file
        self.out = None

    def default_period(self, run) -> int:
        return run.check_steps

    def _open(self, run, frames=()) -> None:
        from warpdem.io.vtk import VtkSeriesFile

        self.out = VtkSeriesFile(run.out_dir / self.file, run.sim.model, frames=frames)

    def start(self, run) -> None:
        self._open(run)
        self.write(run)

    def resume(self, run, progress: dict) -> None:
        _copy_outputs(run, [self.file, "vtk"])
        self._open(run, frames=progress["frames"])

    def write(self, run) -> None:
        if self.out.frames and self.out.frames[-1]["time"] == run.sim.time:
            return
        sim = run.sim
        self.out.append(sim.time, run.host_state(), sim.contact_counts(), run.wall_poses(),
                        sim.wall_sphere_positions() if sim.model.wall_sphere_count else None)

    def progress(self) -> dict:
        return dict(frames=self.out.frames)

    def summary(self) -> dict:
        return dict(vtk_frames=len(self.out.frames) if self.out else 0)


class Checkpoints(Writer):
    """checkpoints/latest.ckpt.npz every ``every_seconds`` of wall time and at each stage's end,
    plus checkpoints/stage-K-NAME.ckpt.npz at the end of stage K (state, contact history and the
    writers' progress; ``warpdem.run.checkpoint``)."""

    order = 2

    def __init__(self, every_seconds: float = 600.0, folder: str = "checkpoints"):
        super().__init__()
        self.every_seconds = validate.positive(every_seconds, "every_seconds", "s of wall time")
        self.folder = folder
        self.last = time.perf_counter()

    def latest(self, run) -> Path:
        return run.out_dir / self.folder / "latest.ckpt.npz"

    def save(self, run, path: Path | None = None) -> Path:
        path = path or self.latest(run)
        run.save_checkpoint(path)
        self.last = time.perf_counter()
        return path

    def poll(self, run, now: float) -> None:
        if now - self.last > self.every_seconds:
            self.save(run)

    def stage_end(self, run, stage) -> None:
        self.save(run, run.out_dir / self.folder / f"stage-{run.stage_index}-{stage.name}.ckpt.npz")
        self.save(run)


def _copy_outputs(run, names) -> None:
    """Files and folders of the run a checkpoint came from, copied into this run's folder (a
    resume with another ``--out``), so that a trajectory goes on from the frames it had."""
    source = run.resumed_from
    if source is None or not source.exists() or source.resolve() == run.out_dir.resolve():
        return
    for name in names:
        origin, target = source / name, run.out_dir / name
        if origin.is_dir():
            shutil.copytree(origin, target, dirs_exist_ok=True)
        elif origin.is_file():
            shutil.copy2(origin, target)
