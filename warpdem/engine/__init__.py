"""Stepping a scene on a device: the static Model, the State, neighbour lists, forces, integrators,
reordering, the time step and its stability, the device choice."""
