"""Run by tests/test_decomposition.py under ``mpiexec -n 2``: the halo exchange of warpdem.engine.halo.

Every rank builds the same grains (seeded), keeps the ones it owns, exchanges halos with its
neighbour, and checks what arrives against the decomposition applied to all the grains: the
ids, and the centres bitwise (periodic images shifted by the period): slabs along x, closed and
periodic, slabs across y, and under ``mpiexec -n 4`` a 2 x 2 grid of boxes. Writes "ok ..." or the
failure into OUT/rank<r>.txt and exits 1 on a failure (so mpiexec fails too)."""

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from warpdem.engine.decomposition import GridDecomposition, SlabDecomposition
from warpdem.engine.halo import exchange


def main(out: Path) -> int:
    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    rng = np.random.default_rng(11)
    everything = np.column_stack([rng.uniform(0.0, 0.4, 3000), rng.normal(0, 0.02, 3000), rng.normal(0, 0.02, 3000)])
    velocity = rng.normal(size=(3000, 3))
    ids = np.arange(3000, dtype=np.int64) * 3 + 1  # ids that are not row numbers
    problems = []
    cases = []
    for periodic in (False, True):
        cases.append((f"periodic={periodic}", GridDecomposition.slabs(
            SlabDecomposition.uniform(size, (1, 0, 0), 0.0, 0.4, reach=0.03, periodic=periodic))))
    # cut across only (y, periodic: the images come across its wrap), and with 4 ranks a 2 x 2
    # grid (x closed, y periodic), whose corners' ghosts come from the diagonal ranks
    cases.append(("across y", GridDecomposition.slabs(
        SlabDecomposition.uniform(size, (0, 1, 0), -0.08, 0.08, reach=0.03, periodic=True))))
    if size == 4:
        cases.append(("2 x 2", GridDecomposition((SlabDecomposition.uniform(2, (1, 0, 0), 0.0, 0.4, reach=0.03),
                                                   SlabDecomposition.uniform(2, (0, 1, 0), -0.08, 0.08, reach=0.03,
                                                                             periodic=True)))))
    for name, d in cases:
        owners = d.owner(everything)
        mine = np.flatnonzero(owners == rank)
        # every grain is owned by exactly one rank
        counts = np.zeros(len(everything), np.int64)
        counts[mine] = 1
        total = np.zeros_like(counts)
        comm.Allreduce(counts, total)
        if not (total == 1).all():
            problems.append(f"{name}: {int((total != 1).sum())} grains not owned exactly once")
        ghost_ids, ghost = exchange(comm, d, everything[mine], ids[mine],
                                    dict(position=everything[mine], velocity=velocity[mine]))
        expected = [(rows, shift) for _, rows, shift in d.halo_rows(rank, everything)]
        want_ids = np.concatenate([ids[rows] for rows, _ in expected]) if expected else np.zeros(0, np.int64)
        want_pos = np.vstack([everything[rows] + shift for rows, shift in expected]) if expected else \
            np.zeros((0, 3))
        if sorted(ghost_ids.tolist()) != sorted(want_ids.tolist()):
            problems.append(f"{name}: ghost ids differ ({len(ghost_ids)} against {len(want_ids)})")
            continue
        by_id = {int(i): k for k, i in enumerate(want_ids)}
        order = np.array([by_id[int(i)] for i in ghost_ids], dtype=np.int64)
        if not np.array_equal(ghost["position"], want_pos[order]):
            problems.append(f"{name}: ghost centres not bitwise")
        if not np.array_equal(ghost["velocity"], velocity[np.searchsorted(ids, ghost_ids)]):
            problems.append(f"{name}: ghost velocities not bitwise")
        if len(ghost_ids) == 0:
            problems.append(f"{name}: no ghosts at all (the check would prove nothing)")
    text = "ok" if not problems else "FAIL " + "; ".join(problems)
    (out / f"rank{rank}.txt").write_text(f"{text} (rank {rank} of {size})\n")
    return 0 if not problems else 1


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1])))
