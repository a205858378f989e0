"""Grains that enter and leave a simulation: insertion, removal, capacity, stable ids.

A continuous process (a rotary kiln fed at one end and discharging at the other:
``warpdem.engine.flows``) changes the set of grains as it runs. The per-particle arrays of the
State, the evaluation state, the force stage and the neighbour lists are held at a *capacity*
C and seen as views of their first N rows, N the active count (``State.resize``). Grains are
always the first N rows; between runs of steps (never inside a captured graph) ``Population``

* **inserts** k grains: their rows written at N ... N+k-1 (centre, velocity, spin, radius,
  material; the Gear rows zero but the acceleration, which is gravity: a grain enters without
  contact), empty list rows, the lists rebuilt. Past the capacity the storage grows by
  ``GROWTH`` (new addresses: graphs are captured again), never past ``max_particles``, where
  the run stops with a message;
* **removes** the grains a device flag marks: a stable sort of the flags is the reorder's
  permutation (``ParticleSorter.permute``), so the grains that stay keep their order and
  every per-particle array, the analytic walls' springs and the pair history follow them;
  the history is re-keyed and every spring of a grain that leaves is dropped, from its
  partners' rows too. The leaving grains' rows are gathered first for the record.

Stable ids: the scene's grains are 0 ... N0-1; every inserted grain takes ``next_id`` and ids
are never reused, so every output (state.npz, trajectories, the exit log) names a grain by the
same number all its life. ``State.particle_order`` holds the id of each row.

A distributed run (grains moving between the processes of a domain decomposition) uses the
same two operations: a grain leaving a subdomain is *removed* with its rows gathered (the
record ``LeftGrains`` carries centre, velocity, spin, radius, material; the Gear rows and the
springs it takes along are gathered the same way, by the permutation's tail, before the
truncation) and *inserted* on the neighbour with its id kept (``insert(ids=...)``) and its
springs seeded into the stash as ``Simulation.contact_springs`` / ``seed_history`` already
do for a checkpoint; the lower stable id owns a pair on both sides. What is not built yet for
that: carrying the Gear rows and springs over in ``insert`` (a kiln's entering grains have
none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.errors import SimulationError
from warpdem.kernels import population as kernels
from warpdem.kernels.status import STATUS_COUNT

GROWTH = 1.5
"""Factor by which the particle storage grows when insertions need more rows."""


@dataclass
class LeftGrains:
    """The grains one removal took out (host copies, float64), in the order they were found."""

    ids: np.ndarray
    """Stable ids, int64 (k,)."""
    position: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    radius: np.ndarray
    material: np.ndarray
    """Material index, int32 (k,)."""


class Population:
    """The active grains of one Simulation: counts, ids, insertion and removal."""

    def __init__(self, simulation, max_particles: int | None = None):
        self.simulation = simulation
        self.next_id = int(simulation.model.particle_count)
        """The stable id the next inserted grain takes."""
        self.inserted = 0
        """Grains inserted so far."""
        self.removed = 0
        """Grains removed so far."""
        self.max_particles = int(max_particles) if max_particles else None
        """Grains at most at one time (``simulation.max_particles``); None: no limit but memory."""
        self.layout = 0
        """Reallocations of the storage so far (captured graphs of another layout are stale; a
        change of the count alone keeps them: the kernels read it from the status)."""
        self.count = int(simulation.state.particle_count)
        """Grains inside now (the arrays' views have this many rows, but while a graph is captured)."""
        device = simulation.device
        self._count = wp.zeros(1, dtype=wp.int32, device=device)
        self._leaving = wp.zeros(max(1, simulation.state.capacity), dtype=wp.int32, device=device)

    # --- the arrays ------------------------------------------------------------------------------
    def views(self, count: int) -> None:
        """Every per-particle array of the simulation as views of its first ``count`` rows (the
        count itself unchanged: ``Simulation._graph`` captures over the capacity)."""
        sim = self.simulation
        sim.state.resize(count)
        sim.evaluation.resize(count)
        sim.forces.resize(count)

    def resize(self, count: int) -> None:
        """``count`` grains inside: the arrays' views and the status's count (what the kernels of a
        captured graph read), the storage grown where ``count`` passes the capacity."""
        sim = self.simulation
        state = sim.state
        if count > state.capacity:
            if self.max_particles is not None and count > self.max_particles:
                raise SimulationError(
                    f"{count:,} grains would be inside at t = {sim.time:.6g} s, more than simulation.max_particles = "
                    f"{self.max_particles:,}: the feed outruns the discharge (an outlet blocked or too far) or the "
                    "limit is too low for the hold-up")
            capacity = max(count, math.ceil(GROWTH * state.capacity))
            if self.max_particles is not None:
                capacity = min(capacity, self.max_particles)
            state.grow(capacity)
            sim.evaluation.reserve(state.capacity)
            self._leaving = wp.zeros(state.capacity, dtype=wp.int32, device=sim.device)
            self.layout += 1
        self.count = int(count)
        self.views(count)
        sim.status[STATUS_COUNT:STATUS_COUNT + 1].fill_(int(count))

    # --- insertion -------------------------------------------------------------------------------
    def insert(self, position: np.ndarray, velocity: np.ndarray, radius: np.ndarray, material: np.ndarray,
               angular_velocity: np.ndarray | None = None, ids: np.ndarray | None = None) -> np.ndarray:
        """Add k grains (host arrays, SI units: centres (k, 3) m, velocities m/s, radii m (float32
        values), material indices); their stable ids come back (new ones, or ``ids``: a grain
        moved in from another process keeps its own). They start without contacts: the caller
        places them clear of every grain and wall (``flows.Inflow`` does)."""
        sim = self.simulation
        position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        k = position.shape[0]
        if k == 0:
            return np.zeros(0, dtype=np.int64)
        if ids is None:
            ids = np.arange(self.next_id, self.next_id + k, dtype=np.int64)
            self.next_id += k
        ids = np.asarray(ids, dtype=np.int64)
        if ids.max() >= np.iinfo(np.int32).max:
            raise SimulationError(f"grain id {int(ids.max())} passes the 32-bit ids this version keeps")
        first = sim.state.particle_count
        self.resize(first + k)
        state, device = sim.state, sim.device
        spin = np.zeros((k, 3)) if angular_velocity is None else np.asarray(angular_velocity, dtype=np.float64)
        rows = np.empty((k, 11), dtype=np.float64)  # (one copy to the device, one launch)
        rows[:, 0:3] = position
        rows[:, 3:6] = np.asarray(velocity, dtype=np.float64).reshape(k, 3)
        rows[:, 6:9] = spin.reshape(k, 3)
        rows[:, 9] = np.asarray(radius, dtype=np.float32)
        rows[:, 10] = np.asarray(material, dtype=np.int32)
        lists = sim.neighbors
        wp.launch(kernels.write_entering, k, inputs=[wp.array(rows, dtype=wp.float64, device=device), first,
                                                     wp.vec3(*sim.model.gravity)],
                  outputs=[state.position, state.velocity, state.angular_velocity, state.orientation, state.radius,
                           state.material, state.translational_derivatives, state.rotational_derivatives,
                           lists.pair_count, lists.stash_count, lists.wall_displacement, lists.wall_touching,
                           lists.wall_near],
                  device=device)
        state.particle_order = np.concatenate([state.particle_order, ids.astype(np.int32)])
        self.inserted += k
        lists.request_rebuild()
        sim.evaluation.stale.fill_(1)
        return ids

    def blocked(self, candidates: np.ndarray, radii: np.ndarray, clearance: float) -> np.ndarray:
        """Which candidate centres (k, 3) with radii (k,) come within ``clearance`` (m) of a grain
        inside (bool (k,)): on the device, one small read."""
        sim = self.simulation
        k, n = len(candidates), sim.state.particle_count
        if k == 0 or n == 0:
            return np.zeros(k, dtype=bool)
        device = sim.device
        host = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
        sizes_host = np.asarray(radii, dtype=np.float64).reshape(-1)
        center = 0.5 * (host.min(axis=0) + host.max(axis=0))
        reach = float(np.linalg.norm(host - center, axis=1).max() + sizes_host.max() + clearance) * (1.0 + 1e-9)
        points = wp.array(host, dtype=wp.vec3d, device=device)
        sizes = wp.array(sizes_host, dtype=wp.float64, device=device)
        blocked = wp.zeros(k, dtype=wp.int32, device=device)
        wp.launch(kernels.blocked_candidates, n,
                  inputs=[sim.state.position, sim.state.radius, points, sizes, wp.float64(clearance),
                          wp.vec3d(*center), wp.float64(reach), sim.model.periodic], outputs=[blocked], device=device)
        return blocked.numpy().astype(bool)

    # --- removal ---------------------------------------------------------------------------------
    def mark(self, kind: int, point, direction, high=(0.0, 0.0, 0.0)) -> None:
        """Flag the grains an outlet takes (``kernels.population.OUTLET_*``); launches only."""
        sim = self.simulation
        n = sim.state.particle_count
        if n:
            wp.launch(kernels.mark_leaving, n,
                      inputs=[sim.state.position, int(kind), wp.vec3d(*point), wp.vec3d(*direction), wp.vec3d(*high)],
                      outputs=[self._leaving, self._count], device=sim.device)

    def remove_marked(self, rebuild: bool = True) -> LeftGrains | None:
        """Remove the flagged grains (``mark``): one read of their count, then their rows gathered
        for the record and the arrays compacted; None where none was flagged. ``rebuild=False``
        leaves the lists' build to the next step (between graph replays: the flows' pass); the
        host views of the contacts rebuild them first (``Simulation.lists_stale``)."""
        sim = self.simulation
        count = int(self._count.numpy()[0])
        n = sim.state.particle_count
        leaving = self._leaving[:n]
        if count == 0:
            return None
        rank = wp.empty(n, dtype=wp.int32, device=sim.device)
        wp.utils.array_scan(leaving, rank, inclusive=False)
        rows = wp.empty(count, dtype=wp.int32, device=sim.device)
        wp.launch(kernels.list_leaving, n, inputs=[leaving, rank], outputs=[rows], device=sim.device)
        left = self._record(rows)
        kept = n - count
        device = sim.device

        def flag_keys(keys, values):
            wp.copy(keys, leaving, count=n)
            wp.launch(kernels.row_numbers, n, outputs=[values], device=device)

        sim.sorter.permute(flag_keys, 1, kept)
        self.resize(kept)
        self._leaving.zero_()
        self._count.zero_()
        self.removed += count
        if rebuild:
            sim.sorter.rebuild_lists()
        else:
            sim.lists_stale = True
        return left

    def remove(self, ids) -> LeftGrains | None:
        """Remove the grains of these stable ids (tests, scripts)."""
        sim = self.simulation
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        where = np.isin(sim.state.particle_order, ids)
        if int(where.sum()) != len(np.unique(ids)):
            missing = sorted(set(ids.tolist()) - set(sim.state.particle_order[where].tolist()))
            raise SimulationError(f"no grain of id {missing[0]} is inside")
        flags = np.zeros(self._leaving.shape[0], dtype=np.int32)
        flags[np.flatnonzero(where)] = 1
        self._leaving.assign(flags)
        self._count.fill_(int(where.sum()))
        return self.remove_marked()

    def _record(self, rows: wp.array) -> LeftGrains:
        """The leaving grains' rows (device indices ``rows``) gathered for the record."""
        sim = self.simulation
        state, device, k = sim.state, sim.device, rows.shape[0]
        index = rows.numpy()
        out = [wp.zeros(k, dtype=wp.vec3d, device=device) for _ in range(3)]
        radius = wp.zeros(k, dtype=wp.float32, device=device)
        material = wp.zeros(k, dtype=wp.int32, device=device)
        wp.launch(kernels.gather_leaving, k,
                  inputs=[rows, state.position, state.velocity, state.angular_velocity, state.radius, state.material],
                  outputs=[*out, radius, material], device=device)
        return LeftGrains(ids=state.particle_order[index].astype(np.int64), position=out[0].numpy(),
                          velocity=out[1].numpy(), angular_velocity=out[2].numpy(),
                          radius=radius.numpy().astype(np.float64), material=material.numpy())

    # --- checkpoints -----------------------------------------------------------------------------
    def meta(self) -> dict:
        return dict(next_id=self.next_id, inserted=self.inserted, removed=self.removed)

    def restore(self, meta: dict, count: int) -> None:
        """A checkpoint's counters, and the arrays resized to its ``count`` grains."""
        self.next_id = int(meta.get("next_id", self.simulation.model.particle_count))
        self.inserted = int(meta.get("inserted", 0))
        self.removed = int(meta.get("removed", 0))
        self.resize(int(count))
