"""Gear predictor-corrector with 6 values (5th order) for translation and rotation.

Allen & Tildesley, *Computer Simulation of Liquids* (1987), Appendix E; Gear (1971); the seed's
Table 7.1. The state keeps the derivatives unscaled (SI units) so that it does not depend on
dt: position x, velocity v, and ``translational_derivatives`` = (a, da/dt, d2a/dt2, d3a/dt3);
angular velocity omega (the first derivative of the angular coordinate) and
``rotational_derivatives`` = (alpha, dalpha/dt, d2alpha/dt2, d3alpha/dt3).

In the scaled (Nordsieck) form y_k = dt^k/k! d^k r/dt^k the scheme reads

    predict:  y_k^p = sum_{j>=k} C(j, k) y_j                  (Taylor series)
    evaluate: forces at the predicted state (x^p, v^p, omega^p)
    correct:  D = dt^2/2 (a(x^p, v^p) - a^p);   y_k = y_k^p + c_k D
              c = (3/16, 251/360, 1, 11/18, 1/6, 1/60)        (velocity-dependent forces)

Unscaled, the correction of the k-th derivative is ``c_k k! / (2 dt^(k-2)) (a - a^p)``. Rotation
uses the same coefficients with omega as y_1 (the angular coordinate y_0 itself is never needed
for spheres, whose inertia is isotropic). The orientation quaternion turns by the mean of the
old and new omega over dt and is renormalised.

Precision: x, v and omega, which sum small increments step after step, are float64; the Gear
rows and every increment are float32 (``kernels.precision``, ``gear5_correct``).

The predictor writes only the evaluation arrays, so a step that halts before ``gear5_correct``
leaves the state untouched. The corrector also writes the next step's prediction (the same
arithmetic on the values it stores), so within a run of steps the predictor runs only for the
first (``Integrator.predict``: under ``wp.capture_if`` on the stale flag).
"""

import warp as wp

from .evaluation import move_evaluation_to
from .indexing import nonnegative
from .mass import inverse_mass_and_inertia
from .orientation import rotate_orientation
from .periodic import wrap_into_period, PeriodicBox
from .precision import advanced
from .status import flag_non_finite, run_halted, beyond_count

wp.set_module_options({"enable_backward": False})

GEAR_C0 = wp.constant(3.0 / 16.0)
GEAR_C1 = wp.constant(251.0 / 360.0)
GEAR_C2 = wp.constant(1.0)
GEAR_C3 = wp.constant(11.0 / 18.0)
GEAR_C4 = wp.constant(1.0 / 6.0)
GEAR_C5 = wp.constant(1.0 / 60.0)
# Taylor series in nested form with the factors dt/k (x + dt (d1 + dt/2 (d2 + dt/3 (d3 + ...)))):
# one multiply-add per derivative and component, where the form with 1/k! inside each level
# took two; the dt/k are uniform scalars, computed once per thread. No power of dt is formed
# (dt^5 / 120 underflows float32 for dt below 7e-8 s).
THIRD = wp.constant(1.0 / 3.0)


@wp.func
def position_step(v: wp.vec3d, d2: wp.vec3, d3: wp.vec3, d4: wp.vec3, d5: wp.vec3, dt: float):
    """x(t+dt) - x(t) (m, float64) from the float64 velocity and the float32 higher derivatives:
    v dt in float64, the smaller terms in float32 (``kernels.precision``)."""
    return v * wp.float64(dt) + wp.vec3d((0.5 * dt * dt) * (d2 + (THIRD * dt) * (d3 + (0.25 * dt) * (d4 + (0.2 * dt) * d5))))


@wp.func
def velocity_step(d2: wp.vec3, d3: wp.vec3, d4: wp.vec3, d5: wp.vec3, dt: float):
    """v(t+dt) - v(t) (m/s, float32) from the acceleration and its next three derivatives (the
    same for omega from alpha and its derivatives)."""
    return dt * (d2 + (0.5 * dt) * (d3 + (THIRD * dt) * (d4 + (0.25 * dt) * d5)))


@wp.func
def taylor3(x: wp.vec3, d1: wp.vec3, d2: wp.vec3, d3: wp.vec3, dt: float):
    return x + dt * (d1 + (0.5 * dt) * (d2 + (THIRD * dt) * d3))


