"""The particles' cell list of a list build: cells as wide as the largest query distance.

Cell (cx, cy, cz) lies in bucket (cx mod dims_x, cy mod dims_y, cz mod dims_z) of the grid
(``CellGrid``). On CUDA the particles are binned into a linked list (``reset_cells``,
``bin_particles``); on the CPU one thread sorts them by cell (``sort_particles_serial``), so
that the serial build (``kernels.pair_list.build_neighbors_serial``) searches each row once.
"""

import warp as wp

from .indexing import nonnegative
from .status import STATUS_COUNT, beyond_count

wp.set_module_options({"enable_backward": False})


@wp.struct
class CellGrid:
    """The particles' cell list of a build: cells ``1 / inverse_width`` wide (m), cell (cx, cy, cz)
    in bucket (cx mod dims_x, cy mod dims_y, cz mod dims_z)."""

    inverse_width: wp.float64
    dims_x: int
    dims_y: int
    dims_z: int


@wp.func
def wrapped(c: int, dims: int):
    """Cell coordinate c modulo the table's dimension along its axis, in [0, dims)."""
    return ((c % dims) + dims) % dims


@wp.func
def next_wrapped(b: int, dims: int):
    """The next bucket coordinate along an axis (b + 1 modulo dims, without a division)."""
    if b + 1 == dims:
        return 0
    return b + 1


@wp.func
def cell_bucket(cx: int, cy: int, cz: int, grid: CellGrid):
    """Bucket of cell (cx, cy, cz): the cell coordinates modulo the table's dimensions (each at
    least 3, so that the 3 x 3 x 3 cells around a point are 27 distinct buckets)."""
    bx = wrapped(cx, grid.dims_x)
    by = wrapped(cy, grid.dims_y)
    bz = wrapped(cz, grid.dims_z)
    return (bx * grid.dims_y + by) * grid.dims_z + bz


@wp.func
def position_bucket(x: wp.vec3d, grid: CellGrid):
    """Bucket of the cell that holds position x (m)."""
    c = x * grid.inverse_width
    return cell_bucket(int(wp.floor(c[0])), int(wp.floor(c[1])), int(wp.floor(c[2])), grid)


@wp.kernel
def reset_cells(
    # inputs
    rebuild_in: wp.array[wp.int32],
    # outputs
    cell_head_out: wp.array[wp.int32],
):
    """Empty every bucket of the cell list."""
    if rebuild_in[0] == 0:
        return
    cell_head_out[wp.tid()] = -1


@wp.kernel
def bin_particles(
    # inputs
    rebuild_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    status_in: wp.array[wp.int32],
    # scalars
    grid: CellGrid,
    # outputs
    cell_head_out: wp.array[wp.int32],
    cell_next_out: wp.array[wp.int32],
):
    """Link particle i into its cell's list (the order within a cell depends on the atomics, but
    the neighbour lists are sorted, so nothing downstream sees it)."""
    if rebuild_in[0] == 0:
        return
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    bucket = position_bucket(position_in[i], grid)
    cell_next_out[i] = wp.atomic_exch(cell_head_out, bucket, i)


@wp.kernel
def sort_particles_serial(
    # inputs
    position_in: wp.array[wp.vec3d],
    status_in: wp.array[wp.int32],
    # scalars
    grid: CellGrid,
    # outputs
    cell_end_out: wp.array[wp.int32],
    cell_particles_out: wp.array[wp.int32],
):
    """The cell list as a counting sort, for a launch of ONE thread (the CPU): the particles of
    bucket b are ``cell_particles_out[cell_end_out[b - 1] : cell_end_out[b]]`` (from 0 for
    b = 0), in ascending id. Against the linked list of ``bin_particles`` (whose pointer chasing
    bounds the CPU's search) a bucket is read in order, and the search stops at the first id
    below its own (``SORTED_CELLS``)."""
    buckets = cell_end_out.shape[0]
    for b in range(buckets):
        cell_end_out[b] = 0
    count = status_in[STATUS_COUNT]  # (the particles now: rows past them are free capacity)
    for i in range(count):
        b = position_bucket(position_in[i], grid)
        cell_end_out[b] = cell_end_out[b] + 1
    start = int(0)
    for b in range(buckets):  # each bucket's start, advanced to its end by the scatter below
        in_bucket = cell_end_out[b]
        cell_end_out[b] = start
        start = start + in_bucket
    for i in range(count):  # (the bucket found again: no scratch array for it)
        b = position_bucket(position_in[i], grid)
        cell_particles_out[cell_end_out[b]] = i
        cell_end_out[b] = cell_end_out[b] + 1
