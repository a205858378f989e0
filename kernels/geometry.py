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

wp.set_module_options({"enable_backward": False})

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
def rigid_point_velocity(linear_velocity: wp.vec3, angular_velocity: wp.vec3, arm: wp.vec3):
    """Velocity (m/s) of a body moving with v and omega about a centre, at the point ``arm`` (m)
    from that centre (the difference taken in float64 by the caller: see ``kernels.precision``)."""
    return linear_velocity + wp.cross(angular_velocity, arm)


@wp.func
def wall_to_world(center_initial: wp.vec3d, center: wp.vec3d, rotation: wp.quatd, point_initial: wp.vec3d):
    """Current position of a wall point given at t = 0 (m, float64)."""
    return center + wp.quat_rotate(rotation, point_initial - center_initial)


@wp.func
def world_to_wall(center_initial: wp.vec3d, center: wp.vec3d, rotation: wp.quatd, point: wp.vec3d):
    """Where a world point sits in the wall's t = 0 frame (m, float64)."""
    return center_initial + wp.quat_rotate_inv(rotation, point - center)


@wp.func
def plane_contact(point: wp.vec3d, unit_normal: wp.vec3d, x: wp.vec3d, radius: float):
    """Overlap (m) and normal of a sphere against a plane; the plane is a solid half-space. The
    distance is taken in float64 and only the overlap rounded (``kernels.precision``)."""
    distance = wp.dot(x - point, unit_normal)
    return wp.float32(wp.float64(radius) - distance), wp.vec3(unit_normal)


@wp.func
def cylinder_contact(axis_point: wp.vec3d, unit_axis: wp.vec3d, cylinder_radius: wp.float64, side: float,
                     x: wp.vec3d, radius: float):
    """Overlap (m) and normal of a sphere against a cylinder, in float64 until the overlap is
    rounded (a drum's radius of 0.1 m in float32 is 7e-9 m coarse, a contact's overlap 1e-8 m).

    ``side`` = +1: particles inside (the seed's drum, a cylinder of "negative radius"; the solid is
    everything outside the cylinder); -1: particles outside (a solid rod).
    """
    offset = x - axis_point
    radial = offset - wp.dot(offset, unit_axis) * unit_axis
    rho = wp.length(radial)
    overlap = wp.float32(wp.float64(radius) - wp.float64(side) * (cylinder_radius - rho))
    normal = wp.vec3(0.0)
    if rho > wp.float64(0.0):
        normal = wp.vec3(radial * (wp.float64(-side) / rho))  # one division, not three
    else:
        overlap = float(-1.0)  # on the axis the normal is undefined; no cylinder that small
    return overlap, normal
