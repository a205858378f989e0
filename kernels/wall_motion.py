"""Poses of the kinematically driven walls, from the simulated time kept on the device.

The rotation angle omega t and the translation v t are computed in float64 from the float64
clock, so that a drum keeps its exact angle over millions of steps; only the resulting pose is
rounded to float32.
"""

import warp as wp

from .geometry import wall_to_world


@wp.kernel
def update_wall_poses(
    # model
    wall_center_initial: wp.array(dtype=wp.vec3),
    wall_velocity: wp.array(dtype=wp.vec3),
    wall_angular_velocity: wp.array(dtype=wp.vec3),
    # inputs
    time_in: wp.array(dtype=wp.float64),
    # scalars
    time_offset: wp.float64,
    # outputs
    wall_center_out: wp.array(dtype=wp.vec3),
    wall_rotation_out: wp.array(dtype=wp.quat),
):
    """Pose of wall w at time ``time_in[0] + time_offset`` (s): centre c(t) (m), rotation q(t)."""
    w = wp.tid()
    t = time_in[0] + time_offset
    c0 = wall_center_initial[w]
    v = wall_velocity[w]
    omega = wall_angular_velocity[w]
    cx = wp.float64(c0[0]) + wp.float64(v[0]) * t
    cy = wp.float64(c0[1]) + wp.float64(v[1]) * t
    cz = wp.float64(c0[2]) + wp.float64(v[2]) * t
    wall_center_out[w] = wp.vec3(wp.float32(cx), wp.float32(cy), wp.float32(cz))

    rate = wp.sqrt(wp.float64(omega[0]) * wp.float64(omega[0]) + wp.float64(omega[1]) * wp.float64(omega[1]) + wp.float64(omega[2]) * wp.float64(omega[2]))
    rotation = wp.quat_identity()
    if rate > wp.float64(0.0):
        two_pi = wp.float64(6.283185307179586)
        angle = rate * t
        angle = angle - two_pi * wp.floor(angle / two_pi)
        half = wp.float64(0.5) * angle
        s = wp.sin(half) / rate
        rotation = wp.quat(
            wp.float32(wp.float64(omega[0]) * s),
            wp.float32(wp.float64(omega[1]) * s),
            wp.float32(wp.float64(omega[2]) * s),
            wp.float32(wp.cos(half)),
        )
    wall_rotation_out[w] = rotation


@wp.kernel
def wall_sphere_world_positions(
    # model
    wall_sphere_position: wp.array(dtype=wp.vec3),
    wall_sphere_wall: wp.array(dtype=wp.int32),
    wall_center_initial: wp.array(dtype=wp.vec3),
    # inputs
    wall_center_in: wp.array(dtype=wp.vec3),
    wall_rotation_in: wp.array(dtype=wp.quat),
    # outputs
    position_out: wp.array(dtype=wp.vec3),
):
    """Current world positions (m) of all wall spheres (for output; forces query in the wall frame)."""
    s = wp.tid()
    w = wall_sphere_wall[s]
    position_out[s] = wall_to_world(wall_center_initial[w], wall_center_in[w], wall_rotation_in[w], wall_sphere_position[s])
