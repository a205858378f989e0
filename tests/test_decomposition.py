"""Slab decomposition: ownership, halos, balance (host code); the MPI exchange on 2 ranks."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from warpdem.engine.decomposition import (GridDecomposition, SlabDecomposition, across_axis, axis_extent,
                                          choose_grid)
from warpdem.errors import SceneError

ROOT = Path(__file__).resolve().parents[1]


def grains(count=4000, length=1.0, seed=3):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.0, length, count), rng.normal(0.0, 0.05, count),
                            rng.normal(0.0, 0.05, count)])


def brute_force_ghosts(decomposition, positions, rank):
    """Every (row, shift) of another rank's grain, or an image, within reach of rank's slab:
    the definition, by checking each grain and each periodic image against the slab."""
    owners = decomposition.owner(positions)
    along = decomposition.wrapped(positions)
    low, high = decomposition.edges[rank], decomposition.edges[rank + 1]
    shifts = (-decomposition.length, 0.0, decomposition.length) if decomposition.periodic else (0.0,)
    found = set()
    for row in range(len(positions)):
        for shift in shifts:
            x = along[row] + shift
            if owners[row] == rank and shift == 0.0:
                continue
            if low - decomposition.reach <= x < low or high <= x < high + decomposition.reach:
                found.add((row, shift))
    return found


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("ranks", [1, 2, 3, 5])
def test_every_grain_has_one_owner_and_the_halos_are_those_within_reach(periodic, ranks):
    positions = grains()
    if periodic:
        positions[::7, 0] += 1.0  # grains outside the cell: the wrap must bring them in
        positions[::11, 0] -= 2.0
    if ranks == 1 and not periodic:
        # one rank on a closed axis: no faces, no ghosts
        d = SlabDecomposition.uniform(1, (1, 0, 0), 0.0, 1.0, reach=0.05)
        assert (d.owner(positions) == 0).all() and d.halo_rows(0, positions) == []
        return
    d = SlabDecomposition.uniform(ranks, (1, 0, 0), 0.0, 1.0, reach=0.05, periodic=periodic)
    owners = d.owner(positions)
    assert owners.min() >= 0 and owners.max() < ranks
    assert np.bincount(owners, minlength=ranks).sum() == len(positions)
    for rank in range(ranks):
        listed = {(int(row), shift) for source, rows, shift in d.halo_rows(rank, positions) for row in rows}
        for source, rows, _ in d.halo_rows(rank, positions):
            assert (owners[rows] == source).all()
        assert listed == brute_force_ghosts(d, positions, rank), (rank, len(listed))


def test_a_grain_on_a_cut_belongs_to_the_upper_slab_and_far_grains_to_the_end_slabs():
    d = SlabDecomposition.uniform(4, (0, 0, 2.0), -1.0, 1.0, reach=0.1)
    points = np.array([[0, 0, -0.5], [0, 0, 0.0], [0, 0, 0.5], [0, 0, -7.0], [0, 0, 9.0], [3, -2, 0.49]])
    assert d.owner(points).tolist() == [1, 2, 3, 0, 3, 2]


def test_balanced_cuts_even_out_grains_and_contacts():
    # three quarters of the grains in the first fifth of the axis (an axially segregated bed)
    rng = np.random.default_rng(5)
    dense = np.column_stack([rng.uniform(0.0, 0.2, 30000), np.zeros(30000), np.zeros(30000)])
    sparse = np.column_stack([rng.uniform(0.2, 1.0, 10000), np.zeros(10000), np.zeros(10000)])
    positions = np.vstack([dense, sparse])
    contacts = np.concatenate([np.full(30000, 5.0), np.full(10000, 1.0)])
    uniform = SlabDecomposition.uniform(4, (1, 0, 0), 0.0, 1.0, reach=0.01)
    balanced = SlabDecomposition.balanced(4, (1, 0, 0), 0.0, 1.0, 0.01, positions, contacts)
    assert uniform.imbalance(positions, contacts) > 3.0
    # weighted quantiles: even to a grain's weight (6 of 190,000)
    assert balanced.imbalance(positions, contacts) < 1.001
    assert np.all(np.diff(balanced.edges) >= 0.01 - 1e-15)


def test_rebalanced_cuts_from_summed_histograms_move_only_past_neighbouring_cuts():
    # The load balancer's path: each rank bins its own grains' weights, the histograms are
    # summed, the cuts go to the quantiles, each no further than its neighbours' old cuts (a
    # grain moves to a neighbouring rank at most). The same segregated bed as above: from
    # uniform cuts the first move is held by that limit, the second reaches the quantiles.
    rng = np.random.default_rng(5)
    along = np.concatenate([rng.uniform(0.0, 0.2, 30000), rng.uniform(0.2, 1.0, 10000)])
    positions = np.column_stack([along, np.zeros_like(along), np.zeros_like(along)])
    weights = np.concatenate([np.full(30000, 6.0), np.full(10000, 2.0)])  # 1 + 1 per contact
    d = SlabDecomposition.uniform(4, (1, 0, 0), 0.0, 1.0, reach=0.01)
    imbalances = [d.imbalance(positions, weights - 1.0)]
    for _ in range(3):
        owners = d.owner(positions)
        summed = sum(d.histogram(positions[owners == r], weights[owners == r], 1024) for r in range(4))
        new = d.rebalanced(summed)
        assert np.all(new.edges[1:-1] >= d.edges[:-2]) and np.all(new.edges[1:-1] <= d.edges[2:])
        assert np.all(np.abs(new.owner(positions) - owners) <= 1)
        assert np.all(np.diff(new.edges) >= 0.01 - 1e-15)
        d = new
        imbalances.append(d.imbalance(positions, weights - 1.0))
    assert imbalances[0] > 3.0 and imbalances[-1] < 1.01, imbalances  # (a bin, 1 mm, of 0.05 m slabs)
    assert d.rebalanced(np.zeros(1024)) is d


def test_balanced_cuts_keep_every_slab_a_reach_thick():
    positions = np.zeros((1000, 3))  # every grain at one point: the quantiles coincide
    d = SlabDecomposition.balanced(5, (1, 0, 0), 0.0, 1.0, 0.1, positions)
    assert np.all(np.diff(d.edges) >= 0.1 - 1e-12), d.edges


def test_too_many_ranks_and_bad_axes_are_refused_with_the_limit():
    with pytest.raises(SceneError, match=r"4 ranks need slabs at least 0.3 m thick .* extent is 1 m: at most 3 ranks"):
        SlabDecomposition.uniform(4, (1, 0, 0), 0.0, 1.0, reach=0.3)
    with pytest.raises(SceneError, match="non-zero 3-vector"):
        SlabDecomposition.uniform(2, (0, 0, 0), 0.0, 1.0, reach=0.1)
    with pytest.raises(SceneError, match=r"extent is 0.3 m: at most 1 rank$"):
        SlabDecomposition.uniform(2, (1, 0, 0), 0.0, 0.3, reach=0.2, periodic=True)


def test_the_axis_extent_comes_from_the_periodic_cell_or_the_end_walls():
    from types import SimpleNamespace

    plane = lambda point, normal: SimpleNamespace(kind="plane", point=np.array(point, float),  # noqa: E731
                                                  direction=np.array(normal, float))
    periodic = SimpleNamespace(axis=np.array([0, 0, 1.0]), origin=np.zeros(3), length=0.4)
    assert axis_extent([], periodic, (0, 0, 1)) == (0.0, 0.4, True)
    walls = [plane((0, 0, -0.1), (0, 0, 1)), plane((0, 0, 0.3), (0, 0, -1)), plane((0, -0.2, 0), (0, 1, 0))]
    assert axis_extent(walls, None, (0, 0, 1)) == (-0.1, 0.3, False)
    with pytest.raises(SceneError, match=r"neither periodic nor closed by walls or outlets across it"):
        axis_extent(walls, None, (1, 0, 0))
    with pytest.raises(SceneError, match=r"neither periodic nor closed by walls or outlets across it"):
        axis_extent(walls, periodic, (1, 0, 0))  # periodic along z, open along x


def grid_of(shape, periodic=(False, False), reach=0.05):
    """A grid over x in [0, 1) and y in [-0.2, 0.2): ``shape`` boxes along each."""
    return GridDecomposition((SlabDecomposition.uniform(shape[0], (1, 0, 0), 0.0, 1.0, reach, periodic[0]),
                              SlabDecomposition.uniform(shape[1], (0, 1, 0), -0.2, 0.2, reach, periodic[1])))


def brute_force_grid_ghosts(grid, positions, rank):
    """Every (row, shift) of another rank's grain, or an image, within reach of the rank's box
    along both directions: each grain and each periodic image checked against the box."""
    owners, index = grid.owner(positions), grid.index(rank)
    found = set()
    for row in range(len(positions)):
        choices = [(-1, 0, 1) if c.periodic else (0,) for c in grid.cuts]
        for images in np.ndindex(*(len(c) for c in choices)):
            m = [choices[k][i] for k, i in enumerate(images)]
            if owners[row] == rank and not any(m):
                continue
            inside = True
            for k, cut in enumerate(grid.cuts):
                x = cut.wrapped(positions[row:row + 1])[0] + m[k] * cut.length
                low = cut.edges[index[k]] if (index[k] > 0 or cut.periodic) else -np.inf
                high = cut.edges[index[k] + 1] if (index[k] < cut.ranks - 1 or cut.periodic) else np.inf
                inside &= low - cut.reach <= x < high + cut.reach
            if inside:
                shift = sum(m[k] * c.length * c.axis for k, c in enumerate(grid.cuts))
                found.add((row, tuple(np.round(shift, 12))))
    return found


@pytest.mark.parametrize("shape,periodic", [((2, 2), (False, False)), ((3, 2), (True, False)),
                                            ((2, 3), (False, True)), ((2, 2), (True, True))])
def test_grid_boxes_own_every_grain_and_hold_as_ghosts_those_within_reach_corners_included(shape, periodic):
    rng = np.random.default_rng(5)
    positions = np.column_stack([rng.uniform(-0.1, 1.1, 1500), rng.uniform(-0.25, 0.25, 1500), np.zeros(1500)])
    grid = grid_of(shape, periodic)
    owners = grid.owner(positions)
    assert grid.ranks == shape[0] * shape[1] and np.bincount(owners, minlength=grid.ranks).sum() == 1500
    for rank in range(grid.ranks):
        i, j = grid.index(rank)
        x, y = grid.cuts[0].wrapped(positions), grid.cuts[1].wrapped(positions)
        mine = owners == rank
        if i > 0:
            assert (x[mine] >= grid.cuts[0].edges[i]).all()
        if j < shape[1] - 1:
            assert (y[mine] < grid.cuts[1].edges[j + 1]).all()
        listed = set()
        for source, rows, shift in grid.halo_rows(rank, positions):
            assert (owners[rows] == source).all() and source in grid.neighbours(rank)
            listed |= {(int(row), tuple(np.round(shift, 12))) for row in rows}
        assert listed == brute_force_grid_ghosts(grid, positions, rank)
        # the corners' ghosts come from the diagonal boxes
        diagonal = [s for s, rows, _ in grid.halo_rows(rank, positions)
                    if len(rows) and all(a != b for a, b in zip(grid.index(s), (i, j)))]
        assert diagonal, rank
    for rank in range(grid.ranks):  # (each rank trades with its neighbours: both must list the other)
        assert all(rank in grid.neighbours(other) for other in grid.neighbours(rank))


def test_a_grid_box_has_eight_neighbours_inside_and_three_in_a_corner():
    grid = grid_of((3, 3))
    assert grid.neighbours(4) == [0, 1, 2, 3, 5, 6, 7, 8] and grid.neighbours(0) == [1, 3, 4]
    assert grid_of((3, 3), (True, True)).neighbours(0) == [1, 2, 3, 4, 5, 6, 7, 8]


def test_grid_cuts_move_along_each_direction_from_summed_histograms():
    rng = np.random.default_rng(2)
    positions = np.column_stack([rng.uniform(0.0, 0.3, 4000), rng.uniform(0.0, 0.2, 4000), np.zeros(4000)])
    grid = grid_of((2, 2), reach=0.02)
    before = grid.imbalance(positions)
    moved = grid.rebalanced(grid.histograms(positions, np.ones(4000), 1024))
    assert not moved.same_cuts(grid) and before > 3.0 and moved.imbalance(positions) < 1.05
    assert grid.rebalanced(grid.histograms(positions[:0], np.ones(0), 1024)) is grid


def test_slabs_while_thick_then_a_cut_across_where_it_copies_fewer_ghosts():
    reach = 0.01
    # 2 periodic slabs 0.5 m thick (halos 4 % of their grains): slabs; 2 slabs 0.05 m thick (40 %):
    # across the drum's 0.2 m (10 %); 4 of the 0.1 m (80 %): across (40 %), or 2 x 2 where the
    # extents are alike; too many for either: the limits named
    assert choose_grid(2, [(1.0, True), (0.2, False)], reach) == (2, 1)
    assert choose_grid(2, [(0.1, True), (0.2, False)], reach) == (1, 2)
    assert choose_grid(4, [(0.1, True), (0.2, False)], reach) == (1, 4)
    assert choose_grid(4, [(0.04, True), (0.04, False)], reach) == (2, 2)
    assert choose_grid(4, [(0.1, True), (0.2, False)], reach, "slabs") == (4, 1)
    assert choose_grid(6, [(0.1, True), (0.2, False)], reach, [2, 3]) == (2, 3)
    with pytest.raises(SceneError, match=r"along the decomposition axis \(0.02 m\) at most 2, across it \(0.02 m\) at "
                                         r"most 2, and no grid of 5 fits \(at most 4 ranks\)"):
        choose_grid(5, [(0.02, True), (0.02, False)], reach)
    with pytest.raises(SceneError, match="whose product is the 6 ranks"):
        choose_grid(6, [(0.1, True), (0.2, False)], reach, [2, 2])
    across = across_axis((1, 0, 0), (0, 0, -9.81))
    assert np.allclose(np.abs(across), [0, 1, 0])
    assert abs(across_axis((0, 0, 1), (0, 0, -9.81)) @ (0, 0, 1)) < 1e-12  # (gravity along the axis)


def test_a_drum_cylinder_bounds_the_direction_across_it():
    from types import SimpleNamespace

    drum = SimpleNamespace(kind="cylinder", side="inside", point=np.array([0.0, 0.3, 0.0]),
                           direction=np.array([1.0, 0.0, 0.0]), radius=-0.1)
    assert axis_extent([drum], None, (0, 1, 0)) == pytest.approx((0.2, 0.4, False))
    with pytest.raises(SceneError, match="neither periodic nor closed"):
        axis_extent([drum], None, (1, 0, 0))  # (along its own axis a cylinder bounds nothing)


def mpi_launcher():
    """``warpdem.engine.halo.find_mpiexec``'s launcher, if mpi4py imports too."""
    import importlib.util

    from warpdem.engine.halo import find_mpiexec

    if importlib.util.find_spec("mpi4py") is None:
        return None
    return find_mpiexec()


