"""Checks of a scene before it runs (initial overlaps)."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def largest_initial_overlap(
    # model
    grid: wp.uint64,
    other_position: wp.array[wp.vec3d],
    other_radius: wp.array[wp.float64],
    # inputs
    position_in: wp.array[wp.vec3],
    position_exact_in: wp.array[wp.vec3d],
    radius_in: wp.array[wp.float64],
    # scalars
    search_radius: float,
    same_set: int,
    touching_fraction: wp.float64,
    # outputs
    partner_out: wp.array[wp.int32],
    overlap_out: wp.array[wp.float64],
    count_out: wp.array[wp.int32],
):
    """For each sphere: the partner (index into ``other_*``) it overlaps by the largest fraction
    of the smaller radius, or -1; that overlap (m); and how many partners it overlaps by more
    than ``touching_fraction`` of the smaller radius (less is a touching placement's rounding).

    Candidates come from the float32 grid searched with a radius widened by the caller (for the
    grid's rounding too); the overlap itself is computed in float64 from the positions as given.
    """
    i = wp.tid()
    best = int(-1)
    best_overlap = wp.float64(0.0)
    best_fraction = wp.float64(0.0)
    count = int(0)
    x = position_exact_in[i]
    r = radius_in[i]
    query = wp.hash_grid_query(grid, position_in[i], search_radius)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if same_set != 0 and j == i:
            continue
        overlap = r + other_radius[j] - wp.length(x - other_position[j])
        fraction = overlap / wp.min(r, other_radius[j])
        if fraction > touching_fraction:
            count = count + 1
            if fraction > best_fraction:
                best_fraction = fraction
                best_overlap = overlap
                best = j
    partner_out[i] = best
    overlap_out[i] = best_overlap
    count_out[i] = count
