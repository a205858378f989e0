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


@wp.func
def pair_contact_velocity(normal: wp.vec3, overlap: float, radius_i: float, radius_j: float,
                          v_i: wp.vec3, w_i: wp.vec3, v_j: wp.vec3, w_j: wp.vec3):
    """Contact-point relative velocity v_ci - v_cj (m/s) of two spheres along the normal n_ij.

    Both lever arms lie along n (d_i = -a_i n, d_j = a_j n with a = R - h/2), so
    v_ci - v_cj = v_i - v_j - (a_i w_i + a_j w_j) x n: one cross product instead of two."""
    arm_i = arm_length(radius_i, overlap)
    arm_j = arm_length(radius_j, overlap)
    return (v_i - v_j) - wp.cross(arm_i * w_i + arm_j * w_j, normal)


@wp.func
def wall_contact_velocity(normal: wp.vec3, overlap: float, radius_i: float, arm_from_wall_center: wp.vec3,
                          v_i: wp.vec3, w_i: wp.vec3, wall_v: wp.vec3, wall_omega: wp.vec3):
    """Contact-point velocity of particle i relative to the wall material there (m/s);
    ``arm_from_wall_center``: i's centre less the wall's centre (m, formed in float64)."""
    d_i = lever_arm(normal, radius_i, overlap)
    return (v_i + wp.cross(w_i, d_i)) - rigid_point_velocity(wall_v, wall_omega, arm_from_wall_center + d_i)


@wp.func
def analytic_wall_contact(kind: int, point: wp.vec3d, direction: wp.vec3d, cylinder_radius: wp.float64, side: float,
                          x: wp.vec3d, radius: float):
    """Overlap (m) and normal of a sphere against a plane or cylinder wall posed at (point, direction)."""
    if kind == WALL_PLANE:
        return plane_contact(point, direction, x, radius)
    if kind == WALL_CYLINDER:
        return cylinder_contact(point, direction, cylinder_radius, side, x, radius)
    return float(-1.0e30), wp.vec3(0.0)


@wp.func
def analytic_wall_apart(kind: int, point: wp.vec3d, direction: wp.vec3d, cylinder_radius: wp.float64, side: float,
                        x: wp.vec3d, radius: float):
    """Whether a sphere is surely apart from a cylinder wall, by squared distances only (most
    grains of a drum are far from its wall; the exact test needs a square root and divisions).
    Planes are cheap anyway: False, the exact test decides."""
    if kind != WALL_CYLINDER:
        return False
    offset = x - point
    radial = offset - wp.dot(offset, direction) * direction
    rho_squared = wp.dot(radial, radial)
    if side > 0.0:  # inside: apart while rho < R - r
        free = cylinder_radius - wp.float64(radius)
        return free > wp.float64(0.0) and rho_squared < free * free
    reach = cylinder_radius + wp.float64(radius)  # outside a rod: apart while rho > R + r
    return rho_squared > reach * reach
