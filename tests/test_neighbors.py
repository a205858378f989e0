"""Verlet neighbour lists: results do not depend on the skin or on when lists are rebuilt."""

import numpy as np
import pytest

from helpers import free_cloud
from warpdem import SceneBuilder, Simulation


def periodic_column(device="cpu"):
    """Spheres falling in a periodic box column onto a plane: contacts across the boundary."""
    rng = np.random.default_rng(5)
    b = SceneBuilder()
    b.add_material("m", density=2500.0, normal_stiffness=1e4, restitution=0.6, friction=0.5, poisson_ratio=0.3)
    r = 0.002
    axis = 2.05 * r * np.arange(5)
    grid = np.stack(np.meshgrid(axis, axis, 2.05 * r * np.arange(1, 6), indexing="ij"), -1).reshape(-1, 3)
    b.add_particles("m", r, grid, velocities=rng.normal(size=grid.shape) * 0.1)
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    b.set_periodic((1.0, 0.0, 0.0), 5 * 2.05 * r, origin=(-1.025 * r, 0.0, 0.0))
    return b.finalize(device)


@pytest.mark.parametrize("scene", ["cloud", "periodic"])
def test_skin_changes_nothing(device, scene):
    # The lists are sorted by partner, so every particle adds its pair forces in the same order
    # whatever else its list holds: a list rebuilt every step (skin 0) and one rebuilt rarely
    # (skin of a radius) must give the same bits. A contact a stale list missed would differ.
    model = free_cloud(restitution=0.5, friction=0.5, speed=0.5, device=device) if scene == "cloud" \
        else periodic_column(device)
    every_step = Simulation(model, neighbor_skin=0.0)
    rare = Simulation(model, neighbor_skin=float(model.min_particle_radius))
    seen = 0
    for _ in range(15):
        every_step.step(100)
        rare.step(100)
        seen = max(seen, every_step.measure().contacts)
    builds_every, builds_rare = int(every_step.neighbors.builds.numpy()[0]), int(rare.neighbors.builds.numpy()[0])
    assert builds_every >= 1500  # skin 0: any motion at all triggers a rebuild
    assert builds_rare < 1500 / 5, builds_rare
    assert seen > 0
    assert_same_state(every_step, rare, device)


def assert_same_state(a, b, device):
    """Bitwise on the CPU, where every particle receives its pair forces in the same order. On
    CUDA the partner's share arrives through atomics in a varying order, so runs agree to float32
    round-off grown by the collisions; there each quantity within 1e-4 of its largest magnitude
    (measured on an H100 over 1500 steps: at most 3e-6 of it; a missed or doubled contact changes
    a colliding grain's velocity by order 1)."""
    for name in ("position", "velocity", "angular_velocity"):
        x, y = getattr(a.state, name).numpy(), getattr(b.state, name).numpy()
        if device == "cpu":
            assert np.array_equal(x, y), name
        else:
            difference = np.abs(x.astype(np.float64) - y).max()
            assert difference <= 1e-4 * np.abs(x).max(), (name, difference, np.abs(x).max())


def test_neighbor_overflow_grows_the_list_and_redoes_the_step_bitwise():
    model = free_cloud(restitution=0.5, friction=0.5, speed=0.5, spacing_factor=1.01)
    small = Simulation(model, neighbor_capacity=0.01)  # 16 entries, the floor
    roomy = Simulation(model)
    small.step(800)
    roomy.step(800)
    assert small.neighbors.capacity > 16
    assert small.step_count == roomy.step_count == 800
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(small.state, name).numpy(), getattr(roomy.state, name).numpy()), name


def rows(lists):
    """{particle: its row's keys, in stored order} of a neighbour list (host copies)."""
    count, first, key = lists.pair_count.numpy(), lists.pair_first.numpy(), lists.pair_key.numpy()
    return {i: list(key[first[i]: first[i] + count[i]]) for i in range(len(count))}


