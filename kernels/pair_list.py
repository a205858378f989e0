"""Half Verlet lists with the contacts' history: which pairs may touch, and their springs.

Pair list. Particle i owns an entry for every particle j > i (by index; a reorder by cell
re-keys the entries, ``kernels/reorder.py``) and every wall sphere s whose surface lies within
``skin`` of i's at the build (distance < R_i + R_j + skin, periodic images included), so each
pair is listed once. An entry holds the
partner's contact key (``kernels/contact_forces.py``), the pair's tangential spring xi (seen
from i) and whether it touched at the last force evaluation; the contact stage updates both in
place. While no particle and no wall sphere has moved more than skin / 2 from where it was at
the build, no pair outside the list can touch. Rows are variable-length: row i is
``[pair_first[i], pair_first[i] + pair_count[i])`` of one array of ``capacity`` entries, its
start handed out by an atomic counter at the build (so memory follows the real number of
candidates, about 4 per grain in a settled bed, not the worst case), its entries sorted by key:
the contact stage then meets a particle's contacts in the same order whatever the list holds
beyond the touching pairs, so results do not depend on when the lists were built.

A rebuild, all kernels (no sort, no allocation, no host decision): each takes the rebuild flag
(``rebuild_in``) and returns at once while it is down, so a step launches the build's kernels
every time and a CUDA graph needs no conditional node for it (``NeighborList.gated_build``;
on the CPU they run in ``wp.capture_if``'s branch instead). ``begin_build`` zeroes the
cursors; ``kernels.history_stash.stash_contacts`` copies the touching entries (key, xi) into a
compact stash; particles are binned into a linked cell list (``kernels.cells``: ``reset_cells``,
``bin_particles``); ``count_neighbors`` counts each row and takes its place;
``fill_neighbors`` writes the sorted keys and takes each key's spring back from the stash. On
the CPU one thread sorts the particles by cell (``kernels.cells.sort_particles_serial``) and builds the rows
in one pass (``build_neighbors_serial``); ``end_build`` counts the build and lowers the flag.
Wall spheres are found through each sphere wall's static hash grid. Each particle also records
which plane and cylinder walls are within the skin (``mark_near_walls``). The list check
(``kernels.list_check``) raises the rebuild flag.

Overflow. If the stash or the entries run out, the build halts the run (``status``) with the
total it needed; the host grows the arrays and redoes the step. The live list is untouched
until ``count_neighbors`` succeeds for every row; once rows were handed out the stash holds all
history, and the host keeps it (``stash_kept``) for the redo.
"""

import warp as wp

from .cells import CellGrid, next_wrapped, wrapped
from .contact_forces import NEAR_WALL_BITS
from .geometry import WALL_CYLINDER, WALL_PLANE, WALL_SPHERES, analytic_wall_contact, wall_to_world, world_to_wall
from .indexing import nonnegative
from .periodic import PeriodicBox, periodic_image_shift
from .status import HALT_NEIGHBOR_OVERFLOW, STATUS_HALT, STATUS_PARTICLE, STATUS_REQUIRED_NEIGHBORS, run_halted, \
    beyond_count, STATUS_COUNT
from .wall_sphere_cells import WallSpheres, cell_span, wrapped_cell

wp.set_module_options({"enable_backward": False})


@wp.func
def halt_for_entries(status_out: wp.array[wp.int32], required: int, particle: int):
    """Halt the run: the pair list needs ``required`` entries in all (found at ``particle``'s row)."""
    wp.atomic_max(status_out, STATUS_REQUIRED_NEIGHBORS, required)
    wp.atomic_max(status_out, STATUS_PARTICLE, particle)
    wp.atomic_max(status_out, STATUS_HALT, HALT_NEIGHBOR_OVERFLOW)


LINKED_CELLS = wp.constant(0)
"""Cell list layout of ``reset_cells`` + ``bin_particles``: head and next, per bucket a linked list."""


SORTED_CELLS = wp.constant(1)
"""Cell list layout of ``sort_particles_serial``: bucket ends and the particles sorted by bucket."""