@pytest.mark.parametrize("ranks", [2, 4])
def test_ranks_exchange_their_halos_over_mpi(tmp_path, ranks):
    # Every rank builds the same grains, decomposes them (slabs along x, across y, and on 4 ranks
    # a 2 x 2 grid), sends each neighbour the rows it needs (host-staged, as GPU ranks do) and
    # checks what arrives against what the decomposition says it should hold: every grain owned
    # by one rank, every ghost's centre bitwise.
    launcher = mpi_launcher()
    if launcher is None:
        pytest.skip("mpi4py / mpiexec not installed (pip install mpi4py mpich)")
    result = subprocess.run([launcher, "-n", str(ranks), sys.executable, str(ROOT / "tests" / "mpi_halo_check.py"),
                             str(tmp_path)], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stdout + result.stderr
    for rank in range(ranks):
        line = (tmp_path / f"rank{rank}.txt").read_text()
        assert line.startswith("ok"), line


def test_two_ranks_step_the_grains_as_one_rank_does(tmp_path):
    # tests/mpi_distributed_check.py: each scene of tests/distributed_scenes.py on 2 ranks against
    # one plain Simulation, bitwise (the beds: within 1e-4 of their moves, bitwise on this CPU).
    # Checked by hand that it can fail: the chain and the bed fail when the exchange is skipped
    # (their ghosts' partners beyond the halo are missing), the pair crossing the cut when the
    # springs do not migrate with it, both moving scenes when the Gear rows do not. Also three
    # checkpoints (written on 2 ranks and resumed on 2 and on 1, written on 1 and resumed on 2)
    # that must end bitwise where the uninterrupted run ends, and ranks building different scenes,
    # which must all stop with one clear line. And the kiln (fed, discharged, a sink astride the
    # cut): on 2 ranks and resumed from a 2-rank checkpoint on 2 and on 1, bitwise a 1-rank run
    # (fails when a rebuild right after a flows pass loses the springs it carried: checked), the
    # same books as one process and within 1e-4 of the moves.
    launcher = mpi_launcher()
    if launcher is None:
        pytest.skip("mpi4py / mpiexec not installed (pip install mpi4py mpich)")
    result = subprocess.run([launcher, "-n", "2", sys.executable, str(ROOT / "tests" / "mpi_distributed_check.py"),
                             str(tmp_path)], capture_output=True, text=True, timeout=600,
                            env={**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'tests'}"})
    report = (tmp_path / "distributed.txt").read_text() if (tmp_path / "distributed.txt").exists() else ""
    assert result.returncode == 0, report + result.stdout[-3000:] + result.stderr[-3000:]
    lines = report.splitlines()
    assert len(lines) == 17 and all(line.startswith("ok") for line in lines), report


def test_four_ranks_on_2_x_2_boxes_step_the_grains_as_one_process(tmp_path):
    # tests/mpi_distributed_check.py --grid: the scenes of distributed_scenes.GRID_SCENES cut along
    # x and across it along y into 2 x 2 boxes (4 ranks on this 2-core machine: slower, not
    # wrong) against one plain Simulation, bitwise on this CPU: a pair pressed together across
    # the corner where the cuts meet (its spring on two ranks that share only that corner), a
    # pair crossing the corner (a grain migrates to the diagonal box with its springs and Gear
    # rows), a pair across a periodic wrap, the beds at rest and migrating; a 2 x 2 checkpoint
    # resumed on 4 slabs and on 1 rank. Checked by hand that it fails when a box's halo leaves out
    # the diagonal boxes' grains (the pair across the corner and both resumed checkpoints).
    launcher = mpi_launcher()
    if launcher is None:
        pytest.skip("mpi4py / mpiexec not installed (pip install mpi4py mpich)")
    result = subprocess.run([launcher, "-n", "4", sys.executable, str(ROOT / "tests" / "mpi_distributed_check.py"),
                             str(tmp_path), "--grid"], capture_output=True, text=True, timeout=600,
                            env={**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'tests'}"})
    report = (tmp_path / "distributed.txt").read_text() if (tmp_path / "distributed.txt").exists() else ""
    assert result.returncode == 0, report + result.stdout[-3000:] + result.stderr[-3000:]
    lines = report.splitlines()
    assert len(lines) == 7 and all(line.startswith("ok") for line in lines), report
    assert all("boxes (2, 2)" in line for line in lines[:5]), report


def test_one_rank_distributed_run_is_the_plain_simulation():
    # The same code path on one process (no MPI): no ghosts on a closed axis, the own images on a
    # periodic one come through the periodic kernels as in a plain run.
    from distributed_scenes import DT, SCENES, SKIN

    from warpdem import Simulation
    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    for name, make, _, _ in SCENES[:3]:
        one = DistributedSimulation(make(), LocalComm(), dt=DT, neighbor_skin=SKIN)
        one.step(200)
        plain = Simulation(make().finalize("cpu"), dt=DT, neighbor_skin=SKIN, sort_interval=0, use_graph=False)
        plain.step(200)
        assert np.array_equal(one.gather_state()["position"], plain.state.position.numpy()), name


def test_a_distributed_run_refuses_what_it_cannot_do_yet():
    from distributed_scenes import pair_across_the_cut

    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    with pytest.raises(SceneError, match="needs dt given in seconds"):
        DistributedSimulation(pair_across_the_cut(), LocalComm())
    # every grain owned once, checked at the start and after every rebuild: a lost one is named
    from distributed_scenes import DT, SKIN

    from warpdem.errors import SimulationError

    run = DistributedSimulation(pair_across_the_cut(), LocalComm(), dt=DT, neighbor_skin=SKIN)
    run.owned_rows = run.owned_rows[1:]
    with pytest.raises(SimulationError, match="own 5 grains of 6"):
        run._check_ownership()


def test_the_ownership_checksum_holds_64_bit_ids():
    # Every grain owned once is checked by counts and a checksum of the owned ids summed over the
    # ranks (an MPI sum of uint64, wrapping mod 2^64). Past 2^32 grains a plain sum of the ids
    # would overflow int64 (N (N - 1) / 2 > 9.2e18 at N > 4.3e9): the checksum takes each id's
    # low 32 bits. Pieces of a shuffled 0 ... N-1 add up to the expected value; a lost or a
    # doubled id does not; a block of ids around 2^33 gives the difference of the expected sums.
    from warpdem.engine.distributed import expected_id_checksum, id_checksum

    ids = np.random.default_rng(3).permutation(100_000)
    pieces = np.array_split(ids, 7)
    total = sum(id_checksum(piece) for piece in pieces) % (1 << 64)
    assert total == expected_id_checksum(100_000) == 100_000 * 99_999 // 2
    assert sum(id_checksum(piece) for piece in pieces[1:]) % (1 << 64) != expected_id_checksum(100_000)
    doubled = np.concatenate([ids, ids[:1]])
    assert id_checksum(doubled[1:]) + id_checksum(np.array([ids[1]])) != expected_id_checksum(100_000)
    low, high = 2**33 - 1000, 2**33 + 1000
    block = np.arange(low, high, dtype=np.int64)
    assert id_checksum(block) == (expected_id_checksum(high) - expected_id_checksum(low)) % (1 << 64)
    # across a whole block of 2^32: the ids k 2^32 + j count as j
    assert id_checksum(np.array([2**32 + 7, 3 * 2**32 + 1])) == 8


@pytest.mark.parametrize("velocity, rebuilds", [((2.0, 0.0, 0.0), (5, 10**6)), ((0.0, 2.0, 0.0), (0, 0))],
                         ids=["along the cut axis", "across it"])
def test_halo_rebuilds_carry_the_run_on_exactly(velocity, rebuilds):
    # A grain at 2 m/s along the cut axis (x) takes the halos out of date every ~60 steps: each
    # rebuild makes the rank's Simulation anew with its time, wall motion, Gear rows and springs
    # carried over. On one rank the run must stay bitwise the plain Simulation's through 6 of
    # them (it fails when the Gear rows or the springs are not carried: checked by hand on the
    # 2-rank scenes). Across the axis the ghosts stay what they are: no rebuild at all.
    from distributed_scenes import DT, SKIN, pair_across_the_cut

    from warpdem import Simulation
    from warpdem.engine.distributed import DistributedSimulation
    from warpdem.engine.halo import LocalComm

    def fast():
        b = pair_across_the_cut()
        b.add_particle("m", 0.002, (0.04, 0.02, 0.002), velocity=velocity)
        return b

    run = DistributedSimulation(fast(), LocalComm(), dt=DT, neighbor_skin=SKIN, halo_skin=2 * SKIN)  # rebuild often
    run.step(400)
    plain = Simulation(fast().finalize("cpu"), dt=DT, neighbor_skin=SKIN, sort_interval=0, use_graph=False)
    plain.step(400)
    assert rebuilds[0] <= run.refreshes <= rebuilds[1]
    got = run.gather_state()
    for key in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(got[key], getattr(plain.state, key).numpy()), key


def test_a_turning_drum_on_two_ranks_is_the_one_process_run(tmp_path):
    # tools/ranks_drum.py on scenes/rotating_drum.toml (630 grains, cut across: its slabs would be thin):
    # 300 steps settling and 300 turning, every 100 steps the centres and kinetic energy against
    # one plain Simulation; bitwise on this CPU (the sums keep one order), through several halo
    # rebuilds as the grains fall and turn (a halo skin of 0.45 mm, hardly more than the lists', so that
    # they rebuild often).
    launcher = mpi_launcher()
    if launcher is None:
        pytest.skip("mpi4py / mpiexec not installed (pip install mpi4py mpich)")
    result = subprocess.run([launcher, "-n", "2", sys.executable, str(ROOT / "tools" / "ranks_drum.py"), "--settle", "300",
                             "--rotate", "300", "--every", "100", "--halo-skin", "0.00045", "--out", str(tmp_path)], capture_output=True, text=True,
                            timeout=600, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    import json

    report = json.loads((tmp_path / "ranks_drum.json").read_text())
    assert report["largest_difference_end_m"] == 0.0 and report["largest_difference_first_m"] == 0.0, report
    assert min(report["halo_rebuilds"]) >= 5, report
    assert abs(report["kinetic_ratio"] - 1.0) < 1e-6, report
    assert (tmp_path / "ranks_drum.png").stat().st_size > 0


def test_too_many_ranks_stop_every_rank_with_one_line_and_exit_2(tmp_path):
    # 8 ranks in slabs only on a drum slice 0.02 m long whose slabs must be 8 mm thick (2 R_max
    # plus the halos' skin, a grain's diameter): each rank prints the same one line (the most
    # ranks it holds) and the run exits 2, none left waiting. (With the default decomposition,
    # "auto", the slice is cut across instead: choose_grid's own test.)
    launcher = mpi_launcher()
    if launcher is None:
        pytest.skip("mpi4py / mpiexec not installed (pip install mpi4py mpich)")
    result = subprocess.run([launcher, "-n", "8", sys.executable, str(ROOT / "tools" / "ranks_drum.py"), "--settle", "10",
                             "--rotate", "10", "--every", "10", "--out", str(tmp_path),
                             "--set", 'simulation.decomposition="slabs"'], capture_output=True, text=True,
                            timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    lines = [line for line in result.stderr.replace("ranks_drum:", "\nranks_drum:").splitlines() if line.strip()]
    assert len(lines) == 8 and all("at most 2 ranks" in line for line in lines), lines
