"""Orientation quaternions advanced from the angular velocity."""

import warp as wp


@wp.func
def rotate_orientation(orientation: wp.quat, angular_velocity: wp.vec3, dt: float):
    """q <- exp(omega dt / 2) q, renormalised: the rotation by |omega| dt about omega (world frame).

    For a step angle theta = |omega| dt below 0.1 rad (every resolved contact: theta is about
    1e-3 there), sin(theta/2)/theta and cos(theta/2) come from their series to theta^4 (error
    below theta^6/46080 < 3e-11, under float32's resolution) instead of a square root and two
    trigonometric calls, which made this the costliest part of the corrector."""
    rotation = angular_velocity * dt
    theta2 = wp.dot(rotation, rotation)
    if theta2 < 0.01:
        sine_over_theta = 0.5 - theta2 * (1.0 / 48.0) + theta2 * theta2 * (1.0 / 3840.0)
        cosine = 1.0 - theta2 * 0.125 + theta2 * theta2 * (1.0 / 384.0)
        step = wp.quat(rotation[0] * sine_over_theta, rotation[1] * sine_over_theta, rotation[2] * sine_over_theta,
                       cosine)
        turned = step * orientation
        # Renormalised by one Newton step for 1/|q| about 1: q stays within float32 round-off
        # of unit length every step, so the step's error (its deviation squared) is nil, and the
        # square root and division of a full normalisation go.
        return turned * (1.5 - 0.5 * wp.dot(turned, turned))
    rate = wp.length(angular_velocity)
    step = wp.quat_from_axis_angle(angular_velocity / rate, rate * dt)
    return wp.normalize(step * orientation)
