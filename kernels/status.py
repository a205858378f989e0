"""Device-side run status: one small int32 array, written by kernels, read by the host between frames.

Kernels never raise; they record why a run must halt and every later kernel of the frame
returns at once, so the last *completed* step stays a consistent state (the integrators write
the dynamic state only in their ``correct`` kernel, after all contacts of the step were found).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# Index of each entry in the status array.
STATUS_HALT = wp.constant(0)
"""Halt code (0: running). Set with atomic_max so the most severe reason wins."""
STATUS_REQUIRED_STASH = wp.constant(1)
"""Entries the contact stash of a list rebuild needed in all (atomic_max)."""
STATUS_PARTICLE = wp.constant(2)
"""Index of a particle involved in the halt (atomic_max), for the error message."""
STATUS_REQUIRED_NEIGHBORS = wp.constant(3)
"""Entries the pair list needed in all (atomic_max)."""
STATUS_COUNT = wp.constant(4)
"""Particles now (the active count N, written by the host at each change): kernels launched over
the capacity (a captured graph's) skip the rows past it (``beyond_count``)."""
STATUS_SIZE = 5

HALT_NONE = wp.constant(0)
HALT_STASH_OVERFLOW = wp.constant(1)
"""A list rebuild found more touching pairs than its stash holds: grow it and redo the step."""
HALT_NEIGHBOR_OVERFLOW = wp.constant(2)
"""A list rebuild found more candidate pairs than the pair list holds: grow it and redo the step."""
HALT_NON_FINITE = wp.constant(3)
"""A position or velocity became NaN or infinite: the run cannot go on."""


@wp.func
def run_halted(status: wp.array[wp.int32]):
    return status[STATUS_HALT] != HALT_NONE


@wp.func
def beyond_count(i: int, status: wp.array[wp.int32]):
    """Whether row i is past the particles now (a free row of the capacity: grains that enter take
    them, ``warpdem.engine.population``)."""
    return i >= status[STATUS_COUNT]


LARGEST_FINITE = wp.constant(3.0e38)
"""Below float32's largest value (3.4e38), m, m/s or rad/s: beyond it a state counts as broken."""


@wp.func
def state_is_finite(x: wp.vec3, v: wp.vec3, w: wp.vec3):
    """Whether no component is NaN or infinite (or, summed, beyond 3e38, which no physical state
    reaches): one sum and one compare, since NaN and inf carry through sums. Nine ``isfinite``
    calls with their branches were a third of a Verlet corrector's time on the CPU."""
    total = (wp.abs(x[0]) + wp.abs(x[1]) + wp.abs(x[2])) + (wp.abs(v[0]) + wp.abs(v[1]) + wp.abs(v[2])) + (
        wp.abs(w[0]) + wp.abs(w[1]) + wp.abs(w[2]))
    return total <= LARGEST_FINITE


@wp.func
def flag_non_finite(i: int, x: wp.vec3, v: wp.vec3, w: wp.vec3, status_out: wp.array[wp.int32]):
    """Halt the run (HALT_NON_FINITE, naming particle i) if its new state is NaN or infinite."""
    if not state_is_finite(x, v, w):
        wp.atomic_max(status_out, STATUS_PARTICLE, i)
        wp.atomic_max(status_out, STATUS_HALT, HALT_NON_FINITE)
