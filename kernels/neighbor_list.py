"""Verlet neighbour lists with a skin: which particles and wall spheres may touch, rebuilt only when needed.

The list of particle i holds every particle j and wall sphere s whose surface lies within
``skin`` of i's at the build (distance < R_i + R_j + skin, periodic images included), as contact
keys (``kernels/contact_forces.py``). While no particle and no wall sphere has moved more than
skin / 2 from where it was at the build, no pair outside the list can touch, so the contact
stage loops over the list instead of searching every step. Particles are binned into a linked
cell list (``reset_cells``, ``bin_particles``: kernels only, no sort and no allocation, so that
the whole rebuild can sit in a CUDA graph's conditional branch); wall spheres are found through
each sphere wall's static hash grid. ``neighbors_moved``
and ``wall_spheres_moved`` raise the rebuild flag; the host launches the rebuild under ``wp.capture_if`` so that a CUDA
graph of many steps decides on the device, without a host synchronisation.

Lists are full (j in i's list and i in j's), slot-major ``[capacity, N]`` like the contact
table, and sorted by key: the contact stage then adds each particle's contact forces in
ascending key order whatever the list holds beyond the touching pairs, so results do not
depend on when the lists were built (a resumed run is bitwise the uninterrupted one) and CPU and
CUDA sum in the same order.
"""

import warp as wp

from .contact_forces import minimum_image, periodic_image_shift
from .geometry import WALL_SPHERES, wall_to_world, world_to_wall
from .status import (
    HALT_NEIGHBOR_OVERFLOW,
    STATUS_HALT,
    STATUS_PARTICLE,
    STATUS_REQUIRED_NEIGHBORS,
    run_halted,
)


@wp.kernel
def neighbors_moved(
    # inputs
    position_in: wp.array(dtype=wp.vec3),
    reference_position_in: wp.array(dtype=wp.vec3),
    # scalars
    half_skin: float,
    periodic_axis: wp.vec3,
    periodic_length: float,
    # outputs
    rebuild_out: wp.array(dtype=wp.int32),
):
    """Raise ``rebuild_out[0]`` if a particle moved more than skin / 2 since the list was built."""
    i = wp.tid()
    moved = position_in[i] - reference_position_in[i]
    moved = minimum_image(moved, periodic_axis, periodic_length)  # a wrap is no motion
    if wp.dot(moved, moved) > half_skin * half_skin:
        rebuild_out[0] = 1


@wp.kernel
def wall_spheres_moved(
    # model
    wall_center_initial: wp.array(dtype=wp.vec3),
    wall_sphere_position: wp.array(dtype=wp.vec3),
    wall_sphere_wall: wp.array(dtype=wp.int32),
    # inputs
    wall_center_in: wp.array(dtype=wp.vec3),
    wall_rotation_in: wp.array(dtype=wp.quat),
    reference_wall_center_in: wp.array(dtype=wp.vec3),
    reference_wall_rotation_in: wp.array(dtype=wp.quat),
    # scalars
    half_skin: float,
    # outputs
    rebuild_out: wp.array(dtype=wp.int32),
):
    """Raise ``rebuild_out[0]`` if wall sphere s moved more than skin / 2 since the build (its
    position under the current pose against the pose at the build: exact for any motion, where
    a bound from the wall's size would grow with a long drum's length)."""
    s = wp.tid()
    w = wall_sphere_wall[s]
    center0 = wall_center_initial[w]
    point = wall_sphere_position[s]
    moved = wall_to_world(center0, wall_center_in[w], wall_rotation_in[w], point) - wall_to_world(
        center0, reference_wall_center_in[w], reference_wall_rotation_in[w], point)
    if wp.dot(moved, moved) > half_skin * half_skin:
        rebuild_out[0] = 1


@wp.kernel
def store_wall_reference(
    # inputs
    wall_center_in: wp.array(dtype=wp.vec3),
    wall_rotation_in: wp.array(dtype=wp.quat),
    # outputs
    reference_wall_center_out: wp.array(dtype=wp.vec3),
    reference_wall_rotation_out: wp.array(dtype=wp.quat),
):
    """The wall poses the new lists are valid around."""
    w = wp.tid()
    reference_wall_center_out[w] = wall_center_in[w]
    reference_wall_rotation_out[w] = wall_rotation_in[w]


@wp.func
def insert_sorted(i: int, count: int, key: int, neighbor_out: wp.array2d(dtype=wp.int32)):
    """Put ``key`` into i's first ``count`` entries (ascending) if there is room; the new count."""
    if count < neighbor_out.shape[0]:
        slot = count
        while slot > 0:
            before = neighbor_out[slot - 1, i]
            if before < key:
                break
            neighbor_out[slot, i] = before
            slot = slot - 1
        neighbor_out[slot, i] = key
    return count + 1


@wp.func
def cell_bucket(cx: int, cy: int, cz: int, dims_x: int, dims_y: int, dims_z: int):
    """Bucket of cell (cx, cy, cz): the cell coordinates modulo the table's dimensions (each at
    least 3, so that the 3 x 3 x 3 cells around a point are 27 distinct buckets)."""
    bx = ((cx % dims_x) + dims_x) % dims_x
    by = ((cy % dims_y) + dims_y) % dims_y
    bz = ((cz % dims_z) + dims_z) % dims_z
    return (bx * dims_y + by) * dims_z + bz


@wp.kernel
def reset_cells(
    # outputs
    cell_head_out: wp.array(dtype=wp.int32),
):
    """Empty every bucket of the cell list."""
    cell_head_out[wp.tid()] = -1


