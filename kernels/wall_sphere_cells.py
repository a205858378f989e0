"""Static cell tables of the sphere walls: each wall's spheres binned once, in its t = 0 frame.

A sphere wall moves rigidly, so its spheres never change cells in the wall's own frame: the
model bins them once (``warpdem.engine.model.wall_sphere_cells``) and the list build queries the table
around a grain mapped into that frame (``pair_list.list_candidates``). Cells are as wide as
a grain's and a wall sphere's largest radii together; cell (cx, cy, cz) lies in bucket
(cx mod dx, cy mod dy, cz mod dz) of the wall's ``dims``, as the particles' cell list does. In
float64 throughout (``kernels.precision``), and 4 bytes per bucket and per sphere: Warp's hash
grid, used before, held float32 points and 56 bytes per sphere.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.struct
class WallSphereCells:
    """The cell tables of all sphere walls (arrays per wall: W; per bucket; per sphere: S)."""

    origin: wp.array[wp.vec3d]
    """Corner of each wall's cell (0, 0, 0) in its t = 0 frame, m (W,)."""
    inverse_width: wp.array[wp.float64]
    """1 / cell width of each wall's table, 1/m (W,)."""
    dims: wp.array[wp.vec3i]
    """Buckets of each wall's table per axis (W,)."""
    first_bucket: wp.array[wp.int32]
    """Each wall's first entry in ``bucket_start`` (W,)."""
    bucket_start: wp.array[wp.int32]
    """Where each bucket's spheres begin in ``spheres``; each wall's block of buckets is followed
    by one entry holding its end (buckets + W,)."""
    spheres: wp.array[wp.int32]
    """Wall-sphere indices (global, as in the model's wall-sphere arrays), by wall, then by
    bucket (S,)."""


@wp.struct
class WallSpheres:
    """The wall spheres of all sphere walls (``Model.wall_spheres``), in each wall's t = 0 frame:
    centres, radii and wall of each sphere (S,), each wall's largest sphere radius (W,), and the
    walls' cell tables."""

    position: wp.array[wp.vec3d]
    """Centre at t = 0, m (S,)."""
    radius: wp.array[float]
    """Radius, m (S,)."""
    wall: wp.array[wp.int32]
    """The wall each sphere belongs to (S,)."""
    max_radius: wp.array[float]
    """Largest sphere radius of each wall, m (W; 0 for other walls)."""
    cells: WallSphereCells


@wp.func
def cell_span(low: wp.float64, high: wp.float64, origin: wp.float64, inverse_width: wp.float64, dims: int):
    """The first cell and the number of cells an interval [low, high] (m) overlaps along one
    axis, at most ``dims`` (so that no bucket is visited twice)."""
    first = int(wp.floor((low - origin) * inverse_width))
    last = int(wp.floor((high - origin) * inverse_width))
    return first, wp.min(last - first + 1, dims)


@wp.func
def wrapped_cell(c: int, dims: int):
    """Cell coordinate c modulo ``dims`` (>= 1), in [0, dims)."""
    return ((c % dims) + dims) % dims
