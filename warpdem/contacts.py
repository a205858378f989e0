"""The contact table: per-particle slots of persistent tangential history."""

from __future__ import annotations

import numpy as np
import warp as wp


class Contacts:
    """Fixed-capacity contact slots, slot-major so that a warp's threads read neighbouring words.

    Keys (``partner``): the partner particle's stable id (>= 0), ``-(1 + w)`` for analytic wall
    w, ``-(1 + wall_count + s)`` for wall sphere s (see ``warpdem.kernels.contact_forces``).
    """

    capacity: int
    """Slots per particle, C."""
    count: wp.array
    """Contacts of each particle (<= C), int32 (N,)."""
    partner: wp.array
    """Partner key of each slot, int32 (C, N); only rows below ``count`` are meaningful."""
    tangential_displacement: wp.array
    """Tangential spring displacement xi of each contact, m, vec3 (C, N)."""

    def __init__(self, particle_count: int, capacity: int, device):
        self.capacity = int(capacity)
        self.particle_count = particle_count
        self.device = device
        with wp.ScopedDevice(device):
            self.count = wp.zeros(particle_count, dtype=wp.int32)
            self.partner = wp.zeros((self.capacity, particle_count), dtype=wp.int32)
            self.tangential_displacement = wp.zeros((self.capacity, particle_count), dtype=wp.vec3)

    def copy_from(self, other: "Contacts") -> None:
        """Take ``other``'s contacts (a table of any capacity that holds them all)."""
        rows = min(self.capacity, other.capacity)
        wp.copy(self.count, other.count)
        if rows:
            # Rows are contiguous blocks of N entries, so the first rows copy as one flat range.
            n = self.particle_count
            wp.copy(self.partner, other.partner, count=rows * n)
            wp.copy(self.tangential_displacement, other.tangential_displacement, count=rows * n)

    def to_numpy(self) -> dict[str, np.ndarray]:
        return dict(count=self.count.numpy(), partner=self.partner.numpy(),
                    tangential_displacement=self.tangential_displacement.numpy())

    def nbytes(self) -> int:
        return self.count.capacity + self.partner.capacity + self.tangential_displacement.capacity