@wp.func
def insert_sorted(first: int, count: int, room: int, key: int, pair_key_out: wp.array[wp.int32]):
    """Put ``key`` into the row's first ``count`` entries (ascending) if the row has room; the new count."""
    if count < room:
        slot = first + count
        while slot > first:
            before = pair_key_out[slot - 1]
            if before < key:
                break
            pair_key_out[slot] = before
            slot = slot - 1
        pair_key_out[slot] = key
    return count + 1


@wp.func
def candidate_limit(radius_i: float, radius_j: float, skin: float):
    """R_i + R_j + skin (m) in float64: the distance within which a pair is listed."""
    return wp.float64(radius_i) + wp.float64(radius_j) + wp.float64(skin)


@wp.func
def take_candidate(
    j: int,
    x_i: wp.vec3d,
    shift: wp.vec3d,
    radius_i: float,
    skin: float,
    fill: int,
    first: int,
    count: int,
    room: int,
    particle_radius: wp.array[float],
    position_in: wp.array[wp.vec3d],
    pair_key_out: wp.array[wp.int32],
):
    """Count particle j (and with ``fill`` insert it into the row) if its surface is within the
    skin of i's (at x_i moved by the periodic image's ``shift``). ``surely_listed`` repeats this
    arithmetic in this order: (x_i - x_j) + shift."""
    separation = (x_i - position_in[j]) + shift
    limit = candidate_limit(radius_i, particle_radius[j], skin)
    if wp.dot(separation, separation) < limit * limit:
        if fill != 0:
            return insert_sorted(first, count, room, j, pair_key_out)
        return count + 1
    return count


@wp.func
def periodic_images(x: wp.vec3d, periodic: PeriodicBox):
    """How many images a search from x tries (1, or 3 where space is periodic: x itself and a
    period either way, see ``periodic_image_shift``) and x's coordinate along the periodic axis (m)."""
    if periodic.length > wp.float64(0.0):
        return int(3), wp.dot(x - periodic.origin, periodic.axis)
    return int(1), wp.float64(0.0)


