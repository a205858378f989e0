"""A simulation: model + state + neighbour lists with contact history + integrator, on the device.

    model = builder.finalize("cuda")
    sim = Simulation(model, integrator="gear5", dt="auto")
    sim.step(1000)                 # no host synchronisation inside; one check at the end
    totals = sim.measure()         # energies and contact counts

A step launches, in order: wall poses, ``predict``, the neighbour-list check (and rebuild,
decided on the device), contact forces, ``correct``, and the clock. None of them waits for the
device, so a run of steps is captured once as a graph and replayed: a CUDA graph on a GPU, and
on the CPU Warp's CPU capture, which replays the launches from C++ without Python's per-launch
cost (docs/performance.md, "Measured design choices": CPU graph capture). Kernels record
problems in a device-side status array and every later kernel returns at once; ``step`` reads
it once at the end. A list rebuild that ran out of entries then grows the list and redoes the
halted step (its state was left untouched); a non-finite state stops the run with a clear message.
On the CPU the steps run with subnormal floats flushed to zero (``kernels.float_mode``), and the
caller's float mode is put back when ``step`` returns.

Every ``sort_interval`` steps (between runs of launches, never inside a graph) the particles
are reordered by grid cell (``warpdem.engine.reorder``), the cells taken in ``sort_curve`` order
(``"rows"``, the default, or ``"morton"``): the State's per-particle arrays then follow
``State.particle_order``, and every host view here is in stable-id order. The Model is static:
Simulations may share it.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.engine.device import graphs_supported
from warpdem.errors import SceneError, SimulationError
from warpdem.engine.forces import ContactForces
from warpdem.engine.limits import BYTES_PER_LIST_ENTRY, BYTES_PER_STASH_ENTRY, BYTES_PER_WALL_SPHERE, \
    DEVICE_BYTES_PER_PARTICLE, HOST_BYTES_PER_PARTICLE, INDEX_LIMIT, check_device_memory
from warpdem.engine.neighbors import DEFAULT_SKIN_FRACTION, DEFAULT_STASH_PER_PARTICLE, default_entries_per_particle, \
    fit_skin, seen_from_lower
from warpdem.engine.integrators import EvaluationState, make_integrator
from warpdem.kernels import cells, clock, contact_forces, diagnostics, float_mode, history_stash, list_check, pair_list, \
    reorder, wall_motion
from warpdem.kernels import evaluation as evaluation_kernels
from warpdem.kernels.status import HALT_NEIGHBOR_OVERFLOW, HALT_NON_FINITE, HALT_STASH_OVERFLOW, STATUS_HALT, \
    STATUS_COUNT, STATUS_PARTICLE, STATUS_REQUIRED_NEIGHBORS, STATUS_REQUIRED_STASH, STATUS_SIZE
from warpdem.engine.model import Model
from warpdem.engine.flows import flows_for
from warpdem.engine.population import Population
from warpdem.engine.reorder import ParticleSorter
from warpdem.engine.state import State
from warpdem.scene.settings import check_simulation_options, default
from warpdem.engine.timestep import TimeStep, choose_time_step, contact_kinds, rayleigh_limit, shortest_contact

GRAPH_STEPS = 500
"""Steps per captured graph; longer runs replay it."""
AUTO_SORT_INTERVAL = 1000
"""Steps between reorders by cell with ``sort_interval = "auto"`` (LAMMPS's default sort period)."""
FLOW_CAPACITY = 1.5
"""Particle storage of a scene with inflows, relative to its grains at the start (it grows when needed)."""
AUTO_SORT_MIN_PARTICLES = 4096
"""``sort_interval = "auto"`` reorders only scenes of at least this many particles."""


@dataclass(frozen=True)
class Totals:
    """Whole-system quantities at one time (SI units)."""

    time: float
    step: int
    kinetic_translational: float
    kinetic_rotational: float
    potential_gravity: float
    """-sum m g . x, J (zero at the origin)."""
    elastic: float
    """Energy stored in the contact springs, J."""
    particle_contacts: int
    wall_contacts: int

    @property
    def kinetic_total(self) -> float:
        return self.kinetic_translational + self.kinetic_rotational

    @property
    def energy_total(self) -> float:
        return self.kinetic_total + self.potential_gravity + self.elastic

    @property
    def contacts(self) -> int:
        return self.particle_contacts + self.wall_contacts

    def row(self) -> dict:
        return dict(time=self.time, step=self.step, kinetic_translational=self.kinetic_translational,
                    kinetic_rotational=self.kinetic_rotational, kinetic_total=self.kinetic_total,
                    potential_gravity=self.potential_gravity, elastic=self.elastic, energy_total=self.energy_total,
                    contacts=self.contacts, particle_contacts=self.particle_contacts, wall_contacts=self.wall_contacts)


class Simulation:
    """Steps a :class:`~warpdem.engine.model.Model` with one integrator and a fixed time step."""

    def __init__(self, model: Model, *, integrator: str = default("integrator"), dt=default("dt"),
                 min_steps_per_contact: float = default("min_steps_per_contact"),
                 max_impact_speed=default("max_impact_speed"), rayleigh_fraction: float = default("rayleigh_fraction"),
                 neighbor_skin=default("neighbor_skin"), neighbor_capacity: float | None = default("neighbor_capacity"),
                 max_neighbors: float = default("max_neighbors"), track_orientation: bool = default("track_orientation"),
                 sort_interval=default("sort_interval"), sort_curve: str = default("sort_curve"),
                 max_memory=default("max_memory"), particle_capacity: int | None = None,
                 max_particles: int | None = None, flow_interval: int = default("flow_interval"),
                 use_graph: bool = True, graph_steps: int = GRAPH_STEPS,
                 event_correction: bool = True, check_time_step: bool = True, start_integrator: bool = True):
        """The settings' defaults, units and checks are those of the scene file's ``[simulation]``
        table (``warpdem.scene.settings``: declared once; bad values get the file's messages).
        ``use_graph``, ``graph_steps``, ``event_correction`` and ``check_time_step=False`` serve
        studies and benchmarks; ``start_integrator=False`` leaves the integrator's derivative rows
        for the caller to fill (a distributed run's rebuild carries them over)."""
        options = dict(integrator=integrator, neighbor_skin=neighbor_skin, neighbor_capacity=neighbor_capacity,
                       max_neighbors=max_neighbors, track_orientation=track_orientation, sort_interval=sort_interval,
                       sort_curve=sort_curve, max_memory=max_memory, flow_interval=flow_interval)
        if check_time_step:
            options.update(dt=dt, min_steps_per_contact=min_steps_per_contact, max_impact_speed=max_impact_speed,
                           rayleigh_fraction=rayleigh_fraction)
        checked = check_simulation_options(options)
        integrator, neighbor_skin, neighbor_capacity, max_neighbors, track_orientation, sort_interval, sort_curve = (
            checked[name] for name in ("integrator", "neighbor_skin", "neighbor_capacity", "max_neighbors",
                                       "track_orientation", "sort_interval", "sort_curve"))
        self.model = model
        self.device = model.device
        self.sort_interval = _sort_interval(sort_interval, model.particle_count)
        """Steps between reorders of the particles by grid cell (0: never; ``warpdem.engine.reorder``).
        ``"auto"``: every ``AUTO_SORT_INTERVAL`` steps in scenes of ``AUTO_SORT_MIN_PARTICLES`` or
        more. A reorder permutes this Simulation's State only: the Model is shared freely."""
        self.integrator = make_integrator(integrator)
        self.integrator.track_orientation = bool(track_orientation)
        """False: the orientation quaternions stay as built (a sphere's orientation feeds nothing
        back into its motion; LAMMPS's nve/sphere does not track it either). The corrector's
        quaternion update is a third of the Gear-5 corrector on the CPU."""
        self.transition_weight = self.integrator.transition_weight if event_correction else -1.0
        """Weight of the contact-event correction passed to the force stage (< 0: off)."""
        if check_time_step or dt == "auto":
            self.time_step = choose_time_step(dt, min_steps_per_contact, contact_kinds(model, max_impact_speed),
                                              self.integrator.name, rayleigh_limit(model), rayleigh_fraction)
        else:
            # Studies of under-resolved or unstable steps only (tools/integrator_study.py): no
            # 10-steps-per-contact floor and no stability check.
            self.time_step = TimeStep(float(dt), shortest_contact(model), "given (unchecked)")
        self.dt = self.time_step.dt
        self.contact_time = self.time_step.contact
        self.steps_per_contact = self.contact_time.seconds / self.dt
        n = model.particle_count
        if neighbor_skin == "auto":
            neighbor_skin = DEFAULT_SKIN_FRACTION * model.min_particle_radius
        if particle_capacity is None and model.has_flows:
            particle_capacity = math.ceil(FLOW_CAPACITY * n)
        self.max_memory = checked["max_memory"]
        """``simulation.max_memory`` as given (None or "auto": the device's budget): checked before
        the arrays are made, and again when the particle storage grows (``Population.resize``)."""
        self._check_memory(self.max_memory, neighbor_skin, neighbor_capacity, float(max_neighbors),
                           max(n, int(particle_capacity or n)))
        self.state = State(model, self.integrator.derivative_rows, particle_capacity)
        self.evaluation = EvaluationState(n, self.device, self.state.capacity)
        self.forces = ContactForces(model, self.state, neighbor_skin, neighbor_capacity)
        self.neighbors = self.forces.neighbors
        """The Verlet lists (skin, capacity, builds so far)."""
        self.max_neighbors = float(max_neighbors)
        """Mean list entries per particle past which a growing list stops the run instead."""
        self.status = wp.zeros(STATUS_SIZE, dtype=wp.int32, device=self.device)
        """The run's status on the device (``kernels.status``): halt codes, and the particle count."""
        self.clear_status()
        self.step_count = 0
        """Completed steps (host copy of ``state.step``)."""
        self.capacity_growths: list[tuple[int, str, int, int]] = []
        """(step, "entries" or "stash", old capacity, new capacity) of each growth of the lists."""
        self.use_graph = bool(use_graph) and graphs_supported(self.device)
        """Replay captured graphs of steps (CUDA graphs, or Warp's CPU capture where this Warp has
        it); False: launch each kernel from Python (tools/step_profile.py times them one by one)."""
        self.graph_steps = max(1, int(graph_steps))
        self.flush_subnormals = self.device.is_cpu
        """On the CPU, run steps with subnormal floats flushed to zero (``kernels.float_mode``:
        decaying subnormal Gear rows slowed a drum's corrector, docs/performance.md, "Measured design choices": subnormals); the
        caller's mode is put back after each ``step``. No effect on a GPU."""
        self._float_mode = wp.zeros(1, dtype=wp.int32, device=self.device)
        self._graphs: dict[tuple[int, int], object] = {}
        self._totals = wp.zeros(diagnostics.TOTAL_COUNT, dtype=wp.float64, device=self.device)
        self.sorter = ParticleSorter(self, sort_curve)
        """Reorders the particles by cell (``sorter.reorders``: how many times so far)."""
        self._sorted_at = -1
        """Step count at the last reorder (-1: none yet)."""
        self.population = Population(self, max_particles)
        """The grains inside now: insertion and removal between runs of steps, stable ids
        (``warpdem.engine.population``)."""
        self.lists_stale = False
        """True after a removal left the lists' build to the next step: the host views of the
        contacts rebuild them first."""
        self.flows = flows_for(self, checked["flow_interval"]) if model.has_flows else None
        """The inflows and outflows (``warpdem.engine.flows.Flows``) that ``step`` applies every
        ``flows.interval`` steps, or None (a closed batch)."""
        if model.initial_contacts is not None:
            self.neighbors.seed_history(*model.initial_contacts)
        if start_integrator:
            self.integrator.start(self)

    # --- properties ----------------------------------------------------------------------------
    @property
    def particle_count(self) -> int:
        """Particles now (grains enter and leave: ``warpdem.engine.population``)."""
        return self.state.particle_count

    @property
    def time(self) -> float:
        """Simulated time, s (reads the device)."""
        return float(self.state.time.numpy()[0])

    def contacts(self, particle: int) -> dict[int, np.ndarray]:
        """{partner key: tangential spring xi (m)} of the contacts particle ``particle`` (a
        stable id) touched at the last step, seen from it (keys: a partner particle's stable id,
        or a wall's key of ``warpdem.kernels.contact_forces``)."""
        self._fresh_lists()
        order = self.state.particle_order
        found_at = np.flatnonzero(order == int(particle))
        if not found_at.size:
            raise SimulationError(f"no particle {particle}: the scene has {len(order)} now (ids "
                                  f"{int(order.min(initial=0))} ... {int(order.max(initial=0))})")
        index = int(found_at[0])
        found = self.neighbors.contacts(index)
        return dict(sorted((int(order[key]) if key >= 0 else key, xi) for key, xi in found.items()))

    def contact_springs(self, rolling: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Every contact that touched at the last step: pairs (K, 2, int64) of a particle's stable
        id and its partner's (a higher stable id, or a wall's key < 0) and their springs xi (K, 3,
        m, float64) seen from the first (``state.npz``'s ``contact_pairs`` / ``contact_springs``;
        ``SceneBuilder.set_initial_contacts`` takes them back). ``rolling``: their EPSD rolling
        springs instead (N m, the torque on the first; a scene with EPSD rolling resistance)."""
        if rolling and not self.neighbors.rolling_springs:
            raise SimulationError("this scene keeps no rolling springs (no material pair has rolling_model = \"epsd\")")
        self._fresh_lists()
        lists, order = self.neighbors, self.state.particle_order.astype(np.int64)
        owner, entries = lists._entries()
        touching = lists.pair_touching.numpy()[entries].astype(bool)
        owner, entries = owner[touching], entries[touching]
        key = lists.pair_key.numpy()[entries].astype(np.int64)
        xi = (lists.pair_rolling if rolling else lists.pair_displacement).numpy()[entries].astype(np.float64)
        first = order[owner]
        second = np.where(key >= 0, order[np.maximum(key, 0)], key)
        first, second, xi = seen_from_lower(first, second, xi)
        pairs, springs = [np.stack([first, second], axis=1)], [xi]
        rows = lists.wall_history_row.numpy()
        wall_touching = lists.wall_touching.numpy()
        wall_xi = (lists.wall_rolling if rolling else lists.wall_displacement).numpy()
        for w, row in enumerate(rows):
            if row >= 0:
                at = np.flatnonzero(wall_touching[row])
                pairs.append(np.stack([order[at], np.full(len(at), -(1 + w))], axis=1))
                springs.append(wall_xi[row, at].astype(np.float64))
        if lists.mesh_feature.shape[0]:
            particle, key, row = lists.mesh_contacts()
            pairs.append(np.stack([order[particle], key], axis=1))
            springs.append(wall_xi[row, particle].astype(np.float64))
        pairs, springs = np.concatenate(pairs), np.concatenate(springs)
        ranked = np.lexsort((pairs[:, 1], pairs[:, 0]))
        return pairs[ranked], springs[ranked]

    def contact_counts(self) -> np.ndarray:
        """Contacts (with particles and walls) of each particle at the last step, int (N,), by stable id."""
        self._fresh_lists()
        return self.in_id_order(self.neighbors.contact_counts())

    def in_id_order(self, values: np.ndarray) -> np.ndarray:
        """A host copy of a per-particle array (device order, first axis) in stable-id order
        (ascending ids: ``particle_ids``)."""
        order = self.state.particle_order
        if self._ids_are_dense():
            out = np.empty_like(values)
            out[order] = values
            return out
        return values[np.argsort(order, kind="stable")]

    def _ids_are_dense(self) -> bool:
        """Whether the ids now are 0 ... N-1 (no grain left: those that entered took the next ids)."""
        return self.population.removed == 0

    def particle_ids(self) -> np.ndarray:
        """Stable ids of the particles now, ascending (the order of every host view), int64 (N,)."""
        return np.sort(self.state.particle_order.astype(np.int64))

    def particle_label(self, index: int) -> str:
        """Which scene entry the particle at device index ``index`` came from (error messages)."""
        return self.model.particle_label(int(self.state.particle_order[index]))

    def settings_summary(self) -> dict:
        """The settings this simulation runs with (summary.json)."""
        return dict(integrator=self.integrator.name, track_orientation=self.integrator.track_orientation,
                    neighbor_skin=self.neighbors.skin, sort_interval=self.sort_interval, sort_curve=self.sorter.curve,
                    max_neighbors=self.max_neighbors)

    def steps_for(self, duration: float) -> int:
        """Whole steps that cover ``duration`` seconds of simulated time (at least one)."""
        if not (isinstance(duration, (int, float)) and duration > 0 and math.isfinite(duration)):
            raise SimulationError(f"duration must be a number of seconds > 0, got {duration!r}")
        return max(1, math.ceil(duration / self.dt - 1e-9))

    def run(self, duration: float) -> None:
        """Advance ``duration`` seconds of simulated time (whole steps, ``steps_for``); for stages
        and writers use ``warpdem.Run``."""
        self.step(self.steps_for(duration))

    # --- one step ------------------------------------------------------------------------------
    def _launch_step(self, first: bool) -> None:
        """Launch one step. No sync. Only the ``first`` step of a run of launches (or of a
        graph) asks for the predictor (under the device's stale flag): the later ones find the
        prediction the corrector before them wrote (docs/performance.md, "Measured design choices": one predictor per graph)."""
        state, evaluation, dt = self.state, self.evaluation, self.dt
        if first:
            self.integrator.predict(self.model, state, evaluation, dt, self.status)
        self.forces.evaluate(evaluation, state, self.integrator.evaluation_time_offset * dt, dt, self.status,
                             transition_weight=self.transition_weight)
        self.integrator.correct(self.model, state, evaluation, self.forces.force, self.forces.torque, dt, self.status)
        wp.launch(clock.advance_clock, 1, inputs=[wp.float64(dt)], outputs=[state.time, state.step, self.status],
                  device=self.device)

    def _launch_steps(self, count: int) -> None:
        # The state may have changed since the last step (a checkpoint, the host's own writes):
        # the first step predicts afresh.
        self.evaluation.stale.fill_(1)
        with self.subnormals_flushed():
            self._launch_steps_in_mode(count)

    @contextmanager
    def subnormals_flushed(self):
        """Steps launched inside run with subnormal floats flushed to zero where
        ``flush_subnormals`` (the CPU), the caller's mode put back after; nothing elsewhere."""
        if not self.flush_subnormals:
            yield
            return
        wp.launch(float_mode.enter_flush_to_zero, 1, outputs=[self._float_mode], device=self.device)
        try:
            yield
        finally:
            wp.launch(float_mode.leave_flush_to_zero, 1, inputs=[self._float_mode], device=self.device)

    def _launch_steps_in_mode(self, count: int) -> None:
        if not self.use_graph:
            for k in range(count):
                self._launch_step(first=k == 0)
            return
        for chunk in self._graph_chunks(count):
            wp.capture_launch(self._graph(chunk))

    def _graph_chunks(self, count: int):
        """Steps of each graph replay of ``count`` steps."""
        while count > 0:
            chunk = min(count, self.graph_steps)
            yield chunk
            count -= chunk

    def _graph(self, chunk: int):
        """The captured graph of ``chunk`` steps (captured once per allocation of the lists, whose
        arrays it holds)."""
        key = (chunk, self.neighbors.allocations, self.population.layout, self.forces.contact_models)
        if key not in self._graphs:
            self._graphs = {k: g for k, g in self._graphs.items() if k[1:] == key[1:]}
            self._load_modules()
            # Captured over the whole capacity: the kernels skip the rows past the particle count
            # the status holds, so that grains entering and leaving keep the graph (a graph
            # captured again after each change cost 16x the steps it replays on the CPU).
            self.population.views(self.state.capacity)
            try:
                with wp.ScopedCapture(device=self.device) as capture:
                    for k in range(chunk):
                        self._launch_step(first=k == 0)
            finally:
                self.population.views(self.population.count)
            self._graphs[key] = capture.graph
        return self._graphs[key]

    def prepare(self, steps: int) -> None:
        """Compile the kernels and capture the graphs that ``step(steps)`` will replay, without
        stepping (benchmarks call it so that their clock sees replays only)."""
        self._load_modules()
        if self.use_graph:
            for _, run in self._runs(int(steps)):
                for chunk in self._graph_chunks(run):
                    self._graph(chunk)

    def _runs(self, steps: int):
        """(reorder first, steps) of each run of launches that ``step(steps)`` makes from now:
        runs end where a reorder is due (at every multiple of ``sort_interval`` steps) and where
        the flows' pass is due (every ``flows.interval`` steps)."""
        count, end, interval = self.step_count, self.step_count + steps, self.sort_interval
        flow_interval = self.flows.interval if self.flows is not None else 0
        while count < end:
            due = bool(interval) and count % interval == 0 and count != self._sorted_at
            run = end - count
            for every in (interval, flow_interval):
                if every:
                    run = min(run, every - count % every)
            yield due, run
            count += run

    def reorder(self) -> None:
        """Reorder the particles by grid cell now (``warpdem.engine.reorder``; ``step`` does it
        every ``sort_interval`` steps)."""
        self.sorter.reorder()
        self._sorted_at = self.step_count

    def _load_modules(self) -> None:
        modules = (*self.integrator.modules, contact_forces, cells, history_stash, list_check, pair_list, wall_motion, clock,
                   evaluation_kernels)
        modules += (float_mode,) if self.flush_subnormals else ()
        for module in modules + ((reorder,) if self.sort_interval else ()):
            wp.load_module(module, device=self.device)
        for kernel in (self.forces.pair_kernel, self.forces.analytic_wall_kernel):  # (each in a module of its own)
            wp.load_module(kernel.module, device=self.device)

    def set_contact_models(self, models) -> None:
        """Run the contact kernels compiled for ``models`` (``warpdem.kernels.contact_law.ContactModels``),
        a superset of the laws the scene uses, instead of those laws alone: the same results,
        for measuring what the other laws' code costs (``tools/scaling.py --every-law-rounds``)."""
        self.forces.use_models(models)

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` time steps; waits for the device once at the end, and once at each
        reorder by cell (every ``sort_interval`` steps)."""
        for due, run in list(self._runs(int(steps))):
            if due:
                self.reorder()
            self._step_run(run)
            if self.flows is not None and self.step_count % self.flows.interval == 0:
                self.flows.apply(self)

    def _step_run(self, steps: int) -> None:
        remaining = int(steps)
        while remaining > 0:
            before = self.step_count
            self._launch_steps(remaining)
            status = self.status.numpy()
            if status[STATUS_HALT] == 0:
                self._completed(remaining)
                return
            done = int(self.state.step.numpy()[0]) - before
            self._completed(done)
            remaining -= done
            self._recover(status)

    def _completed(self, steps: int) -> None:
        self.step_count += steps
        if steps:
            self.lists_stale = False

    def _fresh_lists(self) -> None:
        """The lists built now if a removal left them to the next step (host views read them)."""
        if self.lists_stale:
            self.sorter.rebuild_lists()
            self.lists_stale = False

    def _recover(self, status: np.ndarray) -> None:
        """Grow the neighbour lists or their stash after an overflow (the step is then redone), or stop."""
        code = int(status[STATUS_HALT])
        particle = int(status[STATUS_PARTICLE])
        label = self.particle_label(particle)
        if code == HALT_NON_FINITE:
            raise SimulationError(
                f"{label} (grain id {int(self.state.particle_order[particle])}) got a non-finite position or velocity "
                f"at step {self.step_count + 1} "
                f"(t = {self.time:.6g} s): the time step ({self.dt:.3g} s, {self.steps_per_contact:.1f} steps per "
                f"contact) is too large for the contact stiffness, or particles started far inside each other or a wall")
        lists = self.neighbors
        if code == HALT_NEIGHBOR_OVERFLOW:
            required = int(status[STATUS_REQUIRED_NEIGHBORS])
            if required > self.max_neighbors * max(1, self.particle_count):
                raise SimulationError(
                    f"the neighbour lists need {required} entries ({required / max(1, self.particle_count):.1f} per "
                    f"particle, {label} among them) at step {self.step_count + 1}, more than max_neighbors = "
                    f"{self.max_neighbors:g} per particle: spheres are packed far closer than contacts allow (time "
                    f"step too large, stiffness too low) or the skin ({lists.skin:.3g} m) is far larger than the "
                    f"particles")
            old = lists.capacity
            lists.grow_entries(required)
            self.capacity_growths.append((self.step_count, "entries", old, lists.capacity))
        elif code == HALT_STASH_OVERFLOW:
            old = lists.stash_capacity
            lists.grow_stash(int(status[STATUS_REQUIRED_STASH]))
            self.capacity_growths.append((self.step_count, "stash", old, lists.stash_capacity))
        else:
            raise SimulationError(f"the device reported an unknown halt code {code}")
        self.clear_status()

    def clear_status(self) -> None:
        """No halt recorded; the particle count kept."""
        self.status.assign(np.array([0] * STATUS_COUNT + [self.particle_count], dtype=np.int32))

    # --- wall motion -----------------------------------------------------------------------------
    def set_wall_motion(self, wall: int, velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0)) -> None:
        """From the current time on, wall ``wall`` moves with this velocity (m/s) and angular
        velocity (rad/s, about its centre), continuing from the pose it has reached."""
        if not 0 <= wall < self.model.wall_count:
            raise SimulationError(f"no wall {wall}: the scene has {self.model.wall_count}")
        s = self.state
        wp.launch(wall_motion.change_wall_motion, 1,
                  inputs=[s.time, int(wall), wp.vec3(*map(float, velocity)), wp.vec3(*map(float, angular_velocity))],
                  outputs=[s.wall_velocity, s.wall_angular_velocity, s.wall_start_time, s.wall_start_center,
                           s.wall_start_rotation], device=self.device)

    def wall_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every wall's pose now, host copies: centres (W, 3, m, float64) and rotations from its
        t = 0 frame (W, 4, quaternion x, y, z, w)."""
        self.forces.update_walls(self.state, 0.0)
        return self.forces.wall_center.numpy(), self.forces.wall_rotation.numpy()

    def wall_angle(self, wall: int) -> float:
        """Total rotation angle of a wall since t = 0 (rad, from its quaternion; in [0, 2 pi))."""
        self.forces.update_walls(self.state, 0.0)
        x, y, z, w = self.forces.wall_rotation.numpy()[wall].astype(np.float64)
        return float(2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), w)) % (2.0 * math.pi)

    # --- evaluations outside the step loop -------------------------------------------------------
    def load_state(self) -> None:
        """Put the state itself (positions, velocities, angular velocities) into the evaluation
        state, for an evaluation at the current time (``evaluate_now``); the next run of steps
        predicts afresh. Launches only."""
        s, e = self.state, self.evaluation
        wp.launch(evaluation_kernels.load_state, self.particle_count,
                  inputs=[s.position, s.velocity, s.angular_velocity, self.model.periodic],
                  outputs=[e.position, e.velocity, e.angular_velocity, e.displacement_since_build], device=self.device)

    def evaluate_now(self, time_offset: float, history_dt: float, totals: wp.array | None = None) -> None:
        """Forces at the evaluation state (``self.evaluation``: ``load_state`` puts the current
        state there) into ``forces``, walls posed at the state's time plus ``time_offset`` (s); the
        contacts' history is read, not changed.

        ``totals``: see ``ContactForces.evaluate``. A list overflow grows the lists and retries.
        """
        while True:
            self.forces.evaluate(self.evaluation, self.state, time_offset, history_dt, self.status,
                                 store_history=False, totals=totals)
            status = self.status.numpy()
            if status[STATUS_HALT] == 0:
                self.lists_stale = False  # (its update built any list a removal left to be built)
                return
            self._recover(status)

    def measure(self) -> Totals:
        """Energies and contact counts of the current state."""
        state = self.state
        m = self.model
        self._totals.zero_()
        self.load_state()
        self.evaluate_now(0.0, 0.0, totals=self._totals)
        wp.launch(diagnostics.accumulate_totals, self.particle_count,
                  inputs=[*state.inertia_arrays(m), state.position, state.velocity, state.angular_velocity,
                          wp.vec3(*m.gravity)],
                  outputs=[self._totals], device=self.device)
        t = self._totals.numpy()
        return Totals(time=self.time, step=self.step_count,
                      kinetic_translational=float(t[0]), kinetic_rotational=float(t[1]), potential_gravity=float(t[2]),
                      elastic=float(t[3]), particle_contacts=int(round(t[4])), wall_contacts=int(round(t[5])))

    # --- memory ----------------------------------------------------------------------------------
    def _check_memory(self, max_memory, skin: float, entries_per_particle, max_neighbors: float,
                      capacity: int) -> None:
        """Refuse, before anything is allocated, lists or a scene the device cannot hold
        (``warpdem.engine.limits``): the per-particle storage at its ``capacity`` (a scene with
        inflows holds room for more grains than it starts with), the lists for the grains at the
        start."""
        model, n = self.model, self.model.particle_count
        if entries_per_particle is not None and entries_per_particle > max_neighbors:
            raise SceneError(f"{entries_per_particle:g} entries per particle is more than simulation.max_neighbors = "
                             f"{max_neighbors:g}, past which the lists stop the run; a dense bed needs ~10",
                             key="simulation.neighbor_capacity")
        per_particle = default_entries_per_particle(model, fit_skin(model, skin)) if entries_per_particle is None \
            else float(entries_per_particle)
        entries = per_particle * n
        if entries > INDEX_LIMIT:
            raise SceneError(f"{entries:.4g} neighbour-list entries ({per_particle:g} per particle x {n:,}) are more "
                             f"than the {INDEX_LIMIT:,} a Warp kernel indexes (32-bit): fewer particles or entries",
                             key="simulation.neighbor_capacity")
        rolling = 12 if model.has_rolling_springs else 0  # (an EPSD rolling spring, vec3, beside xi)
        check_device_memory(self.device, dict(
            particles=capacity * DEVICE_BYTES_PER_PARTICLE, neighbour_lists=entries * (BYTES_PER_LIST_ENTRY + rolling),
            contact_stash=n * DEFAULT_STASH_PER_PARTICLE * (BYTES_PER_STASH_ENTRY + rolling),
            wall_spheres=model.wall_sphere_count * BYTES_PER_WALL_SPHERE),
            max_memory, host_bytes=capacity * HOST_BYTES_PER_PARTICLE)

    def memory_report(self) -> dict:
        """Bytes of the device arrays by component, and per particle.

        ``neighbor_lists`` holds the lists with the contacts' history, the stash and the cell list
        (``NeighborList.nbytes``); ``wall_sphere_cells`` the sphere walls' cell tables
        (``model.wall_sphere_cells``); ``mesh_walls`` the meshes' arrays and BVHs
        (``DeviceMeshes.nbytes``, the BVHs estimated); the other parts are the arrays' own sizes.
        """
        def size(objects) -> int:
            return int(sum(getattr(o, "capacity", 0) for o in objects if isinstance(o, wp.array)))

        m, n = self.model, self.particle_count
        model = size(vars(m).values())
        state = self.state.nbytes()
        forces = self.forces.nbytes()
        evaluation = self.evaluation.nbytes()
        parts = dict(model=model, state=state, forces=forces, evaluation_state=evaluation,
                     neighbor_lists=self.neighbors.nbytes(), wall_sphere_cells=m.wall_sphere_cell_bytes,
                     mesh_walls=m.meshes.nbytes())
        total = sum(parts.values())
        return dict(parts, total=total, bytes_per_particle=total / max(n, 1),
                    neighbor_entries=self.neighbors.capacity, stash_entries=self.neighbors.stash_capacity)

    # --- host copies ---------------------------------------------------------------------------
    def particle_state(self) -> dict[str, np.ndarray]:
        """Host copies (SI units) of the particles' state, in stable-id order."""
        s = self.state
        arrays = dict(position=s.position, velocity=s.velocity, angular_velocity=s.angular_velocity,
                      orientation=s.orientation, radius=s.radius, material=s.material)
        host = {name: self.in_id_order(array.numpy()) for name, array in arrays.items()}
        return dict(time=np.float64(self.time), **host, id=self.particle_ids().astype(np.int32))

    def particle_array(self, name: str) -> np.ndarray:
        """A host copy of one per-particle state array (``"position"``, ``"velocity"``,
        ``"angular_velocity"``, ``"orientation"``) in stable-id order."""
        return self.in_id_order(getattr(self.state, name).numpy())

    def wall_sphere_positions(self) -> np.ndarray:
        """Current world positions of all wall spheres, m, (S, 3)."""
        m = self.model
        out = wp.zeros(m.wall_sphere_count, dtype=wp.vec3d, device=self.device)
        if m.wall_sphere_count:
            self.forces.update_walls(self.state, 0.0)
            wp.launch(wall_motion.wall_sphere_world_positions, m.wall_sphere_count,
                      inputs=[m.wall_spheres, m.wall_center_initial, self.forces.wall_center,
                              self.forces.wall_rotation], outputs=[out], device=self.device)
        return out.numpy()


def _sort_interval(value, particle_count: int) -> int:
    """Steps between reorders of ``sort_interval`` (checked already: ``warpdem.scene.settings``)."""
    if isinstance(value, str) and value == "auto":
        return AUTO_SORT_INTERVAL if particle_count >= AUTO_SORT_MIN_PARTICLES else 0
    return int(value)
