"""Semi-implicit (symplectic) Euler, kept for comparison (same interface).

Forces are evaluated at the current state (x, v, omega) at time t, then

    v <- v + a dt,   x <- x + v_new dt,   omega <- omega + alpha dt.
"""

import warp as wp

from .indexing import nonnegative
from .mass import inverse_mass_and_inertia
from .orientation import rotate_orientation
from .periodic import wrap_into_period
from .precision import advanced
from .status import flag_non_finite, run_halted


@wp.kernel
def euler_predict(
    # inputs
    position_in: wp.array(dtype=wp.vec3d),
    velocity_in: wp.array(dtype=wp.vec3),
    translational_derivatives_in: wp.array2d(dtype=wp.vec3),
    angular_velocity_in: wp.array(dtype=wp.vec3),
    rotational_derivatives_in: wp.array2d(dtype=wp.vec3),
    status_in: wp.array(dtype=wp.int32),
    # scalars
    dt: float,
    # outputs
    position_out: wp.array(dtype=wp.vec3d),
    velocity_out: wp.array(dtype=wp.vec3),
    angular_velocity_out: wp.array(dtype=wp.vec3),
):
    i = nonnegative(wp.tid())
    if run_halted(status_in):
        return
    position_out[i] = position_in[i]
    velocity_out[i] = velocity_in[i]
    angular_velocity_out[i] = angular_velocity_in[i]


@wp.kernel
def euler_correct(
    # model
    particle_radius: wp.array(dtype=float),
    particle_material: wp.array(dtype=wp.int32),
    material_mass: wp.array(dtype=float),
    # inputs
    force_in: wp.array(dtype=wp.vec3),
    torque_in: wp.array(dtype=wp.vec3),
    # scalars
    gravity: wp.vec3,
    dt: float,
    track_orientation: int,
    periodic_origin: wp.vec3d,
    periodic_axis: wp.vec3d,
    periodic_length: wp.float64,
    # outputs (read and written in place)
    position: wp.array(dtype=wp.vec3d),
    velocity: wp.array(dtype=wp.vec3),
    translational_derivatives: wp.array2d(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    rotational_derivatives: wp.array2d(dtype=wp.vec3),
    orientation: wp.array(dtype=wp.quat),
    predicted_position: wp.array(dtype=wp.vec3d),
    predicted_velocity: wp.array(dtype=wp.vec3),
    predicted_angular_velocity: wp.array(dtype=wp.vec3),
    prediction_stale: wp.array(dtype=wp.int32),
    status: wp.array(dtype=wp.int32),
):
    """The state at t + dt, also written as the next step's evaluation state (forces are taken at
    the state itself; ``prediction_stale`` cleared). With ``track_orientation`` 0 the
    orientation quaternions are left as they are."""
    i = nonnegative(wp.tid())
    if run_halted(status):
        return
    inverse_mass, inverse_inertia = inverse_mass_and_inertia(particle_radius[i], material_mass[particle_material[i]])
    v_new = velocity[i] + dt * (force_in[i] * inverse_mass + gravity)
    x_new = advanced(position[i], dt * v_new)
    w_new = angular_velocity[i] + dt * (torque_in[i] * inverse_inertia)
    x_stored = wrap_into_period(x_new, periodic_origin, periodic_axis, periodic_length)
    velocity[i] = v_new
    position[i] = x_stored
    angular_velocity[i] = w_new
    if track_orientation != 0:
        orientation[i] = rotate_orientation(orientation[i], w_new, dt)
    predicted_position[i] = x_stored
    predicted_velocity[i] = v_new
    predicted_angular_velocity[i] = w_new
    if i == 0:
        prediction_stale[0] = 0
    flag_non_finite(i, wp.vec3(x_new), v_new, w_new, status)