@wp.kernel
def bin_particles(
    # inputs
    position_in: wp.array(dtype=wp.vec3),
    # scalars
    inverse_cell_width: float,
    dims_x: int,
    dims_y: int,
    dims_z: int,
    # outputs
    cell_head_out: wp.array(dtype=wp.int32),
    cell_next_out: wp.array(dtype=wp.int32),
):
    """Link particle i into its cell's list (the order within a cell depends on the atomics, but
    the neighbour lists are sorted, so nothing downstream sees it)."""
    i = wp.tid()
    x = position_in[i] * inverse_cell_width
    bucket = cell_bucket(int(wp.floor(x[0])), int(wp.floor(x[1])), int(wp.floor(x[2])), dims_x, dims_y, dims_z)
    cell_next_out[i] = wp.atomic_exch(cell_head_out, bucket, i)


@wp.kernel
def build_neighbor_list(
    # model
    particle_radius: wp.array(dtype=float),
    wall_kind: wp.array(dtype=wp.int32),
    wall_center_initial: wp.array(dtype=wp.vec3),
    wall_sphere_grid: wp.array(dtype=wp.uint64),
    wall_sphere_first: wp.array(dtype=wp.int32),
    wall_sphere_max_radius: wp.array(dtype=float),
    wall_sphere_position: wp.array(dtype=wp.vec3),
    wall_sphere_radius: wp.array(dtype=float),
    # inputs
    cell_head_in: wp.array(dtype=wp.int32),
    cell_next_in: wp.array(dtype=wp.int32),
    position_in: wp.array(dtype=wp.vec3),
    wall_center_in: wp.array(dtype=wp.vec3),
    wall_rotation_in: wp.array(dtype=wp.quat),
    # scalars
    inverse_cell_width: float,
    dims_x: int,
    dims_y: int,
    dims_z: int,
    max_particle_radius: float,
    skin: float,
    periodic_origin: wp.vec3,
    periodic_axis: wp.vec3,
    periodic_length: float,
    # outputs
    neighbor_count_out: wp.array(dtype=wp.int32),
    neighbor_out: wp.array2d(dtype=wp.int32),
    reference_position_out: wp.array(dtype=wp.vec3),
    status_out: wp.array(dtype=wp.int32),
):
    """Every particle j and wall sphere s within R_i + R_j + skin of i (through one periodic
    image at most: the period is more than twice the reach), as contact keys (j >= 0; wall
    sphere s: -(1 + W + s)), and the positions the list is valid around."""
    i = wp.tid()
    if run_halted(status_out):
        return
    x_i = position_in[i]
    radius_i = particle_radius[i]
    images = int(1)
    along = float(0.0)
    if periodic_length > 0.0:
        images = 3
        along = wp.dot(x_i - periodic_origin, periodic_axis)
    count = int(0)
    reach = radius_i + max_particle_radius + skin
    for image in range(images):
        shift = periodic_image_shift(image, along, reach, periodic_axis, periodic_length)
        if image > 0 and wp.length(shift) == 0.0:
            continue
        # The cells the sphere of radius ``reach`` around x_i + shift overlaps (at most 3 per axis:
        # cells are as wide as the largest reach).
        low = (x_i + shift - wp.vec3(reach)) * inverse_cell_width
        high = (x_i + shift + wp.vec3(reach)) * inverse_cell_width
        for cx in range(int(wp.floor(low[0])), int(wp.floor(high[0])) + 1):
            for cy in range(int(wp.floor(low[1])), int(wp.floor(high[1])) + 1):
                for cz in range(int(wp.floor(low[2])), int(wp.floor(high[2])) + 1):
                    j = cell_head_in[cell_bucket(cx, cy, cz, dims_x, dims_y, dims_z)]
                    while j >= 0:
                        if j != i:
                            separation = (x_i - position_in[j]) + shift
                            limit = radius_i + particle_radius[j] + skin
                            if wp.dot(separation, separation) < limit * limit:
                                count = insert_sorted(i, count, j, neighbor_out)
                        j = cell_next_in[j]
    # Wall spheres, through each sphere wall's own grid in its t = 0 frame (see contact_forces).
    wall_count = wall_kind.shape[0]
    for w in range(wall_count):
        if wall_kind[w] != WALL_SPHERES:
            continue
        center0 = wall_center_initial[w]
        center = wall_center_in[w]
        rotation = wall_rotation_in[w]
        first = wall_sphere_first[w]
        sphere_reach = radius_i + wall_sphere_max_radius[w] + skin
        for image in range(images):
            shift = periodic_image_shift(image, along, sphere_reach, periodic_axis, periodic_length)
            if image > 0 and wp.length(shift) == 0.0:
                continue
            x_q = x_i + shift
            query = wp.hash_grid_query(wall_sphere_grid[w], world_to_wall(center0, center, rotation, x_q), sphere_reach)
            k = int(0)
            while wp.hash_grid_query_next(query, k):
                s = first + k
                separation = x_q - wall_to_world(center0, center, rotation, wall_sphere_position[s])
                limit = radius_i + wall_sphere_radius[s] + skin
                if wp.dot(separation, separation) < limit * limit:
                    count = insert_sorted(i, count, -(1 + wall_count + s), neighbor_out)
    if count > neighbor_out.shape[0]:
        wp.atomic_max(status_out, STATUS_REQUIRED_NEIGHBORS, count)
        wp.atomic_max(status_out, STATUS_PARTICLE, i)
        wp.atomic_max(status_out, STATUS_HALT, HALT_NEIGHBOR_OVERFLOW)
        count = neighbor_out.shape[0]
    neighbor_count_out[i] = count
    reference_position_out[i] = x_i


@wp.kernel
def count_build(builds_out: wp.array(dtype=wp.int32)):
    """One more build (a statistic for the host: steps per build)."""
    builds_out[0] = builds_out[0] + 1
