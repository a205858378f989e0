"""Velocity Verlet, kept beside Gear-5 for comparison (same interface).

State: x, v, omega and, as the one derivative row, the acceleration a (and alpha) of the last
force evaluation. Forces at t + dt are evaluated at

    x^p = x + v dt + a dt^2/2,   v^p = v + a dt,   omega^p = omega + alpha dt

(v^p only matters for dashpots and friction; LAMMPS uses the half-step velocity v + a dt/2
instead), then

    v <- v + (a + a_new) dt/2,   omega <- omega + (alpha + alpha_new) dt/2,   x <- x^p.
"""

import warp as wp

from .evaluation import move_evaluation_to
from .indexing import nonnegative
from .mass import inverse_mass_and_inertia
from .orientation import rotate_orientation
from .periodic import wrap_into_period, PeriodicBox
from .status import flag_non_finite, run_halted, beyond_count

wp.set_module_options({"enable_backward": False})


@wp.func
def verlet_step(v: wp.vec3d, a: wp.vec3, dt: float):
    """x^p - x = v dt + a dt^2/2 (m, float64: v dt in float64, the rest in float32; one function
    for the predictor and the corrector's prediction, so both give the same bits)."""
    return v * wp.float64(dt) + wp.vec3d((0.5 * dt * dt) * a)


@wp.kernel
def verlet_predict(
    # inputs
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    translational_derivatives_in: wp.array2d[wp.vec3],
    angular_velocity_in: wp.array[wp.vec3d],
    rotational_derivatives_in: wp.array2d[wp.vec3],
    status_in: wp.array[wp.int32],
    # scalars
    dt: float,
    periodic: PeriodicBox,
    # outputs (the evaluation state; its position and displacement are read and written)
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
):
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    if run_halted(status_in):
        return
    v = velocity_in[i]
    a = translational_derivatives_in[0, i]
    x_p = position_in[i] + verlet_step(v, a, dt)
    move_evaluation_to(i, x_p, periodic, position_out, displacement_since_build_out)
    velocity_out[i] = wp.vec3(v + wp.vec3d(dt * a))
    angular_velocity_out[i] = wp.vec3(angular_velocity_in[i] + wp.vec3d(dt * rotational_derivatives_in[0, i]))


@wp.kernel
def verlet_correct(
    # model
    particle_radius: wp.array[float],
    particle_material: wp.array[wp.int32],
    material_mass: wp.array[float],
    # inputs
    force_in: wp.array[wp.vec3],
    torque_in: wp.array[wp.vec3],
    # scalars
    gravity: wp.vec3,
    dt: float,
    track_orientation: int,
    periodic: PeriodicBox,
    # outputs (read and written in place)
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3d],
    translational_derivatives_out: wp.array2d[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3d],
    rotational_derivatives_out: wp.array2d[wp.vec3],
    orientation_out: wp.array[wp.quat],
    predicted_position_out: wp.array[wp.vec3d],
    predicted_velocity_out: wp.array[wp.vec3],
    predicted_angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
    prediction_stale_out: wp.array[wp.int32],
    status_out: wp.array[wp.int32],
):
    """The state at t + dt, and the next step's prediction (``prediction_stale_out`` cleared), the
    evaluation's displacement since the list build advanced by its step. x, v and omega are
    float64 (see ``gear5.gear5_correct``). With ``track_orientation`` 0 the orientation
    quaternions are left as they are."""
    i = nonnegative(wp.tid())
    if beyond_count(i, status_out):
        return
    if run_halted(status_out):
        return
    a = translational_derivatives_out[0, i]
    inverse_mass, inverse_inertia = inverse_mass_and_inertia(particle_radius[i], material_mass[particle_material[i]])
    a_new = force_in[i] * inverse_mass + gravity
    v = velocity_out[i]
    x_new = predicted_position_out[i]  # x^p is the new position (the predictor's or the last corrector's)
    v_new = v + wp.vec3d((0.5 * dt) * (a + a_new))
    x_stored = wrap_into_period(x_new, periodic)
    position_out[i] = x_stored
    velocity_out[i] = v_new
    translational_derivatives_out[0, i] = a_new
    b = rotational_derivatives_out[0, i]
    b_new = torque_in[i] * inverse_inertia
    w = angular_velocity_out[i]
    w_new = w + wp.vec3d((0.5 * dt) * (b + b_new))
    angular_velocity_out[i] = w_new
    rotational_derivatives_out[0, i] = b_new
    if track_orientation != 0:
        orientation_out[i] = rotate_orientation(orientation_out[i], wp.vec3(wp.float64(0.5) * (w + w_new)), dt)
    next_step = verlet_step(v_new, a_new, dt)
    predicted_position_out[i] = x_stored + next_step
    predicted_velocity_out[i] = wp.vec3(v_new + wp.vec3d(dt * a_new))
    predicted_angular_velocity_out[i] = wp.vec3(w_new + wp.vec3d(dt * b_new))
    displacement_since_build_out[i] = displacement_since_build_out[i] + wp.vec3(next_step)
    if i == 0:
        prediction_stale_out[0] = 0
    flag_non_finite(i, wp.vec3(x_new), wp.vec3(v_new), wp.vec3(w_new), status_out)
