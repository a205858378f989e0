"""The dynamic part of a simulation on the device."""

from __future__ import annotations

import numpy as np
import warp as wp

from warpdem.engine.device import copy_first_rows, first_columns, first_items


PARTICLE_DTYPES = dict(position=wp.vec3d, velocity=wp.vec3d, angular_velocity=wp.vec3d, orientation=wp.quat,
                       radius=wp.float32, material=wp.int32)
PARTICLE_ARRAYS = tuple(PARTICLE_DTYPES)
"""The state's arrays of one item per particle (the derivative rows, (K, N), come beside them)."""
DERIVATIVE_ARRAYS = ("translational_derivatives", "rotational_derivatives")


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
    particle_count: int
    """Particles now (the active count N: the arrays above are views of the first N rows)."""
    capacity: int
    """Particles the storage holds (C >= N): grains that enter take its free rows
    (``warpdem.engine.population``); past it the storage grows."""

    def __init__(self, model, derivative_rows: int, capacity: int | None = None):
        n = model.particle_count
        init = model.initial
        self.derivative_rows = derivative_rows
        self.device = model.device
        self._storage: dict[str, wp.array] = {}
        self._allocate(max(n, int(capacity or n)))
        self._order = np.zeros(self.capacity, dtype=np.int32)
        self.resize(n)
        self.particle_order = model.particle_id
        for name, dtype in PARTICLE_DTYPES.items():
            getattr(self, name).assign(wp.array(np.asarray(init[name]), dtype=dtype, device=self.device))
        with wp.ScopedDevice(model.device):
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

    def _allocate(self, capacity: int) -> None:
        """Storage for ``capacity`` particles (zeroed)."""
        self.capacity = int(capacity)
        k = self.derivative_rows
        with wp.ScopedDevice(self.device):
            self._storage = {name: wp.zeros(self.capacity, dtype=dtype) for name, dtype in PARTICLE_DTYPES.items()}
            for name in DERIVATIVE_ARRAYS:
                self._storage[name] = wp.zeros((k, self.capacity), dtype=wp.vec3)

    def resize(self, count: int) -> None:
        """Make the arrays views of the first ``count`` rows (within the capacity; rows beyond
        the old count hold whatever was there: ``population`` writes them)."""
        if not 0 <= count <= self.capacity:
            raise ValueError(f"{count} particles do not fit a capacity of {self.capacity}")
        self.particle_count = int(count)
        for name, storage in self._storage.items():
            setattr(self, name, first_columns(storage, count) if storage.ndim == 2 else first_items(storage, count))

    def grow(self, capacity: int) -> None:
        """Storage for ``capacity`` particles, the active rows copied over (new addresses: the
        Simulation recaptures its graphs)."""
        old, n = self._storage, self.particle_count
        self._allocate(max(int(capacity), n))
        copy_first_rows(self._storage, old, n)
        order, self._order = self._order, np.zeros(self.capacity, dtype=np.int32)
        self._order[:n] = order[:n]
        self.resize(n)

    @property
    def particle_order(self) -> np.ndarray:
        """Stable id of the particle at each index of the per-particle arrays, int32 (N,), on the
        host: a view of the first N rows of a host array of the capacity, so that grains entering
        write their rows and grains leaving move a few (a copy of all N at each pass cost a 1e6
        grain kiln's pass ~1 ms each way: docs/performance.md). Assigning copies into it."""
        return self._order[:self.particle_count]

    @particle_order.setter
    def particle_order(self, order) -> None:
        order = np.asarray(order, dtype=np.int32).reshape(-1)
        if order.size > self.capacity:
            raise ValueError(f"an order of {order.size} particles does not fit a capacity of {self.capacity}")
        self._order[:order.size] = order

    def particle_blocks(self) -> list[wp.array]:
        """Every per-particle array, the derivative rows as their (K, N) arrays: what a removal
        moves rows of (a 2-D array in one launch)."""
        return [getattr(self, name) for name in PARTICLE_ARRAYS] + [self.translational_derivatives,
                                                                   self.rotational_derivatives]

    def particle_arrays(self) -> list[wp.array]:
        """Every per-particle array (one item per particle; the derivative rows one by one): what
        a reorder permutes."""
        return [row for block in self.particle_blocks()
                for row in ([block[k] for k in range(block.shape[0])] if block.ndim == 2 else [block])]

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
        """Bytes of the device arrays (the per-particle storage at its capacity)."""
        others = [a for name, a in self.arrays().items() if name not in self._storage]
        return sum(a.capacity for a in others) + sum(a.capacity for a in self._storage.values())
