"""Velocity Verlet, kept beside Gear-5 for comparison (same interface).

State: x, v, omega and, as the one derivative row, the acceleration a (and alpha) of the last
force evaluation. Forces at t + dt are evaluated at

    x^p = x + v dt + a dt^2/2,   v^p = v + a dt,   omega^p = omega + alpha dt

(v^p only matters for dashpots and friction; LAMMPS uses the half-step velocity v + a dt/2
instead), then

    v <- v + (a + a_new) dt/2,   omega <- omega + (alpha + alpha_new) dt/2,   x <- x^p.
"""

import warp as wp

from .orientation import rotate_orientation
from .periodic import wrap_into_period
from .status import flag_non_finite, run_halted


@wp.kernel
def verlet_predict(
    # inputs
    position_in: wp.array(dtype=wp.vec3),
    velocity_in: wp.array(dtype=wp.vec3),
    translational_derivatives_in: wp.array2d(dtype=wp.vec3),
    angular_velocity_in: wp.array(dtype=wp.vec3),
    rotational_derivatives_in: wp.array2d(dtype=wp.vec3),
    status_in: wp.array(dtype=wp.int32),
    # scalars
    dt: float,
    # outputs
    position_out: wp.array(dtype=wp.vec3),
    velocity_out: wp.array(dtype=wp.vec3),
    angular_velocity_out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    if run_halted(status_in):
        return
    a = translational_derivatives_in[0, i]
    position_out[i] = position_in[i] + dt * velocity_in[i] + (0.5 * dt * dt) * a
    velocity_out[i] = velocity_in[i] + dt * a
    angular_velocity_out[i] = angular_velocity_in[i] + dt * rotational_derivatives_in[0, i]


@wp.kernel
def verlet_correct(
    # model
    particle_mass: wp.array(dtype=float),
    particle_inertia: wp.array(dtype=float),
    # inputs
    force_in: wp.array(dtype=wp.vec3),
    torque_in: wp.array(dtype=wp.vec3),
    # scalars
    gravity: wp.vec3,
    dt: float,
    periodic_origin: wp.vec3,
    periodic_axis: wp.vec3,
    periodic_length: float,
    # outputs (read and written in place)
    position: wp.array(dtype=wp.vec3),
    velocity: wp.array(dtype=wp.vec3),
    translational_derivatives: wp.array2d(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    rotational_derivatives: wp.array2d(dtype=wp.vec3),
    orientation: wp.array(dtype=wp.quat),
    status: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    if run_halted(status):
        return
    a = translational_derivatives[0, i]
    a_new = force_in[i] / particle_mass[i] + gravity
    v = velocity[i]
    x_new = position[i] + dt * v + (0.5 * dt * dt) * a
    v_new = v + (0.5 * dt) * (a + a_new)
    position[i] = wrap_into_period(x_new, periodic_origin, periodic_axis, periodic_length)
    velocity[i] = v_new
    translational_derivatives[0, i] = a_new
    b = rotational_derivatives[0, i]
    b_new = torque_in[i] / particle_inertia[i]
    w = angular_velocity[i]
    w_new = w + (0.5 * dt) * (b + b_new)
    angular_velocity[i] = w_new
    rotational_derivatives[0, i] = b_new
    orientation[i] = rotate_orientation(orientation[i], 0.5 * (w + w_new), dt)
    flag_non_finite(i, x_new, v_new, w_new, status)