@wp.func
def list_candidates(
    i: int,
    fill: int,
    first: int,
    room: int,
    particle_radius: wp.array[float],
    wall_kind: wp.array[wp.int32],
    wall_center_initial: wp.array[wp.vec3d],
    wall_spheres: WallSpheres,
    cell_head_in: wp.array[wp.int32],
    cell_next_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    grid: CellGrid,
    max_particle_radius: float,
    skin: float,
    periodic: PeriodicBox,
    cell_layout: int,
    pair_key_out: wp.array[wp.int32],
):
    """The number of i's candidates: particles j > i and wall spheres s within R_i + R_j + skin
    (through one periodic image at most: the period is more than twice the reach). With ``fill``
    it also writes their keys (j; wall sphere s: -(1 + W + s)), sorted, into the ``room`` entries
    from ``first`` on. ``cell_layout``: LINKED_CELLS (``cell_head_in``/``cell_next_in`` are head
    and next) or SORTED_CELLS (bucket ends and sorted particles)."""
    x_i = position_in[i]
    radius_i = particle_radius[i]
    images, along = periodic_images(x_i, periodic)
    count = int(0)
    reach = candidate_limit(radius_i, max_particle_radius, skin)
    for image in range(images):
        shift = periodic_image_shift(image, along, reach, periodic)
        if image > 0 and wp.dot(shift, shift) == wp.float64(0.0):
            continue
        # The cells the sphere of radius ``reach`` around x_i + shift overlaps (at most 3 per axis:
        # cells are as wide as the largest reach).
        low = (x_i + shift - wp.vec3d(reach)) * grid.inverse_width
        high = (x_i + shift + wp.vec3d(reach)) * grid.inverse_width
        low_x = int(wp.floor(low[0]))
        low_y = int(wp.floor(low[1]))
        low_z = int(wp.floor(low[2]))
        # Bucket coordinates stepped along with the cells: three integer divisions per search
        # instead of six per cell (``cell_bucket``), which were most of the CPU's build time.
        by_low = wrapped(low_y, grid.dims_y)
        bz_low = wrapped(low_z, grid.dims_z)
        bx = wrapped(low_x, grid.dims_x)
        for cx in range(low_x, int(wp.floor(high[0])) + 1):
            by = by_low
            for cy in range(low_y, int(wp.floor(high[1])) + 1):
                bz = bz_low
                for cz in range(low_z, int(wp.floor(high[2])) + 1):
                    bucket = (bx * grid.dims_y + by) * grid.dims_z + bz
                    bz = next_wrapped(bz, grid.dims_z)
                    if cell_layout == SORTED_CELLS:
                        # Ascending ids: walk down from the bucket's end to the first j <= i.
                        k = cell_head_in[bucket] - 1
                        bucket_start = int(0)
                        if bucket > 0:
                            bucket_start = cell_head_in[bucket - 1]
                        while k >= bucket_start:
                            j = cell_next_in[k]
                            if j <= i:
                                break
                            count = take_candidate(j, x_i, shift, radius_i, skin, fill, first, count, room,
                                                   particle_radius, position_in, pair_key_out)
                            k = k - 1
                    else:
                        j = cell_head_in[bucket]
                        while j >= 0:
                            if j > i:  # each pair once, on its lower id
                                count = take_candidate(j, x_i, shift, radius_i, skin, fill, first, count, room,
                                                       particle_radius, position_in, pair_key_out)
                            j = cell_next_in[j]
                by = next_wrapped(by, grid.dims_y)
            bx = next_wrapped(bx, grid.dims_x)
    # Wall spheres, through each sphere wall's cell table in its t = 0 frame (see contact_forces).
    wall_count = wall_kind.shape[0]
    for w in range(wall_count):
        if wall_kind[w] != WALL_SPHERES:
            continue
        center0 = wall_center_initial[w]
        center = wall_center_in[w]
        rotation = wall_rotation_in[w]
        sphere_reach = candidate_limit(radius_i, wall_spheres.max_radius[w], skin)
        origin = wall_spheres.cells.origin[w]
        inverse_width = wall_spheres.cells.inverse_width[w]
        dims = wall_spheres.cells.dims[w]
        first_bucket = wall_spheres.cells.first_bucket[w]
        for image in range(images):
            shift = periodic_image_shift(image, along, sphere_reach, periodic)
            if image > 0 and wp.dot(shift, shift) == wp.float64(0.0):
                continue
            x_q = x_i + shift
            q = world_to_wall(center0, center, rotation, x_q)
            low_x, cells_x = cell_span(q[0] - sphere_reach, q[0] + sphere_reach, origin[0], inverse_width, dims[0])
            low_y, cells_y = cell_span(q[1] - sphere_reach, q[1] + sphere_reach, origin[1], inverse_width, dims[1])
            low_z, cells_z = cell_span(q[2] - sphere_reach, q[2] + sphere_reach, origin[2], inverse_width, dims[2])
            for cx in range(low_x, low_x + cells_x):
                bx = wrapped_cell(cx, dims[0])
                for cy in range(low_y, low_y + cells_y):
                    by = wrapped_cell(cy, dims[1])
                    for cz in range(low_z, low_z + cells_z):
                        bucket = first_bucket + (bx * dims[1] + by) * dims[2] + wrapped_cell(cz, dims[2])
                        for k in range(wall_spheres.cells.bucket_start[bucket], wall_spheres.cells.bucket_start[bucket + 1]):
                            s = wall_spheres.cells.spheres[k]
                            separation = x_q - wall_to_world(center0, center, rotation, wall_spheres.position[s])
                            limit = candidate_limit(radius_i, wall_spheres.radius[s], skin)
                            if wp.dot(separation, separation) < limit * limit:
                                if fill != 0:
                                    count = insert_sorted(first, count, room, -(1 + wall_count + s), pair_key_out)
                                else:
                                    count = count + 1
    return count


