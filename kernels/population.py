"""Grains that enter and leave: which grains cross an outlet, their rows gathered for the record,
fresh rows written for grains that enter, candidate positions tested against the bed.

Host side and order of the launches: ``warpdem/engine/population.py`` (insertion, removal, the
compaction that reuses the reorder's permutation) and ``warpdem/engine/flows.py`` (inflows and
outflows).
"""

import warp as wp

from .periodic import PeriodicBox

wp.set_module_options({"enable_backward": False})

OUTLET_PLANE = wp.constant(0)
"""Removed once the centre is on the outlet's side of a plane: (x - point) . normal > 0."""
OUTLET_BOX = wp.constant(1)
"""Removed once the centre is inside an axis-aligned box [low, high]."""
OUTLET_BELOW = wp.constant(2)
"""Removed once the centre is below a level along -gravity: (x - point) . up < 0."""
OUTSIDE_CYLINDER = wp.constant(3)
"""Flagged once the centre is farther than ``high[0]`` from the axis (``point``, ``direction``):
a grain that escaped the drum's wall (the run stops)."""
LEFT_BY_OUTLET = 0
"""``count_out`` slot of the grains an outlet took (``mark_leaving``)."""
LEFT_BY_ESCAPE = 1
"""``count_out`` slot of the grains that escaped the drum (the run stops)."""


@wp.func
def crossed_outlet(x: wp.vec3d, kind: int, point: wp.vec3d, direction: wp.vec3d, high: wp.vec3d):
    """Whether a centre ``x`` is past one outlet (``OUTLET_*``: plane point and normal, box low =
    ``point`` and ``high``, level point and up direction, cylinder axis and radius ``high[0]``)."""
    if kind == OUTLET_PLANE:
        return wp.dot(x - point, direction) > wp.float64(0.0)
    if kind == OUTLET_BOX:
        return x[0] >= point[0] and x[1] >= point[1] and x[2] >= point[2] and x[0] <= high[0] and \
            x[1] <= high[1] and x[2] <= high[2]
    if kind == OUTLET_BELOW:
        return wp.dot(x - point, direction) < wp.float64(0.0)
    offset = x - point
    radial = offset - direction * wp.dot(offset, direction)
    return wp.dot(radial, radial) > high[0] * high[0]


@wp.kernel
def mark_leaving(
    # inputs
    position_in: wp.array[wp.vec3d],
    outlet_kind_in: wp.array[wp.int32],
    outlet_point_in: wp.array[wp.vec3d],
    outlet_direction_in: wp.array[wp.vec3d],
    outlet_high_in: wp.array[wp.vec3d],
    outlet_escape_in: wp.array[wp.int32],
    # outputs
    leaving_out: wp.array[wp.int32],
    count_out: wp.array[wp.int32],
):
    """Flag grain i with 1 + the first entry of the outlet table its centre is past
    (``leaving_out[i]``), counted in ``count_out[0]`` (an outlet) or ``count_out[1]`` (an entry
    that marks an escape from the drum: ``outlet_escape_in``). One launch for every outlet and
    every escape check of a pass, read back in one copy."""
    i = wp.tid()
    x = position_in[i]
    for e in range(outlet_kind_in.shape[0]):
        if crossed_outlet(x, outlet_kind_in[e], outlet_point_in[e], outlet_direction_in[e], outlet_high_in[e]):
            leaving_out[i] = e + 1
            wp.atomic_add(count_out, outlet_escape_in[e], 1)
            return


LEFT_COLUMNS = 12
"""Columns of a leaving grain's record row (``gather_leaving``): centre (3), velocity (3), spin
(3), radius, material, outlet entry."""


@wp.kernel
def gather_leaving(
    # inputs
    index_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    angular_velocity_in: wp.array[wp.vec3d],
    radius_in: wp.array[wp.float32],
    material_in: wp.array[wp.int32],
    leaving_in: wp.array[wp.int32],
    # outputs
    record_out: wp.array2d[wp.float64],
):
    """Row ``index_in[k]`` of the state into record row k (the grains that leave: one copy to the
    host), with the outlet table's entry that took it (``LEFT_COLUMNS``)."""
    k = wp.tid()
    i = index_in[k]
    x = position_in[i]
    v = velocity_in[i]
    w = angular_velocity_in[i]
    for c in range(3):
        record_out[k, c] = x[c]
        record_out[k, 3 + c] = v[c]
        record_out[k, 6 + c] = w[c]
    record_out[k, 9] = wp.float64(radius_in[i])
    record_out[k, 10] = wp.float64(material_in[i])
    record_out[k, 11] = wp.float64(leaving_in[i] - 1)


