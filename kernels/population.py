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


@wp.kernel
def mark_leaving(
    # inputs
    position_in: wp.array[wp.vec3d],
    # scalars
    kind: int,
    point: wp.vec3d,
    direction: wp.vec3d,
    high: wp.vec3d,
    # outputs
    leaving_out: wp.array[wp.int32],
    count_out: wp.array[wp.int32],
):
    """Flag grain i (``leaving_out[i] = 1``, counted once in ``count_out[0]``) if its centre crossed
    this outlet (``OUTLET_*``: plane point and normal, box low = ``point`` and ``high``, level
    point and up direction). A grain already flagged by another outlet keeps its flag and count."""
    i = wp.tid()
    if leaving_out[i] != 0:
        return
    x = position_in[i]
    crossed = False
    if kind == OUTLET_PLANE:
        crossed = wp.dot(x - point, direction) > wp.float64(0.0)
    elif kind == OUTLET_BOX:
        crossed = x[0] >= point[0] and x[1] >= point[1] and x[2] >= point[2] and x[0] <= high[0] and \
            x[1] <= high[1] and x[2] <= high[2]
    elif kind == OUTLET_BELOW:
        crossed = wp.dot(x - point, direction) < wp.float64(0.0)
    else:
        offset = x - point
        radial = offset - direction * wp.dot(offset, direction)
        crossed = wp.dot(radial, radial) > high[0] * high[0]
    if crossed:
        leaving_out[i] = 1
        wp.atomic_add(count_out, 0, 1)


@wp.kernel
def gather_leaving(
    # inputs
    index_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    angular_velocity_in: wp.array[wp.vec3d],
    # outputs
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3d],
    angular_velocity_out: wp.array[wp.vec3d],
):
    """Row ``index_in[k]`` of the state into slot k (the record of the grains that leave)."""
    k = wp.tid()
    i = index_in[k]
    position_out[k] = position_in[i]
    velocity_out[k] = velocity_in[i]
    angular_velocity_out[k] = angular_velocity_in[i]


@wp.kernel
def blocked_candidates(
    # inputs
    position_in: wp.array[wp.vec3d],
    radius_in: wp.array[wp.float32],
    candidate_in: wp.array[wp.vec3d],
    candidate_radius_in: wp.array[wp.float64],
    # scalars
    clearance: wp.float64,
    periodic: PeriodicBox,
    # outputs
    blocked_out: wp.array[wp.int32],
):
    """Grain i against every candidate position: a candidate closer to it than the two radii
    plus ``clearance`` is blocked (its insertion waits). Brute force over the few candidates of
    one insertion (tens), so O(N x candidates), no cell list (the lists' cells are a build's
    scratch)."""
    i = wp.tid()
    x = position_in[i]
    r = wp.float64(radius_in[i])
    for c in range(candidate_in.shape[0]):
        d = candidate_in[c] - x
        if periodic.length > wp.float64(0.0):
            along = wp.dot(d, periodic.axis)
            d = d - periodic.axis * (periodic.length * wp.round(along / periodic.length))
        reach = r + candidate_radius_in[c] + clearance
        if wp.dot(d, d) < reach * reach:
            blocked_out[c] = 1


@wp.kernel
def clear_rows(
    # scalars
    first: int,
    # outputs
    pair_count_out: wp.array[wp.int32],
):
    """Empty list rows for the grains that enter at ``first`` + i (they have no history)."""
    i = wp.tid()
    pair_count_out[first + i] = 0


@wp.kernel
def row_numbers(
    # outputs
    index_out: wp.array[wp.int32],
):
    """``index_out[i] = i`` (the sort's values: a removal's permutation)."""
    i = wp.tid()
    index_out[i] = i


@wp.kernel
def gather_sizes(
    # inputs
    index_in: wp.array[wp.int32],
    radius_in: wp.array[wp.float32],
    material_in: wp.array[wp.int32],
    # outputs
    radius_out: wp.array[wp.float32],
    material_out: wp.array[wp.int32],
):
    """Radius and material of row ``index_in[k]`` into slot k (the record of the grains that leave)."""
    k = wp.tid()
    i = index_in[k]
    radius_out[k] = radius_in[i]
    material_out[k] = material_in[i]
