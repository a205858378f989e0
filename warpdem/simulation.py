"""A simulation: model + state + contact tables + integrator, stepped on the device.

    model = builder.finalize("cuda")
    sim = Simulation(model, integrator="gear5", dt="auto")
    sim.step(1000)                 # no host synchronisation inside; one check at the end
    totals = sim.measure()         # energies and contact counts

A step launches, in order: wall poses, ``predict``, the hash-grid build, contact forces,
``correct``, and the clock. None of them waits for the device, so on CUDA a run of steps is
captured once as a graph and replayed. Kernels record problems in a device-side status array
and every later kernel returns at once; ``step`` reads it once at the end. A contact-table
overflow then grows the table and redoes the halted step (its state was left untouched); a
non-finite state stops the run with a clear message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .contacts import Contacts
from .errors import SimulationError
from .forces import ContactForces
from .neighbors import DEFAULT_SKIN_FRACTION
from .integrators import EvaluationState, make_integrator
from .kernels import clock, contact_forces, diagnostics, neighbor_list, periodic, wall_motion
from .kernels.status import HALT_CONTACT_OVERFLOW, HALT_NEIGHBOR_OVERFLOW, HALT_NON_FINITE, STATUS_HALT, \
    STATUS_PARTICLE, STATUS_REQUIRED_CAPACITY, STATUS_REQUIRED_NEIGHBORS, STATUS_SIZE
from .model import Model
from .state import State
from .timestep import DEFAULT_STEPS_PER_CONTACT, TimeStep, choose_time_step, contact_kinds, shortest_contact

DEFAULT_MAX_CONTACT_CAPACITY = 256
"""Slots per particle beyond which a run stops instead of growing its contact table."""
GRAPH_STEPS = 500
"""Steps per captured CUDA graph; longer runs replay it."""


def default_contact_capacity(model: Model) -> int:
    """Slots per particle: 12 for equal spheres (their kissing number), more for a size spread.

    A sphere of radius R can touch about 12 ((R + r) / 2r)^2 spheres of radius r; walls add up
    to three analytic contacts (a corner) and a few wall spheres.
    """
    ratio = model.max_particle_radius / model.min_particle_radius
    slots = math.ceil(12.0 * ((1.0 + ratio) / 2.0) ** 2)
    analytic = sum(1 for w in model.walls if w.kind != "spheres")
    slots += min(3, analytic) + (4 if model.wall_sphere_count else 0)
    return int(min(DEFAULT_MAX_CONTACT_CAPACITY, slots))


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
    """Steps a :class:`~warpdem.model.Model` with one integrator and a fixed time step."""

    def __init__(self, model: Model, integrator: str = "gear5", dt="auto",
                 min_steps_per_contact: float = DEFAULT_STEPS_PER_CONTACT, contact_capacity: int | None = None,
                 max_contact_capacity: int = DEFAULT_MAX_CONTACT_CAPACITY, use_cuda_graph: bool | None = None,
                 graph_steps: int = GRAPH_STEPS, event_correction: bool = True, neighbor_skin="auto",
                 neighbor_capacity: int | None = None, check_time_step: bool = True):
        self.model = model
        self.device = model.device
        self.integrator = make_integrator(integrator)
        self.transition_weight = self.integrator.transition_weight if event_correction else -1.0
        """Weight of the contact-event correction passed to the force stage (< 0: off)."""
        if check_time_step or dt == "auto":
            self.time_step = choose_time_step(dt, min_steps_per_contact, contact_kinds(model), self.integrator.name)
        else:
            # Studies of under-resolved or unstable steps only (tools/integrator_study.py): no
            # 10-steps-per-contact floor and no stability check.
            self.time_step = TimeStep(float(dt), shortest_contact(model), "given (unchecked)")
        self.dt = self.time_step.dt
        self.contact_time = self.time_step.contact
        self.steps_per_contact = self.contact_time.seconds / self.dt
        n = model.particle_count
        self.state = State(model, self.integrator.derivative_rows)
        self.evaluation = EvaluationState(n, self.device)
        if neighbor_skin == "auto":
            neighbor_skin = DEFAULT_SKIN_FRACTION * model.min_particle_radius
        self.forces = ContactForces(model, neighbor_skin, neighbor_capacity)
        self.neighbors = self.forces.neighbors
        """The Verlet lists (skin, capacity, builds so far)."""
        capacity = default_contact_capacity(model) if contact_capacity is None else int(contact_capacity)
        if capacity < 1:
            raise SimulationError(f"contact_capacity must be >= 1, got {capacity}")
        self.max_contact_capacity = max(int(max_contact_capacity), capacity)
        self.contacts = [Contacts(n, capacity, self.device), Contacts(n, capacity, self.device)]
        self.current = 0
        """Index into ``contacts`` of the table that holds the history of the last step."""
        self.status = wp.zeros(STATUS_SIZE, dtype=wp.int32, device=self.device)
        self.step_count = 0
        """Completed steps (host copy of ``state.step``)."""
        self.capacity_growths: list[tuple[int, int, int]] = []
        """(step, old capacity, new capacity) of each growth of the contact table."""
        self.use_cuda_graph = self.device.is_cuda if use_cuda_graph is None else bool(use_cuda_graph and self.device.is_cuda)
        self.graph_steps = max(1, int(graph_steps))
        self._graphs: dict[tuple[int, int], object] = {}
        self._totals = wp.zeros(diagnostics.TOTAL_COUNT, dtype=wp.float64, device=self.device)
        self.integrator.start(self)

    # --- properties ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time, s (reads the device)."""
        return float(self.state.time.numpy()[0])

    @property
    def contact_capacity(self) -> int:
        return self.contacts[0].capacity

    @property
    def current_contacts(self) -> Contacts:
        return self.contacts[self.current]

    # --- one step ------------------------------------------------------------------------------
    def _launch_step(self, current: int) -> None:
        """Launch one step reading contact table ``current`` and writing the other. No sync."""
        state, evaluation, dt = self.state, self.evaluation, self.dt
        self.integrator.predict(state, evaluation, dt, self.status)
        self.forces.evaluate(evaluation.position, evaluation.velocity, evaluation.angular_velocity, state,
                             self.integrator.evaluation_time_offset * dt, self.contacts[current],
                             self.contacts[1 - current], dt, self.status,
                             transition_weight=self.transition_weight)
        self.integrator.correct(self.model, state, self.forces.force, self.forces.torque, dt, self.status)
        if self.model.is_periodic:
            m = self.model
            wp.launch(periodic.wrap_positions, m.particle_count,
                      inputs=[wp.vec3(*m.periodic_origin), wp.vec3(*m.periodic_axis), m.periodic_length],
                      outputs=[state.position], device=self.device)
        wp.launch(clock.advance_clock, 1, inputs=[wp.float64(dt)], outputs=[state.time, state.step, self.status],
                  device=self.device)

    def _launch_steps(self, count: int) -> None:
        current = self.current
        if not self.use_cuda_graph:
            for _ in range(count):
                self._launch_step(current)
                current = 1 - current
            return
        for current, chunk in self._graph_chunks(current, count):
            wp.capture_launch(self._graph(current, chunk))

    def _graph_chunks(self, current: int, count: int):
        """(table parity, steps) of each graph replay of ``count`` steps starting at ``current``."""
        while count > 0:
            chunk = min(count, self.graph_steps)
            yield current, chunk
            current = (current + chunk) % 2
            count -= chunk

    def _graph(self, current: int, chunk: int):
        """The captured graph of ``chunk`` steps starting from table ``current`` (captured once)."""
        key = (current, chunk)
        if key not in self._graphs:
            self._load_modules()
            with wp.ScopedCapture(device=self.device) as capture:
                parity = current
                for _ in range(chunk):
                    self._launch_step(parity)
                    parity = 1 - parity
            self._graphs[key] = capture.graph
        return self._graphs[key]

    def prepare(self, steps: int) -> None:
        """Compile the kernels and capture the CUDA graphs that ``step(steps)`` will replay, without
        stepping (benchmarks call it so that their clock sees replays only)."""
        self._load_modules()
        if self.use_cuda_graph:
            for current, chunk in self._graph_chunks(self.current, int(steps)):
                self._graph(current, chunk)

    def _load_modules(self) -> None:
        for module in (*self.integrator.modules, contact_forces, neighbor_list, wall_motion, clock, periodic):
            wp.load_module(module, device=self.device)

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` time steps; waits for the device once, at the end."""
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
        self.current = (self.current + steps) % 2

    def _recover(self, status: np.ndarray) -> None:
        """Grow the contact table after an overflow (the step is then redone), or stop."""
        code = int(status[STATUS_HALT])
        particle = int(status[STATUS_PARTICLE])
        label = self.model.builder.particle_label(particle)
        if code == HALT_NON_FINITE:
            raise SimulationError(
                f"{label} got a non-finite position or velocity at step {self.step_count + 1} "
                f"(t = {self.time:.6g} s): the time step ({self.dt:.3g} s, {self.steps_per_contact:.1f} steps per "
                f"contact) is too large for the contact stiffness, or particles started far inside each other or a wall")
        if code == HALT_NEIGHBOR_OVERFLOW:
            required = int(status[STATUS_REQUIRED_NEIGHBORS])
            if required > self.max_contact_capacity * 4:
                raise SimulationError(
                    f"{label} has {required} neighbours within the skin ({self.neighbors.skin:.3g} m) at step "
                    f"{self.step_count + 1}: spheres are packed far closer than contacts allow (time step too large, "
                    f"stiffness too low) or the skin is far larger than the particles")
            self.neighbors.grow(max(required, math.ceil(1.25 * self.neighbors.capacity)))
            self._graphs.clear()
            self.status.zero_()
            return
        if code != HALT_CONTACT_OVERFLOW:
            raise SimulationError(f"the device reported an unknown halt code {code}")
        required = int(status[STATUS_REQUIRED_CAPACITY])
        old = self.contact_capacity
        new = max(required, math.ceil(1.5 * old))
        if required > self.max_contact_capacity:
            raise SimulationError(
                f"{label} has {required} simultaneous contacts at step {self.step_count + 1}, more than "
                f"max_contact_capacity = {self.max_contact_capacity}: spheres overlap far more than contacts should "
                f"(time step too large, stiffness too low, or a huge size ratio); raise simulation.max_contact_capacity "
                f"if this is intended")
        self.grow_contacts(min(new, self.max_contact_capacity))
        self.status.zero_()

    def grow_contacts(self, capacity: int) -> None:
        """Reallocate both contact tables with ``capacity`` slots, keeping the current history."""
        old = self.contact_capacity
        n = self.model.particle_count
        fresh = [Contacts(n, capacity, self.device), Contacts(n, capacity, self.device)]
        fresh[self.current].copy_from(self.contacts[self.current])
        self.contacts = fresh
        self._graphs.clear()
        self.capacity_growths.append((self.step_count, old, capacity))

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

    def wall_angle(self, wall: int) -> float:
        """Total rotation angle of a wall since t = 0 (rad, from its quaternion; in [0, 2 pi))."""
        self.forces.update_walls(self.state, 0.0)
        x, y, z, w = self.forces.wall_rotation.numpy()[wall].astype(np.float64)
        return float(2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), w)) % (2.0 * math.pi)

    # --- evaluations outside the step loop -------------------------------------------------------
    def evaluate_now(self, position, velocity, angular_velocity, time_offset: float, history_dt: float,
                     compute_energy: bool = False) -> Contacts:
        """Forces at a given state into ``forces``, the history written to the spare table.

        The current history is left as it is; a contact overflow grows the tables and retries.
        """
        while True:
            spare = self.contacts[1 - self.current]
            self.forces.evaluate(position, velocity, angular_velocity, self.state, time_offset,
                                 self.contacts[self.current], spare, history_dt, self.status,
                                 compute_energy=compute_energy)
            status = self.status.numpy()
            if status[STATUS_HALT] == 0:
                return spare
            self._recover(status)

    def measure(self) -> Totals:
        """Energies and contact counts of the current state."""
        state = self.state
        contacts = self.evaluate_now(state.position, state.velocity, state.angular_velocity, 0.0, 0.0,
                                     compute_energy=True)
        self._totals.zero_()
        m = self.model
        wp.launch(diagnostics.accumulate_totals, m.particle_count,
                  inputs=[m.particle_mass, m.particle_inertia, state.position, state.velocity, state.angular_velocity,
                          self.forces.elastic_energy, contacts.count, contacts.partner, wp.vec3(*m.gravity)],
                  outputs=[self._totals], device=self.device)
        t = self._totals.numpy()
        return Totals(time=self.time, step=self.step_count,
                      kinetic_translational=float(t[0]), kinetic_rotational=float(t[1]), potential_gravity=float(t[2]),
                      elastic=float(t[3]), particle_contacts=int(round(t[4] / 2)), wall_contacts=int(round(t[5])))

    # --- memory ----------------------------------------------------------------------------------
    def memory_report(self) -> dict:
        """Bytes of the device arrays by component, and per particle.

        ``neighbor_lists`` includes the hash grid, estimated from its layout (see
        ``NeighborList.nbytes``); everything else is the arrays' own sizes.
        """
        def size(objects) -> int:
            return int(sum(getattr(o, "capacity", 0) for o in objects if isinstance(o, wp.array)))

        m, n = self.model, self.model.particle_count
        model = size(vars(m).values())
        state = self.state.nbytes()
        contacts = sum(c.nbytes() for c in self.contacts)
        forces = size(vars(self.forces).values())
        evaluation = size(vars(self.evaluation).values())
        parts = dict(model=model, state=state, contacts=contacts, forces=forces, evaluation_state=evaluation,
                     neighbor_lists=self.neighbors.nbytes())
        total = sum(parts.values())
        return dict(parts, total=total, bytes_per_particle=total / max(n, 1), contact_capacity=self.contact_capacity,
                    neighbor_capacity=self.neighbors.capacity)

    # --- host copies ---------------------------------------------------------------------------
    def particle_state(self) -> dict[str, np.ndarray]:
        """Host copies (SI units) of the particles' state, in stable-id order."""
        s, m = self.state, self.model
        return dict(time=np.float64(self.time), position=s.position.numpy(), velocity=s.velocity.numpy(),
                    angular_velocity=s.angular_velocity.numpy(), orientation=s.orientation.numpy(),
                    radius=m.particle_radius.numpy(), id=m.particle_id.numpy(), material=m.particle_material.numpy())

    def wall_sphere_positions(self) -> np.ndarray:
        """Current world positions of all wall spheres, m, (S, 3)."""
        m = self.model
        out = wp.zeros(m.wall_sphere_count, dtype=wp.vec3, device=self.device)
        if m.wall_sphere_count:
            self.forces.update_walls(self.state, 0.0)
            wp.launch(wall_motion.wall_sphere_world_positions, m.wall_sphere_count,
                      inputs=[m.wall_sphere_position, m.wall_sphere_wall, m.wall_center_initial, self.forces.wall_center,
                              self.forces.wall_rotation], outputs=[out], device=self.device)
        return out.numpy()
