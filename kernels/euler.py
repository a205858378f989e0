"""Semi-implicit (symplectic) Euler, kept for comparison (same interface).

Forces are evaluated at the current state (x, v, omega) at time t, then

    v <- v + a dt,   x <- x + v_new dt,   omega <- omega + alpha dt.
"""

import warp as wp

from .evaluation import evaluate_at_state
from .indexing import nonnegative
from .mass import inverse_mass_and_inertia
from .orientation import rotate_orientation
from .periodic import wrap_into_period, PeriodicBox
from .status import flag_non_finite, run_halted, beyond_count

wp.set_module_options({"enable_backward": False})


@wp.kernel
def euler_predict(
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
    evaluate_at_state(i, position_in, velocity_in, angular_velocity_in, periodic, position_out,
                      velocity_out, angular_velocity_out, displacement_since_build_out)


@wp.kernel
def euler_correct(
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
    translational_derivatives: wp.array2d[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3d],
    rotational_derivatives: wp.array2d[wp.vec3],
    orientation_out: wp.array[wp.quat],
    predicted_position_out: wp.array[wp.vec3d],
    predicted_velocity_out: wp.array[wp.vec3],
    predicted_angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
    prediction_stale_out: wp.array[wp.int32],
    status_out: wp.array[wp.int32],
):
    """The state at t + dt, also written as the next step's evaluation state (forces are taken at
    the state itself; ``prediction_stale_out`` cleared), the evaluation's displacement since the list
    build advanced by the step. x, v and omega are float64 (see ``gear5.gear5_correct``). With
    ``track_orientation`` 0 the orientation quaternions are left as they are."""
    i = nonnegative(wp.tid())
    if beyond_count(i, status_out):
        return
    if run_halted(status_out):
        return
    inverse_mass, inverse_inertia = inverse_mass_and_inertia(particle_radius[i], material_mass[particle_material[i]])
    v_new = velocity_out[i] + wp.vec3d(dt * (force_in[i] * inverse_mass + gravity))
    step = v_new * wp.float64(dt)
    x_new = position_out[i] + step
    w_new = angular_velocity_out[i] + wp.vec3d(dt * (torque_in[i] * inverse_inertia))
    x_stored = wrap_into_period(x_new, periodic)
    velocity_out[i] = v_new
    position_out[i] = x_stored
    angular_velocity_out[i] = w_new
    if track_orientation != 0:
        orientation_out[i] = rotate_orientation(orientation_out[i], wp.vec3(w_new), dt)
    predicted_position_out[i] = x_stored
    predicted_velocity_out[i] = wp.vec3(v_new)
    predicted_angular_velocity_out[i] = wp.vec3(w_new)
    displacement_since_build_out[i] = displacement_since_build_out[i] + wp.vec3(step)
    if i == 0:
        prediction_stale_out[0] = 0
    flag_non_finite(i, wp.vec3(x_new), wp.vec3(v_new), wp.vec3(w_new), status_out)