@wp.kernel
def blocked_candidates(
    # inputs
    position_in: wp.array[wp.vec3d],
    radius_in: wp.array[wp.float32],
    candidate_in: wp.array[wp.vec4d],
    # scalars
    clearance: wp.float64,
    region_center: wp.vec3d,
    region_reach: wp.float64,
    periodic: PeriodicBox,
    # outputs
    blocked_out: wp.array[wp.int32],
):
    """Grain i against every candidate position: a candidate closer to it than the two radii
    plus ``clearance`` is blocked (its insertion waits). Only grains within ``region_reach`` of
    ``region_center`` (the candidates' bounding sphere, grown by the radii and the clearance)
    loop over the candidates; the rest of the bed returns after one distance (no cell list: the
    lists' cells are a build's scratch)."""
    i = wp.tid()
    x = position_in[i]
    r = wp.float64(radius_in[i])
    near = x - region_center
    if periodic.length > wp.float64(0.0):
        along_near = wp.dot(near, periodic.axis)
        near = near - periodic.axis * (periodic.length * wp.round(along_near / periodic.length))
    if wp.dot(near, near) > (region_reach + r) * (region_reach + r):
        return
    for c in range(candidate_in.shape[0]):
        candidate = candidate_in[c]  # (centre, radius: one copy to the device)
        d = wp.vec3d(candidate[0], candidate[1], candidate[2]) - x
        if periodic.length > wp.float64(0.0):
            along = wp.dot(d, periodic.axis)
            d = d - periodic.axis * (periodic.length * wp.round(along / periodic.length))
        reach = r + candidate[3] + clearance
        if wp.dot(d, d) < reach * reach:
            blocked_out[c] = 1


@wp.kernel
def write_entering(
    # inputs
    rows_in: wp.array2d[wp.float64],
    # scalars
    first: int,
    gravity: wp.vec3,
    # outputs
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3d],
    angular_velocity_out: wp.array[wp.vec3d],
    orientation_out: wp.array[wp.quat],
    radius_out: wp.array[wp.float32],
    material_out: wp.array[wp.int32],
    translational_derivatives_out: wp.array2d[wp.vec3],
    rotational_derivatives_out: wp.array2d[wp.vec3],
    pair_count_out: wp.array[wp.int32],
    stash_count_out: wp.array[wp.int32],
    wall_displacement_out: wp.array2d[wp.vec3],
    wall_touching_out: wp.array2d[wp.uint8],
    wall_near_out: wp.array[wp.uint8],
):
    """Row ``first`` + k of every per-particle array for entering grain k (``rows_in[k]``: centre
    x y z, velocity, angular velocity, radius, material): identity orientation, the Gear rows
    zero but the acceleration (row 0: gravity, a grain enters without contact), no history: an
    empty list row, and an empty stash row (a removal in the same pass left the stash holding
    the history for the next build, which reads every row of it)."""
    k = wp.tid()
    i = first + k
    r = rows_in[k]
    position_out[i] = wp.vec3d(r[0], r[1], r[2])
    velocity_out[i] = wp.vec3d(r[3], r[4], r[5])
    angular_velocity_out[i] = wp.vec3d(r[6], r[7], r[8])
    orientation_out[i] = wp.quat(0.0, 0.0, 0.0, 1.0)
    radius_out[i] = wp.float32(r[9])
    material_out[i] = int(r[10])
    for row in range(translational_derivatives_out.shape[0]):
        translational_derivatives_out[row, i] = wp.vec3(0.0)
        rotational_derivatives_out[row, i] = wp.vec3(0.0)
    if translational_derivatives_out.shape[0] > 0:
        translational_derivatives_out[0, i] = gravity
    pair_count_out[i] = 0
    stash_count_out[i] = 0
    for row in range(wall_displacement_out.shape[0]):
        wall_displacement_out[row, i] = wp.vec3(0.0)
        wall_touching_out[row, i] = wp.uint8(0)
    if wall_near_out.shape[0] > 0:
        wall_near_out[i] = wp.uint8(0)


@wp.kernel
def leaving_indicator(
    # inputs
    leaving_in: wp.array[wp.int32],
    # outputs
    indicator_out: wp.array[wp.int32],
):
    """1 where a grain is flagged to leave (whichever outlet), else 0: what the rows' scan counts."""
    i = wp.tid()
    indicator_out[i] = wp.where(leaving_in[i] != 0, 1, 0)


@wp.kernel
def given_sort_keys(
    # inputs
    keys_in: wp.array[wp.int32],
    # outputs
    keys_out: wp.array[wp.int32],
    values_out: wp.array[wp.int32],
):
    """Each row's sort key as given (its new index; rows that leave share one key past the
    others) and the row itself: a distributed run's rows put in stable-id order at a rebuild."""
    i = wp.tid()
    keys_out[i] = keys_in[i]
    values_out[i] = i


@wp.kernel
def leaving_sort_keys(
    # inputs
    leaving_in: wp.array[wp.int32],
    # outputs
    keys_out: wp.array[wp.int32],
    values_out: wp.array[wp.int32],
):
    """Sort key 1 for a row flagged to leave, 0 for one that stays, and the row itself: a stable
    sort by them keeps the staying rows in their order, the leaving ones after them."""
    i = wp.tid()
    keys_out[i] = wp.where(leaving_in[i] != 0, 1, 0)
    values_out[i] = i


@wp.kernel
def list_leaving(
    # inputs
    leaving_in: wp.array[wp.int32],
    rank_in: wp.array[wp.int32],
    # outputs
    index_out: wp.array[wp.int32],
):
    """The rows flagged to leave, in row order (``rank_in``: the flags' exclusive scan)."""
    i = wp.tid()
    if leaving_in[i] != 0:
        index_out[rank_in[i]] = i
