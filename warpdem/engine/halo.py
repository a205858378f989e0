"""The halo exchange of a distributed run: each rank sends its neighbours the rows they hold as ghosts.

Host-staged (NumPy buffers through MPI): neither MPI wheel of the package index is CUDA-aware,
so GPU ranks copy their send rows to the host, exchange, and copy the ghosts back; NCCL between
the GPUs of one node is the later path (``docs/scaling-out.md``). A rank decides what to send
from its own grains alone (``send_plan``: which of them lie within reach of each neighbour's
slab, and the period to add to the centres of those that cross a periodic face), so no rank
needs another's state to know what it will receive: the receiver learns the counts first.

``comm`` is an ``mpi4py.MPI.Comm`` or anything with its ``Get_rank``, ``Get_size``, ``Isend``,
``Irecv`` (``LocalComm``: one rank, no MPI, for runs and tests without mpi4py).
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np

from warpdem.engine.decomposition import GridDecomposition

HALO_TAG = 7001
"""MPI tag of the halo messages (counts at HALO_TAG, rows at HALO_TAG + 1, ids at + 2)."""


class LocalComm:
    """One rank and no MPI: a run on one process goes through the same calls."""

    def Get_rank(self) -> int:  # noqa: N802 (mpi4py's spelling)
        return 0

    def Get_size(self) -> int:  # noqa: N802
        return 1


def find_mpiexec() -> str | None:
    """The launcher of a run's ranks: ``$MPIEXEC``, else the ``mpiexec`` beside this Python (the
    MPICH wheel puts it in the environment's bin, matching the MPI that mpi4py loads), else one
    on the PATH; None if there is none."""
    given = os.environ.get("MPIEXEC")
    if given:
        return given
    beside = Path(sys.executable).parent / "mpiexec"
    return str(beside) if beside.exists() else shutil.which("mpiexec")


def send_plan(decomposition: GridDecomposition, rank: int, positions: np.ndarray) -> dict[int, list]:
    """For each neighbour rank, the (rows, shift) of this rank's grains it holds as ghosts, from
    this rank's own ``positions`` (its owned grains, (N, 3) m): {dest: [(rows, shift (3,) m), ...]},
    one entry per periodic image."""
    plan: dict[int, list] = {dest: [] for dest in decomposition.neighbours(rank)}
    for dest in plan:
        plan[dest] = [(rows, shift) for source, rows, shift in decomposition.halo_rows(dest, positions)
                      if source == rank]  # (halo_rows gives only rows whose owner is the source)
    return plan


def pack(decomposition: GridDecomposition, entries: list, ids: np.ndarray, columns: dict) -> tuple:
    """The rows of ``entries`` as one float64 buffer (k, C) (centres shifted by their image's
    periods) and their int64 ids (k,)."""
    blocks, id_blocks = [], []
    for rows, shift in entries:
        parts = []
        for name, values in columns.items():
            part = np.asarray(values, dtype=np.float64)[rows].reshape(len(rows), -1)
            if name == "position" and np.any(shift != 0.0):
                part = part + shift
            parts.append(part)
        blocks.append(np.hstack(parts) if parts else np.zeros((len(rows), 0)))
        id_blocks.append(np.asarray(ids, dtype=np.int64)[rows])
    width = sum(int(np.asarray(v).reshape(len(ids), -1).shape[1]) for v in columns.values())
    data = np.vstack(blocks) if blocks else np.zeros((0, width))
    return np.ascontiguousarray(data), np.concatenate(id_blocks) if id_blocks else np.zeros(0, np.int64)


def exchange(comm, decomposition: GridDecomposition, positions: np.ndarray, ids: np.ndarray,
             columns: dict) -> tuple[np.ndarray, dict]:
    """Send every neighbour its ghosts of this rank's grains and receive this rank's ghosts.

    ``positions`` (N, 3) m are this rank's grains (the owned ones are sent), ``ids`` their stable
    ids (N,), ``columns`` the named per-grain arrays to send (``position`` among them, shifted
    across periodic faces). Returns (ghost ids (G,) int64, {name: (G, ...) float64}), the ghosts
    in the order of the source ranks, then of the faces, then of the source's rows."""
    rank, size = comm.Get_rank(), comm.Get_size()
    widths = {name: int(np.asarray(values).reshape(len(ids), -1).shape[1]) for name, values in columns.items()}
    width = sum(widths.values())
    plan = send_plan(decomposition, rank, positions)
    if size == 1:  # one rank: on a periodic axis it holds its own images across both faces
        entries = [(rows, shift) for _, rows, shift in decomposition.halo_rows(0, positions)]
        received = [pack(decomposition, entries, ids, columns)] if entries else []
    else:
        received = _exchange_buffers(comm, rank, size, decomposition, plan, ids, columns, width)
    ghost_ids = np.concatenate([r[1] for r in received]) if received else np.zeros(0, np.int64)
    data = np.vstack([r[0] for r in received]) if received else np.zeros((0, width))
    out, start = {}, 0
    for name, w in widths.items():
        out[name] = data[:, start:start + w]
        start += w
    return ghost_ids, out


def _exchange_buffers(comm, rank, size, decomposition, plan, ids, columns, width) -> list:
    neighbours = decomposition.neighbours(rank)
    outgoing = {dest: pack(decomposition, plan.get(dest, []), ids, columns) for dest in neighbours}
    counts_in = {source: np.zeros(1, np.int64) for source in neighbours}
    requests = [comm.Irecv(counts_in[s], source=s, tag=HALO_TAG) for s in neighbours]
    counts_out = {d: np.array([len(outgoing[d][1])], np.int64) for d in neighbours}
    requests += [comm.Isend(counts_out[d], dest=d, tag=HALO_TAG) for d in neighbours]
    for request in requests:
        request.Wait()
    data_in = {s: np.empty((int(counts_in[s][0]), width)) for s in neighbours}
    ids_in = {s: np.empty(int(counts_in[s][0]), np.int64) for s in neighbours}
    requests = [comm.Irecv(data_in[s], source=s, tag=HALO_TAG + 1) for s in neighbours]
    requests += [comm.Irecv(ids_in[s], source=s, tag=HALO_TAG + 2) for s in neighbours]
    requests += [comm.Isend(outgoing[d][0], dest=d, tag=HALO_TAG + 1) for d in neighbours]
    requests += [comm.Isend(outgoing[d][1], dest=d, tag=HALO_TAG + 2) for d in neighbours]
    for request in requests:
        request.Wait()
    return [(data_in[s], ids_in[s]) for s in neighbours]
