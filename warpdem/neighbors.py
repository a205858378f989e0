"""Verlet neighbour lists on the host side: the cell list, the list arrays and when to rebuild.

Device code: ``warpdem.kernels.neighbor_list``. The list is rebuilt on the device (under
``wp.capture_if``) when some particle or wall sphere has moved more than half the skin since the last build,
so a captured frame of steps never waits for the host.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .errors import SimulationError
from .kernels.neighbor_list import bin_particles, build_neighbor_list, count_build, neighbors_moved, reset_cells, \
    store_wall_reference, wall_spheres_moved
from .model import Model, hash_grid_shape

DEFAULT_SKIN_FRACTION = 0.2
"""Default skin as a fraction of the smallest particle radius (LAMMPS' granular examples use
0.1-0.3 r; larger skins rebuild less often but list more candidates)."""


def default_neighbor_capacity(model: Model, skin: float) -> int:
    """Slots per particle: 12 for equal spheres touching, scaled by the volume of the shell the
    skin adds and by the size spread (as ``simulation.default_contact_capacity``), plus room for
    wall spheres; a list that overflows grows."""
    r_min, r_max = model.min_particle_radius, model.max_particle_radius
    touching = 12.0 * ((1.0 + r_max / r_min) / 2.0) ** 2
    walls = 6 if model.wall_sphere_count else 0
    return int(math.ceil(touching * ((2.0 * r_min + skin) / (2.0 * r_min)) ** 3)) + 2 + walls


def fit_skin(model: Model, skin: float) -> float:
    """The skin, shrunk where a periodic period leaves no room for it: the period must exceed
    twice the largest reach (2 R_max + skin) so that a neighbour is listed through one image."""
    if not model.is_periodic:
        return skin
    room = 0.5 * model.periodic_length - 2.0 * model.max_particle_radius
    return max(0.0, min(skin, 0.9 * room))


class NeighborList:
    """Full Verlet lists of the particles, fixed capacity, rebuilt on the device when needed."""

    skin: float
    """Extra distance beyond contact that the list covers, m."""
    capacity: int
    """Slots per particle, K."""
    count: wp.array
    """Neighbours of each particle (<= K), int32 (N,)."""
    neighbor: wp.array
    """Index of each neighbour, int32 (K, N); only rows below ``count`` are meaningful."""
    reference_position: wp.array
    """Positions at the last build, m, vec3 (N,)."""
    rebuild: wp.array
    """1 when the list must be rebuilt before the next force evaluation, int32 (1,)."""
    builds: wp.array
    """Number of builds so far, int32 (1,) (a statistic: steps per build = steps / builds)."""
    reference_wall_center: wp.array
    """Wall rotation centres at the last build, m, vec3 (W,)."""
    reference_wall_rotation: wp.array
    """Wall rotations at the last build, quat (W,)."""

    def __init__(self, model: Model, skin: float, capacity: int | None = None):
        if not skin >= 0.0:
            raise SimulationError(f"neighbor_skin must be >= 0 m, got {skin!r}")
        self.model = model
        self.skin = fit_skin(model, float(skin))
        self.capacity = default_neighbor_capacity(model, self.skin) if capacity is None else int(capacity)
        n = model.particle_count
        # Cells as wide as the largest query distance: a query spans at most 3 cells per axis.
        self.cell_width = 2.0 * model.max_particle_radius + self.skin
        extent = np.concatenate([model.initial["position"], model.wall_sphere_position.numpy().reshape(-1, 3)])
        self.cell_dims = tuple(max(3, d) for d in hash_grid_shape(extent, self.cell_width))
        """Buckets of the cell list per axis (cells wrap onto them modulo these)."""
        with wp.ScopedDevice(model.device):
            self.cell_head = wp.zeros(int(np.prod(self.cell_dims)), dtype=wp.int32)
            """First particle of each bucket's list (-1: empty), int32 (buckets,)."""
            self.cell_next = wp.zeros(n, dtype=wp.int32)
            """Next particle in the same bucket (-1: last), int32 (N,)."""
            self.count = wp.zeros(n, dtype=wp.int32)
            self.neighbor = wp.zeros((self.capacity, n), dtype=wp.int32)
            self.reference_position = wp.zeros(n, dtype=wp.vec3)
            self.rebuild = wp.ones(1, dtype=wp.int32)
            self.builds = wp.zeros(1, dtype=wp.int32)
            self.reference_wall_center = wp.zeros(model.wall_count, dtype=wp.vec3)
            self.reference_wall_rotation = wp.zeros(model.wall_count, dtype=wp.quat)

    def grow(self, capacity: int) -> None:
        """Reallocate with ``capacity`` slots; the next update rebuilds."""
        m = self.model
        self.capacity = int(capacity)
        self.neighbor = wp.zeros((self.capacity, m.particle_count), dtype=wp.int32, device=m.device)
        self.request_rebuild()

    def request_rebuild(self) -> None:
        self.rebuild.fill_(1)

    def update(self, position: wp.array, wall_center: wp.array, wall_rotation: wp.array, status: wp.array) -> None:
        """Rebuild the lists around ``position`` and the wall poses if a particle or a wall sphere
        moved more than skin / 2 since the last build (decided on the device). Launches only."""
        m = self.model
        half_skin = 0.5 * self.skin
        wp.launch(neighbors_moved, m.particle_count,
                  inputs=[position, self.reference_position, half_skin, wp.vec3(*m.periodic_axis), m.periodic_length],
                  outputs=[self.rebuild], device=m.device)
        if m.wall_sphere_count:
            wp.launch(wall_spheres_moved, m.wall_sphere_count,
                      inputs=[m.wall_center_initial, m.wall_sphere_position, m.wall_sphere_wall, wall_center,
                              wall_rotation, self.reference_wall_center, self.reference_wall_rotation, half_skin],
                      outputs=[self.rebuild], device=m.device)
        wp.capture_if(self.rebuild, on_true=self._build, position=position, wall_center=wall_center,
                      wall_rotation=wall_rotation, status=status)

    def _build(self, position: wp.array, wall_center: wp.array, wall_rotation: wp.array, status: wp.array) -> None:
        m = self.model
        cells = (1.0 / self.cell_width, *self.cell_dims)
        wp.launch(reset_cells, self.cell_head.shape[0], outputs=[self.cell_head], device=m.device)
        wp.launch(bin_particles, m.particle_count, inputs=[position, *cells], outputs=[self.cell_head, self.cell_next],
                  device=m.device)
        wp.launch(build_neighbor_list, m.particle_count,
                  inputs=[m.particle_radius, m.wall_kind, m.wall_center_initial, m.wall_sphere_grid,
                          m.wall_sphere_first, m.wall_sphere_max_radius, m.wall_sphere_position, m.wall_sphere_radius,
                          self.cell_head, self.cell_next, position, wall_center, wall_rotation, *cells,
                          m.max_particle_radius, self.skin,
                          wp.vec3(*m.periodic_origin), wp.vec3(*m.periodic_axis), m.periodic_length],
                  outputs=[self.count, self.neighbor, self.reference_position, status], device=m.device)
        if m.wall_count:
            wp.launch(store_wall_reference, m.wall_count, inputs=[wall_center, wall_rotation],
                      outputs=[self.reference_wall_center, self.reference_wall_rotation], device=m.device)
        self.rebuild.zero_()
        wp.launch(count_build, 1, outputs=[self.builds], device=m.device)

    def nbytes(self) -> int:
        arrays = (self.count, self.neighbor, self.reference_position, self.rebuild, self.builds,
                  self.reference_wall_center, self.reference_wall_rotation, self.cell_head, self.cell_next)
        return int(sum(a.capacity for a in arrays))
