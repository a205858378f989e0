"""Running a scene: build, step frame by frame, write energy.csv, state.npz and summary.json.

A frame is the steps of one output interval: launched without host synchronisation (a CUDA
graph on the GPU), then one read-back for the energy row. Progress goes to stderr.
"""

from __future__ import annotations

import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from . import __version__
from .device import describe_device, device_choice_note, resolve_device
from .io import write_energy_csv, write_json, write_state_npz
from .scene_file import Scene
from .simulation import Simulation

PROGRESS_SECONDS = 2.0
"""Wall time between progress lines."""
CSV_FLUSH_SECONDS = 10.0
"""Wall time between rewrites of energy.csv during a run (it is always complete at the end)."""


@dataclass
class RunResult:
    simulation: Simulation
    out_dir: Path
    summary: dict
    rows: list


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
        if self.tty:
            self.stream.write("\r\033[K" + text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def simulation_for(scene: Scene, model) -> Simulation:
    """The scene's ``[simulation]`` settings applied to a finalized model."""
    settings = scene.settings
    return Simulation(model, integrator=settings.integrator, dt=settings.dt,
                      min_steps_per_contact=settings.min_steps_per_contact, neighbor_skin=settings.neighbor_skin,
                      neighbor_capacity=settings.neighbor_capacity, max_neighbors=settings.max_neighbors,
                      track_orientation=settings.track_orientation, sort_interval=settings.sort_interval,
                      sort_curve=settings.sort_curve)


def state_file_arrays(sim: Simulation, state: dict, species=None) -> dict:
    """What state.npz holds: the particles' state (``Simulation.particle_state``), the materials'
    names, the drum species if any, the touching contacts and their springs."""
    pairs, springs = sim.contact_springs()
    extra = dict(material_names=np.array(sim.model.material_names), contact_pairs=pairs, contact_springs=springs)
    if species is not None:
        extra["species"] = np.asarray(species, dtype=np.int32)
    return dict(state, **extra)


def model_for(scene: Scene, device):
    """The scene finalized onto ``device`` with its ``[simulation]`` checks (initial overlaps)."""
    return scene.builder.finalize(device, max_initial_overlap=scene.settings.max_initial_overlap)


def run_summary(scene: Scene, sim: Simulation, warp_device, wall_seconds: float) -> dict:
    """What summary.json says of every run: versions, sizes, the time step and why, device, speed."""
    model = sim.model
    return dict(
        warpdem_version=__version__, warp_version=wp.config.version, python=platform.python_version(),
        scene=str(scene.path) if scene.path else None, particles=model.particle_count, walls=model.wall_count,
        wall_spheres=model.wall_sphere_count, integrator=scene.settings.integrator, steps=sim.step_count, dt=sim.dt,
        steps_per_contact=sim.steps_per_contact, contact_time=sim.contact_time.seconds,
        contact_time_pair=sim.contact_time.description, time_step_limited_by=sim.time_step.limited_by,
        simulated_time=sim.time, device=describe_device(warp_device), wall_seconds=wall_seconds,
        particle_steps_per_second=model.particle_count * sim.step_count / max(wall_seconds, 1e-12),
        neighbor_skin=sim.neighbors.skin, neighbor_entries=sim.neighbors.capacity,
        stash_entries=sim.neighbors.stash_capacity,
        list_growths=[dict(step=s, array=a, old=o, new=n) for s, a, o, n in sim.capacity_growths],
        neighbor_list_builds=int(sim.neighbors.builds.numpy()[0]),
        sort_interval=sim.sort_interval, sort_curve=sim.sorter.curve, reorders=sim.sorter.reorders,
        time_step_warning=sim.time_step.warning or None,
        initial_overlaps=model.initial_overlaps.summary() if model.initial_overlaps is not None else None,
    )


def start_lines(sim: Simulation) -> list[str]:
    """What a run says of its start beyond its sizes: the initial overlaps, a time-step warning."""
    lines = []
    if sim.model.initial_overlaps is not None:
        lines.append(sim.model.initial_overlaps.line())
    if sim.time_step.warning:
        lines.append(f"warning: {sim.time_step.warning}")
    return lines


def run_scene(scene: Scene, out_dir, device: str | None = None, progress: bool = True, log=None) -> RunResult:
    """Run ``scene`` for its duration and write the outputs into ``out_dir``."""
    log = log or (lambda text: print(text, file=sys.stderr))
    settings = scene.settings
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = device or settings.device
    warp_device = resolve_device(chosen)
    model = model_for(scene, warp_device)  # (bad input is refused before anything is said)
    sim = simulation_for(scene, model)
    log(f"warpdem {__version__}: device {describe_device(warp_device)}{device_choice_note(chosen, warp_device)}")
    dt = sim.dt
    total_steps = max(1, math.ceil(settings.duration / dt - 1e-9))
    frame_steps = max(1, int(round(settings.output_interval / dt)))
    log(f"{model.particle_count} particles, {model.wall_count} walls; {settings.integrator}, dt = {dt:.4g} s "
        f"({sim.steps_per_contact:.1f} steps per contact, limited by {sim.time_step.limited_by}); "
        f"{total_steps} steps, a row every {frame_steps}")
    for line in start_lines(sim):
        log(line)
    rows = [sim.measure().row()]
    energy_path = out_dir / "energy.csv"
    write_energy_csv(energy_path, rows)
    bar = Progress(enabled=progress)
    wall_start = time.perf_counter()
    last_csv = wall_start
    done = 0
    while done < total_steps:
        steps = min(frame_steps, total_steps - done)
        sim.step(steps)
        done += steps
        row = sim.measure().row()
        rows.append(row)
        now = time.perf_counter()
        if now - last_csv > CSV_FLUSH_SECONDS:
            write_energy_csv(energy_path, rows)
            last_csv = now
        rate = done / max(now - wall_start, 1e-9)
        bar.update(f"t = {row['time']:.4g}/{settings.duration:.4g} s ({100.0 * done / total_steps:5.1f}%)  "
                   f"{rate:,.0f} steps/s  KE = {row['kinetic_total']:.4g} J  contacts = {row['contacts']}",
                   force=done == total_steps)
    wp.synchronize_device(warp_device)
    wall_seconds = time.perf_counter() - wall_start
    bar.done()
    write_energy_csv(energy_path, rows)
    write_state_npz(out_dir / "state.npz", state_file_arrays(sim, sim.particle_state()))
    summary = dict(run_summary(scene, sim, warp_device, wall_seconds),
                   final_kinetic_total=rows[-1]["kinetic_total"], final_contacts=rows[-1]["contacts"])
    write_json(out_dir / "summary.json", summary)
    log(f"done: {sim.step_count} steps in {wall_seconds:.2f} s "
        f"({summary['particle_steps_per_second']:.3g} particle-steps/s); outputs in {out_dir}")
    return RunResult(simulation=sim, out_dir=out_dir, summary=summary, rows=rows)
