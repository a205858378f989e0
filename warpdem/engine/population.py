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
* **removes** the grains a device flag marks: the last rows that stay move into the holes the
  leaving grains make (``ParticleSorter.fill_holes``: k removals move at most k rows of every
  per-particle array, the analytic walls' springs with them; a full permutation of all N rows,
  as a reorder makes, cost a pass at 1e6 grains most of its time: docs/performance.md); the
  pair history is re-keyed and every spring of a grain that leaves is dropped, from its
  partners' rows too. The leaving grains' rows are gathered first for the record.

Stable ids: the scene's grains are 0 ... N0-1; every inserted grain takes ``next_id`` and ids
are never reused, so every output (state.npz, trajectories, the exit log) names a grain by the
same number all its life. ``State.particle_order`` holds the id of each row.

A distributed run (``warpdem.engine.distributed``: grains moving between the processes of a
domain decomposition) uses the same operations: it flags the grains past an outlet with
``mark`` and reads them with ``marked_grains`` (then ``clear_marks``), tests a feed's positions
with ``blocked`` against the grains that stay, drops rows with ``remove_rows_in_order`` and, at a
rebuild of its halos, appends the grains that arrived and its new ghosts with ``insert`` (their
Gear rows and orientation written after it), puts every row back in stable-id order with
``reorder_rows`` and seeds the springs of its own grains' contacts
(``NeighborLists.seed_history``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.engine.limits import DEVICE_BYTES_PER_PARTICLE, check_device_memory
from warpdem.errors import SceneError, SimulationError
from warpdem.kernels import population as kernels
from warpdem.kernels.population import LEFT_BY_ESCAPE, LEFT_BY_OUTLET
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
    outlet: np.ndarray
    """Entry of the outlet table that took each (``Population.outlet_table``; 0 for ``remove``)."""


@dataclass
class OutletTable:
    """The outlets one ``Population.mark`` launch tests (device arrays, (E,) each): kind
    (``kernels.population.OUTLET_*``), point m, direction (unit), high m (a box's upper corner, a
    cylinder's radius in x), escape (1: a grain past it escaped the drum)."""

    kind: wp.array
    point: wp.array
    direction: wp.array
    high: wp.array
    escape: wp.array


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
        self._count = wp.zeros(2, dtype=wp.int32, device=device)
        """Grains flagged by outlets, and as escaped (``kernels.population.LEFT_BY_*``)."""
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
            self._check_growth(capacity)
            state.grow(capacity)
            sim.evaluation.reserve(state.capacity)
            self._leaving = wp.zeros(state.capacity, dtype=wp.int32, device=sim.device)
            self.layout += 1
        self.count = int(count)
        self.views(count)
        sim.status[STATUS_COUNT:STATUS_COUNT + 1].fill_(int(count))

    def _check_growth(self, capacity: int) -> None:
        """Stop the run with a message, not an allocation error, where the storage for ``capacity``
        grains would pass the device's memory: while it grows, the new storage (the state's, the
        evaluation state's, the lists' per-particle rows: ``DEVICE_BYTES_PER_PARTICLE`` a grain)
        is there beside everything the run holds now."""
        sim = self.simulation
        now = sim.memory_report()["total"]
        try:
            check_device_memory(sim.device, dict(run_now=now, grown_particles=capacity * DEVICE_BYTES_PER_PARTICLE),
                                sim.max_memory)
        except SceneError as error:
            raise SimulationError(
                f"the feed needs room for {capacity:,} grains at t = {sim.time:.6g} s: {error.message}; the kiln's "
                "hold-up outgrows this device (a lower feed rate, a shorter kiln, or simulation.max_particles to stop "
                "earlier)") from None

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
        for row in range(lists.mesh_feature.shape[0]):  # (no mesh contact yet; rows past the count hold old keys)
            lists.mesh_feature[row][first:first + k].fill_(-1)
        state.particle_order[first:first + k] = ids  # (the view of the host order's capacity: no copy of all N)
        self.inserted += k
        lists.request_rebuild()
        sim.evaluation.stale.fill_(1)
        return ids

    def blocked(self, candidates: np.ndarray, radii: np.ndarray, clearance: float, position: wp.array | None = None,
                radius: wp.array | None = None) -> np.ndarray:
        """Which candidate centres (k, 3) with radii (k,) come within ``clearance`` (m) of a grain
        inside (bool (k,)): on the device, one small read. ``position``/``radius``: other grains
        to test against than the State's (device arrays: a distributed run's grains that stay)."""
        sim = self.simulation
        if position is None:
            position, radius = sim.state.position, sim.state.radius
        k, n = len(candidates), position.shape[0]
        if k == 0 or n == 0:
            return np.zeros(k, dtype=bool)
        device = sim.device
        host = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
        sizes_host = np.asarray(radii, dtype=np.float64).reshape(-1)
        center = 0.5 * (host.min(axis=0) + host.max(axis=0))
        reach = float(np.linalg.norm(host - center, axis=1).max() + sizes_host.max() + clearance) * (1.0 + 1e-9)
        candidates = wp.array(np.column_stack([host, sizes_host]), dtype=wp.vec4d, device=device)
        blocked = wp.zeros(k, dtype=wp.int32, device=device)
        wp.launch(kernels.blocked_candidates, n,
                  inputs=[position, radius, candidates, wp.float64(clearance),
                          wp.vec3d(*center), wp.float64(reach), sim.model.periodic], outputs=[blocked], device=device)
        return blocked.numpy().astype(bool)

    # --- removal ---------------------------------------------------------------------------------
    def outlet_table(self, outlets: list) -> "OutletTable":
        """The device table of the outlets ``mark`` tests, in order (the first a grain is past takes
        it): (kind ``kernels.population.OUTLET_*``, point, direction, high, escape) each; an escape
        entry (a grain past a drum's wall) is counted apart: the run stops."""
        device = self.simulation.device
        rows = list(outlets)
        kinds = np.array([int(r[0]) for r in rows], dtype=np.int32)
        vectors = [np.array([np.asarray(r[k], dtype=np.float64).reshape(3) for r in rows]).reshape(-1, 3)
                   for k in (1, 2, 3)]
        escape = np.array([int(bool(r[4])) for r in rows], dtype=np.int32)
        return OutletTable(kind=wp.array(kinds, dtype=wp.int32, device=device),
                           point=wp.array(vectors[0], dtype=wp.vec3d, device=device),
                           direction=wp.array(vectors[1], dtype=wp.vec3d, device=device),
                           high=wp.array(vectors[2], dtype=wp.vec3d, device=device),
                           escape=wp.array(escape, dtype=wp.int32, device=device))

    def mark(self, table: "OutletTable") -> None:
        """Flag the grains past an outlet of the table (one launch for all; ``marked`` reads the
        counts)."""
        sim = self.simulation
        n = sim.state.particle_count
        if n and table.kind.shape[0]:
            wp.launch(kernels.mark_leaving, n,
                      inputs=[sim.state.position, table.kind, table.point, table.direction, table.high, table.escape],
                      outputs=[self._leaving, self._count], device=sim.device)

    def marked(self) -> tuple[int, int]:
        """(grains flagged by outlets, grains flagged as escaped): one read."""
        counts = self._count.numpy()
        return int(counts[LEFT_BY_OUTLET]), int(counts[LEFT_BY_ESCAPE])

    def marked_grains(self) -> LeftGrains:
        """The flagged grains' record, left inside (the run stops: a grain escaped)."""
        sim = self.simulation
        n = sim.state.particle_count
        rows, index = self._flagged_rows(n, sum(self.marked()))
        return self._record(rows, index)

    def clear_marks(self) -> None:
        """Forget the flags ``mark`` set (a caller that reads ``marked_grains`` and removes them its
        own way: a distributed run)."""
        self._leaving.zero_()
        self._count.zero_()

    def _flagged_rows(self, n: int, count: int) -> tuple[wp.array, np.ndarray]:
        """The flagged rows, ascending, on the device and the host."""
        device = self.simulation.device
        indicator = wp.empty(n, dtype=wp.int32, device=device)
        wp.launch(kernels.leaving_indicator, n, inputs=[self._leaving[:n]], outputs=[indicator], device=device)
        rank = wp.empty(n, dtype=wp.int32, device=device)
        wp.utils.array_scan(indicator, rank, inclusive=False)
        rows = wp.empty(count, dtype=wp.int32, device=device)
        wp.launch(kernels.list_leaving, n, inputs=[self._leaving[:n], rank], outputs=[rows], device=device)
        return rows, rows.numpy()

    def remove_marked(self, rebuild: bool = True, marked: tuple[int, int] | None = None) -> LeftGrains | None:
        """Remove the grains flagged (``mark``) by outlets: one read of their count, then their rows
        gathered for the record and the last rows moved into their holes; None where none was
        flagged. ``rebuild=False`` leaves the lists' build to the next step (between graph
        replays: the flows' pass); the host views of the contacts rebuild them first
        (``Simulation.lists_stale``). Escaped grains are the caller's to report (``marked``; a caller
        that read the counts already passes them as ``marked``)."""
        sim = self.simulation
        count, escaped = self.marked() if marked is None else marked
        if escaped:
            raise SimulationError(f"{escaped} grain(s) flagged as escaped: read them with marked_grains()")
        n = sim.state.particle_count
        if count == 0:
            return None
        rows, index = self._flagged_rows(n, count)
        left = self._record(rows, index)
        kept = n - count
        # The rows past the kept count that stay fill the holes below it (a few rows move, not N).
        holes = index[index < kept]
        movers = np.setdiff1d(np.arange(kept, n, dtype=np.int64), index, assume_unique=True)
        sim.sorter.fill_holes(self._leaving[:n], holes, movers, kept)
        self.resize(kept)
        self.clear_marks()
        self.removed += count
        if rebuild:
            sim.sorter.rebuild_lists()
        else:
            sim.lists_stale = True
        return left

    def remove_rows_in_order(self, rows: np.ndarray) -> None:
        """Remove these rows (host indices), the others keeping their order (a stable sort of the
        rows by whether they leave: ``ParticleSorter.permute``; every per-particle array moves, and
        the history is re-keyed, a leaving grain's springs dropped from its partners' rows too).
        For a distributed run, whose rows stay in stable-id order; a kiln in one process moves
        fewer rows with ``remove_marked``. The lists are rebuilt by the next step."""
        sim = self.simulation
        n = sim.state.particle_count
        rows = np.unique(np.asarray(rows, dtype=np.int64))
        if not len(rows):
            return
        flags = np.zeros(self._leaving.shape[0], dtype=np.int32)
        flags[rows] = 1
        self._leaving.assign(flags)

        def keys(keys_out, values_out):
            wp.launch(kernels.leaving_sort_keys, n, inputs=[self._leaving], outputs=[keys_out, values_out],
                      device=sim.device)

        sim.sorter.permute(keys, 1, n - len(rows))
        self.resize(n - len(rows))
        self.clear_marks()
        self.removed += len(rows)
        sim.lists_stale = True

    def reorder_rows(self, new_index: np.ndarray, kept: int) -> None:
        """Put row i at ``new_index[i]`` (host ints: a permutation of 0 ... kept-1 over the rows
        that stay, ``kept`` or more for the rows that leave) and keep the first ``kept``: every
        per-particle array moves, the history is re-keyed, a leaving grain's springs are dropped
        from its partners' rows too (``ParticleSorter.permute``). For a distributed run's rebuild
        in place, whose rows stay in stable-id order as grains come and go. The lists are
        rebuilt by the next step."""
        sim = self.simulation
        n = sim.state.particle_count
        keys_in = wp.array(np.asarray(new_index, dtype=np.int32), dtype=wp.int32, device=sim.device)

        def keys(keys_out, values_out):
            wp.launch(kernels.given_sort_keys, n, inputs=[keys_in], outputs=[keys_out, values_out],
                      device=sim.device)

        sim.sorter.permute(keys, max(1, int(kept).bit_length()), int(kept))
        self.resize(int(kept))
        self.clear_marks()
        sim.lists_stale = True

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
        self._count.assign(np.array([int(where.sum()), 0], dtype=np.int32))
        return self.remove_marked()

    def _record(self, rows: wp.array, index: np.ndarray) -> LeftGrains:
        """The leaving grains' rows (device indices ``rows``, on the host ``index``) gathered for
        the record."""
        sim = self.simulation
        state, device, k = sim.state, sim.device, rows.shape[0]
        record = wp.empty((k, kernels.LEFT_COLUMNS), dtype=wp.float64, device=device)
        wp.launch(kernels.gather_leaving, k,
                  inputs=[rows, state.position, state.velocity, state.angular_velocity, state.radius, state.material,
                          self._leaving],
                  outputs=[record], device=device)
        host = record.numpy()  # (one copy back)
        return LeftGrains(ids=state.particle_order[index].astype(np.int64), position=host[:, 0:3].copy(),
                          velocity=host[:, 3:6].copy(), angular_velocity=host[:, 6:9].copy(),
                          radius=host[:, 9].copy(), material=host[:, 10].astype(np.int32),
                          outlet=host[:, 11].astype(np.int32))

    # --- checkpoints -----------------------------------------------------------------------------
    def meta(self) -> dict:
        return dict(next_id=self.next_id, inserted=self.inserted, removed=self.removed)

    def restore(self, meta: dict, count: int) -> None:
        """A checkpoint's counters, and the arrays resized to its ``count`` grains."""
        self.next_id = int(meta.get("next_id", self.simulation.model.particle_count))
        self.inserted = int(meta.get("inserted", 0))
        self.removed = int(meta.get("removed", 0))
        self.resize(int(count))
