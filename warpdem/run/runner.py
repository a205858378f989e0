"""One runner for every scene: a Simulation, a list of stages and a list of writers.

    import warpdem as wd
    run = wd.Run(sim, stages=[wd.Settle(relative_kinetic_energy_below=1e-3), wd.Rotate(revolutions=2)],
                 writers=[wd.UsdTrajectory(fps=25), wd.EnergyCsv(every=0.01), wd.Checkpoints(every_seconds=600)])
    result = run.execute("runs/my_drum")
    run.execute("runs/my_drum", resume_from="runs/my_drum/checkpoints/latest.ckpt.npz")   # after a crash

Stages run in order (``warpdem.run.stages``); writers fire on their triggers
(``warpdem.run.writers``). Between triggers the simulation steps without host synchronisation
(a CUDA graph on the GPU); every ``check_every`` simulated seconds (default: the EnergyCsv
writer's interval, else 1/100 s) the runner measures the totals, asks the stage whether it is
done, checks that every grain is still inside a drum, prints progress and lets the writers do
their wall-clock work (checkpoints, CSV flushes). A scene file runs through the same code
(``scene_run``): its plain scenes are one ``RunFor`` stage, and the scene file and the
equivalent Python script give bitwise the same state on the CPU.
"""

from __future__ import annotations

import contextlib
import math
import platform
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from warpdem import __version__
from warpdem.engine.device import describe_device, device_choice_note
from warpdem.engine.simulation import Simulation
from warpdem.errors import SceneError, SimulationError
from warpdem.engine.limits import Limits
from warpdem.io.files import prepare_output_folder
from warpdem.run import checkpoint as checkpoints
from warpdem.run.stages import Stage, start_stage
from warpdem.run.writers import Checkpoints, EnergyCsv, Writer

PROGRESS_SECONDS = 2.0
"""Wall time between progress lines."""
DEFAULT_CHECK_SECONDS = 0.01
"""Simulated time between checks of a run with no EnergyCsv writer, s."""
ESCAPE_TOLERANCE = 1e-6
"""Relative slack of the inside-the-drum check (a grain pressed into the wall overlaps it a little)."""


def log_to_stderr(text: str) -> None:
    """The runs' default log: a line on stderr."""
    print(text, file=sys.stderr)


def turn_drum(sim: Simulation, drum, turning: bool = True) -> None:
    """Set a drum's turning walls (``DrumLayout.rotating_walls``: its cylinder or wall spheres,
    end caps that turn with it) moving at its angular speed about its axis, or at rest."""
    spec = drum.spec
    omega = np.asarray(spec.axis) * (spec.angular_speed if turning else 0.0)
    for wall in drum.rotating_walls:
        sim.set_wall_motion(wall, (0.0, 0.0, 0.0), omega)


@dataclass
class RunResult:
    simulation: Simulation
    out_dir: Path
    summary: dict
    rows: list
    """The EnergyCsv writer's rows (empty without one)."""


class RunInterrupted(Exception):
    """Raised by ``interrupt_after_step`` (tests): the run stopped after writing a checkpoint."""

    def __init__(self, checkpoint: Path):
        super().__init__(str(checkpoint))
        self.checkpoint = checkpoint


