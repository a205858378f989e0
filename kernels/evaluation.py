"""The evaluation state: where a step's forces are evaluated, and how far it moved since the
neighbour lists were built.

Every kernel that writes the evaluation's positions (the integrators' predictors and
correctors, the Gear start-up, ``load_state`` here) adds what it moved them by to
``displacement_since_build`` (float32; a periodic wrap is no motion), and every list build sets
it to zero: the lists' check (``list_check.neighbors_moved``) then reads 12 bytes per grain,
where comparing float64 positions with float64 reference positions read 48 and kept 24 bytes
per grain more (``warpdem.engine.integrators.EvaluationState``).
"""

import warp as wp

from .indexing import nonnegative
from .periodic import minimum_image, PeriodicBox

wp.set_module_options({"enable_backward": False})


@wp.func
def moved_by(old: wp.vec3d, new: wp.vec3d, periodic: PeriodicBox):
    """new - old (m) as a float32 displacement, by the shortest periodic image."""
    return wp.vec3(minimum_image(new - old, periodic))


@wp.func
def move_evaluation_to(
    i: int,
    x: wp.vec3d,
    periodic: PeriodicBox,
    position_out: wp.array[wp.vec3d],
    displacement_since_build_out: wp.array[wp.vec3],
):
    """Grain i's evaluation position set to x (m), its displacement since the build advanced by
    the move (the shortest periodic image): what every writer of an evaluation position owes."""
    displacement_since_build_out[i] = displacement_since_build_out[i] + moved_by(position_out[i], x, periodic)
    position_out[i] = x


@wp.func
def evaluate_at_state(
    i: int,
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    angular_velocity_in: wp.array[wp.vec3d],
    periodic: PeriodicBox,
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
):
    """Grain i's evaluation state set to its state (velocities rounded to float32), the
    displacement since the build advanced by the move (``load_state``, Euler's predictor)."""
    move_evaluation_to(i, position_in[i], periodic, position_out, displacement_since_build_out)
    velocity_out[i] = wp.vec3(velocity_in[i])
    angular_velocity_out[i] = wp.vec3(angular_velocity_in[i])


@wp.kernel
def load_state(
    # inputs
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    angular_velocity_in: wp.array[wp.vec3d],
    # scalars
    periodic: PeriodicBox,
    # outputs (the evaluation state; its position and displacement are read and written)
    position_out: wp.array[wp.vec3d],
    velocity_out: wp.array[wp.vec3],
    angular_velocity_out: wp.array[wp.vec3],
    displacement_since_build_out: wp.array[wp.vec3],
):
    """The evaluation state set to the state itself (x m, v m/s, omega rad/s; velocities rounded
    to float32), its displacement since the build advanced by the move."""
    evaluate_at_state(nonnegative(wp.tid()), position_in, velocity_in, angular_velocity_in, periodic, position_out,
                      velocity_out, angular_velocity_out, displacement_since_build_out)
