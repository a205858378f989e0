"""Contact geometry of a sphere against its partners, and rigid wall kinematics.

Every contact is described by the same four quantities, whatever the partner:
``normal`` (unit vector from the partner into particle i), ``overlap`` h (m, > 0 when touching),
``lever_arm`` d_ci = -(R_i - h/2) n (m, from i's centre to the contact point, the middle of the
overlap region) and the partner's material velocity at the contact point (m/s).

A wall moves rigidly: its reference frame maps a point X0 given at t = 0 to
``c(t) + q(t) (X0 - c0)`` with c(t) = c0 + v t and q(t) the rotation by omega t about the axis
through c(t); the velocity of wall material at a point x is ``v + omega x (x - c(t))``.
"""

import warp as wp

WALL_PLANE = wp.constant(0)
"""Infinite plane through ``point`` with unit ``direction`` pointing into the particles' side."""
WALL_CYLINDER = wp.constant(1)
"""Infinite circular cylinder (``point`` on its axis, unit axis ``direction``, ``radius``)."""
WALL_SPHERES = wp.constant(2)
"""A rigid set of kinematic wall spheres (infinite mass), searched through their own hash grid."""


@wp.func
def arm_length(radius: float, overlap: float):
    """|d_ci| = R_i - h/2: from the centre of particle i to the contact point (m)."""
    return radius - 0.5 * overlap


@wp.func
def lever_arm(normal: wp.vec3, radius: float, overlap: float):
    """d_ci = -(R_i - h/2) n: from the centre of particle i to the contact point (m)."""
    return -arm_length(radius, overlap) * normal


@wp.func
def rigid_point_velocity(linear_velocity: wp.vec3, angular_velocity: wp.vec3, center: wp.vec3, point: wp.vec3):
    """Velocity (m/s) at ``point`` of a body moving with v and omega about ``center``."""
    return linear_velocity + wp.cross(angular_velocity, point - center)


@wp.func
def wall_to_world(center_initial: wp.vec3, center: wp.vec3, rotation: wp.quat, point_initial: wp.vec3):
    """Current position of a wall point given at t = 0 (m)."""
    return center + wp.quat_rotate(rotation, point_initial - center_initial)


@wp.func
def world_to_wall(center_initial: wp.vec3, center: wp.vec3, rotation: wp.quat, point: wp.vec3):
    """Where a world point sits in the wall's t = 0 frame (m)."""
    return center_initial + wp.quat_rotate_inv(rotation, point - center)


@wp.func
def plane_contact(point: wp.vec3, unit_normal: wp.vec3, x: wp.vec3, radius: float):
    """Overlap (m) and normal of a sphere against a plane; the plane is a solid half-space."""
    distance = wp.dot(x - point, unit_normal)
    return radius - distance, unit_normal


@wp.func
def cylinder_contact(axis_point: wp.vec3, unit_axis: wp.vec3, cylinder_radius: float, side: float, x: wp.vec3, radius: float):
    """Overlap (m) and normal of a sphere against a cylinder.

    ``side`` = +1: particles inside (the seed's drum, a cylinder of "negative radius"; the solid is
    everything outside the cylinder); -1: particles outside (a solid rod).
    """
    offset = x - axis_point
    radial = offset - wp.dot(offset, unit_axis) * unit_axis
    rho = wp.length(radial)
    overlap = radius - side * (cylinder_radius - rho)
    normal = wp.vec3(0.0)
    if rho > 0.0:
        normal = radial * (-side / rho)  # one division, not three
    else:
        overlap = float(-1.0)  # on the axis the normal is undefined; no cylinder that small
    return overlap, normal
