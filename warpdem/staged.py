"""Staged runs (the seed's drum workflow): settle the bed with the drum at rest, then rotate it.

    scene = load_scene("scenes/rotating_drum.toml")
    result = run_staged(scene, "runs/rotating_drum")
    resume_run("runs/rotating_drum/checkpoints/latest.ckpt.npz")      # after an interruption

Stages run in order; each begins from the state the previous one left:

* ``settle``: the drum (and rotating end caps) at rest; ends when the total kinetic energy is
  below the threshold (absolute, J, or relative to the stage's peak) after ``min_duration``, or
  stops the run with a message when ``max_duration`` passes first (the state is checkpointed, and
  ``warpdem resume CKPT --set stages.N.max_duration=...`` goes on).
* ``rotate``: the drum turns at its speed for ``revolutions`` or ``duration``.

Every ``output_interval`` an energy row (with a ``stage`` column) is recorded and every grain is
checked to be inside the drum (a grain outside stops the run: checked, not assumed); every
1/``fps`` a trajectory frame is kept for ``trajectory.usdc``. Checkpoints are written at the end of
each stage (``checkpoints/stage-K-NAME.ckpt.npz``) and every ``checkpoint_interval`` seconds of
wall time (``checkpoints/latest.ckpt.npz``, which the end of a stage also updates).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from . import __version__
from .checkpoint import load_checkpoint, restore, save_checkpoint
from .device import describe_device, device_choice_note, resolve_device
from .errors import SceneError, SimulationError
from .io import write_energy_csv, write_json, write_state_npz
from .plots import bed_snapshot, energy_plot
from .run import Progress, RunResult, model_for, run_summary, simulation_for, start_lines, state_file_arrays
from .simulation import Simulation

ESCAPE_TOLERANCE = 1e-6
"""Relative slack of the inside-the-drum check (a grain pressed into the wall overlaps it a little)."""


class RunInterrupted(Exception):
    """Raised by ``interrupt_after_step`` (tests): the run stopped after writing a checkpoint."""

    def __init__(self, checkpoint: Path):
        super().__init__(str(checkpoint))
        self.checkpoint = checkpoint


def _build(scene, device):
    warp_device = resolve_device(device or scene.settings.device)
    return warp_device, simulation_for(scene, model_for(scene, warp_device))


def run_staged(scene, out_dir, device: str | None = None, progress: bool = True, log=None,
               interrupt_after_step: int | None = None) -> RunResult:
    """Run a staged scene from its initial state."""
    warp_device, sim = _build(scene, device)
    run = StagedRun(scene, sim, Path(out_dir), warp_device, device, progress, log)
    return run.execute(interrupt_after_step)


def resume_run(checkpoint, out_dir=None, device: str | None = None, overrides=(), progress: bool = True, log=None,
               interrupt_after_step: int | None = None) -> RunResult:
    """Continue a run from a checkpoint (bit-identical to an uninterrupted run on the CPU)."""
    from .scene_file import apply_overrides, scene_from_table, tomllib

    meta, arrays = load_checkpoint(checkpoint)
    if not meta.get("scene_text"):
        raise SceneError("this checkpoint comes from a scene built in Python, not read from a scene file, so "
                         "`warpdem resume` cannot rebuild it: rebuild the same scene in Python and call "
                         "warpdem.checkpoint.restore(simulation, *load_checkpoint(path))", file=str(checkpoint))
    table = tomllib.loads(meta["scene_text"])
    all_overrides = list(meta.get("overrides", [])) + list(overrides or [])
    try:
        apply_overrides(table, all_overrides)
        scene = scene_from_table(table, base_dir=Path(meta["scene_dir"]), path=Path(meta["scene_path"]))
    except SceneError as error:
        raise error.located(file=meta["scene_path"]) from None
    scene.text, scene.overrides = meta["scene_text"], tuple(all_overrides)
    warp_device, sim = _build(scene, device or meta.get("device"))
    restore(sim, meta, arrays)
    frames = {key[len("frames."):]: value for key, value in arrays.items() if key.startswith("frames.")}
    run = StagedRun(scene, sim, Path(out_dir or meta["out_dir"]), warp_device, device or meta.get("device"), progress,
                    log)
    run.load_progress(meta, frames)
    run.log(f"resumed from {checkpoint} at t = {sim.time:.6g} s (stage {run.stage_index + 1}/{len(scene.stages)})")
    return run.execute(interrupt_after_step)


class StagedRun:
    def __init__(self, scene, sim: Simulation, out_dir: Path, warp_device, device_request, progress: bool, log):
        self.scene, self.sim, self.out_dir = scene, sim, out_dir
        self.device_request = device_request
        self.warp_device = warp_device
        self.log = log or (lambda text: print(text, file=sys.stderr))
        self.bar = Progress(enabled=progress)
        s = scene.settings
        self.row_steps = max(1, int(round(s.output_interval / sim.dt)))
        self.frame_steps = max(1, int(round(1.0 / (s.fps * sim.dt)))) if s.fps > 0 else self.row_steps
        self.fps = 1.0 / (self.frame_steps * sim.dt)
        """Frames per simulated second as realised with whole steps."""
        self.stage_index = 0
        self.stage_started = False
        self.stage_start_time = 0.0
        self.stage_start_step = 0
        self.stage_peak = 0.0
        self.stage_log: list[dict] = []
        self.rows: list[dict] = []
        self.frames = dict(time=[], position=[], orientation=[], wall_center=[], wall_rotation=[])
        self.frame_origin = np.asarray(scene.drum.spec.center if scene.drum is not None else np.zeros(3), np.float64)
        """The trajectory's origin, m: frames keep float32 positions relative to it (the USD's
        Grains translate), precise to 6e-8 of the drum's size wherever it sits."""
        self.last_checkpoint_wall = time.perf_counter()
        self.wall_seconds_before = 0.0
        self.latest = out_dir / "checkpoints" / "latest.ckpt.npz"

    # --- progress that checkpoints carry ---------------------------------------------------------
    def progress_meta(self) -> dict:
        scene = self.scene
        return dict(scene_text=scene.text, scene_path=str(Path(scene.path).resolve()) if scene.path else "",
                    scene_dir=str(Path(scene.path).resolve().parent) if scene.path else ".",
                    overrides=list(scene.overrides), device=self.device_request, out_dir=str(self.out_dir.resolve()),
                    stage_index=self.stage_index, stage_started=self.stage_started,
                    stage_start_time=self.stage_start_time, stage_start_step=self.stage_start_step,
                    stage_peak=self.stage_peak, stage_log=self.stage_log, rows=self.rows,
                    wall_seconds=self.wall_seconds_before + time.perf_counter() - self.wall_start,
                    drum_angle=self.drum_angle())

    def load_progress(self, meta: dict, frames: dict) -> None:
        for key in ("stage_index", "stage_started", "stage_start_time", "stage_start_step", "stage_peak", "stage_log",
                    "rows"):
            setattr(self, key, meta[key])
        self.wall_seconds_before = float(meta.get("wall_seconds", 0.0))
        for key in self.frames:
            if key in frames:
                self.frames[key] = list(frames[key])

    def frames_arrays(self) -> dict:
        return {key: np.asarray(value) for key, value in self.frames.items() if len(value)}

    def checkpoint(self, path: Path) -> None:
        save_checkpoint(path, self.sim, self.progress_meta(), self.frames_arrays())
        self.last_checkpoint_wall = time.perf_counter()

    # --- helpers ---------------------------------------------------------------------------------
    def drum_angle(self) -> float:
        drum = self.scene.drum
        return self.sim.wall_angle(drum.drum_wall) if drum is not None else 0.0

    def set_rotation(self, turning: bool) -> None:
        drum = self.scene.drum
        if drum is None:
            return
        omega = drum.spec.axis * (drum.spec.angular_speed if turning else 0.0)
        for wall in drum.rotating_walls:
            self.sim.set_wall_motion(wall, (0.0, 0.0, 0.0), omega)

    def record_frame(self, position: np.ndarray) -> None:
        sim = self.sim
        self.frames["time"].append(sim.time)
        self.frames["position"].append((position - self.frame_origin).astype(np.float32))
        self.frames["orientation"].append(sim.particle_array("orientation"))
        if sim.model.wall_count:
            sim.forces.update_walls(sim.state, 0.0)
            wall = self.scene.drum.drum_wall if self.scene.drum is not None else 0
            self.frames["wall_center"].append(sim.forces.wall_center.numpy()[wall])
            self.frames["wall_rotation"].append(sim.forces.wall_rotation.numpy()[wall])

    def check_inside(self, position: np.ndarray) -> None:
        drum = self.scene.drum
        if drum is None:
            return
        spec = drum.spec
        offset = position.astype(np.float64) - spec.center
        along = offset @ spec.axis
        radial = np.linalg.norm(offset - np.outer(along, spec.axis), axis=1)
        outside = radial > spec.radius * (1.0 + ESCAPE_TOLERANCE)
        if spec.ends == "walls":
            outside |= np.abs(along) > 0.5 * spec.length * (1.0 + ESCAPE_TOLERANCE)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            self.checkpoint(self.latest)
            raise SimulationError(
                f"{self.sim.model.builder.particle_label(i)} left the drum at t = {self.sim.time:.6g} s (centre "
                f"{radial[i]:.4g} m from the axis, drum radius {spec.radius:g} m; {int(outside.sum())} grains outside): "
                f"the wall let it through (time step, stiffness or wall-sphere gaps); state saved in {self.latest}")

    # --- the loop ----------------------------------------------------------------------------------
    def execute(self, interrupt_after_step: int | None = None) -> RunResult:
        sim, scene = self.sim, self.scene
        stages = scene.stages
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.wall_start = time.perf_counter()
        if not self.rows:
            note = device_choice_note(self.device_request or scene.settings.device, self.warp_device)
            self.log(f"warpdem {__version__}: device {describe_device(self.warp_device)}{note}; {sim.model.particle_count} "
                     f"particles, {sim.model.wall_sphere_count} wall spheres; {scene.settings.integrator}, dt = "
                     f"{sim.dt:.4g} s ({sim.steps_per_contact:.1f} steps per contact); stages: "
                     + ", ".join(s.name for s in stages))
            for line in start_lines(sim):
                self.log(line)
            first = sim.measure().row()
            first["stage"] = stages[0].name
            self.rows.append(first)
            self.record_frame(sim.particle_array("position"))
        energy_path = self.out_dir / "energy.csv"
        last_csv = time.perf_counter()
        rate_start, rate_steps = time.perf_counter(), sim.step_count
        while self.stage_index < len(stages):
            stage = stages[self.stage_index]
            if not self.stage_started:
                self.set_rotation(stage.kind == "rotate")
                self.stage_started = True
                self.stage_start_time, self.stage_start_step, self.stage_peak = sim.time, sim.step_count, 0.0
            end_step = None
            if stage.kind == "rotate":
                end_step = self.stage_start_step + max(1, math.ceil(stage.duration / sim.dt - 1e-9))
            done = False
            while not done:
                next_row = (sim.step_count // self.row_steps + 1) * self.row_steps
                next_frame = (sim.step_count // self.frame_steps + 1) * self.frame_steps
                target = min(next_row, next_frame, end_step if end_step is not None else next_row)
                sim.step(target - sim.step_count)
                position = None
                if sim.step_count % self.frame_steps == 0:
                    position = sim.particle_array("position")
                    self.record_frame(position)
                if sim.step_count % self.row_steps == 0 or sim.step_count == end_step:
                    row = sim.measure().row()
                    row["stage"] = stage.name
                    self.rows.append(row)
                    self.check_inside(position if position is not None else sim.particle_array("position"))
                    elapsed = sim.time - self.stage_start_time
                    ke = row["kinetic_total"]
                    self.stage_peak = max(self.stage_peak, ke)
                    if stage.kind == "rotate":
                        done = sim.step_count >= end_step
                    else:
                        threshold = stage.kinetic_energy_threshold(self.stage_peak)
                        if elapsed >= stage.min_duration and ke < threshold:
                            done = True
                        elif elapsed >= stage.max_duration:
                            self.finish_outputs(partial=True)
                            self.checkpoint(self.latest)
                            raise SimulationError(
                                f"stage '{stage.name}' did not settle: the kinetic energy is {ke:.3g} J after "
                                f"max_duration = {stage.max_duration:g} s, above the threshold {threshold:.3g} J. "
                                f"Outputs so far are in {self.out_dir}; to go on: warpdem resume {self.latest} --set "
                                f"stages.{self.stage_index}.max_duration=<longer>")
                    now = time.perf_counter()
                    rate = (sim.step_count - rate_steps) / max(now - rate_start, 1e-9)
                    self.bar.update(f"[{stage.name} {self.stage_index + 1}/{len(stages)}] t = {row['time']:.4g} s "
                                    f"({elapsed:.3g} s in stage)  {rate:,.0f} steps/s  KE = {ke:.3g} J  "
                                    f"contacts = {row['contacts']}", force=done)
                    if now - last_csv > 10.0:
                        write_energy_csv(energy_path, self.rows)
                        last_csv = now
                    if now - self.last_checkpoint_wall > scene.settings.checkpoint_interval:
                        self.checkpoint(self.latest)
                    if interrupt_after_step is not None and sim.step_count >= interrupt_after_step:
                        self.checkpoint(self.latest)
                        raise RunInterrupted(self.latest)
            if self.frames["time"] and self.frames["time"][-1] != sim.time:
                self.record_frame(sim.particle_array("position"))  # every stage's end state is a frame
            self.stage_log.append(dict(name=stage.name, type=stage.kind, start_time=self.stage_start_time,
                                       end_time=sim.time, steps=sim.step_count - self.stage_start_step,
                                       final_kinetic_total=self.rows[-1]["kinetic_total"],
                                       peak_kinetic_total=self.stage_peak, drum_angle=self.drum_angle()))
            self.bar.done()
            self.log(f"stage '{stage.name}' done at t = {sim.time:.6g} s: KE = {self.rows[-1]['kinetic_total']:.3g} J")
            self.stage_index += 1
            self.stage_started = False
            stage_file = self.out_dir / "checkpoints" / f"stage-{self.stage_index}-{stage.name}.ckpt.npz"
            self.checkpoint(stage_file)
            self.checkpoint(self.latest)
        summary = self.finish_outputs(partial=False)
        return RunResult(simulation=sim, out_dir=self.out_dir, summary=summary, rows=self.rows)

    def finish_outputs(self, partial: bool) -> dict:
        sim, scene, out = self.sim, self.scene, self.out_dir
        wp.synchronize_device(self.warp_device)
        wall_seconds = self.wall_seconds_before + time.perf_counter() - self.wall_start
        write_energy_csv(out / "energy.csv", self.rows)
        state = sim.particle_state()  # one host copy for state.npz, the snapshot and the USD
        drum = scene.drum
        write_state_npz(out / "state.npz", state_file_arrays(sim, state, drum.species_index if drum else None))
        title = Path(scene.path).stem if scene.path else "run"
        energy_plot(out / "energy.png", self.rows, title=f"{title}: total kinetic energy")
        if drum is not None:
            spec = drum.spec
            from .drum import drum_frame

            up, _ = drum_frame(spec.axis, np.asarray(scene.builder.gravity))
            bed_snapshot(out / "snapshot.png", state["position"], state["radius"], drum.species_index, drum.colors,
                         [s.name for s in spec.species], spec.center, spec.axis, up, spec.radius,
                         sim.wall_sphere_positions() if sim.model.wall_sphere_count else None,
                         spec.wall_sphere_radius if spec.wall == "spheres" else 0.0,
                         title=f"{title} at t = {sim.time:.3g} s")
            if scene.settings.usd:
                self.write_usd(out / "trajectory.usdc", state)
        summary = dict(run_summary(scene, sim, self.warp_device, wall_seconds), stages=self.stage_log,
                       complete=not partial, frames=len(self.frames["time"]), fps=self.fps,
                       drum_angle=self.drum_angle())
        if drum is not None:
            summary["drum"] = drum_summary(drum)
        write_json(out / "summary.json", summary)
        if not partial:
            self.log(f"done: {sim.step_count} steps, t = {sim.time:.6g} s in {wall_seconds:.1f} s of wall time "
                     f"({summary['particle_steps_per_second']:.3g} particle-steps/s); outputs in {out}")
        return summary

    def write_usd(self, path: Path, state: dict) -> None:
        from .usd_export import write_trajectory

        sim, scene, drum = self.sim, self.scene, self.scene.drum
        frames = self.frames_arrays()
        model = sim.model
        wall_positions = wall_radii = None
        if model.wall_sphere_count:
            wall_positions = model.wall_sphere_position.numpy()
            wall_radii = model.wall_sphere_radius.numpy()
        write_trajectory(
            path, frame_times=frames["time"], positions=frames["position"], orientations=frames["orientation"],
            radii=state["radius"], ids=state["id"], species_index=drum.species_index,
            species_names=[s.name for s in drum.spec.species], species_colors=drum.colors, fps=self.fps,
            gravity=scene.builder.gravity, parameters=self.usd_parameters(), origin=self.frame_origin,
            wall_sphere_positions=wall_positions,
            wall_sphere_radii=wall_radii, wall_center_initial=drum.spec.center,
            wall_centers=frames.get("wall_center"), wall_rotations=frames.get("wall_rotation"))

    def usd_parameters(self) -> dict:
        sim, scene = self.sim, self.scene
        return dict(warpdem_version=__version__, scene=str(scene.path), integrator=scene.settings.integrator,
                    dt=sim.dt, steps_per_contact=sim.steps_per_contact, gravity=list(scene.builder.gravity),
                    particles=sim.model.particle_count, drum=drum_summary(scene.drum),
                    stages=[dict(name=s.name, type=s.kind) for s in scene.stages],
                    materials={name: {k: v for k, v in vars(m).items() if v is not None}
                               for name, m in scene.builder.materials.items()})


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