class Progress:
    """One line per PROGRESS_SECONDS (rewritten in place on a terminal)."""

    def __init__(self, stream=None, enabled: bool = True):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.last = 0.0

    def update(self, text: str, force: bool = False) -> None:
        now = time.perf_counter()
        if not self.enabled or (not force and now - self.last < PROGRESS_SECONDS):
            return
        self.last = now
        self.stream.write(("\r\033[K" + text) if self.tty else (text + "\n"))
        self.stream.flush()

    def done(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


class Run:
    """Stages and writers around one Simulation (module docstring)."""

    def __init__(self, simulation: Simulation, stages, writers=(), *, check_every: float | None = None,
                 title: str = "run", scene=None, device_request: str | None = None, progress: bool = True, log=None,
                 limits: Limits | None = None):
        self.sim = simulation
        self.stages: list[Stage] = list(stages)
        if not self.stages or not all(isinstance(s, Stage) for s in self.stages):
            raise SceneError("a run needs one or more stages (Settle, Rotate, RunFor)", key="stages")
        self.writers: list[Writer] = sorted(writers, key=lambda w: w.order)
        if not all(isinstance(w, Writer) for w in self.writers):
            raise SceneError("writers must be warpdem writers (EnergyCsv, UsdTrajectory, ...)", key="writers")
        self.drum = simulation.model.drum
        if self.drum is None:
            turning = [s.name for s in self.stages if s.kind in ("rotate", "settle")]
            if turning:
                raise SceneError(f"stage '{turning[0]}' turns or stops a drum, and this scene has none (add one with "
                                 "SceneBuilder.add_drum, or use RunFor)", key="stages")
        energy = next((w for w in self.writers if isinstance(w, EnergyCsv)), None)
        if check_every is None:
            check_every = energy.every if energy is not None and energy.every else DEFAULT_CHECK_SECONDS
        self.check_steps = max(1, int(round(check_every / simulation.dt)))
        """Steps between checks (stage ends, the drum's inside, progress, wall-clock writers)."""
        for writer in self.writers:
            writer.bind(self)
        self.limits = limits or Limits()
        """Steps and frames the run may take (``warpdem.engine.limits``), checked here, before it starts."""
        self.planned_steps = self._check_course()
        """The most steps the stages can take (each to its longest course)."""
        self._check_starts_inside()
        self.title, self.scene, self.device_request = title, scene, device_request
        self.log = log or log_to_stderr
        self.bar = Progress(enabled=progress)
        self.out_dir = Path(".")
        self.frame_origin = self._frame_origin()
        """Trajectories keep float32 positions relative to this point (m, float64): the drum's
        centre, else the middle of the bed's initial box (precise to 6e-8 of the scene's size
        wherever it sits)."""
        self.stage_index = 0
        self.stage_started = False
        self.stage_start_time = 0.0
        self.stage_start_step = 0
        self.stage_peak = 0.0
        self.stage_log: list[dict] = []
        self.wall_seconds_before = 0.0
        self.wall_start = time.perf_counter()
        self.last_summary: dict = {}
        self.resumed_from: Path | None = None
        """The output folder of the run a checkpoint came from (writers copy their files from
        there when this run writes elsewhere)."""
        self._totals = None
        self._host = None
        self._stopped = False
        self._stop_requested = False
        self.writer_failures: list[str] = []
        self.stop_reason: str | None = None
        """Why the run stopped early (summary.json's ``stopped``), or None."""

    # --- checks before the run -------------------------------------------------------------------
    def _check_course(self) -> int:
        """Refuse stages whose longest course needs more than ``max_steps`` steps, or writers that
        would write more than ``max_frames`` frames or rows (before anything runs)."""
        sim, limits = self.sim, self.limits
        seconds = [s for s in (stage.longest_seconds(self) for stage in self.stages) if s is not None]
        steps = sum(s / sim.dt for s in seconds)
        spans = " + ".join(f"{s:.4g}" for s in seconds)
        limits.check_count("steps", steps, limits.max_steps, "simulation.max_steps",
                           f"the stages last up to {spans} s, at dt = {sim.dt:.4g} s ({sim.time_step.limited_by}) "
                           f"that is")
        for writer in self.writers:
            if writer.period:
                frames = steps / writer.period + len(self.stages) + 1
                limits.check_count(f"{writer.unit} ({type(writer).__name__})", frames, limits.max_frames,
                                   "simulation.max_frames",
                                   f"{steps:.4g} steps with one every {writer.period} steps is")
        return int(math.ceil(steps))

    def _check_disk(self) -> None:
        """Refuse a run whose trajectories would not fit on the disk of its output folder."""
        from warpdem.engine.limits import BYTES_PER_FRAME_GRAIN, human_bytes
        from warpdem.io.files import free_bytes

        n = self.sim.model.particle_count
        need = sum((self.planned_steps / w.period + len(self.stages) + 1) * n * BYTES_PER_FRAME_GRAIN * w.disk_factor
                   for w in self.writers if w.period and w.disk_factor)
        free = free_bytes(self.out_dir)
        if free is not None and need > free:
            raise SceneError(f"the trajectory frames would take up to {human_bytes(need)} and {self.out_dir} has "
                             f"{human_bytes(free)} free: a lower fps (or output_interval), fewer grains, or another "
                             "disk", key="simulation.fps")

    def _check_starts_inside(self) -> None:
        """A grain outside the drum at the start is bad input (exit 2), not a run stop."""
        outside, radial = self._outside(self.sim.model.initial["position"])
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            spec = self.drum.spec
            raise SceneError(f"{self.sim.model.particle_label(i)} starts outside the drum: its centre is "
                             f"{radial[i]:.4g} m from the axis (drum radius {spec.radius:g} m"
                             f"{', length ' + format(spec.length, 'g') + ' m' if spec.ends == 'walls' else ''}); "
                             f"{int(outside.sum())} grains start outside", key="particles")

    # --- what writers and stages read (cached per step) ------------------------------------------
    def totals(self):
        """``Simulation.measure()`` of the current step (measured once per step)."""
        if self._totals is None or self._totals.step != self.sim.step_count:
            self._totals = self.sim.measure()
        return self._totals

    def host_state(self) -> dict:
        """``Simulation.particle_state()`` of the current step (copied once per step)."""
        if self._host is None or self._host[0] != self.sim.step_count:
            self._host = (self.sim.step_count, self.sim.particle_state())
        return self._host[1]

    def host_positions(self):
        """Grain centres of the current step (m, float64, by stable id): from ``host_state`` when
        this step was copied already, else the positions alone (a check needs no more)."""
        if self._host is not None and self._host[0] == self.sim.step_count:
            return self._host[1]["position"]
        return self.sim.particle_array("position")

    @property
    def stage_name(self) -> str:
        return self.stages[min(self.stage_index, len(self.stages) - 1)].name

    def _frame_origin(self) -> np.ndarray:
        if self.drum is not None:
            return np.asarray(self.drum.spec.center, np.float64)
        position = self.sim.model.initial["position"]
        return 0.5 * (position.min(axis=0) + position.max(axis=0)) if len(position) else np.zeros(3)

    def drum_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre (3,), rotation (4, x y z w)) of the drum's wall now."""
        centers, rotations = self.sim.wall_poses()
        return centers[self.drum.drum_wall], rotations[self.drum.drum_wall]

    def wall_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(centres (W, 3), rotations (W, 4)) of every wall now."""
        if not self.sim.model.wall_count:
            return np.zeros((0, 3)), np.zeros((0, 4))
        return self.sim.wall_poses()

    def drum_angle(self) -> float:
        return self.sim.wall_angle(self.drum.drum_wall) if self.drum is not None else 0.0

    def turn_drum(self, turning: bool) -> None:
        """The drum's turning walls at its angular speed (or at rest)."""
        turn_drum(self.sim, self.drum, turning)

    def state_arrays(self) -> dict:
        """What state.npz holds (``warpdem.io.files.STATE_ARRAYS``)."""
        pairs, springs = self.sim.contact_springs()
        extra = dict(material_names=np.array(self.sim.model.material_names), contact_pairs=pairs,
                     contact_springs=springs)
        state = self.host_state()
        if self.drum is not None:
            extra["species"] = self.drum.species_of(state, self.sim.model.material_names, self.sim.model.has_flows)
        return dict(state, **extra)

    def parameters(self) -> dict:
        """The run's parameters for a trajectory's metadata."""
        sim, model = self.sim, self.sim.model
        return dict(warpdem_version=__version__, scene=str(self.scene.path) if self.scene and self.scene.path else None,
                    integrator=sim.integrator.name, dt=sim.dt, steps_per_contact=sim.steps_per_contact,
                    gravity=list(model.gravity), particles=model.particle_count,
                    drum=drum_summary(self.drum) if self.drum is not None else None,
                    stages=[s.describe() for s in self.stages],
                    materials={name: {k: v for k, v in vars(m).items() if v is not None}
                               for name, m in zip(model.material_names, model.materials)})

    def summary(self, complete: bool) -> dict:
        """summary.json's common part (the writers add theirs)."""
        sim, model = self.sim, self.sim.model
        wall_seconds = self.wall_seconds()
        out = dict(
            warpdem_version=__version__, warp_version=wp.config.version, python=platform.python_version(),
            scene=str(self.scene.path) if self.scene is not None and self.scene.path else None,
            particles=sim.particle_count, particles_at_start=model.particle_count, walls=model.wall_count,
            wall_spheres=model.wall_sphere_count,
            **sim.settings_summary(), steps=sim.step_count, dt=sim.dt, steps_per_contact=sim.steps_per_contact,
            contact_time=sim.contact_time.seconds, contact_time_pair=sim.contact_time.description,
            time_step_limited_by=sim.time_step.limited_by, simulated_time=sim.time,
            device=describe_device(sim.device), wall_seconds=wall_seconds,
            particle_steps_per_second=model.particle_count * sim.step_count / max(wall_seconds, 1e-12),
            neighbor_entries=sim.neighbors.capacity, stash_entries=sim.neighbors.stash_capacity,
            list_growths=[dict(step=s, array=a, old=o, new=n) for s, a, o, n in sim.capacity_growths],
            neighbor_list_builds=int(sim.neighbors.builds.numpy()[0]), reorders=sim.sorter.reorders,
            time_step_warning=sim.time_step.warning or None,
            initial_overlaps=model.initial_overlaps.summary() if model.initial_overlaps is not None else None,
            stages=self.stage_log, complete=complete, stopped=self.stop_reason,
            writer_failures=list(self.writer_failures) or None, drum_angle=self.drum_angle())
        if self.drum is not None:
            out["drum"] = drum_summary(self.drum)
        if self.scene is not None:
            out["settings"] = self.scene.settings.as_dict()
        return out

    def wall_seconds(self) -> float:
        return self.wall_seconds_before + time.perf_counter() - self.wall_start

    # --- checkpoints -------------------------------------------------------------------------------
    def progress_meta(self) -> dict:
        scene = self.scene
        meta = dict(device=self.device_request, out_dir=str(self.out_dir.resolve()), stage_index=self.stage_index,
                    stage_started=self.stage_started, stage_start_time=self.stage_start_time,
                    stage_start_step=self.stage_start_step, stage_peak=self.stage_peak, stage_log=self.stage_log,
                    wall_seconds=self.wall_seconds(), drum_angle=self.drum_angle(),
                    stages=[s.describe() for s in self.stages],
                    writers=[dict(type=type(w).__name__, progress=w.progress()) for w in self.writers])
        if scene is not None:
            meta.update(scene_text=scene.text, overrides=list(scene.overrides),
                        scene_path=str(Path(scene.path).resolve()) if scene.path else "",
                        scene_dir=str(Path(scene.path).resolve().parent) if scene.path else ".")
        return meta

    def save_checkpoint(self, path: Path) -> None:
        checkpoints.save_checkpoint(path, self.sim, self.progress_meta())

    def checkpointer(self) -> Checkpoints | None:
        return next((w for w in self.writers if isinstance(w, Checkpoints)), None)

    def stop_with_checkpoint(self) -> Path | None:
        """The run stops early: the writers finish (partial outputs) and a checkpoint is written."""
        self.finish(complete=False)
        keeper = self.checkpointer()
        self._stopped = True
        return keeper.save(self) if keeper is not None else None

    def _stop_without_checkpoint(self, reason: str) -> None:
        """The state went bad (non-finite): energy.csv and summary.json say how far the run got
        and why it stopped; no state.npz, trajectory frame or checkpoint of the bad state is
        written, so the last good checkpoint stays the one to resume from."""
        self._stopped = True
        self.stop_reason = reason
        for writer in self.writers:
            if writer.keeps_bad_state:
                try:
                    writer.finish(self, complete=False)
                except Exception as error:  # noqa: BLE001 - the run's own error is the one to report
                    self.log(f"warning: {type(writer).__name__} could not finish: {error}")

    def _resume(self, path) -> None:
        meta, arrays = checkpoints.load_checkpoint(path)
        checkpoints.check_meta(meta, path)
        try:
            self._restore(path, meta, arrays)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
            if isinstance(error, SceneError):
                raise
            raise SceneError(f"damaged checkpoint: a record of it is missing or of the wrong kind "
                             f"({type(error).__name__}: {error}); resume from an earlier one "
                             "(checkpoints/stage-*.ckpt.npz)", file=str(path)) from None

    def _restore(self, path, meta: dict, arrays: dict) -> None:
        checkpoints.restore(self.sim, meta, arrays)
        saved = [w["type"] for w in meta["writers"]]
        if saved != [type(w).__name__ for w in self.writers]:
            raise SceneError(f"the checkpoint was written by a run with the writers {saved}, this run has "
                             f"{[type(w).__name__ for w in self.writers]}: resume with the same writers", file=str(path))
        if len(meta["stages"]) != len(self.stages):
            raise SceneError(f"the checkpoint's run has {len(meta['stages'])} stages, this one {len(self.stages)}",
                             file=str(path))
        for key in ("stage_index", "stage_started", "stage_start_time", "stage_start_step", "stage_peak", "stage_log"):
            setattr(self, key, meta[key])
        self.wall_seconds_before = float(meta.get("wall_seconds", 0.0))
        self.resumed_from = Path(meta["out_dir"])
        for writer, saved_writer in zip(self.writers, meta["writers"]):
            writer.resume(self, saved_writer["progress"])
        self.log(f"resumed from {path} at t = {self.sim.time:.6g} s (stage {self.stage_index + 1}/{len(self.stages)})")

    # --- the loop ----------------------------------------------------------------------------------
    def execute(self, out_dir, resume_from=None, interrupt_after_step: int | None = None) -> RunResult:
        """Run every stage (from a checkpoint of this same run with ``resume_from``) and write the
        outputs into ``out_dir``."""
        sim = self.sim
        self.out_dir = prepare_output_folder(out_dir, key="out_dir")
        self._check_disk()
        self.wall_start = time.perf_counter()
        if resume_from is not None:
            self._resume(resume_from)
        else:
            self._start_lines()
            for writer in self.writers:
                writer.start(self)
        try:
            with self._ctrl_c_stops_between_steps():
                while self.stage_index < len(self.stages):
                    self._run_stage(self.stages[self.stage_index], interrupt_after_step)
        except SimulationError as error:
            if not self._stopped:
                self._stop_without_checkpoint(str(error))
            raise
        self.finish(complete=True)
        self.log(f"done: {sim.step_count} steps, t = {sim.time:.6g} s in {self.wall_seconds():.1f} s of wall time "
                 f"({sim.model.particle_count * sim.step_count / max(self.wall_seconds(), 1e-12):.3g} "
                 f"particle-steps/s); outputs in {self.out_dir}")
        energy = next((w for w in self.writers if isinstance(w, EnergyCsv)), None)
        return RunResult(simulation=sim, out_dir=self.out_dir, summary=self.last_summary,
                         rows=energy.rows if energy is not None else [])

    def _start_lines(self) -> None:
        sim, model = self.sim, self.sim.model
        note = device_choice_note(self.device_request, sim.device) if self.device_request else ""
        self.log(f"warpdem {__version__}: device {describe_device(sim.device)}{note}; {model.particle_count} particles, "
                 f"{model.wall_count} walls, {model.wall_sphere_count} wall spheres; {sim.integrator.name}, dt = "
                 f"{sim.dt:.4g} s ({sim.steps_per_contact:.1f} steps per contact, limited by "
                 f"{sim.time_step.limited_by}); stages: " + ", ".join(s.name for s in self.stages)
                 + f" (up to {self.planned_steps:,} steps, "
                   f"{self.planned_steps * model.particle_count:.3g} particle-steps)")
        if model.initial_overlaps is not None:
            self.log(model.initial_overlaps.line())
        if sim.time_step.warning:
            self.log(f"warning: {sim.time_step.warning}")

    def _run_stage(self, stage: Stage, interrupt_after_step) -> None:
        sim = self.sim
        end = start_stage(self, stage)
        rate_start, rate_steps = time.perf_counter(), sim.step_count
        periods = [w.period for w in self.writers if w.period] + [self.check_steps]
        done = False
        while not done:
            step = sim.step_count
            target = min((step // p + 1) * p for p in periods)
            if end is not None:
                target = min(target, end)
            sim.step(target - step)
            step = sim.step_count
            for writer in self.writers:
                if writer.period and step % writer.period == 0:
                    writer.write(self)
            self._stop_if_asked()
            if step % self.check_steps and step != end:
                continue
            kinetic = self.totals().kinetic_total
            self._check_finite()
            self.stage_peak = max(self.stage_peak, kinetic)
            self._check_inside()
            done = stage.finished(self, kinetic)
            now = time.perf_counter()
            rate = (step - rate_steps) / max(now - rate_start, 1e-9)
            timed = end is not None and rate > 0 and not done
            left = f"  ~{_duration_text((end - step) / rate)} left in stage" if timed else ""
            self.bar.update(f"[{stage.name} {self.stage_index + 1}/{len(self.stages)}] t = {sim.time:.4g} s "
                            f"({sim.time - self.stage_start_time:.3g} s in stage)  {rate:,.0f} steps/s{left}  "
                            f"KE = {kinetic:.3g} J  contacts = {self.totals().contacts}", force=done)
            if not done:  # (at the stage's last step its end writes come next: a checkpoint now would
                # resume into one more step of a finished stage)
                for writer in self.writers:
                    writer.poll(self, now)
            if interrupt_after_step is not None and step >= interrupt_after_step and not done:
                keeper = self.checkpointer()
                if keeper is None:
                    raise SceneError("interrupt_after_step needs a Checkpoints writer", key="writers")
                raise RunInterrupted(keeper.save(self))
        self.stage_log.append(dict(name=stage.name, type=stage.kind, start_time=self.stage_start_time,
                                   end_time=sim.time, steps=sim.step_count - self.stage_start_step,
                                   final_kinetic_total=self.totals().kinetic_total,
                                   peak_kinetic_total=self.stage_peak, drum_angle=self.drum_angle()))
        self.bar.done()
        self.log(f"stage '{stage.name}' done at t = {sim.time:.6g} s: KE = {self.totals().kinetic_total:.3g} J")
        for writer in self.writers:
            if writer.at_stage_end:
                writer.write(self)  # (once per step: a trigger may have written this step already)
        self.stage_index += 1
        self.stage_started = False
        for writer in self.writers:
            writer.stage_end(self, stage)

    def finish(self, complete: bool) -> None:
        """Every writer finishes; one that fails does not keep the others from writing theirs
        (the failures are in summary.json's ``writer_failures`` and stop the run with exit 1)."""
        wp.synchronize_device(self.sim.device)
        for writer in self.writers:
            try:
                writer.finish(self, complete)
            except Exception as error:  # noqa: BLE001 - a failing writer must not lose the others' outputs
                self.writer_failures.append(f"{type(writer).__name__}: {type(error).__name__}: {error}")
        if self.writer_failures and complete:
            raise SimulationError("the run finished but a writer failed (the other outputs are written): "
                                  + "; ".join(self.writer_failures))

    @contextlib.contextmanager
    def _ctrl_c_stops_between_steps(self):
        """Ctrl-C (SIGINT) asks the run to stop after the steps under way: it writes a checkpoint
        of a consistent state and raises KeyboardInterrupt (a second Ctrl-C stops at once, with no
        checkpoint). Only where Python's own handler is in place (the main thread, not ignored)."""
        self._stop_requested = False
        if threading.current_thread() is not threading.main_thread() or \
                signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            yield
            return

        def request_stop(signum, frame):
            if self._stop_requested:
                raise KeyboardInterrupt
            self._stop_requested = True

        signal.signal(signal.SIGINT, request_stop)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, signal.default_int_handler)

    def _stop_if_asked(self) -> None:
        if self._stop_requested:
            latest = self.stop_with_checkpoint()
            if latest is not None:
                self.log(f"interrupted at t = {self.sim.time:.6g} s; to go on: warpdem resume {latest}")
            raise KeyboardInterrupt

    def _check_finite(self) -> None:
        """Totals that are not finite (the state is, the device checks that at every step, but
        its energies overflowed): the run stops, naming the grain with the largest speed."""
        row = self.totals().row()
        bad = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
        if not bad:
            return
        speed = np.linalg.norm(self.sim.particle_array("velocity"), axis=1)
        i = int(np.nanargmax(np.where(np.isfinite(speed), speed, np.inf)))
        raise SimulationError(
            f"the run's totals ({', '.join(bad)}) are not finite at step {self.sim.step_count} (t = "
            f"{self.sim.time:.6g} s): {self.sim.model.particle_label(i)} moves at {speed[i]:.3g} m/s; the scene's "
            "forces or speeds are beyond what float arithmetic holds (gravity, stiffness, initial speeds)")

    def _outside(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """(outside (N,) bool, distance from the axis (N,), m) of grain centres against the drum."""
        if self.drum is None:
            return np.zeros(len(positions), bool), np.zeros(len(positions))
        spec = self.drum.spec
        offset = np.asarray(positions, np.float64) - np.asarray(spec.center, np.float64)
        along = offset @ spec.axis
        radial = np.linalg.norm(offset - np.outer(along, spec.axis), axis=1)
        outside = radial > spec.radius * (1.0 + ESCAPE_TOLERANCE)
        if spec.ends == "walls":
            outside |= np.abs(along) > 0.5 * spec.length * (1.0 + ESCAPE_TOLERANCE)
        return outside, radial

    def _check_inside(self) -> None:
        if self.drum is None:
            return
        spec = self.drum.spec
        outside, radial = self._outside(self.host_positions())
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            latest = self.stop_with_checkpoint()
            raise SimulationError(
                f"{self.sim.model.particle_label(i)} left the drum at t = {self.sim.time:.6g} s (centre "
                f"{radial[i]:.4g} m from the axis, drum radius {spec.radius:g} m; {int(outside.sum())} grains outside): "
                f"the wall let it through (time step, stiffness or wall-sphere gaps); state saved in {latest}")


def _duration_text(seconds: float) -> str:
    """Wall time for a progress line: 45 s, 12 min, 3.5 h, 2.1 days."""
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.2g} {unit}"
    return f"{seconds:.0f} s"


def drum_summary(drum) -> dict:
    spec = drum.spec
    return dict(radius=spec.radius, length=spec.length, center=list(spec.center), axis=list(spec.axis),
                angular_speed=spec.angular_speed, rpm=spec.angular_speed * 60.0 / (2.0 * math.pi),
                wall=spec.wall, wall_sphere_radius=spec.wall_sphere_radius, ends=spec.ends,
                fill_fraction=spec.fill_fraction, packing_fraction=spec.packing_fraction,
                fraction_basis=spec.fraction_basis, counts=drum.counts,
                species=[dict(name=s.name, diameter=s.diameter, fraction=s.fraction, material=s.material,
                              color=list(s.color)) for s in spec.species],
                wall_sphere_pitch=list(drum.wall_sphere_pitch), wall_gap_radius=drum.wall_gap_radius)
