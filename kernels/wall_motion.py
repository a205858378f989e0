"""Poses of the kinematically driven walls, from the simulated time kept on the device.

A wall's motion is a sequence of segments (a drum at rest while the bed settles, then turning):
each holds a velocity v and angular velocity omega from a start time t_s and start pose
(c_s, q_s), kept in float64 in the ``State``. The rotation angle omega (t - t_s) and the
translation v (t - t_s) are computed in float64 from the float64 clock, so that a drum keeps its
exact angle over millions of steps. The poses stay float64 on the device, as every centre
(``kernels.precision``): a drum's wall spheres 0.1 m from its axis, turned by a float32
quaternion, would sit 1e-8 m off, the size of a stiff contact's overlap.
"""

import warp as wp

from .geometry import wall_to_world
from .wall_sphere_cells import WallSpheres

wp.set_module_options({"enable_backward": False})


@wp.func
def rotation_about(omega: wp.vec3d, elapsed: wp.float64):
    """Unit quaternion (x, y, z, w) in float64 of the rotation by |omega| elapsed about omega."""
    rate = wp.sqrt(wp.dot(omega, omega))
    if rate == wp.float64(0.0):
        return wp.vec4d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
    two_pi = wp.float64(6.283185307179586)
    angle = rate * elapsed
    angle = angle - two_pi * wp.floor(angle / two_pi)
    half = wp.float64(0.5) * angle
    s = wp.sin(half) / rate
    return wp.vec4d(omega[0] * s, omega[1] * s, omega[2] * s, wp.cos(half))


@wp.func
def quat_product(a: wp.vec4d, b: wp.vec4d):
    """Hamilton product a b of float64 quaternions stored as (x, y, z, w)."""
    return wp.vec4d(
        a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
        a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
        a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
        a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
    )


@wp.func
def wall_pose(
    velocity: wp.vec3,
    angular_velocity: wp.vec3,
    start_time: wp.float64,
    start_center: wp.vec3d,
    start_rotation: wp.vec4d,
    t: wp.float64,
):
    """Centre (m) and rotation of a wall at time t (s), in float64:

        c(t) = c_s + v (t - t_s),     q(t) = R(omega (t - t_s)) q_s

    for the motion (v, omega) that began at t_s with pose (c_s, q_s).
    """
    elapsed = t - start_time
    v = wp.vec3d(wp.float64(velocity[0]), wp.float64(velocity[1]), wp.float64(velocity[2]))
    omega = wp.vec3d(wp.float64(angular_velocity[0]), wp.float64(angular_velocity[1]), wp.float64(angular_velocity[2]))
    center = start_center + v * elapsed
    rotation = quat_product(rotation_about(omega, elapsed), start_rotation)
    return center, rotation / wp.length(rotation)


@wp.kernel
def update_wall_poses(
    # model
    wall_center_initial: wp.array[wp.vec3d],
    wall_point: wp.array[wp.vec3d],
    wall_direction: wp.array[wp.vec3d],
    # inputs
    wall_velocity_in: wp.array[wp.vec3],
    wall_angular_velocity_in: wp.array[wp.vec3],
    wall_start_time_in: wp.array[wp.float64],
    wall_start_center_in: wp.array[wp.vec3d],
    wall_start_rotation_in: wp.array[wp.vec4d],
    time_in: wp.array[wp.float64],
    # scalars
    time_offset: wp.float64,
    # outputs
    wall_center_out: wp.array[wp.vec3d],
    wall_rotation_out: wp.array[wp.quatd],
    wall_point_out: wp.array[wp.vec3d],
    wall_direction_out: wp.array[wp.vec3d],
):
    """Pose of wall w at time ``time_in[0] + time_offset`` (s): centre c(t) (m), rotation q(t),
    and where that pose puts the wall's point (m) and direction (a plane's normal, a cylinder's
    axis), so that the contact stage does not rotate them once per particle."""
    w = wp.tid()
    center, rotation = wall_pose(wall_velocity_in[w], wall_angular_velocity_in[w], wall_start_time_in[w],
                                 wall_start_center_in[w], wall_start_rotation_in[w], time_in[0] + time_offset)
    q = wp.quatd(rotation[0], rotation[1], rotation[2], rotation[3])
    wall_center_out[w] = center
    wall_rotation_out[w] = q
    wall_point_out[w] = wall_to_world(wall_center_initial[w], center, q, wall_point[w])
    wall_direction_out[w] = wp.quat_rotate(q, wall_direction[w])


@wp.kernel
def change_wall_motion(
    # inputs
    time_in: wp.array[wp.float64],
    # scalars
    wall: int,
    velocity: wp.vec3,
    angular_velocity: wp.vec3,
    # outputs (read and written)
    wall_velocity_out: wp.array[wp.vec3],
    wall_angular_velocity_out: wp.array[wp.vec3],
    wall_start_time_out: wp.array[wp.float64],
    wall_start_center_out: wp.array[wp.vec3d],
    wall_start_rotation_out: wp.array[wp.vec4d],
):
    """From now on (t = time_in[0]) wall ``wall`` moves with (velocity, angular_velocity), starting
    from the pose its old motion has reached, so that its path is continuous."""
    t = time_in[0]
    center, rotation = wall_pose(wall_velocity_out[wall], wall_angular_velocity_out[wall], wall_start_time_out[wall],
                                 wall_start_center_out[wall], wall_start_rotation_out[wall], t)
    wall_start_time_out[wall] = t
    wall_start_center_out[wall] = center
    wall_start_rotation_out[wall] = rotation
    wall_velocity_out[wall] = velocity
    wall_angular_velocity_out[wall] = angular_velocity


@wp.kernel
def wall_sphere_world_positions(
    # model
    wall_spheres: WallSpheres,
    wall_center_initial: wp.array[wp.vec3d],
    # inputs
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    # outputs
    position_out: wp.array[wp.vec3d],
):
    """Current world positions (m) of all wall spheres (for output; forces query in the wall frame)."""
    s = wp.tid()
    w = wall_spheres.wall[s]
    position_out[s] = wall_to_world(wall_center_initial[w], wall_center_in[w], wall_rotation_in[w], wall_spheres.position[s])
