"""Integrators with one interface: ``start``, ``predict``, ``correct``.

A step is: ``predict`` writes the evaluation state (where forces are evaluated, at time
t + ``evaluation_time_offset`` dt), the force stage reads it, ``correct`` advances the state.
Only ``correct`` writes the state, so a step that halts before it leaves the state as it was.

* ``gear5`` (default): 6-value Gear predictor-corrector, 5th order (``kernels/gear5.py``).
* ``verlet``: velocity Verlet (``kernels/verlet.py``).
* ``euler``: semi-implicit Euler (``kernels/euler.py``).
"""

from __future__ import annotations

import warp as wp

from warpdem.kernels import euler, gear5, verlet


EVALUATION_DTYPES = dict(position=wp.vec3d, velocity=wp.vec3, angular_velocity=wp.vec3,
                         displacement_since_build=wp.vec3)


class EvaluationState:
    """Where the forces of a step are evaluated (written by ``predict``, or by
    ``Simulation.load_state`` for an evaluation at the state itself)."""

    position: wp.array
    """Predicted position, m, vec3d (N,) (float64, as the state's)."""
    velocity: wp.array
    """Predicted velocity, m/s, vec3 (N,) (float32: it enters a contact's relative velocity, and
    is not summed step after step as the state's float64 one is)."""
    angular_velocity: wp.array
    """Predicted angular velocity, rad/s, vec3 (N,)."""
    displacement_since_build: wp.array
    """How far ``position`` moved since the neighbour lists were last built, m, vec3 (N,): every
    kernel that moves ``position`` adds its move, a build zeroes it (``kernels.evaluation``); the
    lists rebuild when one exceeds half the skin."""
    stale: wp.array
    """1 unless the arrays hold the prediction from the current state (which every corrector
    writes for the next step; ``Simulation.step`` sets it before each run of steps), int32 (1,)."""

    def __init__(self, particle_count: int, device, capacity: int | None = None):
        self.capacity = max(int(particle_count), int(capacity or particle_count))
        with wp.ScopedDevice(device):
            self._storage = {name: wp.zeros(self.capacity, dtype=dtype) for name, dtype in EVALUATION_DTYPES.items()}
            self.stale = wp.ones(1, dtype=wp.int32)
        self.resize(particle_count)

    def reserve(self, capacity: int) -> None:
        """Storage for ``capacity`` particles (contents dropped: the next prediction rewrites them)."""
        device = self.stale.device
        self.capacity = int(capacity)
        self._storage = {name: wp.zeros(self.capacity, dtype=dtype, device=device)
                         for name, dtype in EVALUATION_DTYPES.items()}
        self.resize(min(self.position.shape[0], self.capacity))

    def resize(self, count: int) -> None:
        """Views of the first ``count`` rows (the contents are rewritten by the next prediction)."""
        for name, storage in self._storage.items():
            setattr(self, name, storage[:count])

    def nbytes(self) -> int:
        return sum(a.capacity for a in self._storage.values()) + self.stale.capacity


class Integrator:
    name: str
    derivative_rows: int
    """Rows of ``State.translational_derivatives`` / ``rotational_derivatives`` it needs."""
    evaluation_time_offset: float
    """Forces of a step are evaluated at t + evaluation_time_offset * dt."""
    transition_weight: float
    """Where in a step the scheme puts a force jump seen between two force samples, as a
    fraction of the step (the contact-event correction of ``kernels/contact_forces.py``)."""
    predict_kernel: wp.Kernel
    correct_kernel: wp.Kernel
    modules = ()
    track_orientation: bool = True
    """Whether the corrector turns the orientation quaternions (``Simulation(track_orientation=)``);
    a sphere's orientation feeds nothing back into the dynamics."""

    def predict(self, model, state, evaluation: EvaluationState, dt: float, status: wp.array) -> None:
        """``evaluation`` from the state, where the last corrector's prediction is stale (the
        first step of a run of steps; every corrector writes the next step's): decided on the
        device."""
        wp.capture_if(evaluation.stale, on_true=lambda: self._launch_predict(model, state, evaluation, dt, status))

    def _launch_predict(self, model, state, evaluation: EvaluationState, dt: float, status: wp.array) -> None:
        wp.launch(self.predict_kernel, state.particle_count,
                  inputs=[state.position, state.velocity, *self.derivative_arguments(state.translational_derivatives),
                          state.angular_velocity, *self.derivative_arguments(state.rotational_derivatives), status, dt,
                          model.periodic],
                  outputs=[evaluation.position, evaluation.velocity, evaluation.angular_velocity,
                           evaluation.displacement_since_build],
                  device=state.position.device)

    def correct(self, model, state, evaluation: EvaluationState, force: wp.array, torque: wp.array, dt: float,
                status: wp.array) -> None:
        """The state at t + dt from the forces at ``evaluation`` (where ``predict`` put it), the
        new positions wrapped into a periodic cell, and the next step's prediction."""
        device = state.position.device
        wp.launch(self.correct_kernel, state.particle_count,
                  inputs=[*state.inertia_arrays(model), force, torque, wp.vec3(*model.gravity), dt,
                          int(self.track_orientation), *self.corrector_scalars(device), model.periodic],
                  outputs=[state.position, state.velocity, *self.derivative_arguments(state.translational_derivatives),
                           state.angular_velocity, *self.derivative_arguments(state.rotational_derivatives),
                           state.orientation, evaluation.position, evaluation.velocity, evaluation.angular_velocity,
                           evaluation.displacement_since_build, evaluation.stale, status],
                  device=device)

    def corrector_scalars(self, device) -> tuple:
        """The corrector's scalars after dt and track_orientation, before the periodic ones (none by
        default)."""
        return ()

    def derivative_arguments(self, derivatives: wp.array) -> list[wp.array]:
        """How the predictor and corrector take a (rows, N) derivative array: whole, by default
        (kernels that index a row beyond the first take 1D views instead: see
        ``Gear5Integrator``)."""
        return [derivatives]

    def start(self, simulation, share_accelerations=None) -> None:
        """Fill the derivative rows at t0 from the initial state (nothing to do by default).
        ``share_accelerations(acceleration, angular_acceleration)``, if given, is called on the
        accelerations at t0 before anything else reads them (a distributed run brings its
        ghosts' from their owners: ``warpdem.engine.distributed``)."""