@wp.func
def taylor2(x: wp.vec3, d1: wp.vec3, d2: wp.vec3, dt: float):
    return x + dt * (d1 + (0.5 * dt) * d2)


@wp.kernel
def gear5_predict(
    # inputs
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    acceleration_in: wp.array[wp.vec3],
    acceleration_d1_in: wp.array[wp.vec3],
    acceleration_d2_in: wp.array[wp.vec3],
    acceleration_d3_in: wp.array[wp.vec3],
    angular_velocity_in: wp.array[wp.vec3d],
    angular_acceleration_in: wp.array[wp.vec3],
    angular_acceleration_d1_in: wp.array[wp.vec3],
    angular_acceleration_d2_in: wp.array[wp.vec3],
    angular_acceleration_d3_in: wp.array[wp.vec3],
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
    """Predicted x (m), v (m/s) and omega (rad/s) at t + dt, where forces are evaluated, and the
    evaluation's displacement since the list build advanced by the move. The rows come as 1D
    views, as in ``gear5_correct``."""
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    if run_halted(status_in):
        return
    a = acceleration_in[i]
    a1 = acceleration_d1_in[i]
    a2 = acceleration_d2_in[i]
    a3 = acceleration_d3_in[i]
    v = velocity_in[i]
    x_p = position_in[i] + position_step(v, a, a1, a2, a3, dt)
    move_evaluation_to(i, x_p, periodic, position_out, displacement_since_build_out)
    velocity_out[i] = wp.vec3(v + wp.vec3d(velocity_step(a, a1, a2, a3, dt)))
    b = angular_acceleration_in[i]
    b1 = angular_acceleration_d1_in[i]
    b2 = angular_acceleration_d2_in[i]
    b3 = angular_acceleration_d3_in[i]
    angular_velocity_out[i] = wp.vec3(angular_velocity_in[i] + wp.vec3d(velocity_step(b, b1, b2, b3, dt)))


@wp.kernel
def gear5_correct(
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
    reuse_prediction: int,
    periodic: PeriodicBox,
    # outputs (read and written in place)
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3d],
    acceleration_out: wp.array[wp.vec3],
    acceleration_d1_out: wp.array[wp.vec3],
    acceleration_d2_out: wp.array[wp.vec3],
    acceleration_d3_out: wp.array[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3d],
    angular_acceleration_out: wp.array[wp.vec3],
    angular_acceleration_d1_out: wp.array[wp.vec3],
    angular_acceleration_d2_out: wp.array[wp.vec3],
    angular_acceleration_d3_out: wp.array[wp.vec3],
    orientation_out: wp.array[wp.quat],
    predicted_position_out: wp.array[wp.vec3d],
    predicted_velocity_out: wp.array[wp.vec3],
    predicted_angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
    prediction_stale_out: wp.array[wp.int32],
    status_out: wp.array[wp.int32],
):
    """Corrected state at t + dt from the force (N) and torque (N m) at the predicted state, and
    the prediction for the next step (``gear5_predict``'s arithmetic on the values just stored,
    so the next step needs no predictor pass; ``prediction_stale_out`` cleared), the evaluation's
    displacement since the list build advanced by the correction and the next prediction's step
    (float32 increments: a periodic wrap is no motion).

    The centre, velocity and angular velocity are float64: each step sums an increment onto a
    value that can be 1e5 times larger (v = 5 m/s, a dt = 1e-5 m/s with a stiff contact), which
    float32 rounds by up to half its resolution of the value, the same way step after step: a
    systematic error of a few percent of the increment (measured: docs/validation.md,
    "Precision"). The increments and the Gear rows stay float32.

    With ``reuse_prediction`` 1 this step's predicted x is read from the prediction array (the
    CPU's choice, where this kernel is bound by its instruction count); with 0 it is recomputed
    from the rows this kernel reads anyway (a GPU's choice, where reading it costs more than the
    arithmetic). The predicted v and omega are always recomputed (the prediction arrays hold
    them rounded to float32). The Gear rows come as one 1D view each (rows 0-3 of
    ``State.translational_derivatives`` / ``rotational_derivatives``): simpler addressing than
    the 2D arrays (docs/performance.md, "Measured design choices": Gear row views); and a row view's address is computed on the
    host in 64 bits, where a kernel's 2D indexing multiplies the row by Warp's 32-bit byte
    stride, which wraps for rows of more than 178,956,970 vec3 (a 2e8-grain drum). With
    ``track_orientation`` 0 the orientation quaternions are left as they are."""
    i = nonnegative(wp.tid())
    if beyond_count(i, status_out):
        return
    if run_halted(status_out):
        return
    v = velocity_out[i]
    a = acceleration_out[i]
    a1 = acceleration_d1_out[i]
    a2 = acceleration_d2_out[i]
    a3 = acceleration_d3_out[i]
    x_p = wp.vec3d(wp.float64(0.0))
    if reuse_prediction != 0:
        x_p = predicted_position_out[i]
    else:
        x_p = position_out[i] + position_step(v, a, a1, a2, a3, dt)
    v_p = v + wp.vec3d(velocity_step(a, a1, a2, a3, dt))
    a_p = taylor3(a, a1, a2, a3, dt)
    a1_p = taylor2(a1, a2, a3, dt)
    a2_p = a2 + dt * a3
    a3_p = a3
    # One division for the 1/dt^k factors of the higher rows (divisions dominate this kernel's cost).
    inv_dt = 1.0 / dt
    c3 = GEAR_C3 * 3.0 * inv_dt
    c4 = GEAR_C4 * 12.0 * inv_dt * inv_dt
    c5 = GEAR_C5 * 60.0 * inv_dt * inv_dt * inv_dt
    inverse_mass, inverse_inertia = inverse_mass_and_inertia(particle_radius[i], material_mass[particle_material[i]])
    delta = force_in[i] * inverse_mass + gravity - a_p
    correction = (GEAR_C0 * 0.5 * dt * dt) * delta
    x_new = advanced(x_p, correction)
    v_new = v_p + wp.vec3d((GEAR_C1 * 0.5 * dt) * delta)
    x_stored = wrap_into_period(x_new, periodic)
    a_new = a_p + GEAR_C2 * delta
    a1_new = a1_p + c3 * delta
    a2_new = a2_p + c4 * delta
    a3_new = a3_p + c5 * delta
    position_out[i] = x_stored
    velocity_out[i] = v_new
    acceleration_out[i] = a_new
    acceleration_d1_out[i] = a1_new
    acceleration_d2_out[i] = a2_new
    acceleration_d3_out[i] = a3_new
    next_step = position_step(v_new, a_new, a1_new, a2_new, a3_new, dt)
    predicted_position_out[i] = x_stored + next_step
    predicted_velocity_out[i] = wp.vec3(v_new + wp.vec3d(velocity_step(a_new, a1_new, a2_new, a3_new, dt)))
    displacement_since_build_out[i] = displacement_since_build_out[i] + (correction + wp.vec3(next_step))

    w = angular_velocity_out[i]
    b = angular_acceleration_out[i]
    b1 = angular_acceleration_d1_out[i]
    b2 = angular_acceleration_d2_out[i]
    b3 = angular_acceleration_d3_out[i]
    w_p = w + wp.vec3d(velocity_step(b, b1, b2, b3, dt))
    b_p = taylor3(b, b1, b2, b3, dt)
    b1_p = taylor2(b1, b2, b3, dt)
    b2_p = b2 + dt * b3
    angular_delta = torque_in[i] * inverse_inertia - b_p
    w_new = w_p + wp.vec3d((GEAR_C1 * 0.5 * dt) * angular_delta)
    b_new = b_p + GEAR_C2 * angular_delta
    b1_new = b1_p + c3 * angular_delta
    b2_new = b2_p + c4 * angular_delta
    b3_new = b3 + c5 * angular_delta
    angular_velocity_out[i] = w_new
    angular_acceleration_out[i] = b_new
    angular_acceleration_d1_out[i] = b1_new
    angular_acceleration_d2_out[i] = b2_new
    angular_acceleration_d3_out[i] = b3_new
    predicted_angular_velocity_out[i] = wp.vec3(w_new + wp.vec3d(velocity_step(b_new, b1_new, b2_new, b3_new, dt)))
    if track_orientation != 0:
        orientation_out[i] = rotate_orientation(orientation_out[i], wp.vec3(wp.float64(0.5) * (w + w_new)), dt)
    if i == 0:
        prediction_stale_out[0] = 0

    flag_non_finite(i, wp.vec3(x_new), wp.vec3(v_new), wp.vec3(w_new), status_out)


