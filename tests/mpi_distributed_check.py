"""Run by tests/test_decomposition.py under ``mpiexec -n 2``: a distributed run against one rank.

Every rank builds the same scenes; rank 0 also steps each whole scene in one plain Simulation
(the reference). The distributed run's grains, gathered on rank 0, must equal the reference
bitwise in the scenes of few contacts (tests/distributed_scenes.py: a pair pressed together
across the cut while it slides along it, a chain whose middle grain's other partner lies beyond
the halo, a pair across the periodic wrap, a grain on wall spheres across the cut), and within
1e-4 of the grains' moves on a bed with many contacts (float32 sums in another order where
atomics add in another order, as on a GPU; on the CPU it is bitwise too). Writes one line per
scene into OUT/distributed.txt (rank 0), and one per checkpoint across rank counts, and exits
1 on a failure. With tests/distributed_scenes.py
on the path (the test runs it from tests/)."""

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from distributed_scenes import DT, GRID_SCENES, SCENES, SKIN, STEPS
from warpdem import Simulation
from warpdem.engine.distributed import DistributedSimulation


def main(out: Path, device: str = "cpu", grid: bool = False) -> int:
    """``device``: where both runs go (on a GPU every scene is held to 1e-4 of its moves: the
    atomic additions' order differs between the runs; whether it came out bitwise is reported).
    ``grid``: the scenes cut into 2 x 2 boxes (``GRID_SCENES``, 4 ranks) and a checkpoint of
    theirs resumed on 4 slabs and on 1 rank, instead of the slabs' scenes."""
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    failures, lines = 0, []
    for name, make, bitwise, options in (GRID_SCENES if grid else SCENES):
        bitwise = bitwise and device == "cpu"
        distributed = DistributedSimulation(make(), comm, device=device, dt=DT, neighbor_skin=SKIN, **options)
        balancing = "load balancer" in name
        if balancing:
            distributed.balance_every_checks = 1  # (a look at the loads at every check: a short run)
            started = comm.gather(len(distributed.owned_rows), root=0)
        distributed.step(STEPS)
        got = distributed.gather_state()
        counts = comm.gather(len(distributed.owned_rows), root=0)
        refreshes = distributed.refreshes
        if rank != 0:
            continue
        reference = Simulation(make().finalize(device), dt=DT, neighbor_skin=SKIN, sort_interval=0, use_graph=False)
        touching = 0
        for _ in range(STEPS // 50):
            reference.step(50)
            totals = reference.measure()
            touching = max(touching, totals.particle_contacts + totals.wall_contacts)
        want = {key: getattr(reference.state, key).numpy() for key in ("position", "velocity", "angular_velocity")}
        moved = float(np.abs(want["position"] - make().particle_arrays()["position"]).max())
        ok = got["ids"].tolist() == list(range(len(want["position"])))
        worst = float(np.abs(got["position"] - want["position"]).max()) if ok else float("inf")
        if bitwise:
            ok = ok and all(np.array_equal(got[key], want[key]) for key in want)
        else:
            # float32 round-off of force sums in another order, grown over the collisions
            ok = ok and float(np.abs(got["position"] - want["position"]).max()) <= 1e-4 * moved
        if "corner" in name:
            # the pair's grains start in boxes diagonal to each other (their slabs differ along x
            # and along y); the one crossing the corner ends in the box diagonal to its first
            # (grain 0: x < 0, y < 0 -> x > 0, y > 0: rank 0 -> 3; its partner stays on rank 1)
            grid = distributed.decomposition
            first = grid.owner(make().particle_arrays()["position"][:2]).tolist()
            diagonal = all(a != b for a, b in zip(grid.index(first[0]), grid.index(first[1])))
            ok = ok and (diagonal if "across" in name else (first == [0, 1] and counts == [0, 1, 0, 1]))
            name = f"{name}: the pair's grains start on ranks {first}"
        if balancing:
            # all 150 on one rank at the start, within a column (30) of even after the balancer
            ok = ok and started == [150, 0] and distributed.rebalances >= 1 and max(counts) <= 90
            name = f"{name}: grains per rank at the start {started}, {distributed.rebalances} moves of the cuts"
        failures += not ok
        exact = bool(ok and all(np.array_equal(got[key], want[key]) for key in want))
        lines.append(f"{'ok' if ok else 'FAIL'} {name}: boxes {distributed.decomposition.shape}, grains per rank {counts}, largest difference in position {worst:.3g} m "
                     f"(grains moved up to {moved:.3g} m, up to {touching} contacts at once, {refreshes} halo rebuilds), {'bitwise' if bitwise else 'within 1e-4 of the move'}{' (bitwise)' if exact and not bitwise else ''}")
    if grid:
        failures += grid_checkpoint(comm, out, lines, device)
    else:
        if device == "cpu":
            failures += checkpoints(comm, out, lines)
            failures += kiln(comm, out, lines)
        failures += disagreeing_scenes(comm, lines)
    if rank == 0:
        (out / "distributed.txt").write_text("\n".join(lines) + "\n")
    failures = comm.bcast(failures, root=0)
    return 1 if failures else 0


def disagreeing_scenes(comm, lines: list) -> int:
    """Ranks that build different scenes (rank 1's grain moved by a micron) must all stop with
    the same clear error at the start, none left waiting in a collective."""
    from distributed_scenes import pair_across_the_cut

    from warpdem.errors import SceneError

    builder = pair_across_the_cut()
    if comm.Get_rank() == 1:
        grains = builder.particle_arrays()
        builder.clear_particles()
        grains["position"][0, 1] += 1e-6
        builder.add_particles("m", grains["radius"], grains["position"], velocities=grains["velocity"],
                              angular_velocities=grains["angular_velocity"])
    try:
        DistributedSimulation(builder, comm, dt=DT, neighbor_skin=SKIN)
        message = None
    except SceneError as error:
        message = str(error)
    messages = comm.gather(message, root=0)
    if comm.Get_rank() != 0:
        return 0
    ok = all(m is not None and "do not build the same scene (ranks [1] differ" in m for m in messages)
    lines.append(f"{'ok' if ok else 'FAIL'} ranks building different scenes: every rank refused: {messages}")
    return int(not ok)


def checkpoints(comm, out: Path, lines: list) -> int:
    """Checkpoints across rank counts: the pair crossing the cut (it migrates with its springs)
    stopped halfway and resumed must end bitwise where the uninterrupted run ends: written on 2
    ranks and resumed on 2 and on 1, written on 1 and resumed on 2."""
    from distributed_scenes import THIN_HALO, pair_crossing_the_cut

    from warpdem.engine.halo import LocalComm

    rank, half = comm.Get_rank(), STEPS // 2
    alone = comm.Split(color=rank, key=0)  # each rank a communicator of its own (a 1-rank run)
    reference = None
    if rank == 0:
        reference = Simulation(pair_crossing_the_cut().finalize("cpu"), dt=DT, neighbor_skin=SKIN, sort_interval=0,
                               use_graph=False)
        reference.step(2 * half)
    two = DistributedSimulation(pair_crossing_the_cut(), comm, dt=DT, neighbor_skin=SKIN, **THIN_HALO)
    two.step(half)
    two.write_checkpoint(out / "written_on_2")
    if rank == 0:
        one = DistributedSimulation(pair_crossing_the_cut(), LocalComm(), dt=DT, neighbor_skin=SKIN, **THIN_HALO)
        one.step(half)
        one.write_checkpoint(out / "written_on_1")
    comm.Barrier()
    results = {}
    for label, folder, on in (("2 -> 2", "written_on_2", comm), ("1 -> 2", "written_on_1", comm),
                              ("2 -> 1", "written_on_2", alone if rank == 0 else None)):
        if on is None:
            continue
        run = DistributedSimulation.resume(pair_crossing_the_cut(), on, out / folder, neighbor_skin=SKIN, **THIN_HALO)
        run.step(half)
        results[label] = run.gather_state()
    failures = 0
    if rank == 0:
        want = reference.state.position.numpy()
        for label, got in results.items():
            ok = got is not None and np.array_equal(got["position"], want) and np.array_equal(
                got["velocity"], reference.state.velocity.numpy())
            failures += not ok
            worst = float(np.abs(got["position"] - want).max()) if got is not None else float("inf")
            lines.append(f"{'ok' if ok else 'FAIL'} checkpoint {label} ranks, pair crossing the cut: largest difference "
                         f"in position {worst:.3g} m after {half} + {half} steps, bitwise")
    return failures


def grid_checkpoint(comm, out: Path, lines: list, device: str = "cpu") -> int:
    """The pair across the corner on 2 x 2 boxes stopped halfway, its checkpoint resumed on 4
    slabs along x and on 1 rank: bitwise where the one-process run ends (on a GPU, within 1e-4
    of the grains' moves: its atomic additions)."""
    from distributed_scenes import pair_across_the_corner

    rank, half = comm.Get_rank(), STEPS // 2
    alone = comm.Split(color=rank, key=0)
    written = DistributedSimulation(pair_across_the_corner(), comm, device=device, dt=DT, neighbor_skin=SKIN,
                                    grid=[2, 2], cuts="uniform")
    written.step(half)
    written.write_checkpoint(out / "written_on_2x2")
    results = {}
    for label, on, grid in (("2 x 2 -> 4 slabs", comm, "slabs"), ("2 x 2 -> 1", alone if rank == 0 else None, "auto")):
        if on is None:
            continue
        run = DistributedSimulation.resume(pair_across_the_corner(), on, out / "written_on_2x2", device=device,
                                           neighbor_skin=SKIN, grid=grid, cuts="uniform")
        run.step(half)
        results[label] = (run.gather_state(), run.decomposition.shape)
    failures = 0
    if rank == 0:
        reference = Simulation(pair_across_the_corner().finalize(device), dt=DT, neighbor_skin=SKIN, sort_interval=0,
                               use_graph=False)
        reference.step(2 * half)
        want = reference.state.position.numpy()
        moved = float(np.abs(want - pair_across_the_corner().particle_arrays()["position"]).max())
        for label, (got, shape) in results.items():
            ok = np.array_equal(got["position"], want) and np.array_equal(got["velocity"],
                                                                          reference.state.velocity.numpy())
            if device != "cpu":
                ok = float(np.abs(got["position"] - want).max()) <= 1e-4 * moved
            failures += not ok
            lines.append(f"{'ok' if ok else 'FAIL'} checkpoint {label} (boxes {shape}), pair across the corner: "
                         f"largest difference in position {float(np.abs(got['position'] - want).max()):.3g} m after "
                         f"{half} + {half} steps, {'bitwise' if device == 'cpu' else 'within 1e-4 of the move'}")
    return failures


def kiln_scene():
    """scenes/rotary_kiln.toml fed from the start, with a sink in the bed across the middle of the
    kiln (a box outlet astride the cut between two ranks: grains leave on both sides of it, some
    of them ghosts on the other rank) beside its open discharge end, and a second feed above the
    bed astride the cut (grains enter on both sides of it, some within the other rank's halo)."""
    from warpdem.scene.file import load_scene
    from warpdem.scene.flows import InflowSpec, OutflowSpec

    root = Path(__file__).resolve().parents[1]
    scene = load_scene(root / "scenes" / "rotary_kiln.toml", overrides=["inflows.0.start=0.0",
                                                                         'simulation.device="cpu"'])
    scene.builder.outflows.append(OutflowSpec("sink", "box", np.array([-0.03, -0.015, -0.07]),
                                              high=np.array([0.03, 0.015, -0.048])))
    scene.builder.inflows.append(InflowSpec("middle", "box", mass_rate=None, number_rate=2000.0,
                                            velocity=np.zeros(3), start=0.0, stop=np.inf, species=[0],
                                            low=np.array([-0.02, -0.02, -0.034]), high=np.array([0.02, 0.02, -0.026]),
                                            seed=5))
    return scene


def kiln(comm, out: Path, lines: list) -> int:
    """The kiln on 2 ranks: fed, discharged over its end and into the sink across the cut. It must
    end bitwise where a 1-rank distributed run ends (the same rows in id order), with the same
    books (counts fed, inside, removed, the exits' ids) as a one-process Simulation and its
    grains within float32 round-off of it; a checkpoint written on 2 ranks halfway resumes on 2
    and on 1 and ends bitwise there too. Every rebuild and flows pass checks that each grain is
    owned once. The cuts stay (no load balancer): a rebuild lists the pairs afresh, in another
    order, so runs on different numbers of ranks are bitwise alike where they rebuild at the same
    steps (the balancer of 2 ranks moves the cuts where 1 rank has none to move)."""
    from warpdem.engine.halo import LocalComm
    from warpdem.run.ranks import _auto_dt
    from warpdem.run.runner import turn_drum
    from warpdem.run.scene_runs import model_for

    rank, half = comm.Get_rank(), 1500
    scene = kiln_scene()
    options = {k: v for k, v in scene.settings.simulation_options().items() if k not in ("dt", "sort_interval")}
    options["dt"] = _auto_dt(scene, options)
    alone = comm.Split(color=rank, key=0)

    def distributed(on, resume_from=None):
        scene = kiln_scene()
        if resume_from is None:
            run = DistributedSimulation(scene.builder, on, axis=scene.drum.spec.axis, device="cpu", **options,
                                        balance_threshold=None)
            turn_drum(run, scene.drum, True)
        else:
            run = DistributedSimulation.resume(scene.builder, on, resume_from, axis=scene.drum.spec.axis,
                                               device="cpu", balance_threshold=None, **options)
        return run

    def books(run):
        exits = sorted(e[0] for e in run.flows.exits)
        return dict(run.flows.books(run), exits=exits)

    two = distributed(comm)
    two.step(half)
    halfway = two.gather_state()
    two.write_checkpoint(out / "kiln_on_2")
    two.step(half)
    results = {"2 ranks": (two.gather_state(), books(two), two.refreshes)}
    for label, on in (("resumed 2 -> 2", comm), ("resumed 2 -> 1", alone if rank == 0 else None)):
        if on is not None:
            run = distributed(on, out / "kiln_on_2")
            run.step(half)
            results[label] = (run.gather_state(), books(run), run.refreshes)
    if rank != 0:
        return 0
    one = distributed(LocalComm())
    one.step(2 * half)
    want, want_books = one.gather_state(), books(one)
    scene = kiln_scene()
    plain = Simulation(model_for(scene, "cpu"), sort_interval=0, **options)
    turn_drum(plain, scene.drum, True)
    plain.step(half)
    order = np.argsort(plain.state.particle_order.astype(np.int64), kind="stable")
    plain_ids = plain.state.particle_order[order].astype(np.int64)
    plain_state = {key: getattr(plain.state, key).numpy()[order] for key in ("position", "velocity", "angular_velocity")}
    plain.step(half)
    plain_books = dict(plain.flows.books(plain), exits=sorted(e[0] for e in plain.flows.exits))
    failures = 0
    for label, (got, got_books, refreshes) in results.items():
        ok = got["ids"].tolist() == want["ids"].tolist() and got_books == want_books and all(
            np.array_equal(got[key], want[key]) for key in ("position", "velocity", "angular_velocity"))
        failures += not ok
        lines.append(f"{'ok' if ok else 'FAIL'} kiln {label} against 1 rank: {got_books['inserted']} fed, "
                     f"{got_books['removed']} removed, "
                     f"{got_books['inside']} inside after {2 * half} steps, {refreshes} halo rebuilds, bitwise")
    # The one-process run: its removals move rows into the holes, and the ranks' rebuilds list the
    # pairs afresh (the force sums add in another order): halfway, within 1e-4 of the grains'
    # moves, the float32 round-off of those sums grown over 1500 steps of a dense bed, as the
    # beds of SCENES are held (by 3000 steps the grains fed in the middle have landed and it grew
    # to ~2e-3: a bed's chaos); at the end the same books (counts, the exits' ids).
    start = scene.builder.particle_arrays()["position"]
    initial = halfway["ids"] < len(start)
    moved = float(np.abs(halfway["position"][initial] - start[halfway["ids"][initial]]).max())
    same_ids = plain_ids.tolist() == halfway["ids"].tolist()
    worst = float(np.abs(plain_state["position"] - halfway["position"]).max()) if same_ids else float("inf")
    ok = same_ids and plain_books == want_books and worst <= 1e-4 * moved
    failures += not ok
    exact = same_ids and all(np.array_equal(plain_state[k], halfway[k]) for k in plain_state)
    lines.append(f"{'ok' if ok else 'FAIL'} kiln on ranks against one process: the same books after {2 * half} steps, "
                 f"halfway the same ids and a largest difference in position {worst:.3g} m (grains moved up to "
                 f"{moved:.3g} m){' (bitwise)' if exact else ''}")
    return failures


if __name__ == "__main__":
    flags = [a for a in sys.argv[2:] if a.startswith("--")]
    devices = [a for a in sys.argv[2:] if not a.startswith("--")]
    raise SystemExit(main(Path(sys.argv[1]), *devices[:1], grid="--grid" in flags))
