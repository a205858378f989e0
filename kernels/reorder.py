"""Reordering the particles by grid cell: the sort keys, the gathers, the history's new keys.

Particles that are close in space are then close in memory, so the pair list's rows, the
partner reads of the contact stage and the atomics of Newton's third law touch few cache lines
(a mixed bed, e.g. a drum that has turned for a while, costs more per step on the CPU without
it: docs/performance.md, "Measured design choices": sort curve). Host side and order of the
launches: ``warpdem/engine/reorder.py``.

The permutation ``order`` maps a new index n to the old index ``order[n]`` of the particle put
there (a stable radix sort of the cell keys: particles of a cell keep their order). Per-particle
arrays are gathered through a scratch buffer as 32-bit words (a float, an int, a vec3 as 3, a
quaternion as 4, a float64 centre as 6; in parts of at most the scratch's words per particle) or bytes, then put back
into the same arrays (captured graphs hold their addresses).

A removal (grains leaving a kiln) moves only the rows that change: the last rows, past the
count that stays, fill the holes the leaving grains make (``move_words``), so a pass that
removes k grains of N moves at most k rows, not N; the history is re-keyed the same way.

The contact history is carried in the stash (``kernels/history_stash.py``), re-keyed: a pair
(i, j) listed by i = min(i, j) with spring xi seen from i becomes the pair (i', j') of the new
indices, listed by min(i', j') and seen from it (xi negated where the owner changes); wall
keys (< 0) stay. The rows are then re-bucketed by their new owner and sorted by key, as the
build expects them.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def interleaved_bits(bx: int, by: int, bz: int, bits_x: int, bits_y: int, bits_z: int):
    """The Morton (Z-order) key of cell coordinates (bx, by, bz) < 2^bits each: their bits
    interleaved from the lowest up (z, y, x), an axis with fewer bits dropping out above them."""
    key = int(0)
    out = int(0)
    for b in range(wp.max(bits_x, wp.max(bits_y, bits_z))):
        if b < bits_z:
            key = key | (((bz >> b) & 1) << out)
            out = out + 1
        if b < bits_y:
            key = key | (((by >> b) & 1) << out)
            out = out + 1
        if b < bits_x:
            key = key | (((bx >> b) & 1) << out)
            out = out + 1
    return key


@wp.func
def cell_coordinate(x: wp.float64, origin: wp.float64, inverse_cell_width: wp.float64, cells: int, coarsen: int):
    """A coordinate's cell along one axis of the sort's box, clamped into it (a grain outside
    shares the border's cell), with its ``coarsen`` low bits dropped."""
    c = int(wp.floor((x - origin) * inverse_cell_width))
    return wp.clamp(c, 0, cells - 1) >> coarsen


@wp.kernel
def cell_sort_keys(
    # inputs
    position_in: wp.array[wp.vec3d],
    # scalars
    origin: wp.vec3d,
    inverse_cell_width: wp.float64,
    cells_x: int,
    cells_y: int,
    cells_z: int,
    coarsen: int,
    morton: int,
    bits_x: int,
    bits_y: int,
    bits_z: int,
    # outputs
    key_out: wp.array[wp.int32],
    index_out: wp.array[wp.int32],
):
    """Particle i's sort key and its index (the sort's value). The key: its cell in the sort's
    box (``cells_*`` per axis from ``origin``; coordinates shifted right by ``coarsen`` bits
    where the key would not fit 31 bits), as a Morton key (``morton``: ``bits_*`` bits per
    coarsened coordinate), else as the cell's index in rows along z, then y, then x."""
    i = wp.tid()
    x = position_in[i]
    cx = cell_coordinate(x[0], origin[0], inverse_cell_width, cells_x, coarsen)
    cy = cell_coordinate(x[1], origin[1], inverse_cell_width, cells_y, coarsen)
    cz = cell_coordinate(x[2], origin[2], inverse_cell_width, cells_z, coarsen)
    if morton != 0:
        key_out[i] = interleaved_bits(cx, cy, cz, bits_x, bits_y, bits_z)
    else:
        rows_y = ((cells_y - 1) >> coarsen) + 1
        rows_z = ((cells_z - 1) >> coarsen) + 1
        key_out[i] = (cx * rows_y + cy) * rows_z + cz
    index_out[i] = i


@wp.kernel
def invert_order(
    # inputs
    order_in: wp.array[wp.int32],
    # outputs
    new_index_out: wp.array[wp.int32],
):
    """New index of each old index: ``new_index_out[order_in[n]] = n``."""
    n = wp.tid()
    new_index_out[order_in[n]] = n


@wp.kernel
def gather_words(
    # inputs
    source_in: wp.array[wp.int32],
    order_in: wp.array[wp.int32],
    # scalars
    words_per_item: int,
    first_word: int,
    word_count: int,
    # outputs
    gathered_out: wp.array[wp.int32],
):
    """Words [first_word, first_word + word_count) of item ``order_in[n]`` of ``source_in`` (an
    array of ``words_per_item`` words per item) into slot n of ``gathered_out`` (``word_count``
    words per slot)."""
    n = wp.tid()
    source = order_in[n] * words_per_item + first_word
    for k in range(word_count):
        gathered_out[n * word_count + k] = source_in[source + k]


@wp.kernel
def put_words(
    # inputs
    gathered_in: wp.array[wp.int32],
    # scalars
    words_per_item: int,
    first_word: int,
    word_count: int,
    # outputs
    target_out: wp.array[wp.int32],
):
    """Slot n of ``gathered_in`` back into words [first_word, first_word + word_count) of item n."""
    n = wp.tid()
    target = n * words_per_item + first_word
    for k in range(word_count):
        target_out[target + k] = gathered_in[n * word_count + k]


@wp.kernel
def gather_bytes(
    # inputs
    source_in: wp.array[wp.uint8],
    order_in: wp.array[wp.int32],
    # outputs
    gathered_out: wp.array[wp.uint8],
):
    """Byte ``order_in[n]`` of ``source_in`` into byte n of ``gathered_out``."""
    n = wp.tid()
    gathered_out[n] = source_in[order_in[n]]


@wp.kernel
def move_words(
    # inputs
    hole_in: wp.array[wp.int32],
    mover_in: wp.array[wp.int32],
    # scalars
    words_per_item: int,
    rows: int,
    row_words: int,
    # outputs
    target_out: wp.array[wp.int32],
):
    """Item ``mover_in[k]`` of ``target_out`` into item ``hole_in[k]``, in place, in each of its
    ``rows`` rows (``row_words`` words apart; an array of one item per particle is one row) of
    items of ``words_per_item`` words. The holes (rows of grains that leave) and the movers (rows
    past the kept count) are disjoint, so no item is read after it is written."""
    k = wp.tid()
    for r in range(rows):
        source = r * row_words + mover_in[k] * words_per_item
        target = r * row_words + hole_in[k] * words_per_item
        for w in range(words_per_item):
            target_out[target + w] = target_out[source + w]


@wp.kernel
def move_bytes(
    # inputs
    hole_in: wp.array[wp.int32],
    mover_in: wp.array[wp.int32],
    # scalars
    rows: int,
    row_bytes: int,
    # outputs
    target_out: wp.array[wp.uint8],
):
    """Byte ``mover_in[k]`` of each row of ``target_out`` into byte ``hole_in[k]`` (as ``move_words``)."""
    k = wp.tid()
    for r in range(rows):
        target_out[r * row_bytes + hole_in[k]] = target_out[r * row_bytes + mover_in[k]]


@wp.kernel
def hole_filling_index(
    # inputs
    leaving_in: wp.array[wp.int32],
    # scalars
    kept: int,
    # outputs
    new_index_out: wp.array[wp.int32],
):
    """New index of row i where the rows past ``kept`` fill the holes: i itself, or ``kept`` (past
    the kept rows: dropped) for a grain that leaves; ``moved_index`` then sets the movers'."""
    i = wp.tid()
    if leaving_in[i] != 0:
        new_index_out[i] = kept
    else:
        new_index_out[i] = i


@wp.kernel
def moved_index(
    # inputs
    hole_in: wp.array[wp.int32],
    mover_in: wp.array[wp.int32],
    # outputs
    new_index_out: wp.array[wp.int32],
):
    """The new index of each mover: the hole it fills."""
    k = wp.tid()
    new_index_out[mover_in[k]] = hole_in[k]


@wp.func
def relabelled_contact(owner: int, key: int, new_index: wp.array[wp.int32]):
    """The new (owner, key) of a stashed contact of old row ``owner``, and +1 or -1: whether its
    spring keeps its sign (the owner stays the lower index of a pair) or is negated."""
    new_owner = new_index[owner]
    if key < 0:  # a wall sphere: the key is the wall's, the row the particle's
        return new_owner, key, 1.0
    new_partner = new_index[key]
    if new_partner < new_owner:
        return new_partner, new_owner, -1.0
    return new_owner, new_partner, 1.0


@wp.func
def kept_contact(owner: int, key: int, kept: int):
    """Whether a relabelled contact stays: both partners among the ``kept`` first new indices (a
    grain that leaves takes its springs with it, from its partners' rows too)."""
    return owner < kept and key < kept


@wp.kernel
def count_relabelled_contacts(
    # inputs
    stash_count_in: wp.array[wp.int32],
    stash_first_in: wp.array[wp.int32],
    stash_key_in: wp.array[wp.int32],
    new_index_in: wp.array[wp.int32],
    # scalars
    kept: int,
    # outputs
    new_count_out: wp.array[wp.int32],
):
    """Stashed contacts of old row i counted into their new owner's row (zeroed before); those
    of grains past the ``kept`` first new indices (grains that leave) are dropped."""
    i = wp.tid()
    first = stash_first_in[i]
    for stashed in range(first, first + stash_count_in[i]):
        owner, key, sign = relabelled_contact(i, stash_key_in[stashed], new_index_in)
        if kept_contact(owner, key, kept):
            wp.atomic_add(new_count_out, owner, 1)


@wp.kernel
def scatter_relabelled_contacts(
    # inputs
    stash_count_in: wp.array[wp.int32],
    stash_first_in: wp.array[wp.int32],
    stash_key_in: wp.array[wp.int32],
    stash_displacement_in: wp.array[wp.vec3],
    stash_rolling_in: wp.array[wp.vec3],
    new_index_in: wp.array[wp.int32],
    new_first_in: wp.array[wp.int32],
    # scalars
    kept: int,
    # outputs (``new_fill`` zeroed before: it ends as each new row's count)
    new_fill_out: wp.array[wp.int32],
    new_key_out: wp.array[wp.int32],
    new_displacement_out: wp.array[wp.vec3],
    new_rolling_out: wp.array[wp.vec3],
):
    """Stashed contacts of old row i into their new rows (in an order the atomics decide; the
    rows are sorted next); those of grains that leave (``kept``) are dropped."""
    i = wp.tid()
    first = stash_first_in[i]
    for stashed in range(first, first + stash_count_in[i]):
        owner, key, sign = relabelled_contact(i, stash_key_in[stashed], new_index_in)
        if not kept_contact(owner, key, kept):
            continue
        slot = new_first_in[owner] + wp.atomic_add(new_fill_out, owner, 1)
        new_key_out[slot] = key
        new_displacement_out[slot] = sign * stash_displacement_in[stashed]
        if new_rolling_out.shape[0] > 0:
            new_rolling_out[slot] = sign * stash_rolling_in[stashed]  # (the torque on the other grain)


@wp.kernel
def sort_contact_rows(
    # inputs
    row_count_in: wp.array[wp.int32],
    row_first_in: wp.array[wp.int32],
    # outputs
    key_out: wp.array[wp.int32],
    displacement_out: wp.array[wp.vec3],
    rolling_out: wp.array[wp.vec3],
):
    """Row n's (key, springs) sorted by key, ascending (insertion sort: a row holds the few
    contacts one grain owns; keys within a row are distinct)."""
    n = wp.tid()
    first = row_first_in[n]
    end = first + row_count_in[n]
    rolls = rolling_out.shape[0] > 0
    for e in range(first + 1, end):
        key = key_out[e]
        xi = displacement_out[e]
        rolling = wp.vec3(0.0)
        if rolls:
            rolling = rolling_out[e]
        slot = e
        while slot > first:
            if key_out[slot - 1] < key:
                break
            key_out[slot] = key_out[slot - 1]
            displacement_out[slot] = displacement_out[slot - 1]
            if rolls:
                rolling_out[slot] = rolling_out[slot - 1]
            slot = slot - 1
        key_out[slot] = key
        displacement_out[slot] = xi
        if rolls:
            rolling_out[slot] = rolling