@wp.kernel
def taylor_start_state(
    # inputs
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    angular_velocity_in: wp.array[wp.vec3d],
    acceleration_in: wp.array[wp.vec3],
    angular_acceleration_in: wp.array[wp.vec3],
    # scalars
    h: float,
    periodic: PeriodicBox,
    # outputs (the evaluation state; its position and displacement are read and written)
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
):
    """State at t0 + h from the second-order Taylor series, for the Gear start-up (the
    evaluation's displacement since the list build advanced by the move)."""
    i = nonnegative(wp.tid())
    a = acceleration_in[i]
    v = velocity_in[i]
    x = position_in[i] + v * wp.float64(h) + wp.vec3d((0.5 * h * h) * a)
    move_evaluation_to(i, x, periodic, position_out, displacement_since_build_out)
    velocity_out[i] = wp.vec3(v + wp.vec3d(h * a))
    angular_velocity_out[i] = wp.vec3(angular_velocity_in[i] + wp.vec3d(h * angular_acceleration_in[i]))


@wp.kernel
def accelerations(
    # model
    particle_radius: wp.array[float],
    particle_material: wp.array[wp.int32],
    material_mass: wp.array[float],
    # inputs
    force_in: wp.array[wp.vec3],
    torque_in: wp.array[wp.vec3],
    # scalars
    gravity: wp.vec3,
    # outputs
    acceleration_out: wp.array[wp.vec3],
    angular_acceleration_out: wp.array[wp.vec3],
):
    """a = F/m + g (m/s^2) and alpha = T/I (rad/s^2)."""
    i = nonnegative(wp.tid())
    inverse_mass, inverse_inertia = inverse_mass_and_inertia(particle_radius[i], material_mass[particle_material[i]])
    acceleration_out[i] = force_in[i] * inverse_mass + gravity
    angular_acceleration_out[i] = torque_in[i] * inverse_inertia