def _accelerations(simulation, acceleration: wp.array, angular_acceleration: wp.array) -> None:
    model = simulation.model
    wp.launch(gear5.accelerations, simulation.state.particle_count,
              inputs=[*simulation.state.inertia_arrays(model), simulation.forces.force, simulation.forces.torque,
                      wp.vec3(*model.gravity)],
              outputs=[acceleration, angular_acceleration], device=model.device)


class Gear5Integrator(Integrator):
    name = "gear5"
    derivative_rows = 4
    evaluation_time_offset = 1.0
    transition_weight = 0.5
    predict_kernel = gear5.gear5_predict
    correct_kernel = gear5.gear5_correct
    modules = (gear5,)
    reuse_prediction: bool | None = None
    """Whether the corrector reads the predicted x, v, omega (True) or recomputes them (False);
    None: the device's choice, True on the CPU, False on CUDA (see ``gear5.gear5_correct``)."""

    def corrector_scalars(self, device) -> tuple:
        return (int(device.is_cpu if self.reuse_prediction is None else self.reuse_prediction),)

    def derivative_arguments(self, derivatives: wp.array) -> list[wp.array]:
        """One 1D view per row (no copy; see ``gear5.gear5_correct``: a 2D array's rows beyond
        the first are misaddressed in kernels past 178,956,970 particles)."""
        return [derivatives[k] for k in range(derivatives.shape[0])]

    def start(self, simulation, share_accelerations=None) -> None:
        """Rows from forces at t0 - dt, t0, t0 + dt along the Taylor trajectory (see ``gear5``)."""
        model, state, dt = simulation.model, simulation.state, simulation.dt
        n = state.particle_count
        # The three accelerations wait in rows 1-3, which the last kernel reads before it writes
        # the rows (no scratch: the start-up would otherwise set the run's peak memory).
        acc = [state.translational_derivatives[k] for k in (1, 2, 3)]
        ang = [state.rotational_derivatives[k] for k in (1, 2, 3)]
        simulation.load_state()
        simulation.evaluate_now(0.0, 0.0)
        _accelerations(simulation, acc[1], ang[1])
        if share_accelerations is not None:
            share_accelerations(acc[1], ang[1])
        evaluation = simulation.evaluation
        for index, h in ((0, -dt), (2, dt)):
            wp.launch(gear5.taylor_start_state, n,
                      inputs=[state.position, state.velocity, state.angular_velocity, acc[1], ang[1], h,
                              model.periodic],
                      outputs=[evaluation.position, evaluation.velocity, evaluation.angular_velocity,
                               evaluation.displacement_since_build],
                      device=model.device)
            simulation.evaluate_now(h, h)
            _accelerations(simulation, acc[index], ang[index])
        wp.launch(gear5.gear5_start_derivatives, n, inputs=[*acc, *ang, dt],
                  outputs=[*self.derivative_arguments(state.translational_derivatives),
                           *self.derivative_arguments(state.rotational_derivatives)], device=model.device)


class VelocityVerletIntegrator(Integrator):
    name = "verlet"
    derivative_rows = 1
    evaluation_time_offset = 1.0
    transition_weight = 0.5
    predict_kernel = verlet.verlet_predict
    correct_kernel = verlet.verlet_correct
    modules = (verlet,)

    def start(self, simulation, share_accelerations=None) -> None:
        """The acceleration row from the forces at t0."""
        state = simulation.state
        simulation.load_state()
        simulation.evaluate_now(0.0, 0.0)
        _accelerations(simulation, state.translational_derivatives[0], state.rotational_derivatives[0])


class SemiImplicitEulerIntegrator(Integrator):
    name = "euler"
    derivative_rows = 0
    evaluation_time_offset = 0.0
    transition_weight = 0.0
    predict_kernel = euler.euler_predict
    correct_kernel = euler.euler_correct
    modules = (euler,)


INTEGRATORS = {cls.name: cls for cls in (Gear5Integrator, VelocityVerletIntegrator, SemiImplicitEulerIntegrator)}


def make_integrator(name: str) -> Integrator:
    from warpdem.scene import validate as schema

    return INTEGRATORS[schema.string(name, "simulation.integrator", INTEGRATORS)]()
