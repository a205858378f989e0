"""A scene file's run over MPI ranks: the scene's stages, one process a slab.

    mpiexec -n 2 warpdem run scenes/rotating_drum.toml     # under any MPI launcher
    warpdem run scenes/rotating_drum.toml --ranks 2         # warpdem starts the launcher itself
    mpiexec -n 3 warpdem resume runs/rotating_drum/checkpoints/latest   # on any number of ranks

Every rank reads the same scene file and builds the same grains; each runs its slab of them
(``warpdem.engine.distributed``: slabs along the drum's axis, else the periodic axis) through the
scene's stages (settle, rotate, run), deciding alike from the same all-reduced totals. The
time step is the one-process run's (``dt = "auto"`` is chosen by rank 0 from the whole scene and
sent to the others). What goes into the output folder, no rank gathering another's grains:

- ``energy.csv`` (rank 0): time, step, kinetic energies, contacts, grains, halo rebuilds and the
  stage, every ``output_interval``; ``summary.json`` (rank 0): the ranks, their slabs and grains,
  the stages, the halo rebuilds, the speed;
- ``state/rank-R-of-N.npz``: each rank's own grains at the end (``STATE_ARRAYS``' names, by
  stable id; the springs of their contacts);
- ``checkpoints/latest/`` every ``checkpoint_interval`` seconds of wall time and at each stage's
  end, and ``checkpoints/stage-K-NAME/``: a file a rank (state, Gear rows, springs) and
  ``run.json`` (the scene and the run's progress); ``warpdem resume FOLDER`` goes on from one
  on any number of ranks, bitwise on the CPU where the sums keep one order.

- ``trajectory.pvd`` with ``simulation.vtk = true`` (or ``--vtk``): a ParaView series, each rank
  writing its own grains' piece of every frame (``warpdem.io.vtk.RankVtkSeries``).

- with inflows or outflows (a kiln), the one-process books and files from rank 0: ``mass.csv``
  (checked at every row: fed = inside + discharged, exactly), ``exits.csv``, ``inside.csv``,
  ``rtd.json``, ``rtd.csv``, ``mass.png`` and ``rtd.png`` (``warpdem.run.flow_writers.FlowBooks``:
  the books are the same on every rank, each rank's grains counted by their owner); the steady
  stage and stages' ``feed_rate``.

Not yet on ranks (the one-process run has them): the USD trajectory, the energy plots.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from warpdem import __version__
from warpdem.errors import SceneError, SimulationError
from warpdem.io.files import prepare_output_folder, write_atomic, write_csv, write_json
from warpdem.run.runner import PROGRESS_SECONDS, drum_summary, log_to_stderr, turn_drum
from warpdem.run.stages import start_stage

LAUNCHER_SIZE_VARIABLES = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS", "PMIX_SIZE")
"""Environment variables by which MPICH (Hydra), Open MPI and PMIx launchers tell a process how
many ranks it runs with."""
ENERGY_COLUMNS = ("time", "step", "kinetic_translational", "kinetic_rotational", "kinetic_total", "contacts",
                  "grains", "halo_rebuilds", "stage")
"""energy.csv's columns on ranks (the one-process names where they mean the same)."""
OPTIONS_NOT_ON_RANKS = ("dt", "sort_interval", "sort_curve")
"""``[simulation]`` settings a distributed run sets itself (dt agreed; no reorder)."""


def launched_ranks() -> int:
    """How many ranks the MPI launcher that started this process runs (1 when none did)."""
    for name in LAUNCHER_SIZE_VARIABLES:
        value = os.environ.get(name, "")
        if value.isdigit() and int(value) > 0:
            return int(value)
    return 1


def relaunch(ranks: int, argv: list[str]) -> int:
    """``warpdem ARGV`` again under ``mpiexec -n RANKS`` (the one beside this Python, or MPIEXEC),
    its exit code back."""
    from warpdem.engine.halo import find_mpiexec

    if ranks < 1:
        raise SceneError(f"--ranks must be 1 or more, got {ranks}", key="--ranks")
    launcher = find_mpiexec()
    if launcher is None:
        raise SceneError("--ranks needs mpi4py and an mpiexec (pip install mpi4py mpich, or set MPIEXEC to a "
                         "launcher)", key="--ranks")
    import importlib.util

    if importlib.util.find_spec("mpi4py") is None:
        raise SceneError("--ranks needs mpi4py (pip install mpi4py mpich)", key="--ranks")
    return subprocess.call([launcher, "-n", str(ranks), sys.executable, "-m", "warpdem", *argv])