@wp.func
def surely_listed(
    i: int,
    key: int,
    particle_radius: wp.array[float],
    wall_kind: wp.array[wp.int32],
    wall_center_initial: wp.array[wp.vec3d],
    wall_spheres: WallSpheres,
    position_in: wp.array[wp.vec3d],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    max_particle_radius: float,
    skin: float,
    periodic: PeriodicBox,
):
    """Whether ``list_candidates`` finds partner ``key`` of i, with a margin of 1e-6 of the
    distance limit (the same images and arithmetic; the margin leaves no round-off case where this
    says yes and the search says no). A touching pair it does not surely find gets an entry of
    its own, so that a contact that broke at this build still gets its switch-off corrected."""
    x_i = position_in[i]
    radius_i = particle_radius[i]
    images, along = periodic_images(x_i, periodic)
    wall_count = wall_kind.shape[0]
    partner = wp.vec3d(wp.float64(0.0))
    reach = wp.float64(0.0)
    limit = wp.float64(0.0)
    if key >= 0:
        partner = position_in[key]
        reach = candidate_limit(radius_i, max_particle_radius, skin)
        limit = candidate_limit(radius_i, particle_radius[key], skin)
    else:
        s = -key - 1 - wall_count
        w = wall_spheres.wall[s]
        partner = wall_to_world(wall_center_initial[w], wall_center_in[w], wall_rotation_in[w], wall_spheres.position[s])
        reach = candidate_limit(radius_i, wall_spheres.max_radius[w], skin)
        limit = candidate_limit(radius_i, wall_spheres.radius[s], skin)
    limit = limit * wp.float64(1.0 - 1.0e-6)
    found = bool(False)
    for image in range(images):
        shift = periodic_image_shift(image, along, reach, periodic)
        if image > 0 and wp.dot(shift, shift) == wp.float64(0.0):
            continue
        # (as the search writes it: far from the origin, another order would round differently)
        separation = wp.vec3d(wp.float64(0.0))
        if key >= 0:
            separation = (x_i - partner) + shift
        else:
            separation = (x_i + shift) - partner
        if wp.dot(separation, separation) < limit * limit:
            found = True
    return found


@wp.func
def complete_row(
    first: int,
    room: int,
    count: int,
    stash_start: int,
    stash_count: int,
    stash_key_in: wp.array[wp.int32],
    stash_displacement_in: wp.array[wp.vec3],
    stash_rolling_in: wp.array[wp.vec3],
    pair_key_out: wp.array[wp.int32],
    pair_displacement_out: wp.array[wp.vec3],
    pair_rolling_out: wp.array[wp.vec3],
    pair_touching_out: wp.array[wp.uint8],
):
    """Finish a row whose ``count`` searched keys are sorted in its ``room`` entries from
    ``first``: add the stashed touching pairs the search did not find, then give every entry its
    spring and touching flag from the stash (a pair not in the stash did not touch: xi = 0). A
    touching pair is always a candidate again (it was within contact distance a step ago), so no
    history is lost. Returns the row's length, which may exceed ``room`` (then only ``room``
    entries were written)."""
    # Touching pairs the search did not find (they separated by more than the skin within a
    # step, or a skin of 0): listed once more, so that their switch-off is corrected.
    stash_end = stash_start + stash_count
    for stashed in range(stash_start, stash_end):
        key = stash_key_in[stashed]
        listed = bool(False)
        for e in range(first, first + wp.min(count, room)):
            if pair_key_out[e] == key:
                listed = True
        if not listed:
            count = insert_sorted(first, count, room, key, pair_key_out)
    # Both the row and the stash ascend by key: one forward walk.
    stashed = stash_start
    for e in range(first, first + wp.min(count, room)):
        key = pair_key_out[e]
        while stashed < stash_end:
            if stash_key_in[stashed] >= key:
                break
            stashed = stashed + 1
        xi = wp.vec3(0.0)
        rolling = wp.vec3(0.0)
        touching = wp.uint8(0)
        if stashed < stash_end:
            if stash_key_in[stashed] == key:
                xi = stash_displacement_in[stashed]
                if stash_rolling_in.shape[0] > 0:
                    rolling = stash_rolling_in[stashed]
                touching = wp.uint8(1)
                stashed = stashed + 1
        pair_displacement_out[e] = xi
        if pair_rolling_out.shape[0] > 0:
            pair_rolling_out[e] = rolling
        pair_touching_out[e] = touching
    return count


