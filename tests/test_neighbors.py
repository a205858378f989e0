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
def test_skin_changes_nothing_bitwise(device, scene):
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
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(every_step.state, name).numpy(), getattr(rare.state, name).numpy()), name


def test_neighbor_overflow_grows_the_list_and_redoes_the_step_bitwise():
    model = free_cloud(restitution=0.5, friction=0.5, speed=0.5, spacing_factor=1.01)
    small = Simulation(model, neighbor_capacity=1)
    roomy = Simulation(model)
    small.step(800)
    roomy.step(800)
    assert small.neighbors.capacity > 1
    assert small.step_count == roomy.step_count == 800
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(small.state, name).numpy(), getattr(roomy.state, name).numpy()), name


def test_list_holds_exactly_the_pairs_within_the_skin():
    # Independent float64 reference: all pairs with |x_i - x_j| < R_i + R_j + skin at the build.
    model = free_cloud(count_per_axis=5, spacing_factor=1.05, speed=0.0)
    skin = 0.3 * float(model.min_particle_radius)
    sim = Simulation(model, neighbor_skin=skin)
    sim.step(1)
    x = sim.neighbors.reference_position.numpy().astype(np.float64)
    r = model.particle_radius.numpy().astype(np.float64)
    distance = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    within = (distance < r[:, None] + r[None, :] + skin) & ~np.eye(len(r), dtype=bool)
    count = sim.neighbors.count.numpy()
    table = sim.neighbors.neighbor.numpy()
    for i in range(len(r)):
        listed = table[: count[i], i]
        assert list(listed) == sorted(listed)
        assert set(listed) == set(np.flatnonzero(within[i])), i


def test_skin_changes_nothing_bitwise_in_a_turning_drum_of_wall_spheres():
    # Wall spheres are list entries too: the lists must be rebuilt as the wall turns under the
    # grains (a fast turn: the wall, not the grains, triggers most rebuilds).
    from pathlib import Path

    from warpdem.run import simulation_for
    from warpdem.scene_file import load_scene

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
