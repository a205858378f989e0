"""The history stash of a list build: the touching entries (key, springs) kept while the rows are rebuilt.

``stash_contacts`` copies every touching entry of the old rows into a compact stash (one block
per particle); the build then takes each new entry's spring back from it
(``kernels.pair_list``). If the stash runs out, the build halts the run (``status``) with the
total it needed; the host grows it and redoes the step, and once rows were handed out the stash
holds all history, so the host keeps it (``stash_kept``) for the redo.
"""

import warp as wp

from .indexing import nonnegative
from .status import HALT_STASH_OVERFLOW, STATUS_HALT, STATUS_REQUIRED_STASH, beyond_count

wp.set_module_options({"enable_backward": False})


@wp.kernel
def stash_contacts(
    # inputs
    rebuild_in: wp.array[wp.int32],
    pair_count_in: wp.array[wp.int32],
    pair_first_in: wp.array[wp.int32],
    pair_key_in: wp.array[wp.int32],
    pair_displacement_in: wp.array[wp.vec3],
    pair_rolling_in: wp.array[wp.vec3],
    pair_touching_in: wp.array[wp.uint8],
    stash_kept_in: wp.array[wp.int32],
    # outputs
    cursor_out: wp.array[wp.int32],
    stash_count_out: wp.array[wp.int32],
    stash_first_out: wp.array[wp.int32],
    stash_key_out: wp.array[wp.int32],
    stash_displacement_out: wp.array[wp.vec3],
    stash_rolling_out: wp.array[wp.vec3],
    status_out: wp.array[wp.int32],
):
    """Copy row i's touching entries (key, spring), in order, into the stash (its place from
    ``cursor_out[1]``). Skipped while ``stash_kept_in[0]`` (the stash of a build that overflowed
    and is being redone). A full stash halts with the total it needed; the kernel still runs after
    its own halt (HALT_STASH_OVERFLOW) so that every row adds to that total."""
    if rebuild_in[0] == 0:
        return
    i = nonnegative(wp.tid())
    if beyond_count(i, status_out):
        return
    code = status_out[STATUS_HALT]
    if (code != 0 and code != HALT_STASH_OVERFLOW) or stash_kept_in[0] != 0:
        return
    first = pair_first_in[i]
    end = first + pair_count_in[i]
    touching = int(0)
    for e in range(first, end):
        if pair_touching_in[e] != wp.uint8(0):
            touching = touching + 1
    start = wp.atomic_add(cursor_out, 1, touching)
    stash_first_out[i] = start
    stash_count_out[i] = touching
    if start + touching > stash_key_out.shape[0]:
        wp.atomic_max(status_out, STATUS_REQUIRED_STASH, start + touching)
        wp.atomic_max(status_out, STATUS_HALT, HALT_STASH_OVERFLOW)
        return
    slot = start
    for e in range(first, end):
        if pair_touching_in[e] != wp.uint8(0):
            stash_key_out[slot] = pair_key_in[e]
            stash_displacement_out[slot] = pair_displacement_in[e]
            if stash_rolling_out.shape[0] > 0:
                stash_rolling_out[slot] = pair_rolling_in[e]
            slot = slot + 1