@wp.kernel
def count_neighbors(
    # model
    particle_radius: wp.array[float],
    wall_kind: wp.array[wp.int32],
    wall_center_initial: wp.array[wp.vec3d],
    wall_spheres: WallSpheres,
    # inputs
    rebuild_in: wp.array[wp.int32],
    cell_head_in: wp.array[wp.int32],
    cell_next_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    stash_count_in: wp.array[wp.int32],
    stash_first_in: wp.array[wp.int32],
    stash_key_in: wp.array[wp.int32],
    # scalars
    grid: CellGrid,
    max_particle_radius: float,
    skin: float,
    periodic: PeriodicBox,
    # outputs
    cursor_out: wp.array[wp.int32],
    pair_count_out: wp.array[wp.int32],
    pair_first_out: wp.array[wp.int32],
    pair_key_out: wp.array[wp.int32],
    displacement_since_build_out: wp.array[wp.vec3],
    status_out: wp.array[wp.int32],
):
    """Row i's length and start (from ``cursor_out[0]``), and i's displacement since the build
    zeroed (the list is valid around ``position_in``). Runs only on a complete stash (it overwrites the live rows); too few entries halt with
    the total needed (every row still adds to it, as in ``stash_contacts``)."""
    if rebuild_in[0] == 0:
        return
    i = nonnegative(wp.tid())
    if beyond_count(i, status_out):
        return
    code = status_out[STATUS_HALT]
    if code != 0 and code != HALT_NEIGHBOR_OVERFLOW:
        return
    count = list_candidates(i, 0, 0, 0, particle_radius, wall_kind, wall_center_initial, wall_spheres,
                            cell_head_in, cell_next_in, position_in, wall_center_in, wall_rotation_in,
                            grid, max_particle_radius, skin, periodic, LINKED_CELLS, pair_key_out)
    for stashed in range(stash_first_in[i], stash_first_in[i] + stash_count_in[i]):
        if not surely_listed(i, stash_key_in[stashed], particle_radius, wall_kind, wall_center_initial,
                             wall_spheres,
                             position_in, wall_center_in, wall_rotation_in, max_particle_radius, skin,
                             periodic):
            count = count + 1  # room for a touching pair the search may not find
    first = wp.atomic_add(cursor_out, 0, count)
    if first + count > pair_key_out.shape[0]:
        halt_for_entries(status_out, first + count, i)
    pair_count_out[i] = count
    pair_first_out[i] = first
    displacement_since_build_out[i] = wp.vec3(0.0)