def test_list_holds_each_pair_within_the_skin_once():
    # Independent float64 reference: all pairs i < j with |x_i - x_j| < R_i + R_j + skin at the
    # build, in i's row only, rows sorted and not overlapping one another.
    model = free_cloud(count_per_axis=5, spacing_factor=1.05, speed=0.0)
    skin = 0.3 * float(model.min_particle_radius)
    sim = Simulation(model, neighbor_skin=skin)
    sim.step(1)
    x = sim.evaluation.position.numpy() - sim.evaluation.displacement_since_build.numpy()  # (at the build)
    r = sim.state.radius.numpy().astype(np.float64)
    distance = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    within = (distance < r[:, None] + r[None, :] + skin) & ~np.eye(len(r), dtype=bool)
    listed = rows(sim.neighbors)
    assert sum(len(keys) for keys in listed.values()) == within.sum() // 2
    for i, keys in listed.items():
        assert keys == sorted(keys)
        assert set(keys) == {j for j in np.flatnonzero(within[i]) if j > i}, i
    first, count = sim.neighbors.pair_first.numpy(), sim.neighbors.pair_count.numpy()
    used = np.concatenate([np.arange(f, f + c) for f, c in zip(first, count)])
    assert len(np.unique(used)) == len(used) and used.max() < sim.neighbors.capacity


def test_a_pair_that_separates_past_the_skin_within_a_step_keeps_its_entry_until_corrected():
    # With no skin the list holds only touching pairs; a pair that opens is not found by the next
    # build, yet its switch-off must be corrected: the build lists it again from the stash (and
    # the bitwise skin tests above depend on it). Two spheres in a head-on impact, skin 0.
    from helpers import head_on

    sim = Simulation(head_on(0.9, wall=False), neighbor_skin=0.0)
    touching_steps, kept = 0, 0
    for _ in range(400):
        before = sim.contacts(0)
        sim.step(1)
        listed = rows(sim.neighbors)[0]
        if before and not sim.contacts(0):
            kept += 1
            assert listed == [1], listed  # listed at the step it broke, corrected, then dropped
        touching_steps += bool(before)
    assert touching_steps > 10 and kept == 1


def test_skin_changes_nothing_bitwise_in_a_turning_drum_of_wall_spheres():
    # Wall spheres are list entries too: the lists must be rebuilt as the wall turns under the
    # grains (a fast turn: the wall, not the grains, triggers most rebuilds).
    from pathlib import Path

    from warpdem.run.scene_runs import simulation_for
    from warpdem.scene.file import load_scene

    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "rotating_drum.toml",
                       ["drum.length=0.012", 'simulation.device="cpu"'])
    model = scene.builder.finalize("cpu")
    runs, wall_contacts = [], 0
    for skin in (0.0, float(model.min_particle_radius)):
        sim = simulation_for(scene, model)
        sim = type(sim)(model, dt=sim.dt, neighbor_skin=skin)
        sim.set_wall_motion(scene.drum.drum_wall, angular_velocity=30.0 * scene.drum.spec.axis)
        for _ in range(10):
            sim.step(100)
            wall_contacts = max(wall_contacts, sim.measure().wall_contacts)
        runs.append(sim)
    every_step, rare = runs
    assert wall_contacts > 5
    assert int(rare.neighbors.builds.numpy()[0]) < 1000 / 3
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(every_step.state, name).numpy(), getattr(rare.state, name).numpy()), name


def test_serial_parallel_and_gated_builds_give_the_same_rows_and_results():
    # The CPU builds its lists with one thread (cells sorted, one search per row) inside
    # wp.capture_if's branch, CUDA with a linked cell list and two passes whose kernels run every
    # step and return at once while the rebuild flag is down (gated_build). Forced onto the CPU,
    # the parallel build, in the branch and gated, must give the same rows (same keys, same
    # order), the same number of builds and so the same bits, periodic images and a wall included.
    model = periodic_column()
    serial, parallel, gated = Simulation(model), Simulation(model), Simulation(model)
    assert serial.neighbors.serial_build and not serial.neighbors.gated_build
    parallel.neighbors.serial_build = False
    gated.neighbors.serial_build, gated.neighbors.gated_build = False, True
    for _ in range(6):
        for sim in (serial, parallel, gated):
            sim.step(100)
        assert rows(serial.neighbors) == rows(parallel.neighbors) == rows(gated.neighbors)
    builds = [int(sim.neighbors.builds.numpy()[0]) for sim in (serial, parallel, gated)]
    assert builds[0] == builds[1] == builds[2] > 3, builds
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(serial.state, name).numpy(), getattr(parallel.state, name).numpy()), name
        assert np.array_equal(getattr(serial.state, name).numpy(), getattr(gated.state, name).numpy()), name


