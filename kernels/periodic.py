"""Periodic boundary: keep every particle inside the periodic cell after each step."""

import warp as wp


@wp.kernel
def wrap_positions(
    # scalars
    origin: wp.vec3,
    axis: wp.vec3,
    length: float,
    # outputs (read and written in place)
    position: wp.array(dtype=wp.vec3),
):
    """x <- x - floor(((x - origin) . axis) / L) L axis, so that 0 <= (x - origin) . axis < L.

    Only the position moves; velocities, Gear rows and contact springs are unchanged (they are
    the same in every image), and contacts are keyed by particle id, so nothing else notices.
    """
    i = wp.tid()
    x = position[i]
    periods = wp.floor(wp.dot(x - origin, axis) / length)
    if periods != 0.0:
        position[i] = x - (periods * length) * axis
