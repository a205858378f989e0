"""Periodic boundary: keep every particle inside the periodic cell after each step."""

import warp as wp


@wp.func
def wrap_into_period(x: wp.vec3d, origin: wp.vec3d, axis: wp.vec3d, length: wp.float64):
    """x moved by whole periods so that 0 <= (x - origin) . axis < L; unchanged where space is
    not periodic (L = 0). The integrators' correctors apply it to the new position (so a step
    needs no pass of its own for it, as JAX-MD's shift functions do).

    Only the position moves; velocities, Gear rows and contact springs are unchanged (they are
    the same in every image), and contacts are keyed by particle id, so nothing else notices.
    A grain moves far less than a period per step: the division is taken only by the few that
    crossed an end. In float64, as every centre (``kernels.precision``).
    """
    if length <= wp.float64(0.0):
        return x
    along = wp.dot(x - origin, axis)
    if along >= wp.float64(0.0) and along < length:
        return x
    periods = wp.floor(along / length)
    return x - (periods * length) * axis
