"""Periodic boundary: every particle kept inside the periodic cell, separations by their shortest image."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.struct
class PeriodicBox:
    """The periodic boundary (``Model.periodic``): the cell starts at ``origin`` (m) and repeats
    every ``length`` (m) along the unit ``axis``; length 0: space is not periodic. float64, as
    every centre (``kernels.precision``)."""

    origin: wp.vec3d
    axis: wp.vec3d
    length: wp.float64


@wp.func
def wrap_into_period(x: wp.vec3d, periodic: PeriodicBox):
    """x moved by whole periods so that 0 <= (x - origin) . axis < L; unchanged where space is
    not periodic (L = 0). The integrators' correctors apply it to the new position (so a step
    needs no pass of its own for it, as JAX-MD's shift functions do).

    Only the position moves; velocities, Gear rows and contact springs are unchanged (they are
    the same in every image), and contacts are keyed by particle id, so nothing else notices.
    A grain moves far less than a period per step: the division is taken only by the few that
    crossed an end. In float64, as every centre (``kernels.precision``).
    """
    length = periodic.length
    if length <= wp.float64(0.0):
        return x
    along = wp.dot(x - periodic.origin, periodic.axis)
    if along >= wp.float64(0.0) and along < length:
        return x
    periods = wp.floor(along / length)
    return x - (periods * length) * periodic.axis


@wp.func
def periodic_image_shift(image: int, along: wp.float64, query_radius: wp.float64, periodic: PeriodicBox):
    """Shift (m) from x_i to the image it searches from: image 0 none; 1: +L axis when i is
    within the query radius of the lower end; 2: -L axis near the upper end; else zero (skip)."""
    if image == 1 and along < query_radius:
        return periodic.length * periodic.axis
    if image == 2 and along > periodic.length - query_radius:
        return -periodic.length * periodic.axis
    return wp.vec3d(wp.float64(0.0))


@wp.func
def minimum_image(separation: wp.vec3d, periodic: PeriodicBox):
    """The separation (m) moved by a period along ``axis`` to its shortest image; unchanged where
    space is not periodic (length 0). For separations within 1.5 periods along the axis, as all
    are here (positions are wrapped into the period): two compares instead of the division and
    rounding of the general case, which were a tenth of the contact stage on the CPU. In
    float64 (``kernels.precision``)."""
    length = periodic.length
    if length <= wp.float64(0.0):
        return separation
    axis = periodic.axis
    along = wp.dot(separation, axis)
    half = wp.float64(0.5) * length
    if along >= half:
        return separation - length * axis
    if along <= -half:
        return separation + length * axis
    return separation