@wp.kernel
def gear5_start_derivatives(
    # inputs: accelerations at t0 - h, t0, t0 + h along the Taylor trajectory
    acceleration_before_in: wp.array[wp.vec3],
    acceleration_in: wp.array[wp.vec3],
    acceleration_after_in: wp.array[wp.vec3],
    angular_acceleration_before_in: wp.array[wp.vec3],
    angular_acceleration_in: wp.array[wp.vec3],
    angular_acceleration_after_in: wp.array[wp.vec3],
    # scalars
    h: float,
    # outputs (rows 0-3 of the state's derivative arrays, 1D views as in ``gear5_correct``)
    acceleration_out: wp.array[wp.vec3],
    acceleration_d1_out: wp.array[wp.vec3],
    acceleration_d2_out: wp.array[wp.vec3],
    acceleration_d3_out: wp.array[wp.vec3],
    angular_acceleration_out: wp.array[wp.vec3],
    angular_acceleration_d1_out: wp.array[wp.vec3],
    angular_acceleration_d2_out: wp.array[wp.vec3],
    angular_acceleration_d3_out: wp.array[wp.vec3],
):
    """Start-up rows from central differences of the acceleration with step h = dt.

    Rows left at zero would cost the scheme its order (an O(dt^3) error in the third
    derivative's row persists); central differences give da/dt to O(dt^2) and d2a/dt2 to O(dt),
    which keeps every scaled row correct to O(dt^5). The fifth derivative starts at zero.
    The inputs may be rows 1-3 of the outputs (``Gear5Integrator.start``): each thread reads
    its three accelerations before it writes a row.
    """
    i = nonnegative(wp.tid())
    a_minus = acceleration_before_in[i]
    a0 = acceleration_in[i]
    a_plus = acceleration_after_in[i]
    b_minus = angular_acceleration_before_in[i]
    b0 = angular_acceleration_in[i]
    b_plus = angular_acceleration_after_in[i]
    acceleration_out[i] = a0
    acceleration_d1_out[i] = (a_plus - a_minus) / (2.0 * h)
    acceleration_d2_out[i] = (a_plus - 2.0 * a0 + a_minus) / (h * h)
    acceleration_d3_out[i] = wp.vec3(0.0)
    angular_acceleration_out[i] = b0
    angular_acceleration_d1_out[i] = (b_plus - b_minus) / (2.0 * h)
    angular_acceleration_d2_out[i] = (b_plus - 2.0 * b0 + b_minus) / (h * h)
    angular_acceleration_d3_out[i] = wp.vec3(0.0)