@wp.kernel
def fill_neighbors(
    # model
    particle_radius: wp.array[float],
    wall_kind: wp.array[wp.int32],
    wall_center_initial: wp.array[wp.vec3d],
    wall_spheres: WallSpheres,
    # inputs
    rebuild_in: wp.array[wp.int32],
    cell_head_in: wp.array[wp.int32],
    cell_next_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    pair_first_in: wp.array[wp.int32],
    stash_count_in: wp.array[wp.int32],
    stash_first_in: wp.array[wp.int32],
    stash_key_in: wp.array[wp.int32],
    stash_displacement_in: wp.array[wp.vec3],
    stash_rolling_in: wp.array[wp.vec3],
    status_in: wp.array[wp.int32],
    # scalars
    grid: CellGrid,
    max_particle_radius: float,
    skin: float,
    periodic: PeriodicBox,
    # outputs (``pair_count`` holds the room ``count_neighbors`` gave each row on entry)
    pair_count_out: wp.array[wp.int32],
    pair_key_out: wp.array[wp.int32],
    pair_displacement_out: wp.array[wp.vec3],
    pair_rolling_out: wp.array[wp.vec3],
    pair_touching_out: wp.array[wp.uint8],
):
    """Row i's keys, sorted, each with its spring and touching flag from the stash
    (``complete_row``)."""
    if rebuild_in[0] == 0:
        return
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    if run_halted(status_in):
        return
    first = pair_first_in[i]
    room = pair_count_out[i]
    count = list_candidates(i, 1, first, room, particle_radius, wall_kind, wall_center_initial, wall_spheres,
                            cell_head_in, cell_next_in, position_in, wall_center_in, wall_rotation_in,
                            grid, max_particle_radius, skin, periodic, LINKED_CELLS, pair_key_out)
    count = complete_row(first, room, count, stash_first_in[i], stash_count_in[i], stash_key_in,
                         stash_displacement_in, stash_rolling_in, pair_key_out, pair_displacement_out,
                         pair_rolling_out, pair_touching_out)
    pair_count_out[i] = wp.min(count, room)


@wp.kernel
def build_neighbors_serial(
    # model
    particle_radius: wp.array[float],
    wall_kind: wp.array[wp.int32],
    wall_center_initial: wp.array[wp.vec3d],
    wall_spheres: WallSpheres,
    # inputs
    cell_head_in: wp.array[wp.int32],
    cell_next_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    stash_count_in: wp.array[wp.int32],
    stash_first_in: wp.array[wp.int32],
    stash_key_in: wp.array[wp.int32],
    stash_displacement_in: wp.array[wp.vec3],
    stash_rolling_in: wp.array[wp.vec3],
    # scalars
    grid: CellGrid,
    max_particle_radius: float,
    skin: float,
    periodic: PeriodicBox,
    # outputs
    cursor_out: wp.array[wp.int32],
    pair_count_out: wp.array[wp.int32],
    pair_first_out: wp.array[wp.int32],
    pair_key_out: wp.array[wp.int32],
    pair_displacement_out: wp.array[wp.vec3],
    pair_rolling_out: wp.array[wp.vec3],
    pair_touching_out: wp.array[wp.uint8],
    displacement_since_build_out: wp.array[wp.vec3],
    status_out: wp.array[wp.int32],
):
    """``count_neighbors`` and ``fill_neighbors`` in one pass over the cells of
    ``sort_particles_serial`` (``cell_head_in``: bucket ends, ``cell_next_in``: sorted
    particles), for a launch of ONE thread that builds every row in turn (the CPU: its backend
    runs threads one after another anyway, so one thread loses nothing, and each row can start
    where the previous one ended: the cell search runs once instead of twice). Same rows, same
    order; too few entries halt with the total needed, as ``count_neighbors`` does."""
    code = status_out[STATUS_HALT]
    if code != 0 and code != HALT_NEIGHBOR_OVERFLOW:
        return
    capacity = pair_key_out.shape[0]
    first = int(0)
    for i in range(status_out[STATUS_COUNT]):  # (the particles now: rows past them are free capacity)
        room = wp.max(capacity - first, 0)
        count = list_candidates(i, 1, first, room, particle_radius, wall_kind, wall_center_initial, wall_spheres,
                                cell_head_in, cell_next_in, position_in, wall_center_in, wall_rotation_in,
                                grid, max_particle_radius, skin,
                                periodic, SORTED_CELLS, pair_key_out)
        count = complete_row(first, room, count, stash_first_in[i], stash_count_in[i], stash_key_in,
                             stash_displacement_in, stash_rolling_in, pair_key_out, pair_displacement_out,
                             pair_rolling_out, pair_touching_out)
        if count > room:
            halt_for_entries(status_out, first + count, i)
        pair_count_out[i] = wp.min(count, room)
        pair_first_out[i] = first
        displacement_since_build_out[i] = wp.vec3(0.0)
        first = first + count
    cursor_out[0] = first


