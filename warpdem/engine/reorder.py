"""Reordering a simulation's particles by grid cell, between runs of steps.

A granular bed mixes (a drum turns it over), and then grains that touch sit far apart in
memory: the contact stage reads its partners and adds its reactions through scattered cache
lines. Every ``sort_interval`` steps ``Simulation.step`` reorders the particles by the cell
they are in (``ParticleSorter.reorder``; device code: ``warpdem.kernels.reorder``): cells a
diameter wide over the scene's box at the start, taken in rows (along z, then y, then x; a
Morton order is the other choice, ``ParticleSorter.curve``). A mixed bed of 40,004 grains then
runs 9-10 % faster on the CPU, as fast as a freshly built one (``docs/performance.md``).
Nothing about the physics changes: the contacts' tangential springs are carried over exactly,
re-keyed to the new indices, and every host view
(``Simulation.particle_state``, ``contacts``, ``contact_counts``, trajectory frames,
checkpoints) is in stable-id order whatever the device order. Only the order in which a
particle's forces are summed changes, so trajectories differ from an unsorted run's by float32
round-off.

No memory is added (a grain costs ~400 bytes on a GPU, and every byte of it counts at 2e8
grains): the sort's keys and values and the gathers' scratch are arrays that are free between
steps: the evaluation state (the first step of a run predicts afresh), the force array with the
cell list it lends (rewritten by every evaluation and build), and the pair list (rebuilt from
the stash, which then holds the whole history, as after a build that overflowed).

Every per-particle array is the State's (``State.particle_arrays``, with the radii and
materials), permuted in place (captured graphs hold their addresses); the Model is not
touched. ``State.particle_order`` (host) records the order.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import warp as wp

from warpdem.engine.device import word_view
from warpdem.kernels import reorder as kernels
from warpdem.kernels.history_stash import stash_contacts
from warpdem.kernels.status import STATUS_HALT

RADIX_SORT_TAKES_END_BIT = "end_bit" in inspect.signature(wp.utils.radix_sort_pairs).parameters
"""Whether this Warp's radix sort can stop at the keys' highest bit (1.12 sorts all 32)."""
KEY_BITS = 31
"""Bits of a sort key (a non-negative int32)."""
SORT_CURVES = ("rows", "morton")
"""The orders of the cells a reorder can follow (``ParticleSorter.curve``)."""
GATHER_WORDS = 6
"""Scratch words per particle for a gather (the evaluation state's position: one vec3d)."""


class ParticleSorter:
    """Reorders the particles of one :class:`~warpdem.engine.simulation.Simulation` by grid cell."""

    def __init__(self, simulation, curve: str = "rows"):
        self.simulation = simulation
        self.reorders = 0
        """Reorders done so far."""
        self._one = wp.ones(1, dtype=wp.int32, device=simulation.device)
        model = simulation.model
        self.cell_width = 2.0 * model.max_particle_radius
        """Width of the sort's cells, m: the largest particle's diameter, not the neighbour list's
        cells (which add the skin), so that the order, and with it the order in which forces
        are summed, does not depend on the skin."""
        boxes = [(p.min(axis=0), p.max(axis=0)) for p in (model.initial["position"],
                                                         model.wall_sphere_position_host.reshape(-1, 3)) if len(p)]
        low, high = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
        margin = 0.125 * (high - low) + self.cell_width  # (room for a bed that spreads a little)
        self.origin = low - margin
        """Corner of the sort's box, m: the scene's box at the start (grains and wall spheres) with a
        margin; a grain outside it is sorted into the border's cell."""
        self.cells = tuple(int(c) for c in np.ceil((high - low + 2.0 * margin) / self.cell_width))
        """Cells of the box per axis (no table is kept: a cell is only a key)."""
        bits = [max(0, int(c - 1).bit_length()) for c in self.cells]
        self.coarsen = max(0, math.ceil((sum(bits) - KEY_BITS) / 3))
        """Low bits dropped from each cell coordinate so that a key fits ``KEY_BITS`` bits."""
        self.key_bits = tuple(max(0, b - self.coarsen) for b in bits)
        """Bits of each (coarsened) cell coordinate in a Morton key: x, y, z."""
        self.curve = curve
        """The order of the cells: ``"rows"`` (along z, then y, then x) or ``"morton"`` (Z-order: a
        run of indices is a compact block of space). Rows measured faster on the CPU (a row's
        partners then sit at nearly constant index offsets, streams the prefetcher follows;
        docs/performance.md, "Measured design choices": sort curve)."""

    def word_arrays(self) -> list[wp.array]:
        """Every per-particle array whose values survive a step (32-bit words per item)."""
        sim = self.simulation
        s, lists = sim.state, sim.neighbors
        arrays = s.particle_arrays()
        arrays += [lists.wall_displacement[r] for r in range(lists.wall_displacement.shape[0])]
        arrays += [lists.wall_rolling[r] for r in range(lists.wall_rolling.shape[0])]
        arrays += [lists.mesh_feature[r] for r in range(lists.mesh_feature.shape[0])]
        return arrays

    def moved_arrays(self) -> list[wp.array]:
        """``word_arrays`` with the 2-D ones whole (derivative rows, the analytic walls' and mesh slots'
        springs, the mesh slots' keys)."""
        sim = self.simulation
        lists = sim.neighbors
        return sim.state.particle_blocks() + [lists.wall_displacement] + (
            [lists.wall_rolling] if lists.wall_rolling.shape[0] else []) + (
            [lists.mesh_feature] if lists.mesh_feature.shape[0] else [])

    def byte_arrays(self) -> list[wp.array]:
        lists = self.simulation.neighbors
        return [lists.wall_touching[r] for r in range(lists.wall_touching.shape[0])]

    def reorder(self) -> None:
        """Put the particles in the order of their cells. One wait for the device (whether the
        stash held every contact); the rest is launched."""
        sim = self.simulation
        n = sim.state.particle_count
        if n < 2:
            return
        morton = self.curve == "morton"
        box = (wp.vec3d(*self.origin), wp.float64(1.0 / self.cell_width), *self.cells, self.coarsen, int(morton),
               *self.key_bits)
        rows = int(np.prod([((c - 1) >> self.coarsen) + 1 for c in self.cells]))
        bits = sum(self.key_bits) if morton else int(rows - 1).bit_length()

        def cell_keys(keys, values):
            wp.launch(kernels.cell_sort_keys, n, inputs=[sim.state.position, *box], outputs=[keys, values],
                      device=sim.device)

        self.permute(cell_keys, bits, n)
        self.reorders += 1
        self.rebuild_lists()

    def permute(self, sort_keys, bits: int, kept: int) -> None:
        """Sort the particles by the keys ``sort_keys(keys, values)`` writes (``bits`` of them, a
        stable sort) and keep the first ``kept``: every per-particle array gathered, the history
        re-keyed (the springs of grains past ``kept`` dropped, from their partners' rows too),
        ``State.particle_order`` gathered. The caller resizes to ``kept`` (where fewer) and
        rebuilds the lists (``rebuild_lists``)."""
        sim = self.simulation
        n, device = sim.state.particle_count, sim.device
        self._stash_history()
        lists, forces = sim.neighbors, sim.forces
        evaluation = sim.evaluation  # (free: the first step after a reorder predicts afresh)
        keys = word_view(evaluation.velocity, wp.int32, 2 * n)  # (the radix sort's double buffers: 2 N each)
        values = word_view(evaluation.angular_velocity, wp.int32, 2 * n)
        sort_keys(keys, values)
        if RADIX_SORT_TAKES_END_BIT:
            wp.utils.radix_sort_pairs(keys, values, n, end_bit=max(1, bits))
        else:  # (Warp before 1.13: all 32 bits; the keys' upper bits are zero, so the same order)
            wp.utils.radix_sort_pairs(keys, values, n)
        order = word_view(evaluation.angular_velocity, wp.int32, n)  # new index -> old index
        new_index = word_view(evaluation.velocity, wp.int32, n)  # old index -> new index (the keys are done)
        wp.launch(kernels.invert_order, n, inputs=[order], outputs=[new_index], device=device)
        kept_order = order[:kept]
        scratch = word_view(evaluation.position, wp.int32, GATHER_WORDS * n)
        for array in self.word_arrays():
            self._gather_words(array, kept_order, scratch)
        byte_scratch = word_view(forces.force, wp.uint8, n)  # (and the cell list it lends: both rebuilt next)
        for array in self.byte_arrays():
            if kept:
                wp.launch(kernels.gather_bytes, kept, inputs=[array, kept_order], outputs=[byte_scratch],
                          device=device)
                wp.copy(array, byte_scratch, count=kept)
        self._relabel_history(new_index, kept)
        sim.state.particle_order = self._order_after(kept_order)
        lists.stash_kept.fill_(1)  # the build takes the history from the stash, as after an overflow
        lists.request_rebuild()
        sim.evaluation.stale.fill_(1)

    def fill_holes(self, leaving: wp.array, holes: np.ndarray, movers: np.ndarray, kept: int) -> None:
        """Drop the rows ``leaving`` flags (non-zero) by moving the rows past ``kept`` that stay
        (``movers``, ascending) into the flagged rows below ``kept`` (``holes``, ascending, as
        many): a removal of k grains moves at most k rows of every per-particle array where a
        permutation (``permute``) gathers all N. The history is re-keyed (a leaving grain's springs
        dropped, from its partners' rows too), ``State.particle_order`` follows; the caller
        resizes to ``kept`` and has the lists rebuilt (``rebuild_lists``, or by the next step)."""
        sim = self.simulation
        n, device = sim.state.particle_count, sim.device
        self._stash_history()
        m = len(holes)
        new_index = word_view(sim.evaluation.velocity, wp.int32, n)  # (free: the next step predicts afresh)
        wp.launch(kernels.hole_filling_index, n, inputs=[leaving, kept], outputs=[new_index], device=device)
        if m:
            pairs = wp.array(np.concatenate([holes, movers]).astype(np.int32), dtype=wp.int32, device=device)
            hole, mover = pairs[:m], pairs[m:]
            wp.launch(kernels.moved_index, m, inputs=[hole, mover], outputs=[new_index], device=device)
            for array in self.moved_arrays():  # (a 2-D array, rows of the capacity, in one launch)
                words = wp.types.type_size_in_bytes(array.dtype) // 4
                rows, row_words = (array.shape[0], array.strides[0] // 4) if array.ndim == 2 else (1, 0)
                if rows:
                    wp.launch(kernels.move_words, m, inputs=[hole, mover, words, rows, row_words],
                              outputs=[word_view(array, wp.int32, array.capacity // 4)], device=device)
            touching = sim.neighbors.wall_touching
            if touching.shape[0]:
                wp.launch(kernels.move_bytes, m, inputs=[hole, mover, touching.shape[0], touching.strides[0]],
                          outputs=[word_view(touching, wp.uint8, touching.capacity)], device=device)
        self._relabel_history(new_index, kept)
        order = sim.state.particle_order  # (a view: moved in place; the caller's resize shortens it)
        order[holes] = order[movers]
        sim.neighbors.stash_kept.fill_(1)  # the build takes the history from the stash, as after an overflow
        sim.neighbors.request_rebuild()
        sim.evaluation.stale.fill_(1)

    def _order_after(self, order: wp.array) -> np.ndarray:
        """``State.particle_order`` (index -> stable id) in the new order, gathered on the device:
        a host gather (NumPy) of a 2e8-grain order took 2.0 s for a mostly local permutation, as
        a reorder makes, and 8.7 s for a random one on one CPU core (2026-12-17), at every
        reorder; here it costs a copy each way. The old ids wait in the force array (rewritten
        by the next evaluation), the new ones in the evaluation's position (the gathers'
        scratch, free again)."""
        sim = self.simulation
        n, kept = sim.state.particle_count, order.shape[0]
        ids = word_view(sim.forces.force, wp.int32, n)
        ids.assign(sim.state.particle_order)
        gathered = word_view(sim.evaluation.position, wp.int32, kept)
        if kept:
            wp.launch(kernels.gather_words, kept, inputs=[ids, order, 1, 0, 1], outputs=[gathered], device=sim.device)
        return gathered.numpy()  # (on the CPU a view of the scratch: the State's setter copies it at once)

    def rebuild_lists(self) -> None:
        """The lists built now, around the current positions, so that they (and the host views
        of the contacts) are valid at once; more entries where they ran out."""
        sim = self.simulation
        forces, state = sim.forces, sim.state
        sim.load_state()  # (the reorder used the evaluation state as scratch; the build zeroes its displacement)
        while True:
            forces.update_walls(state, 0.0)
            sim.neighbors.update(sim.evaluation.position, sim.evaluation.displacement_since_build, forces.wall_center,
                                 forces.wall_rotation, forces.wall_point, forces.wall_direction, sim.status)
            status = sim.status.numpy()
            if status[STATUS_HALT] == 0:
                return
            sim._recover(status)

    def _gather_words(self, array: wp.array, order: wp.array, scratch: wp.array) -> None:
        """Item ``order[k]`` of ``array`` (all its items) into item k, for the ``order``'s items."""
        n, device = order.shape[0], order.device
        if not n:
            return
        words = wp.types.type_size_in_bytes(array.dtype) // 4
        source = word_view(array, wp.int32, words * array.shape[0])
        for first in range(0, words, GATHER_WORDS):
            count = min(GATHER_WORDS, words - first)
            wp.launch(kernels.gather_words, n, inputs=[source, order, words, first, count], outputs=[scratch],
                      device=device)
            wp.launch(kernels.put_words, n, inputs=[scratch, words, first, count], outputs=[source], device=device)

    def _stash_history(self) -> None:
        """Every touching pair's (key, spring) into the stash, by (old) owner; a larger stash where it
        ran out (the live list is untouched until then). Skipped by the kernel while the stash
        already holds the history (``stash_kept``)."""
        sim = self.simulation
        lists = sim.neighbors
        while True:
            lists.cursor.zero_()
            wp.launch(stash_contacts, sim.state.particle_count,
                      inputs=[self._one, lists.pair_count, lists.pair_first, lists.pair_key, lists.pair_displacement,
                              lists.pair_rolling, lists.pair_touching, lists.stash_kept],
                      outputs=[lists.cursor, lists.stash_count, lists.stash_first, lists.stash_key,
                               lists.stash_displacement, lists.stash_rolling, sim.status], device=sim.device)
            status = sim.status.numpy()
            if status[STATUS_HALT] == 0:
                return
            sim._recover(status)  # (a larger stash, as after a build whose stash ran out)

    def _relabel_history(self, new_index: wp.array, kept: int) -> None:
        """The stash re-keyed to the new indices, bucketed by new owner and sorted by key (the pair
        list's arrays, rebuilt next, serve as the new rows; then copied back into the stash);
        contacts of grains past the ``kept`` first new indices dropped."""
        sim = self.simulation
        lists, n, device = sim.neighbors, sim.state.particle_count, sim.device
        new_count, new_first = lists.pair_count, lists.pair_first
        stash = [lists.stash_count, lists.stash_first, lists.stash_key]
        new_count.zero_()
        wp.launch(kernels.count_relabelled_contacts, n, inputs=[*stash, new_index, kept], outputs=[new_count],
                  device=device)
        wp.utils.array_scan(new_count, new_first, inclusive=False)
        new_count.zero_()
        wp.launch(kernels.scatter_relabelled_contacts, n,
                  inputs=[*stash, lists.stash_displacement, lists.stash_rolling, new_index, new_first, kept],
                  outputs=[new_count, lists.pair_key, lists.pair_displacement, lists.pair_rolling], device=device)
        wp.launch(kernels.sort_contact_rows, n, inputs=[new_count, new_first],
                  outputs=[lists.pair_key, lists.pair_displacement, lists.pair_rolling], device=device)
        wp.copy(lists.stash_count, new_count)
        wp.copy(lists.stash_first, new_first)
        # The stash holds only touching entries of the list, so at most the list's capacity.
        entries = min(lists.capacity, lists.stash_capacity)
        wp.copy(lists.stash_key, lists.pair_key, count=entries)
        wp.copy(lists.stash_displacement, lists.pair_displacement, count=entries)
        if lists.stash_rolling.shape[0]:
            wp.copy(lists.stash_rolling, lists.pair_rolling, count=entries)