def world():
    """MPI's world communicator (mpi4py), a clear error without it."""
    try:
        from mpi4py import MPI
    except ImportError:
        raise SceneError("this process was started by an MPI launcher, and a run over ranks needs mpi4py "
                         "(pip install mpi4py mpich)", key="mpi4py") from None
    return MPI.COMM_WORLD


def decomposition_axis(scene) -> np.ndarray:
    """The drum's axis, else the periodic axis: slabs across which grains stay whole sections."""
    if scene.drum is not None:
        return np.asarray(scene.drum.spec.axis, np.float64)
    periodic = getattr(scene.builder, "periodic", None)
    if periodic is not None:
        return np.asarray(periodic.axis, np.float64)
    raise SceneError("a run over ranks cuts the scene into slabs along a drum's axis or a periodic axis, and this "
                     "scene has neither", key="drum")


class RanksRun:
    """One rank's part of a scene file's run (module docstring); every rank makes one alike."""

    def __init__(self, scene, comm, device: str | None = None, progress: bool = True, log=None, resume_from=None):
        from warpdem.engine.distributed import DistributedSimulation

        self.scene, self.comm = scene, comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.log = (log or log_to_stderr) if self.rank == 0 else (lambda text: None)
        self.progress = progress and self.rank == 0
        self.drum = scene.drum
        self.stages = list(scene.stages)
        builder = scene.builder
        options = {k: v for k, v in scene.settings.simulation_options().items() if k not in OPTIONS_NOT_ON_RANKS}
        start = builder.particle_arrays()["position"]
        self._scene_box = (0.5 * (start.min(axis=0) + start.max(axis=0)), float(np.ptp(start, axis=0).max()))
        """(centre, extent) of the whole bed at the start, m: what the walls are drawn around."""
        axis = decomposition_axis(scene)
        self.device = device or scene.settings.device
        if resume_from is None:
            dt = self._agreed(lambda: _auto_dt(scene, options))
            self.sim = DistributedSimulation(builder, comm, axis=axis, device=self.device, dt=dt,
                                             grid=scene.settings.decomposition, **options)
        else:
            self.sim = DistributedSimulation.resume(builder, comm, resume_from, axis=axis, device=self.device,
                                                    grid=scene.settings.decomposition, **options)
        settings = scene.settings
        self.check_steps = max(1, int(round(settings.output_interval / self.sim.dt)))
        self.checkpoint_seconds = float(settings.checkpoint_interval)
        self.frame_steps = 0
        """Steps between two ParaView frames (``simulation.vtk``: at ``fps``, else every
        ``output_interval``; and at each stage's end); 0: no trajectory."""
        if settings.vtk:
            self.frame_steps = max(1, int(round(1.0 / (settings.fps * self.sim.dt)))) if settings.fps > 0 \
                else self.check_steps
        self._restored_frames: list = []
        self._last_frame_step = -1
        self.series = None
        """The ParaView series (``RankVtkSeries``), opened by ``execute`` in the output folder
        where ``simulation.vtk`` asks for one."""
        self.out_dir = Path(".")
        self.stage_index, self.stage_started = 0, False
        self.stage_start_time, self.stage_start_step, self.stage_peak = 0.0, 0, 0.0
        self.stage_log: list[dict] = []
        self.rows: list[dict] = []
        self.wall_seconds_before = 0.0
        self.wall_start = time.perf_counter()
        self._last_checkpoint = time.perf_counter()
        self._last_progress = 0.0
        self.resumed_from = resume_from
        self.writers = []
        """The books of the inflows and outflows (``FlowBooks``; every rank keeps them alike, rank 0
        writes their files), where the scene has any: what the steady stage reads."""
        if self.sim.flows is not None:
            from warpdem.run.flow_writers import FlowBooks

            self.writers.append(FlowBooks())

    @property
    def books(self):
        """The ``FlowBooks`` of ``writers``, or None (a closed batch)."""
        return self.writers[0] if self.writers else None

    @property
    def stage_name(self) -> str:
        return self.stages[min(self.stage_index, len(self.stages) - 1)].name if self.stages else ""

    # --- what the stages read and call (as warpdem.run.runner.Run gives them) -----------------------
    def turn_drum(self, turning: bool) -> None:
        turn_drum(self.sim, self.drum, turning)

    def stop_with_checkpoint(self) -> Path:
        """The run stops early (a stage that cannot finish): outputs so far and a checkpoint."""
        self._write_outputs(complete=False)
        return self._checkpoint("latest")

    # --- agreement ------------------------------------------------------------------------------
    def _agreed(self, decide):
        """``decide()`` on rank 0, its value (or its SceneError) on every rank."""
        outcome = None
        if self.rank == 0:
            try:
                outcome = ("value", decide())
            except SceneError as error:
                outcome = ("error", error.message, error.key, error.file)
        outcome = self.comm.bcast(outcome, root=0) if self.size > 1 else outcome
        if outcome[0] == "error":
            raise SceneError(outcome[1], key=outcome[2], file=outcome[3])
        return outcome[1]

    # --- the loop -------------------------------------------------------------------------------
    def execute(self, out_dir) -> dict:
        """Every stage, then the outputs (module docstring); summary.json's content back."""
        self.out_dir = Path(out_dir)
        if self.resumed_from is not None:
            self._restore(Path(self.resumed_from))
        self.series = self._open_series()
        if self.resumed_from is None:
            if self.series is not None:
                self._frame()
            cuts = self.sim.decomposition
            self.log(f"warpdem {__version__} on {self.size} ranks: {self.sim.global_count} grains, boxes "
                     f"{' x '.join(map(str, cuts.shape))}: {cuts.text()}; dt = "
                     f"{self.sim.dt:.4g} s; stages: " + ", ".join(s.name for s in self.stages))
            self._record()
        while self.stage_index < len(self.stages):
            self._run_stage(self.stages[self.stage_index])
        summary = self._write_outputs(complete=True)
        ranks = f"{self.size} rank{'s' if self.size > 1 else ''}"
        self.log(f"done: {self.sim.step_count} steps, t = {self.sim.time:.6g} s on {ranks} in "
                 f"{self._wall_seconds():.1f} s ({summary['particle_steps_per_second']:.3g} particle-steps/s); "
                 f"outputs in {self.out_dir}")
        return summary

    def _run_stage(self, stage) -> None:
        sim = self.sim
        end = start_stage(self, stage)
        periods = [self.check_steps] + ([self.frame_steps] if self.frame_steps else [])
        while True:
            step = sim.step_count
            target = min((step // period + 1) * period for period in periods)
            if end is not None:
                target = min(target, end)
            sim.step(target - step)
            step = sim.step_count
            if self.frame_steps and step % self.frame_steps == 0:
                self._frame()
            if step % self.check_steps and step != end:
                continue
            totals = self._record(stage.name)
            kinetic = totals["kinetic_total"]
            if not math.isfinite(kinetic):
                raise SimulationError(f"the kinetic energy is not finite at step {sim.step_count} (t = "
                                      f"{sim.time:.6g} s): the forces or speeds are beyond float arithmetic")
            self._check_inside()
            self.stage_peak = max(self.stage_peak, kinetic)
            done = stage.finished(self, kinetic)
            self._show(stage, totals, done)
            if done:
                break
            if self._agreed(lambda: time.perf_counter() - self._last_checkpoint >= self.checkpoint_seconds):
                self._checkpoint("latest")
        self.stage_log.append(dict(name=stage.name, type=stage.kind, start_time=self.stage_start_time,
                                   end_time=sim.time, steps=sim.step_count - self.stage_start_step,
                                   final_kinetic_total=self.rows[-1]["kinetic_total"],
                                   peak_kinetic_total=self.stage_peak))
        self.log(f"stage '{stage.name}' done at t = {sim.time:.6g} s: KE = {self.rows[-1]['kinetic_total']:.3g} J")
        if self.series is not None and self._last_frame_step != sim.step_count:
            self._frame()  # (each stage's last state, as the one-process series has it)
        self.stage_index += 1
        self.stage_started = False
        self._checkpoint(f"stage-{self.stage_index - 1}-{stage.name}")
        self._checkpoint("latest")

    def _record(self, stage_name: str | None = None) -> dict:
        """An energy row of every rank's grains (all ranks take part; rank 0 keeps it)."""
        totals = self.sim.totals()
        row = dict(time=self.sim.time, step=self.sim.step_count, kinetic_translational=totals["translational"],
                   kinetic_rotational=totals["rotational"], kinetic_total=totals["kinetic"],
                   contacts=totals["contacts"], grains=totals["grains"],
                   halo_rebuilds=self.sim.refreshes, stage=stage_name or (self.stages[0].name if self.stages else ""))
        if row["grains"] != self.sim.global_count:
            raise SimulationError(f"the ranks hold {row['grains']} grains of {self.sim.global_count}")
        self.rows.append(row)
        if self.books is not None:
            self.books.write(self)  # (every rank: the counts inside are summed over them; the books checked)
        return row

    def _check_inside(self) -> None:
        """Every rank's own grains inside the drum (a grain through the wall stops the run)."""
        if self.drum is None:
            return
        spec = self.drum.spec
        own = self.sim.owned_state()
        offset = own["position"] - np.asarray(spec.center, np.float64)
        along = offset @ np.asarray(spec.axis, np.float64)
        radial = np.linalg.norm(offset - np.outer(along, spec.axis), axis=1)
        outside = radial > spec.radius * (1.0 + 1e-6)
        if spec.ends == "walls":
            outside |= np.abs(along) > 0.5 * spec.length * (1.0 + 1e-6)
        first = int(own["ids"][np.flatnonzero(outside)[0]]) if outside.any() else -1
        counts = np.array([int(outside.sum()), first if first >= 0 else -1])
        everyone = self.comm.allgather(counts.tolist()) if self.size > 1 else [counts.tolist()]
        if sum(c for c, _ in everyone):
            grain = next(g for c, g in everyone if c)
            latest = self.stop_with_checkpoint()
            raise SimulationError(f"grain {grain} left the drum at t = {self.sim.time:.6g} s "
                                  f"({sum(c for c, _ in everyone)} grains outside): state saved in {latest}")

    def _show(self, stage, row: dict, done: bool) -> None:
        now = time.perf_counter()
        if not self.progress or (not done and now - self._last_progress < PROGRESS_SECONDS):
            return
        self._last_progress = now
        self.log(f"[{stage.name} {self.stage_index + 1}/{len(self.stages)}] t = {self.sim.time:.4g} s  KE = "
                 f"{row['kinetic_total']:.3g} J  contacts = {row['contacts']}  halo rebuilds = {self.sim.refreshes}")

    def _wall_seconds(self) -> float:
        return self.wall_seconds_before + time.perf_counter() - self.wall_start

    # --- outputs --------------------------------------------------------------------------------
    def _open_series(self):
        """The ParaView series (``warpdem.io.vtk.RankVtkSeries``), or None without ``simulation.vtk``."""
        if not self.frame_steps:
            return None
        from warpdem.io.vtk import RankVtkSeries

        center, extent = self._scene_box
        return RankVtkSeries(self.out_dir / "trajectory.pvd", self.sim.sim.model, self.comm, center, extent,
                             frames=self._restored_frames)

    def _frame(self) -> None:
        """A ParaView frame: every rank its own grains (no gather), rank 0 the walls."""
        from warpdem.engine.distributed import contact_counts

        sim, inner = self.sim, self.sim.sim
        records, pairs, _ = sim.owned_records()
        state = {name: records[name] for name in ("position", "velocity", "angular_velocity", "orientation",
                                                  "radius", "material")}
        state["id"] = records["ids"]
        model = inner.model
        poses = inner.wall_poses() if model.wall_count else (np.zeros((0, 3)), np.zeros((0, 4)))
        self.series.model = model  # (a rebuild makes the rank's Model anew: the series keeps none alive)
        self.series.append(sim.time, state, contact_counts(records["ids"], pairs), poses,
                           inner.wall_sphere_positions() if model.wall_sphere_count else None)
        self._last_frame_step = sim.step_count

    def _write_outputs(self, complete: bool) -> dict:
        """energy.csv and summary.json (rank 0), each rank's state file."""
        sim = self.sim
        records, pairs, springs = sim.owned_records()
        arrays = dict(time=np.array(sim.time), position=records["position"], velocity=records["velocity"],
                      angular_velocity=records["angular_velocity"], orientation=records["orientation"],
                      radius=records["radius"], id=records["ids"], material=records["material"],
                      material_names=np.array(list(self.scene.builder.materials)), contact_pairs=pairs,
                      contact_springs=springs)
        buffer = _npz(arrays)
        write_atomic(self.out_dir / "state" / f"rank-{self.rank}-of-{self.size}.npz", buffer)
        owned = self.comm.allgather(len(sim.owned_rows)) if self.size > 1 else [len(sim.owned_rows)]
        ghosts = self.comm.allgather(len(sim.global_rows) - len(sim.owned_rows)) if self.size > 1 else \
            [len(sim.global_rows) - len(sim.owned_rows)]
        rebuilds = self.comm.allgather(sim.refreshes) if self.size > 1 else [sim.refreshes]
        wall = self._wall_seconds()
        summary = dict(warpdem_version=__version__, scene=str(self.scene.path) if self.scene.path else None,
                       ranks=self.size, particles=sim.global_count, steps=sim.step_count, dt=sim.dt,
                       simulated_time=sim.time, wall_seconds=wall,
                       particle_steps_per_second=sim.global_count * sim.step_count / max(wall, 1e-12),
                       decomposition=dict(sim.decomposition.describe(), halo_skin=sim.halo_skin),
                       owned_per_rank=owned, ghosts_per_rank=ghosts, halo_rebuilds_per_rank=rebuilds,
                       stages=self.stage_log, complete=complete, state_files="state/rank-R-of-N.npz",
                       vtk_frames=len(self.series.frames) if self.series is not None else 0,
                       drum=drum_summary(self.drum) if self.drum is not None else None,
                       settings=self.scene.settings.as_dict())
        if self.books is not None:
            summary.update(self.books.summary())
            summary["flow_passes"] = sim.flow_passes
        if self.rank == 0:
            write_csv(self.out_dir / "energy.csv", ENERGY_COLUMNS, self.rows, exact_floats=True)
            write_json(self.out_dir / "summary.json", summary)
            if self.books is not None:
                self.books.finish(self, complete)
        return summary

    def _checkpoint(self, name: str) -> Path:
        """checkpoints/NAME/: every rank's file and run.json, swapped in whole (a reader never
        finds half of one)."""
        folder = self.out_dir / "checkpoints" / name
        partial = folder.with_name(name + ".partial")
        if self.rank == 0:
            shutil.rmtree(partial, ignore_errors=True)
        if self.size > 1:
            self.comm.Barrier()
        self.sim.write_checkpoint(partial)  # (ends with a barrier: every rank's file is there)
        if self.rank == 0:
            write_json(partial / "run.json", self._progress())
            old = folder.with_name(name + ".old")
            shutil.rmtree(old, ignore_errors=True)
            if folder.exists():
                folder.rename(old)
            partial.rename(folder)
            shutil.rmtree(old, ignore_errors=True)
        if self.size > 1:
            self.comm.Barrier()
        self._last_checkpoint = time.perf_counter()
        return folder

    def _progress(self) -> dict:
        scene = self.scene
        return dict(kind="warpdem run over ranks", warpdem_version=__version__, ranks=self.size,
                    device=self.device, out_dir=str(self.out_dir.resolve()), stage_index=self.stage_index,
                    stage_started=self.stage_started, stage_start_time=self.stage_start_time,
                    stage_start_step=self.stage_start_step, stage_peak=self.stage_peak, stage_log=self.stage_log,
                    rows=self.rows, frames=self.series.frames if self.series is not None else [],
                    flow_rows=self.books.rows if self.books is not None else [],
                    wall_seconds=self._wall_seconds(), scene_text=scene.text,
                    overrides=list(scene.overrides),
                    scene_path=str(Path(scene.path).resolve()) if scene.path else "",
                    scene_dir=str(Path(scene.path).resolve().parent) if scene.path else ".")

    def _restore(self, folder: Path) -> None:
        meta = read_progress(folder)
        for key in ("stage_index", "stage_started", "stage_start_time", "stage_start_step", "stage_peak",
                    "stage_log", "rows"):
            setattr(self, key, meta[key])
        self.rows = [row for row in self.rows if row["step"] <= self.sim.step_count]
        if self.books is not None:
            self.books.rows = [row for row in meta.get("flow_rows", []) if row["step"] <= self.sim.step_count]
        self._restored_frames = [f for f in meta.get("frames", []) if f["time"] <= self.sim.time]
        old = Path(meta["out_dir"])
        if self._restored_frames and old.resolve() != self.out_dir.resolve():
            # (resumed into another folder: the series so far comes along, as a one-process run's)
            if self.rank == 0:
                shutil.copytree(old / "vtk", self.out_dir / "vtk", dirs_exist_ok=True)
            if self.size > 1:
                self.comm.Barrier()
        self.wall_seconds_before = float(meta["wall_seconds"])
        self.log(f"resumed from {folder} (written on {meta['ranks']} ranks) on {self.size} ranks at t = "
                 f"{self.sim.time:.6g} s (stage {self.stage_index + 1}/{len(self.stages)})")


def _npz(arrays: dict) -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _auto_dt(scene, options: dict) -> float:
    """The time step a one-process run of the scene takes (its model on the CPU: the overlap
    check and the contact-time choice see every grain)."""
    from warpdem.engine.simulation import Simulation
    from warpdem.run.scene_runs import model_for

    given = scene.settings.simulation_options()["dt"]
    model = model_for(scene, "cpu")
    if given != "auto":
        return float(given)
    keep = ("integrator", "min_steps_per_contact", "max_impact_speed", "rayleigh_fraction")
    return Simulation(model, dt="auto", **{k: options[k] for k in keep if k in options}).dt


def is_ranks_checkpoint(path) -> bool:
    """Whether ``path`` is a folder a run over ranks checkpointed into."""
    path = Path(path)
    return path.is_dir() and (path / "run.json").is_file()


def read_progress(folder: Path) -> dict:
    """run.json of a checkpoint folder, a clear error when it is missing or damaged."""
    try:
        meta = json.loads((Path(folder) / "run.json").read_text())
    except (OSError, ValueError) as error:
        raise SceneError(f"not a checkpoint of a run over ranks (run.json: {error})", file=str(folder)) from None
    if not isinstance(meta, dict) or meta.get("kind") != "warpdem run over ranks":
        raise SceneError("not a checkpoint of a run over ranks (run.json is of another kind)", file=str(folder))
    return meta


def run_scene_on_ranks(scene, out_dir, device: str | None = None, progress: bool = True, log=None) -> dict:
    """``warpdem run`` under an MPI launcher: the scene's run on this world's ranks."""
    comm = world()
    run = RanksRun(scene, comm, device=device, progress=progress, log=log)
    if run.rank == 0:
        prepare_output_folder(out_dir, key="--out")
    if run.size > 1:
        comm.Barrier()
    return run.execute(out_dir)


def resume_on_ranks(folder, out_dir=None, device: str | None = None, overrides=(), progress: bool = True,
                    log=None) -> dict:
    """``warpdem resume FOLDER`` of a run over ranks, on this world's ranks (any number)."""
    from warpdem.run.scene_runs import check_resume_override, scene_from_progress

    comm = world()
    folder = Path(folder)
    meta = read_progress(folder)
    for text in overrides or ():
        check_resume_override(text)
    device = device or meta.get("device")
    scene = scene_from_progress(meta, overrides, device, folder)
    run = RanksRun(scene, comm, device=device, progress=progress, log=log, resume_from=folder)
    out = Path(out_dir or meta["out_dir"])
    if run.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    if run.size > 1:
        comm.Barrier()
    return run.execute(out)


__all__ = ["RanksRun", "launched_ranks", "relaunch", "run_scene_on_ranks", "resume_on_ranks",
           "is_ranks_checkpoint"]