@wp.kernel
def begin_build(
    # inputs
    rebuild_in: wp.array[wp.int32],
    # outputs
    cursor_out: wp.array[wp.int32],
    wall_reach_out: wp.array[float],
):
    """Zero the build's entry cursors and the walls' reach (``mark_near_walls`` raises them)."""
    if rebuild_in[0] == 0:
        return
    t = wp.tid()
    if t < cursor_out.shape[0]:
        cursor_out[t] = 0
    if t < wall_reach_out.shape[0]:
        wall_reach_out[t] = 0.0


@wp.kernel
def end_build(
    # outputs
    rebuild_out: wp.array[wp.int32],
    stash_kept_out: wp.array[wp.int32],
    builds_out: wp.array[wp.int32],
    checks_since_build_out: wp.array[wp.int32],
):
    """Count a build (a statistic for the host: steps per build) and lower the flags. (A build
    that halted is redone from the start: the host raises ``rebuild`` again.)"""
    if rebuild_out[0] != 0:
        builds_out[0] = builds_out[0] + 1
        rebuild_out[0] = 0
        stash_kept_out[0] = 0
        checks_since_build_out[0] = 0


@wp.kernel
def mark_near_walls(
    # model
    particle_radius: wp.array[float],
    wall_kind: wp.array[wp.int32],
    wall_radius: wp.array[wp.float64],
    wall_side: wp.array[float],
    wall_history_row: wp.array[wp.int32],
    # inputs
    rebuild_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    wall_point_in: wp.array[wp.vec3d],
    wall_direction_in: wp.array[wp.vec3d],
    wall_touching_in: wp.array2d[wp.uint8],
    status_in: wp.array[wp.int32],
    # scalars
    skin: float,
    # outputs
    wall_near_out: wp.array[wp.uint8],
    wall_reach_out: wp.array[float],
):
    """Bit r of ``wall_near_out[i]``: particle i's surface is within ``skin`` of the analytic wall
    of history row r (< NEAR_WALL_BITS), or it touched that wall at the last force evaluation
    (so that a contact that broke gets its switch-off corrected). The contact stage tries only
    those walls (and every wall of a later row); most grains of a drum are far from its wall.
    Also the farthest particle from each wall's point (``wall_reach_out``, zeroed before)."""
    if rebuild_in[0] == 0:
        return
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    x = position_in[i]
    radius = particle_radius[i]
    near = int(0)
    for w in range(wall_kind.shape[0]):
        kind = wall_kind[w]
        if kind != WALL_PLANE and kind != WALL_CYLINDER:
            continue
        point = wall_point_in[w]
        wp.atomic_max(wall_reach_out, w, wp.float32(wp.length(x - point)))
        row = wall_history_row[w]
        if row >= NEAR_WALL_BITS:
            continue
        overlap, normal = analytic_wall_contact(kind, point, wall_direction_in[w], wall_radius[w], wall_side[w], x,
                                                radius)
        if overlap > -skin or wall_touching_in[row, i] != wp.uint8(0):
            near = near | (1 << row)
    wall_near_out[i] = wp.uint8(near)


@wp.kernel
def store_wall_reference(
    # inputs
    rebuild_in: wp.array[wp.int32],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    wall_point_in: wp.array[wp.vec3d],
    wall_direction_in: wp.array[wp.vec3d],
    # outputs
    reference_wall_center_out: wp.array[wp.vec3d],
    reference_wall_rotation_out: wp.array[wp.quatd],
    reference_wall_point_out: wp.array[wp.vec3d],
    reference_wall_direction_out: wp.array[wp.vec3d],
):
    """The wall poses the new lists are valid around."""
    if rebuild_in[0] == 0:
        return
    w = wp.tid()
    reference_wall_center_out[w] = wall_center_in[w]
    reference_wall_rotation_out[w] = wall_rotation_in[w]
    reference_wall_point_out[w] = wall_point_in[w]
    reference_wall_direction_out[w] = wall_direction_in[w]