def test_wall_near_marks_the_grains_within_the_skin_of_each_analytic_wall():
    # Independent float64 reference of the gap to a plane and to a drum's cylinder at the build:
    # bit r of wall_near is set exactly where the gap is below the skin (or the grain touched).
    rng = np.random.default_rng(3)
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e4, restitution=0.6, friction=0.5)
    r, drum = 0.002, 0.03
    axis = np.arange(-drum, drum, 2.3 * r)
    x = np.stack(np.meshgrid(axis, [0.0], axis, indexing="ij"), -1).reshape(-1, 3)
    x = x + rng.uniform(-0.1 * r, 0.1 * r, size=x.shape)  # gaps of every size near the walls
    x = x[(np.hypot(x[:, 0], x[:, 2]) < drum - 1.05 * r) & (x[:, 2] > -drum + 0.01)]
    floor = x[:, 2].min() - r - 0.5 * r  # the lowest row's gaps about the skin
    b.add_particles("m", r, x)
    b.add_plane((0.0, 0.0, floor), (0.0, 0.0, 1.0), "m")
    b.add_cylinder((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), drum, "m")
    sim = Simulation(b.finalize("cpu"), neighbor_skin=0.5 * r)
    sim.step(1)
    lists = sim.neighbors
    position = sim.evaluation.position.numpy() - sim.evaluation.displacement_since_build.numpy()  # (at the build)
    radius = sim.model.initial["radius"]  # (r as the device holds it: rounded to float32)
    gap_plane = position[:, 2] - floor - radius
    gap_drum = drum - np.hypot(position[:, 0], position[:, 2]) - radius
    near = lists.wall_near.numpy()
    rows_of = lists.wall_history_row.numpy()
    for wall, gap in ((0, gap_plane), (1, gap_drum)):
        bit = (near >> rows_of[wall]) & 1
        assert np.array_equal(bit.astype(bool), gap < lists.skin), wall
        assert 0 < bit.sum() < len(bit), wall  # some near, some far: the test can fail


