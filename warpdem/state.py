"""The dynamic part of a simulation on the device."""

from __future__ import annotations

import numpy as np
import warp as wp


class State:
    """Dynamic device arrays; particle arrays have shape (N,), derivative rows shape (K, N).

    Particle arrays are in the model's order (``Model.particle_order``: the stable id at each
    index), which a reordering Simulation changes; ``Simulation.particle_state`` gives host
    copies in stable-id order.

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
        order = model.particle_order  # the device's order (a model reordered by an earlier Simulation)
        if not np.array_equal(order, model.particle_id):  # (else no copies: 4.8 GB each at 2e8 grains)
            init = {key: init[key][order] for key in ("position", "velocity", "angular_velocity", "orientation")}
        self.particle_count = n
        self.derivative_rows = derivative_rows
        with wp.ScopedDevice(model.device):
            self.position = wp.array(init["position"], dtype=wp.vec3d)
            self.velocity = wp.array(init["velocity"], dtype=wp.vec3d)
            self.angular_velocity = wp.array(init["angular_velocity"], dtype=wp.vec3d)
            self.orientation = wp.array(init["orientation"], dtype=wp.quat)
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

    def arrays(self) -> dict[str, wp.array]:
        """Every device array of the state, by name (for checkpoints and copies)."""
        return {name: getattr(self, name) for name in (
            "position", "velocity", "angular_velocity", "orientation", "translational_derivatives",
            "rotational_derivatives", "time", "step", "wall_velocity", "wall_angular_velocity", "wall_start_time",
            "wall_start_center", "wall_start_rotation")}

    def nbytes(self) -> int:
        return sum(a.capacity for a in self.arrays().values())
