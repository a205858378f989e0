"""The dynamic part of a simulation on the device."""

from __future__ import annotations

import numpy as np
import warp as wp


PARTICLE_ARRAYS = ("position", "velocity", "angular_velocity", "orientation", "radius", "material")
"""The state's arrays of one item per particle (the derivative rows, (K, N), come beside them)."""


class State:
    """Dynamic device arrays; particle arrays have shape (N,), derivative rows shape (K, N).

    The per-particle arrays (``PARTICLE_ARRAYS``, and the derivative rows) are in the order
    ``particle_order`` records (the stable id at each index): build order at the start, changed
    by a reorder by cell (``warpdem.engine.reorder``), which permutes them all; the Model is
    never changed. ``Simulation.particle_state`` gives host copies in stable-id order.

    K = ``derivative_rows`` is the integrator's: 4 for ``gear5`` (the 2nd to 5th derivative of
    the position, and the 1st to 4th of the angular velocity), 1 for ``verlet`` (acceleration and
    angular acceleration), 0 for ``euler``.
    """

    position: wp.array
    """Centre position, m, vec3d (N,): float64, as every centre (``warpdem.kernels.precision`` says
    why); the Gear rows above the velocities are float32."""
    velocity: wp.array
    """Velocity, m/s, vec3d (N,): float64, as the position, since each step adds a small
    increment to it (``kernels.gear5.gear5_correct``)."""
    angular_velocity: wp.array
    """Angular velocity, rad/s, vec3d (N,) (float64, as the velocity)."""
    orientation: wp.array
    """Orientation quaternion (x, y, z, w), body to world, quat (N,)."""
    radius: wp.array
    """Radius R, m, float32 (N,) (the builder rounds the scene's radii to float32 values, so that
    the host's float64 copies in ``Model.initial`` are the same numbers)."""
    material: wp.array
    """Material index into ``Model.material_names``, int32 (N,)."""
    particle_order: np.ndarray
    """Stable id of the particle at each index of the per-particle arrays, int32 (N,), on the host."""
    translational_derivatives: wp.array
    """Row k: d^(k+2) x / dt^(k+2), m/s^(k+2), vec3 (K, N)."""
    rotational_derivatives: wp.array
    """Row k: d^(k+1) omega / dt^(k+1), rad/s^(k+2), vec3 (K, N)."""
    time: wp.array
    """Simulated time, s, float64 (1,)."""
    step: wp.array
    """Completed time steps, int64 (1,)."""
    wall_velocity: wp.array
    """Translation velocity of each wall's current motion, m/s, vec3 (W,)."""
    wall_angular_velocity: wp.array
    """Angular velocity of each wall's current motion (about its centre), rad/s, vec3 (W,)."""
    wall_start_time: wp.array
    """Time t_s at which each wall's current motion began, s, float64 (W,)."""
    wall_start_center: wp.array
    """Wall centre at t_s, m, vec3d (W,)."""
    wall_start_rotation: wp.array
    """Wall rotation at t_s (from its t = 0 frame), quaternion (x, y, z, w), vec4d (W,)."""

    def __init__(self, model, derivative_rows: int):
        n = model.particle_count
        init = model.initial
        self.particle_order = model.particle_id.copy()
        self.particle_count = n
        self.derivative_rows = derivative_rows
        with wp.ScopedDevice(model.device):
            self.position = wp.array(init["position"], dtype=wp.vec3d)
            self.velocity = wp.array(init["velocity"], dtype=wp.vec3d)
            self.angular_velocity = wp.array(init["angular_velocity"], dtype=wp.vec3d)
            self.orientation = wp.array(init["orientation"], dtype=wp.quat)
            self.radius = wp.array(init["radius"], dtype=float)
            self.material = wp.array(init["material"], dtype=wp.int32)
            self.translational_derivatives = wp.zeros((derivative_rows, n), dtype=wp.vec3)
            self.rotational_derivatives = wp.zeros((derivative_rows, n), dtype=wp.vec3)
            self.time = wp.zeros(1, dtype=wp.float64)
            self.step = wp.zeros(1, dtype=wp.int64)
            walls = model.walls
            w = len(walls)
            # The current motion starts as the scene's (the model keeps that one unchanged).
            self.wall_velocity = wp.clone(model.wall_velocity)
            self.wall_angular_velocity = wp.clone(model.wall_angular_velocity)
            self.wall_start_time = wp.zeros(w, dtype=wp.float64)
            self.wall_start_center = wp.array(np.array([x.rotation_center for x in walls]).reshape(w, 3), dtype=wp.vec3d)
            self.wall_start_rotation = wp.array(np.tile([0.0, 0.0, 0.0, 1.0], (w, 1)), dtype=wp.vec4d)

    def particle_arrays(self) -> list[wp.array]:
        """Every per-particle array (one item per particle; the derivative rows one by one): what
        a reorder permutes."""
        arrays = [getattr(self, name) for name in PARTICLE_ARRAYS]
        arrays += [self.translational_derivatives[k] for k in range(self.derivative_rows)]
        arrays += [self.rotational_derivatives[k] for k in range(self.derivative_rows)]
        return arrays

    def inertia_arrays(self, model) -> tuple:
        """(radius, material, (4/3) pi rho of each material): what the kernels form a particle's
        mass and moment of inertia from (``kernels.mass``)."""
        return self.radius, self.material, model.material_mass

    def arrays(self) -> dict[str, wp.array]:
        """Every device array of the state, by name (for checkpoints and copies)."""
        return {name: getattr(self, name) for name in (
            *PARTICLE_ARRAYS, "translational_derivatives", "rotational_derivatives", "time", "step", "wall_velocity",
            "wall_angular_velocity", "wall_start_time", "wall_start_center", "wall_start_rotation")}

    def nbytes(self) -> int:
        return sum(a.capacity for a in self.arrays().values())