def wall_motion_scene(kind, device):
    """A few grains at rest, no gravity, several skins from a wall that comes to them: a plane
    moving along its normal, a plane tilting about a far pivot, or a drum moving sideways."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.8, friction=0.4)
    r = 0.005
    if kind == "piston":
        b.add_particles("m", r, np.array([[0.0, 0.0, r + 0.004], [0.03, 0.0, r + 0.006]]))
        b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m", velocity=(0.0, 0.0, 0.4))
    elif kind == "tilt":
        b.add_particles("m", r, np.array([[0.0, 0.1, r + 0.004], [0.0, 0.15, r + 0.008]]))
        b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m", angular_velocity=(4.0, 0.0, 0.0))
    else:
        b.add_particles("m", r, np.array([[0.0, 0.0, 0.0], [0.0, 0.02, 0.004]]))
        b.add_cylinder((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.012, "m", velocity=(0.5, 0.0, 0.0))
    return b.finalize(device)


@pytest.mark.parametrize("kind", ["piston", "tilt", "drum"])
def test_a_wall_that_moves_to_grains_beyond_the_skin_finds_them(device, kind):
    # The grains start farther from the wall than the skin, so the first build marks them far;
    # the wall's motion must trigger rebuilds (analytic_walls_moved) before it reaches them. Same
    # bits as lists rebuilt at every step (skin 0), and each grain was hit.
    model = wall_motion_scene(kind, device)
    every_step = Simulation(model, neighbor_skin=0.0)
    rare = Simulation(model)
    steps = int(0.03 / rare.dt)
    every_step.step(steps)
    rare.step(steps)
    speed = np.linalg.norm(rare.state.velocity.numpy(), axis=1)
    assert (speed > 0.1).all(), speed
    assert int(rare.neighbors.builds.numpy()[0]) < steps / 3
    assert_same_state(every_step, rare, device)


def test_graph_replay_and_launches_one_by_one_give_the_same_bits():
    # On the CPU (Warp 1.19) steps replay from a captured graph, list rebuilds under capture_if;
    # launched one by one from Python they must give the same bits, rebuilds and growth included.
    model = periodic_column()
    replayed, launched = Simulation(model, neighbor_capacity=0.5), Simulation(model, neighbor_capacity=0.5,
                                                                              use_graph=False)
    assert not launched.use_graph
    for run in (replayed, launched):
        for chunk in (1, 7, 300):
            run.step(chunk)
    assert replayed.capacity_growths and len(replayed.capacity_growths) == len(launched.capacity_growths)
    assert int(replayed.neighbors.builds.numpy()[0]) == int(launched.neighbors.builds.numpy()[0]) > 3
    for name in ("position", "velocity", "angular_velocity", "orientation"):
        assert np.array_equal(getattr(replayed.state, name).numpy(), getattr(launched.state, name).numpy()), name


def test_pair_kernels_with_and_without_the_wall_sphere_loop_give_the_same_bits():
    # A scene without wall spheres runs the pair kernel without the wall-sphere loop; the one with
    # it must give the same bits there (same arithmetic in the same order), a wall included.
    model = periodic_column()
    assert model.wall_sphere_count == 0
    lean, full = Simulation(model), Simulation(model)
    assert not lean.forces.pair_kernel_walks_wall_spheres
    full.forces.pair_kernel_walks_wall_spheres = True
    lean.step(300)
    full.step(300)
    assert int(lean.neighbors.builds.numpy()[0]) > 1
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(lean.state, name).numpy(), getattr(full.state, name).numpy()), name


def test_a_bed_at_rest_rebuilds_its_lists_once_per_4096_checks():
    """Nothing moves, so only the cap on checks between builds (MAX_CHECKS_BETWEEN_BUILDS)
    rebuilds: it bounds the float32 rounding of the displacement sums (kernels/list_check.py)."""
    from warpdem.kernels.list_check import MAX_CHECKS_BETWEEN_BUILDS

    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e4, restitution=0.6, friction=0.5)
    b.add_particles("m", 0.002, [(0.0, 0.0, 0.0), (0.01, 0.0, 0.0)])
    sim = Simulation(b.finalize("cpu"), integrator="verlet", dt=1e-5)  # one check per step
    sim.step(1)
    first = int(sim.neighbors.builds.numpy()[0])
    checks = int(MAX_CHECKS_BETWEEN_BUILDS)
    sim.step(2 * checks)
    assert int(sim.neighbors.builds.numpy()[0]) - first == 2


def test_the_displacement_since_the_build_sums_moves_below_float32_s_resolution_of_the_position():
    """A grain 1e4 m from the origin moving 1e-8 m per step (float32 resolves 1e-3 m there):
    the list's displacement since the build follows its float64 move."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e4, restitution=0.6, friction=0.5)
    velocity = np.array([1e-3, 2e-4, -5e-4])
    b.add_particles("m", 0.002, [(1.0e4, 3.0e3, -2.0e3)], velocities=[velocity])
    sim = Simulation(b.finalize("cpu"), integrator="verlet", dt=1e-5, neighbor_skin=4e-4)
    sim.step(1)
    builds = int(sim.neighbors.builds.numpy()[0])
    start_position = sim.evaluation.position.numpy()[0].astype(np.float64)
    start_moved = sim.evaluation.displacement_since_build.numpy()[0].astype(np.float64)
    sim.step(3000)
    assert int(sim.neighbors.builds.numpy()[0]) == builds  # 3e-5 m moved, under half the skin
    moved = sim.evaluation.position.numpy()[0] - start_position
    # float64 positions: each of the 3000 sums rounds by at most half of 1.8e-12 m (1e4 m's ulp).
    assert np.abs(moved - 3000 * 1e-5 * velocity).max() < 3000 * 0.5 * 1.82e-12
    # 3000 float32 sums of 1e-8 m steps into a sum below 4e-5 m: each rounds by at most 2^-24 of
    # the sum (2.4e-12 m), 7e-9 m in all; 1e-3 of the move.
    summed = sim.evaluation.displacement_since_build.numpy()[0] - start_moved
    assert np.linalg.norm(summed - moved) < 1e-3 * np.linalg.norm(moved)
