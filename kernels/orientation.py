"""Orientation quaternions advanced from the angular velocity."""

import warp as wp


@wp.func
def rotate_orientation(orientation: wp.quat, angular_velocity: wp.vec3, dt: float):
    """q <- exp(omega dt / 2) q, renormalised: the exact rotation by |omega| dt about omega (world frame)."""
    rate = wp.length(angular_velocity)
    if rate > 0.0:
        step = wp.quat_from_axis_angle(angular_velocity / rate, rate * dt)
        orientation = step * orientation
    return wp.normalize(orientation)
