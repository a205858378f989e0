"""Half Verlet lists with the contacts' history, on the host side: arrays, sizes, when to rebuild.

Device code: ``warpdem.kernels.pair_list`` (the build; its cells, history stash and list check in
``cells``, ``history_stash``, ``list_check``) and ``warpdem.kernels.contact_forces``
(which updates the history in place). The list is rebuilt on the device (under
``wp.capture_if``) when some particle or wall sphere has moved more than half the skin since the
last build, so a captured frame of steps never waits for the host.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warpdem.engine.device import copy_first_rows, first_columns, first_items, word_view
from warpdem.errors import SimulationError
from warpdem.kernels.cells import CellGrid, bin_particles, reset_cells, sort_particles_serial
from warpdem.kernels.history_stash import stash_contacts
from warpdem.kernels.list_check import analytic_walls_moved, neighbors_moved, wall_spheres_moved
from warpdem.kernels.mesh_contact import (MESH_GRAINS_PER_CPU_THREAD, MESH_SLOTS, begin_mesh_marks, mark_near_meshes,
                                          mesh_walls_moved)
from warpdem.kernels.pair_list import (begin_build, build_neighbors_serial, count_neighbors, end_build, fill_neighbors,
                                       mark_near_walls, store_wall_reference)
from warpdem.engine.model import INDEX_LIMIT, Model, hash_grid_shape

DEFAULT_SKIN_FRACTION = 0.2
"""Default skin as a fraction of the smallest particle radius (LAMMPS' granular examples use
0.1-0.3 r; larger skins rebuild less often but list more candidates)."""
DENSE_PACKING_FRACTION = 0.64
"""Random close packing: the densest bed the default capacity plans for."""
DEFAULT_STASH_PER_PARTICLE = 2.5
"""Touching pairs per particle the stash holds at first, each pair counted once (a settled
frictional drum bed at rest has ~2.4 per grain, ~1.4 once it turns; a jammed frictionless
packing 3): it grows when a rebuild needs more."""
CELLS_PER_PARTICLE = 2.0
"""Buckets of the cell list per particle at most (4 bytes each); more only spread the buckets
of a sparse box, and the list is built every ~10-30 steps."""
GROWTH = 1.1
"""An overflowing array grows to this factor times what the failed build needed (and at least
by this factor), so that a slowly filling bed does not regrow at every build."""


def seen_from_lower(first: np.ndarray, second: np.ndarray, springs: np.ndarray):
    """Contacts (first, second, spring xi seen from first; second < 0: a wall's key) each turned
    to be seen from the lower of its two particles, the spring negated where that swaps them:
    how the lists hold a pair (in the row of its lower index), whatever the numbering (device
    indices or stable ids). Returns (first, second, springs)."""
    swap = (second >= 0) & (second < first)
    return (np.where(swap, second, first), np.where(swap, first, second),
            np.where(swap[:, None], -springs, springs))


def default_entries_per_particle(model: Model, skin: float) -> float:
    """Pair-list entries per particle at the start: the candidates a grain of a randomly close
    packed bed has within 2 R + skin (phi ((2 R + skin) / R)^3 centres, half of them owned, the
    other half listed by the partner), 20 % to spare, scaled up by the size spread, plus room for
    wall spheres. The list grows when a build needs more."""
    r_min, r_max = model.min_particle_radius, model.max_particle_radius
    owned = 0.5 * DENSE_PACKING_FRACTION * ((2.0 * r_min + skin) / r_min) ** 3
    spread = (1.0 + r_max / r_min) / 2.0
    walls = 0.5 if model.wall_sphere_count else 0.0
    return 1.2 * owned * spread + walls


def cell_table_shape(model: Model, cell_width: float) -> tuple[int, int, int]:
    """Buckets per axis of a table of cells ``cell_width`` (m) wide over the scene's box at the
    start (particles and wall spheres), at most ``CELLS_PER_PARTICLE`` per particle in all and at
    least 3 per axis (cells beyond the box wrap onto its buckets)."""
    extent = np.concatenate([model.initial["position"], model.wall_sphere_position_host.reshape(-1, 3)])
    cells_per_point = CELLS_PER_PARTICLE * max(1, model.particle_count) / max(1, len(extent))
    return tuple(max(3, d) for d in hash_grid_shape(extent, cell_width, cells_per_point))


def fit_skin(model: Model, skin: float) -> float:
    """The skin, shrunk where a periodic period leaves no room for it: the period must exceed
    twice the largest reach (2 R_max + skin) so that a neighbour is listed through one image."""
    if not model.is_periodic:
        return skin
    room = 0.5 * model.periodic_length - 2.0 * model.max_particle_radius
    return max(0.0, min(skin, 0.9 * room))


class NeighborList:
    """Half Verlet lists in variable-length rows, each entry with its contact's history."""

    skin: float
    """Extra distance beyond contact that the list covers, m."""
    capacity: int
    """Pair-list entries in all, E (rows share them)."""
    stash_capacity: int
    """Stash entries in all, S."""
    pair_count: wp.array
    """Entries of each particle's row, int32 (N,)."""
    pair_first: wp.array
    """Index of each row's first entry, int32 (N,)."""
    pair_key: wp.array
    """Partner key of each entry (a particle j > i, or a wall sphere), int32 (E,); rows ascend."""
    pair_displacement: wp.array
    """Tangential spring xi of each entry's contact, seen from the row's particle, m, vec3 (E,)
    (zero unless it touches)."""
    pair_rolling: wp.array
    """EPSD rolling spring torque of each entry's contact, on the row's particle, N m, vec3 (E,);
    empty (0,) in a scene without EPSD rolling resistance (``Model.has_rolling_springs``)."""
    pair_touching: wp.array
    """1 if the entry's pair touched at the last force evaluation, uint8 (E,)."""
    wall_displacement: wp.array
    """Tangential spring xi of each particle on each analytic wall, m, vec3 (A + H, N) (A: analytic
    walls, row ``wall_history_row[w]``; then H = ``MESH_SLOTS`` rows of mesh contacts in a scene with
    mesh walls, from row ``first_mesh_row``, 0 without)."""
    wall_rolling: wp.array
    """EPSD rolling spring torque of each particle on each analytic wall, N m, vec3 (A, N); (0, N)
    without EPSD."""
    wall_touching: wp.array
    """1 if the particle touched the analytic wall at the last force evaluation, uint8 (A, N)."""
    wall_history_row: wp.array
    """Row of each wall in ``wall_displacement`` (-1: a sphere wall, whose contacts are entries, or a
    mesh wall, whose contacts take the mesh slots), int32 (W,)."""
    first_mesh_row: int
    """First row of the mesh contacts' slots in ``wall_displacement``, ``wall_rolling``, ``wall_touching``."""
    mesh_feature: wp.array
    """Contact key (``kernels.mesh_contact``) each mesh slot holds, -1: free, int32 (H, N)."""
    mesh_near: wp.array
    """Bit m set: the particle was within the skin of mesh m (m < 8) at the last build, or holds a
    mesh contact, uint8 (N,), or (0,) without mesh walls (``kernels.mesh_contact.mark_near_meshes``)."""
    mesh_near_list: wp.array
    """The particles with ``mesh_near`` bits, ``mesh_near_count[0]`` of them (their order: the
    build's threads'), int32 (N,); (0,) without mesh walls."""
    mesh_near_count: wp.array
    """Particles in ``mesh_near_list``, int32 (1,)."""
    stash_count: wp.array
    """Stashed touching entries of each row during a rebuild, int32 (N,)."""
    stash_first: wp.array
    """Index of each row's first stash entry, int32 (N,)."""
    stash_key: wp.array
    """Key of each stashed contact, int32 (S,)."""
    stash_displacement: wp.array
    """Spring of each stashed contact, m, vec3 (S,)."""
    stash_rolling: wp.array
    """Rolling spring of each stashed contact, N m, vec3 (S,); empty without EPSD."""
    stash_kept: wp.array
    """1 while the stash holds the history of a build that overflowed and is redone, int32 (1,)."""
    cursor: wp.array
    """Entries handed out by the build so far: [pair list, stash], int32 (2,)."""
    rebuild: wp.array
    """1 when the list must be rebuilt before the next force evaluation, int32 (1,)."""
    builds: wp.array
    """Number of builds so far, int32 (1,) (a statistic: steps per build = steps / builds)."""
    checks_since_build: wp.array
    """Displacement checks since the last build, int32 (1,): a build comes at least every
    ``kernels.list_check.MAX_CHECKS_BETWEEN_BUILDS`` of them."""
    reference_wall_center: wp.array
    """Wall rotation centres at the last build, m, vec3d (W,)."""
    reference_wall_rotation: wp.array
    """Wall rotations at the last build, quatd (W,)."""
    reference_wall_point: wp.array
    """Posed wall points (plane point, cylinder axis point) at the last build, m, vec3d (W,)."""
    reference_wall_direction: wp.array
    """Posed wall directions (plane normal, cylinder axis) at the last build, vec3d (W,)."""
    wall_reach: wp.array
    """Distance of the farthest particle from each plane or cylinder wall's point at the last
    build, m, float32 (W,) (bounds how far a tilt moves the wall's surface at any particle)."""
    wall_near: wp.array
    """Bit r set: the particle was within the skin of the analytic wall of history row r (r < 8)
    at the last build, or touched it, uint8 (N,), or (0,) in a scene without plane or cylinder
    walls (``kernels.pair_list.mark_near_walls``)."""
    cell_head: wp.array
    """CUDA: first particle of each bucket's list (-1: empty); CPU: where each bucket's particles
    end in ``cell_next`` (``kernels.pair_list.SORTED_CELLS``), int32 (buckets,). Scratch of a
    build (``cells_borrowed``)."""
    cell_next: wp.array
    """CUDA: next particle in the same bucket (-1: last); CPU: the particles sorted by bucket,
    int32 (N,). Scratch of a build."""

    def __init__(self, model: Model, state, skin: float, entries_per_particle: float | None = None,
                 lent: tuple[wp.array, wp.array] | None = None):
        if not skin >= 0.0:
            raise SimulationError(f"neighbor_skin must be >= 0 m, got {skin!r}")
        self.model = model
        self.particles = state
        """The State whose per-particle radii the builds read (and whose order the history is keyed in)."""
        self.rolling_springs = model.has_rolling_springs
        """Whether the contacts keep an EPSD rolling spring beside xi (``pair_rolling``, ``wall_rolling``)."""
        self.skin = fit_skin(model, float(skin))
        n = model.particle_count
        per_particle = default_entries_per_particle(model, self.skin) if entries_per_particle is None \
            else float(entries_per_particle)
        if not per_particle > 0.0:
            raise SimulationError(f"neighbor_capacity must be > 0 entries per particle, got {entries_per_particle!r}")
        self.capacity = max(16, math.ceil(per_particle * n))
        self.serial_build = model.device.is_cpu
        """Build the lists with one thread that sorts the particles by cell and searches each row
        once (``build_neighbors_serial``; the CPU's way), or in parallel with a linked cell list
        and a count and a fill pass (CUDA's). Both give the same rows."""
        self.gated_build = not self.serial_build
        """Launch the build's kernels every step, each returning at once while the rebuild flag
        is down (CUDA), instead of inside ``wp.capture_if``'s branch (the CPU, whose serial
        build has no gate): faster on an H100 at every size measured (docs/performance.md, "Measured design choices": gated list build)."""
        self.allocations = 0
        """How many times the entries or the stash were (re)allocated: captured graphs of steps
        hold these arrays' addresses, so a graph recorded before the last allocation is stale."""
        self.stash_capacity = max(16, math.ceil(DEFAULT_STASH_PER_PARTICLE * n))
        # Cells as wide as the largest query distance: a query spans at most 3 cells per axis.
        self.cell_width = 2.0 * model.max_particle_radius + self.skin
        self.cell_dims = cell_table_shape(model, self.cell_width)
        """Buckets of the cell list per axis (cells wrap onto them modulo these)."""
        self.grid = CellGrid()
        """The cell list's grid as the kernels take it (``kernels.cells.CellGrid``)."""
        self.grid.inverse_width = wp.float64(1.0 / self.cell_width)
        self.grid.dims_x, self.grid.dims_y, self.grid.dims_z = (int(d) for d in self.cell_dims)
        rows = np.full(model.wall_count, -1, dtype=np.int32)
        analytic = [w for w, wall in enumerate(model.walls) if wall.kind in ("plane", "cylinder")]
        if len(analytic) > 1 and n * 12 > INDEX_LIMIT:
            raise SimulationError(
                f"{n} particles with {len(analytic)} plane/cylinder walls: the walls' contact history has a "
                f"row of {n * 12} bytes per wall, beyond the {INDEX_LIMIT} bytes a Warp kernel addresses in a row; "
                f"with more than one such wall at most {INDEX_LIMIT // 12} particles (one such wall, or walls "
                f"of wall spheres, have no such limit)")
        rows[analytic] = np.arange(len(analytic), dtype=np.int32)
        self.buckets = int(np.prod(self.cell_dims))
        self.lent = lent is not None
        """Whether the build's scratch lives in ``lent`` (the contact forces' force and torque
        arrays, 20 bytes per grain): the cell list in the first (``cells_borrowed``), the stash's
        row starts and lengths in the second. Both are written and read within a build, which
        every evaluation runs before it writes the forces; a halted step leaves the forces
        alone (``kernels.contact_forces.clear_forces``), so a stash kept for a redone build
        survives in the torque array."""
        with wp.ScopedDevice(model.device):
            self.wall_history_row = wp.array(rows, dtype=wp.int32)
            self._allocate_entries(self.capacity)
            self._allocate_stash(self.stash_capacity)
            self.stash_kept = wp.zeros(1, dtype=wp.int32)
            self.cursor = wp.zeros(2, dtype=wp.int32)
            self.rebuild = wp.ones(1, dtype=wp.int32)
            self.builds = wp.zeros(1, dtype=wp.int32)
            self.checks_since_build = wp.zeros(1, dtype=wp.int32)
            self.mesh_near_count = wp.zeros(1, dtype=wp.int32)
            self.reference_wall_center = wp.zeros(model.wall_count, dtype=wp.vec3d)
            self.reference_wall_rotation = wp.zeros(model.wall_count, dtype=wp.quatd)
            self.reference_wall_point = wp.zeros(model.wall_count, dtype=wp.vec3d)
            self.reference_wall_direction = wp.zeros(model.wall_count, dtype=wp.vec3d)
            self.wall_reach = wp.zeros(model.wall_count, dtype=float)
        self._analytic_walls = len(analytic)
        self._mesh_slots = MESH_SLOTS if model.meshes.count else 0
        self.first_mesh_row = len(analytic)
        self._allocate_particles(state.capacity)
        self._lent = lent
        self.lend(*lent) if lent is not None else self._own_scratch()
        self.resize(n)

    def _allocate_particles(self, capacity: int) -> None:
        """The per-particle arrays' storage for ``capacity`` particles (zeroed)."""
        self.particle_capacity = int(capacity)
        a, h = self._analytic_walls, self._mesh_slots
        with wp.ScopedDevice(self.model.device):
            self._storage = dict(pair_count=wp.zeros(capacity, dtype=wp.int32),
                                 pair_first=wp.zeros(capacity, dtype=wp.int32),
                                 wall_displacement=wp.zeros((a + h, capacity), dtype=wp.vec3),
                                 wall_rolling=wp.zeros((a + h if self.rolling_springs else 0, capacity), dtype=wp.vec3),
                                 wall_touching=wp.zeros((a + h, capacity), dtype=wp.uint8),
                                 wall_near=wp.zeros(capacity if a else 0, dtype=wp.uint8),
                                 mesh_feature=wp.full((h, capacity), -1, dtype=wp.int32),
                                 mesh_near=wp.zeros(capacity if h else 0, dtype=wp.uint8),
                                 mesh_near_list=wp.zeros(capacity if h else 0, dtype=wp.int32))

    def _own_scratch(self) -> None:
        c = self.particle_capacity
        with wp.ScopedDevice(self.model.device):
            self._cell_head = wp.zeros(self.buckets, dtype=wp.int32)
            self._cell_next = wp.zeros(c, dtype=wp.int32)
            self._stash_rows = wp.zeros(2 * c, dtype=wp.int32)
        self.cells_borrowed = False

    def lend(self, force: wp.array, torque: wp.array) -> None:
        """Put the build's scratch into the contact forces' arrays (at the particle capacity)."""
        c = self.particle_capacity
        self._lent = (force, torque)
        self.cells_borrowed = 4 * (self.buckets + c) <= force.capacity
        """Whether the cell list lives in the force array (a scene too small for its table has
        arrays of its own)."""
        if self.cells_borrowed:
            self._cell_head = word_view(force, wp.int32, self.buckets)
            self._cell_next = word_view(force, wp.int32, c, offset=self.buckets)
        else:
            with wp.ScopedDevice(self.model.device):
                self._cell_head = wp.zeros(self.buckets, dtype=wp.int32)
                self._cell_next = wp.zeros(c, dtype=wp.int32)
        self._stash_rows = word_view(torque, wp.int32, 2 * c)

    def resize(self, count: int) -> None:
        """The per-particle arrays as views of their first ``count`` rows; storage grown to the
        State's capacity where it grew (``ContactForces.resize`` lends the scratch again)."""
        state = self.particles
        if state.capacity != self.particle_capacity:
            old, n_old = self._storage, self.pair_count.shape[0]
            self._allocate_particles(state.capacity)
            copy_first_rows(self._storage, old, n_old)
            if self.lent:
                self.lend(*self._lent)
            else:
                self._own_scratch()
        c = self.particle_capacity
        for name, storage in self._storage.items():
            setattr(self, name, first_columns(storage, count) if storage.ndim == 2 else first_items(storage, count))
        self.cell_head = self._cell_head
        self.cell_next = self._cell_next[:count]
        self.stash_count = self._stash_rows[:count]
        self.stash_first = self._stash_rows[c:c + count]
        self.particle_count = int(count)

    def _allocate_entries(self, capacity: int) -> None:
        self.capacity = _addressable(capacity, "neighbour-list entries")
        self.allocations += 1
        with wp.ScopedDevice(self.model.device):
            self.pair_key = wp.zeros(self.capacity, dtype=wp.int32)
            self.pair_displacement = wp.zeros(self.capacity, dtype=wp.vec3)
            self.pair_rolling = wp.zeros(self.capacity if self.rolling_springs else 0, dtype=wp.vec3)
            self.pair_touching = wp.zeros(self.capacity, dtype=wp.uint8)

    def _allocate_stash(self, capacity: int) -> None:
        self.stash_capacity = _addressable(capacity, "stashed contacts")
        self.allocations += 1
        with wp.ScopedDevice(self.model.device):
            self.stash_key = wp.zeros(self.stash_capacity, dtype=wp.int32)
            self.stash_displacement = wp.zeros(self.stash_capacity, dtype=wp.vec3)
            self.stash_rolling = wp.zeros(self.stash_capacity if self.rolling_springs else 0, dtype=wp.vec3)

    @property
    def entries_per_particle(self) -> float:
        return self.capacity / max(1, self.particle_count)

    def grow_entries(self, required: int) -> None:
        """After a build that ran out of entries: more entries; the stash (which holds all the
        history) is kept for the redone build."""
        self._allocate_entries(_grown(required, self.capacity))
        self.stash_kept.fill_(1)
        self.request_rebuild()

    def grow_stash(self, required: int) -> None:
        """After a build whose stash ran out (the live list is intact): a larger stash."""
        self._allocate_stash(_grown(required, self.stash_capacity))
        self.request_rebuild()

    def reserve(self, entries: int | None = None, stash: int | None = None) -> None:
        """Reallocate the entries and/or the stash at exactly these sizes (history dropped; for
        a fresh simulation, e.g. tests of the growth path). The next update rebuilds."""
        if entries is not None:
            self._allocate_entries(max(1, int(entries)))
            self.pair_count.zero_()
        if stash is not None:
            self._allocate_stash(max(1, int(stash)))
        self.request_rebuild()

    def request_rebuild(self) -> None:
        self.rebuild.fill_(1)

    def update(self, position: wp.array, displacement_since_build: wp.array, wall_center: wp.array,
               wall_rotation: wp.array, wall_point: wp.array, wall_direction: wp.array, status: wp.array) -> None:
        """Rebuild the lists around ``position`` (the evaluation state's, with its displacement
        since the last build, which a build zeroes) and the wall poses (centre, rotation; posed
        point and direction) if a particle, a wall sphere or a wall's surface moved more than
        skin / 2 since the last build (decided on the device). Launches only."""
        m = self.model
        half_skin = 0.5 * self.skin
        wp.launch(neighbors_moved, self.particle_count, inputs=[displacement_since_build, status, half_skin],
                  outputs=[self.checks_since_build, self.rebuild], device=m.device)
        if m.wall_sphere_count:
            wp.launch(wall_spheres_moved, m.wall_sphere_count,
                      inputs=[m.wall_center_initial, m.wall_spheres, wall_center,
                              wall_rotation, self.reference_wall_center, self.reference_wall_rotation, half_skin],
                      outputs=[self.rebuild], device=m.device)
        if self._mesh_slots:
            wp.launch(mesh_walls_moved, m.wall_count,
                      inputs=[m.meshes.wall_mesh, m.meshes.walls, wall_center, wall_rotation, self.reference_wall_center,
                              self.reference_wall_rotation, self.skin],
                      outputs=[self.rebuild], device=m.device)
        if self._analytic_walls:
            wp.launch(analytic_walls_moved, m.wall_count,
                      inputs=[m.wall_kind, wall_point, wall_direction, self.reference_wall_point,
                              self.reference_wall_direction, self.wall_reach, self.skin],
                      outputs=[self.rebuild], device=m.device)
        poses = dict(position=position, displacement_since_build=displacement_since_build, wall_center=wall_center,
                     wall_rotation=wall_rotation, wall_point=wall_point, wall_direction=wall_direction, status=status)
        if self.gated_build:
            self._build(**poses)
        else:
            wp.capture_if(self.rebuild, on_true=self._build, **poses)

    def _build(self, position: wp.array, displacement_since_build: wp.array, wall_center: wp.array,
               wall_rotation: wp.array, wall_point: wp.array, wall_direction: wp.array, status: wp.array) -> None:
        m, n = self.model, self.particle_count
        geometry = [self.particles.radius, m.wall_kind, m.wall_center_initial, m.wall_spheres]
        search = [self.grid, m.max_particle_radius, self.skin, m.periodic]
        gate = self.rebuild
        wp.launch(begin_build, max(self.cursor.shape[0], self.wall_reach.shape[0]), inputs=[gate],
                  outputs=[self.cursor, self.wall_reach], device=m.device)
        wp.launch(stash_contacts, n,
                  inputs=[gate, self.pair_count, self.pair_first, self.pair_key, self.pair_displacement,
                          self.pair_rolling, self.pair_touching, self.stash_kept],
                  outputs=[self.cursor, self.stash_count, self.stash_first, self.stash_key, self.stash_displacement,
                           self.stash_rolling, status], device=m.device)
        cells_and_poses = [self.cell_head, self.cell_next, position, wall_center, wall_rotation]
        stash = [self.stash_count, self.stash_first, self.stash_key]
        if self.serial_build:
            # The CPU backend runs threads one after another: one thread sorts the particles by
            # cell and searches each row once (see the kernels). (Only inside ``wp.capture_if``.)
            wp.launch(sort_particles_serial, 1, inputs=[position, status, self.grid],
                      outputs=[self.cell_head, self.cell_next],
                      device=m.device)
            wp.launch(build_neighbors_serial, 1, inputs=[*geometry, *cells_and_poses, *stash, self.stash_displacement,
                                                         self.stash_rolling, *search],
                      outputs=[self.cursor, self.pair_count, self.pair_first, self.pair_key, self.pair_displacement,
                               self.pair_rolling, self.pair_touching, displacement_since_build, status],
                      device=m.device)
        else:
            wp.launch(reset_cells, self.cell_head.shape[0], inputs=[gate], outputs=[self.cell_head], device=m.device)
            wp.launch(bin_particles, n, inputs=[gate, position, status, self.grid],
                      outputs=[self.cell_head, self.cell_next],
                      device=m.device)
            wp.launch(count_neighbors, n, inputs=[*geometry, gate, *cells_and_poses, *stash, *search],
                      outputs=[self.cursor, self.pair_count, self.pair_first, self.pair_key, displacement_since_build,
                               status], device=m.device)
            wp.launch(fill_neighbors, n,
                      inputs=[*geometry, gate, *cells_and_poses, self.pair_first, *stash, self.stash_displacement,
                              self.stash_rolling, status, *search],
                      outputs=[self.pair_count, self.pair_key, self.pair_displacement, self.pair_rolling,
                               self.pair_touching],
                      device=m.device)
        if self._mesh_slots:
            self.mark_near_meshes(gate, position, wall_center, wall_rotation, status)
        if self._analytic_walls:
            wp.launch(mark_near_walls, n,
                      inputs=[self.particles.radius, m.wall_kind, m.wall_radius, m.wall_side, self.wall_history_row, gate,
                              position, wall_point, wall_direction, self.wall_touching, status, self.skin],
                      outputs=[self.wall_near, self.wall_reach], device=m.device)
        if m.wall_count:
            wp.launch(store_wall_reference, m.wall_count,
                      inputs=[gate, wall_center, wall_rotation, wall_point, wall_direction],
                      outputs=[self.reference_wall_center, self.reference_wall_rotation, self.reference_wall_point,
                               self.reference_wall_direction], device=m.device)
        wp.launch(end_build, 1, outputs=[self.rebuild, self.stash_kept, self.builds, self.checks_since_build],
                  device=m.device)

    def mark_near_meshes(self, gate: wp.array, position: wp.array, wall_center: wp.array, wall_rotation: wp.array,
                         status: wp.array) -> None:
        """Each grain's ``mesh_near`` bits (``kernels.mesh_contact.mark_near_meshes``), where ``gate``
        (int32 (1,)) is raised; a build runs it, benchmarks alone."""
        m, n = self.model, self.particle_count
        per_thread = MESH_GRAINS_PER_CPU_THREAD if m.device.is_cpu else 1
        wp.launch(begin_mesh_marks, 1, inputs=[gate], outputs=[self.mesh_near_count], device=m.device)
        wp.launch(mark_near_meshes, (n + per_thread - 1) // per_thread,
                  inputs=[self.particles.radius, m.meshes.wall_mesh, m.wall_center_initial, m.meshes.walls, gate,
                          position, wall_center, wall_rotation, self.mesh_feature, status, per_thread, self.skin],
                  outputs=[self.mesh_near, self.mesh_near_count, self.mesh_near_list], device=m.device)

    # --- host views ------------------------------------------------------------------------------
    def contacts(self, particle: int) -> dict[int, np.ndarray]:
        """{partner key: xi (m, float64)} of the contacts the particle at index ``particle`` touched
        at the last force evaluation, seen from it (a pair listed by its partner gives -xi, the
        partner's key i); keys in index space (``Simulation.contacts`` gives stable ids)."""
        owner, entries = self._entries()
        key, xi = self.pair_key.numpy()[entries], self.pair_displacement.numpy()[entries].astype(np.float64)
        touching = self.pair_touching.numpy()[entries].astype(bool)
        found: dict[int, np.ndarray] = {}
        for e in np.flatnonzero(touching & (owner == particle)):
            found[int(key[e])] = xi[e]
        for e in np.flatnonzero(touching & (key == particle)):
            found[int(owner[e])] = -xi[e]
        rows = self.wall_history_row.numpy()
        wall_xi, wall_touching = self.wall_displacement.numpy(), self.wall_touching.numpy()
        for w, row in enumerate(rows):
            if row >= 0 and wall_touching[row, particle]:
                found[-(1 + w)] = wall_xi[row, particle].astype(np.float64)
        for s, key in enumerate(self.mesh_feature.numpy()[:, particle]):
            if key >= 0:
                found[self.mesh_contact_key(int(key))] = wall_xi[self.first_mesh_row + s, particle].astype(np.float64)
        return dict(sorted(found.items()))

    @property
    def analytic_wall_count(self) -> int:
        """Planes and cylinders (their rows come first in ``wall_displacement``)."""
        return self._analytic_walls

    def mesh_contact_key(self, key):
        """A mesh contact's key in the host's contact lists: after the walls' and the wall
        spheres' keys, -(1 + W + S + key) (``warpdem.engine.mesh_walls``)."""
        return -(1 + self.model.wall_count + self.model.wall_sphere_count + key)

    def mesh_contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(particle index, contact key of the host's lists, slot row) of every mesh contact held."""
        feature = self.mesh_feature.numpy()
        slot, particle = np.nonzero(feature >= 0)
        return particle, self.mesh_contact_key(feature[slot, particle].astype(np.int64)), self.first_mesh_row + slot

    def _entries(self) -> tuple[np.ndarray, np.ndarray]:
        """(owner particle, entry index) of every listed pair, host copies."""
        count, first = self.pair_count.numpy(), self.pair_first.numpy()
        owner = np.repeat(np.arange(len(count)), count)
        row_start = np.repeat(np.cumsum(count) - count, count)  # where each row begins in the concatenation
        return owner, np.repeat(first, count) + (np.arange(owner.size) - row_start)

    def contact_counts(self) -> np.ndarray:
        """Contacts (particles and walls) each particle touched at the last force evaluation, (N,),
        by index (``Simulation.contact_counts``: by stable id)."""
        n = self.particle_count
        key, touching = self.pair_key.numpy(), self.pair_touching.numpy().astype(bool)
        owner, entries = self._entries()
        touched = entries[touching[entries]]
        owners = owner[touching[entries]]
        counts = np.bincount(owners, minlength=n)
        partners = key[touched]
        counts += np.bincount(partners[partners >= 0], minlength=n)
        counts += self.wall_touching.numpy().astype(np.int64).sum(axis=0) if self.wall_touching.shape[0] else 0
        return counts

    def arrays(self) -> dict[str, wp.array]:
        """The arrays a checkpoint saves (the list with its history); the cell list and the stash
        are scratch of the build."""
        arrays = dict(pair_count=self.pair_count, pair_first=self.pair_first, pair_key=self.pair_key,
                      pair_displacement=self.pair_displacement, pair_touching=self.pair_touching,
                      wall_displacement=self.wall_displacement, wall_touching=self.wall_touching)
        if self._mesh_slots:
            arrays.update(mesh_feature=self.mesh_feature)
        if self.rolling_springs:
            arrays.update(pair_rolling=self.pair_rolling, wall_rolling=self.wall_rolling)
        return arrays

    def seed_history(self, pairs: np.ndarray, springs: np.ndarray) -> None:
        """Start the contacts' history from ``pairs`` (K, 2: a particle's stable id and its
        partner's, or a wall's key < 0) with springs (K, 3, m) seen from the first: pairs and
        wall-sphere contacts go into the stash, kept for the next build (which takes the history
        from it, as after an overflow), the analytic walls' into their rows."""
        m, n = self.model, self.particle_count
        order = self.particles.particle_order
        index_of = np.full(int(order.max(initial=-1)) + 1, -1, dtype=np.int64)
        index_of[order] = np.arange(n)
        first, second = index_of[pairs[:, 0]], pairs[:, 1]
        mesh = second < -(m.wall_count + m.wall_sphere_count)
        if mesh.any():
            self._seed_mesh_history(first[mesh], -(second[mesh] + 1 + m.wall_count + m.wall_sphere_count),
                                    springs[mesh])
            first, second, springs = first[~mesh], second[~mesh], springs[~mesh]
        analytic = (second < 0) & (second >= -m.wall_count)
        if analytic.any():
            rows = self.wall_history_row.numpy()[-second[analytic] - 1]
            xi, touching = self.wall_displacement.numpy(), self.wall_touching.numpy()
            xi[rows, first[analytic]] = springs[analytic]
            touching[rows, first[analytic]] = 1
            self.wall_displacement.assign(xi)
            self.wall_touching.assign(touching)
        listed = ~analytic
        first, second, springs = first[listed], second[listed], springs[listed]
        partner = np.where(second >= 0, index_of[np.maximum(second, 0)], second)
        owner, key, springs = seen_from_lower(first, partner, springs)  # each pair in the row of its lower index
        order = np.lexsort((key, owner))
        owner, key, springs = owner[order], key[order], springs[order]
        count = np.bincount(owner, minlength=n)
        if len(key) > self.stash_capacity:
            self._allocate_stash(_grown(len(key), self.stash_capacity))
        self.stash_count.assign(count.astype(np.int32))
        self.stash_first.assign((np.cumsum(count) - count).astype(np.int32))
        stash_key, stash_xi = np.zeros(self.stash_capacity, np.int32), np.zeros((self.stash_capacity, 3), np.float32)
        stash_key[: len(key)], stash_xi[: len(key)] = key, springs
        self.stash_key.assign(stash_key)
        self.stash_displacement.assign(stash_xi)
        self.stash_rolling.zero_()  # (state.npz keeps the tangential springs only: rolling ones start at zero)
        self.stash_kept.fill_(1)
        self.request_rebuild()

    def _seed_mesh_history(self, particle: np.ndarray, key: np.ndarray, springs: np.ndarray) -> None:
        """Mesh contacts (particle index, mesh key, spring) into the slots, in the order given."""
        feature, touching, xi = self.mesh_feature.numpy(), self.wall_touching.numpy(), self.wall_displacement.numpy()
        feature[:] = -1
        touching[self.first_mesh_row:] = 0
        taken = np.zeros(self.particle_count, dtype=np.int64)
        for i, k, spring in zip(particle, key, springs):
            s = taken[i]
            if s >= self._mesh_slots:
                continue  # (more mesh contacts than slots: the rest start without a spring, as on the device)
            feature[s, i], touching[self.first_mesh_row + s, i], xi[self.first_mesh_row + s, i] = k, 1, spring
            taken[i] += 1
        self.mesh_feature.assign(feature)
        self.wall_touching.assign(touching)
        self.wall_displacement.assign(xi)

    def restore(self, saved: dict[str, np.ndarray]) -> None:
        """Put a checkpoint's list and history back; the next update rebuilds around the restored
        positions and takes the history over."""
        entries = len(saved["pair_key"])
        if entries > self.capacity:
            self._allocate_entries(entries)
        for name, array in self.arrays().items():
            value = np.asarray(saved[name])
            if name in ("pair_key", "pair_displacement", "pair_rolling", "pair_touching"):
                padded = np.zeros((self.capacity, *value.shape[1:]), dtype=value.dtype)
                padded[:entries] = value
                value = padded
            array.assign(value)
        self.request_rebuild()

    def nbytes(self) -> int:
        arrays = (self.pair_key, self.pair_displacement, self.pair_rolling, self.pair_touching, self.wall_history_row,
                  self.stash_key, self.stash_displacement, self.stash_rolling, self.stash_kept, self.cursor,
                  self.rebuild, self.builds, self.checks_since_build, self.mesh_near_count, self.reference_wall_center,
                  self.reference_wall_rotation, self.reference_wall_point, self.reference_wall_direction,
                  self.wall_reach, *self._storage.values())
        if not self.cells_borrowed:
            arrays += (self._cell_head, self._cell_next)
        if not self.lent:
            arrays += (self._stash_rows,)
        return int(sum(a.capacity for a in arrays))


def _grown(required: int, capacity: int) -> int:
    """A capacity for ``required`` entries with room to grow, within what kernels can index."""
    grown = math.ceil(GROWTH * max(int(required), capacity))
    return grown if grown <= INDEX_LIMIT or int(required) > INDEX_LIMIT else INDEX_LIMIT


def _addressable(capacity: int, what: str) -> int:
    if int(capacity) > INDEX_LIMIT:
        raise SimulationError(f"{int(capacity)} {what} needed, more than the {INDEX_LIMIT} a Warp kernel can index "
                              f"(32-bit): the scene has too many particles or contacts for one simulation")
    return int(capacity)
