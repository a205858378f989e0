"""Reordering the particles by grid cell (``warpdem.engine.reorder``): a relabelling that changes nothing
but the device's order, with the contacts' history carried over exactly."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem import SceneBuilder, Simulation
from warpdem.errors import SceneError, SimulationError

RADIUS = 0.005


def mixed_bed(side=8, device="cpu", seed=0, wall_spheres=True, **material):
    """Frictional spheres on a tight lattice, ids shuffled against space, random velocities,
    between planes, on a floor of wall spheres: contacts with particles, planes and wall spheres
    within a few hundred steps. ``material``: more material keys (a rolling model)."""
    rng = np.random.default_rng(seed)
    b = SceneBuilder(gravity=(0.0, 0.0, -300.0))  # (a bed pressed together within a few hundred steps)
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.6, friction=0.5, poisson_ratio=0.3,
                   **material)
    spacing = 2.01 * RADIUS
    axis = spacing * np.arange(side)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3) + [0.0, 0.0, 2.2 * RADIUS]
    grid = grid[rng.permutation(len(grid))]
    b.add_particles("m", RADIUS, grid, velocities=rng.normal(size=grid.shape) * 0.05,
                    angular_velocities=rng.normal(size=grid.shape) * 30.0)
    b.add_plane((-1.01 * RADIUS, 0.0, 0.0), (1.0, 0.0, 0.0), "m")
    b.add_plane((spacing * side, 0.0, 0.0), (-1.0, 0.0, 0.0), "m")
    if wall_spheres:
        floor = np.arange(-1, side + 1) * 2.0 * RADIUS
        spheres = np.stack(np.meshgrid(floor, floor, [0.0], indexing="ij"), -1).reshape(-1, 3)
        b.add_wall_spheres(spheres, RADIUS, "m")
    else:
        b.add_plane((0.0, 0.0, 1.1 * RADIUS), (0.0, 0.0, 1.0), "m")
    return b.finalize(device)


def snapshot(sim: Simulation) -> dict:
    """Everything a reorder must leave as it was, in stable-id order (host copies)."""
    state = sim.particle_state()
    rows = {name: [sim.in_id_order(row) for row in getattr(sim.state, name).numpy()]
            for name in ("translational_derivatives", "rotational_derivatives")}
    contacts = {i: sim.contacts(i) for i in range(sim.model.particle_count)}
    return dict(state=state, rows=rows, contacts=contacts, counts=sim.contact_counts())


def assert_same(a: dict, b: dict, last_bits: bool = False) -> int:
    """Bitwise equal snapshots (``last_bits``: floats equal to a few units in their last place
    instead; ids, counts and contact keys still exactly); returns the number of contacts compared."""
    def same(x, y, what, rtol=1e-5):
        if not last_bits:
            np.testing.assert_array_equal(x, y, err_msg=what)
            return
        # A relabelling error (a spring seen from the wrong side, a lost or doubled contact)
        # changes a value by its whole size; the last bits of a product differ by 1e-7 of it.
        scale = float(np.abs(y).max()) if np.size(y) else 0.0
        np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-6 * scale, err_msg=what)

    for key in ("position", "velocity", "angular_velocity", "orientation"):
        same(a["state"][key], b["state"][key], key)
    for key in ("radius", "material", "id"):
        np.testing.assert_array_equal(a["state"][key], b["state"][key], err_msg=key)
    for name in a["rows"]:
        if last_bits:
            # The Gear rows above the acceleration are force differences over powers of dt: a
            # last-bit difference of a force grows there without bound (an H100, 2026-12-22, the
            # code before issue 21 and after it alike: 9.2e-5 relative in 3 of 240 values in one
            # call, 1e-2 and 5e-2 in one value in later ones). Bitwise on the CPU.
            continue
        for row_a, row_b in zip(a["rows"][name], b["rows"][name]):
            same(row_a, row_b, name)
    np.testing.assert_array_equal(a["counts"], b["counts"])
    compared = 0
    for particle, found in a["contacts"].items():
        assert found.keys() == b["contacts"][particle].keys(), particle
        for key, xi in found.items():
            same(xi, b["contacts"][particle][key], f"{particle} {key}")
            compared += 1
    return compared


def sort_keys(sim: Simulation) -> np.ndarray:
    """Each particle's cell key, in device order (an independent NumPy version of the kernel's)."""
    sorter = sim.sorter
    # (as the kernel computes it, in float32)
    offset = sim.state.position.numpy() - sorter.origin.astype(np.float32)
    c = np.floor(offset * np.float32(1.0 / sorter.cell_width)).astype(np.int64)
    coarse = np.clip(c, 0, np.array(sorter.cells) - 1) >> sorter.coarsen
    if sorter.curve == "rows":
        _, rows_y, rows_z = ((np.array(sorter.cells) - 1) >> sorter.coarsen) + 1
        return (coarse[:, 0] * rows_y + coarse[:, 1]) * rows_z + coarse[:, 2]
    key = np.zeros(len(c), dtype=np.int64)
    out = 0
    for bit in range(max(sorter.key_bits)):
        for axis in (2, 1, 0):  # z, y, x from the lowest bit up
            if bit < sorter.key_bits[axis]:
                key |= ((coarse[:, axis] >> bit) & 1) << out
                out += 1
    return key


def test_reorder_is_an_exact_relabelling_with_the_history_kept(device):
    sim = Simulation(mixed_bed(device=device), sort_interval=0)
    sim.step(400)
    before = snapshot(sim)
    kinds = {k for found in before["contacts"].values() for k in found}
    n = sim.model.particle_count
    walls = sim.model.wall_count
    assert any(k >= 0 for k in kinds) and any(-walls <= k < 0 for k in kinds) and any(k < -walls for k in kinds), \
        "the scene must have particle, plane and wall-sphere contacts"
    sim.sorter.curve = "rows"
    sim.reorder()
    assert np.all(np.diff(sort_keys(sim)) >= 0), "the particles are in the order of their cells' rows"
    sim.sorter.curve = "morton"
    sim.reorder()
    order = sim.state.particle_order
    assert sorted(order) == list(range(n)) and not np.array_equal(order, np.arange(n))
    keys = sort_keys(sim)
    assert np.all(np.diff(keys) >= 0), "the particles are in the Morton order of their cells"
    assert len(np.unique(keys)) > n // 4  # (a key per cell, not one for all)
    compared = assert_same(before, snapshot(sim))
    assert compared > n  # a dense bed: more than one contact per grain on average
    # a spring that is not zero in every contact (so a sign error on an owner change would show)
    assert np.mean([np.linalg.norm(xi) > 0 for found in before["contacts"].values() for xi in found.values()]) > 0.5


def test_reorder_grows_a_stash_that_is_too_small_and_loses_nothing(device):
    sim = Simulation(mixed_bed(side=6, wall_spheres=False, device=device), sort_interval=0)
    sim.step(300)
    before = snapshot(sim)
    sim.neighbors.reserve(stash=4)  # (the history is still in the list: it is stashed at the reorder)
    sim.reorder()
    assert sim.capacity_growths and sim.capacity_growths[-1][1] == "stash"
    assert assert_same(before, snapshot(sim)) > 4


def isolated_pairs(device="cpu", pairs=40, seed=2):
    """Stacks of two spheres far apart on a frictional floor, each grain sliding and spinning:
    the top one has one contact, the bottom one that and the floor's, whose forces are added in
    a fixed order (the pair kernel, then the wall's) whatever the particles' order. Ids shuffled
    against space."""
    rng = np.random.default_rng(seed)
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.4, poisson_ratio=0.3)
    centres = np.stack(np.meshgrid(np.arange(8), np.arange(5), [0], indexing="ij"), -1).reshape(-1, 3)[:pairs]
    bottom = centres * 10.0 * RADIUS + [0.0, 0.0, RADIUS]
    top = bottom + [0.0, 0.0, 2.0 * RADIUS * (1.0 + 1e-4)] + rng.normal(size=(pairs, 3)) * [0.05 * RADIUS, 0.05 * RADIUS, 0]
    positions = np.concatenate([bottom, top])
    velocities = rng.normal(size=(2 * pairs, 3)) * [0.02, 0.02, 0.0]
    shuffle = rng.permutation(len(positions))
    b.add_particles("m", RADIUS, positions[shuffle], velocities=velocities[shuffle],
                    angular_velocities=rng.normal(size=positions.shape) * 5.0)
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    return b.finalize(device)


def test_a_sorted_run_equals_an_unsorted_one_where_the_sums_have_one_order(device):
    """Bitwise on the CPU: with one pair contact per grain the reorder changes no sum's order, so
    any difference would be the relabelling's (a spring seen from the wrong side, a lost
    contact). On CUDA to the last bits: there the compiler contracts a*b + c*d into a fused
    multiply-add, which rounds one of the two products and not the other, so a pair whose owner
    flips at a reorder (its force then computed from the other grain's side) differs in the
    last bit of a product (measured on an H100, 2026-12-17: 4 of 240 coordinates, by 1.6e-7 of
    their size, after 400 steps and 8 reorders)."""
    plain = Simulation(isolated_pairs(device), sort_interval=0)
    sorted_ = Simulation(isolated_pairs(device), sort_interval=50)
    plain.step(400)
    sorted_.step(400)
    assert sorted_.sorter.reorders == 8  # at steps 0, 50, ..., 350
    assert not np.array_equal(sorted_.state.particle_order, np.arange(sorted_.model.particle_count))
    a, b = snapshot(plain), snapshot(sorted_)
    assert assert_same(a, b, last_bits=not plain.device.is_cpu) > 2 * 30  # most stacks touch (a top grain may be in the air, bouncing)
    # the premise: no grain has more than one particle contact
    assert max(sum(key >= 0 for key in found) for found in a["contacts"].values()) == 1
    # and the comparison to the last bits still sees a spring from the wrong side
    particle, key = next((p, k) for p, found in b["contacts"].items() for k, xi in found.items() if np.any(xi))
    b["contacts"][particle][key] = -b["contacts"][particle][key]
    with pytest.raises(AssertionError):
        assert_same(a, b, last_bits=True)


def test_checkpoint_of_a_sorted_run_resumes_bit_for_bit(tmp_path):
    """(On the CPU: there every force sum has one order, so a resumed run is the same bits.)"""
    from warpdem.run.checkpoint import load_checkpoint, restore, save_checkpoint

    sim = Simulation(mixed_bed(side=6, wall_spheres=True), sort_interval=100)
    sim.step(250)
    save_checkpoint(tmp_path / "c.npz", sim, {})
    sim.step(150)  # reorders at 300
    resumed = Simulation(mixed_bed(side=6, wall_spheres=True), sort_interval=100)
    restore(resumed, *load_checkpoint(tmp_path / "c.npz"))
    assert np.array_equal(resumed.state.particle_order, np.load(tmp_path / "c.npz")["state.particle_order"])
    resumed.step(150)
    assert sim.sorter.reorders == resumed.sorter.reorders == 4  # 0, 100, 200, 300
    assert assert_same(snapshot(sim), snapshot(resumed)) > 0


def test_simulations_share_a_static_model_while_one_reorders():
    def bed():
        return mixed_bed(side=4, wall_spheres=False)

    # The Model is static: a reordering Simulation permutes its own State only, so Simulations
    # share a model, and one made after a reorder starts in build order and steps the same.
    model = bed()
    sorting, plain = Simulation(model, sort_interval=100), Simulation(model, sort_interval=0)
    sorting.reorder()
    assert not np.array_equal(sorting.state.particle_order, model.particle_id)
    assert np.array_equal(plain.state.particle_order, model.particle_id)
    later = Simulation(model, sort_interval=0)
    for sim in (sorting, plain, later):
        state = sim.particle_state()
        np.testing.assert_array_equal(state["position"], model.initial["position"])
        np.testing.assert_array_equal(state["radius"], model.initial["radius"].astype(np.float32))
    plain.step(50)
    later.step(50)
    assert np.array_equal(plain.particle_state()["position"], later.particle_state()["position"])


def test_sort_interval_auto_and_bad_values():
    small = Simulation(mixed_bed(side=4, wall_spheres=False))
    assert small.sort_interval == 0  # "auto": too few particles to gain from it
    # bad values are bad input, refused with the scene file's messages (warpdem.scene.settings)
    for bad in (-1, 2.5, "often", True):
        with pytest.raises(SceneError) as error:
            Simulation(mixed_bed(side=4, wall_spheres=False), sort_interval=bad)
        assert error.value.key == "sort_interval"
    assert Simulation(mixed_bed(side=4, wall_spheres=False), sort_curve="morton").sorter.curve == "morton"
    with pytest.raises(SceneError, match="'hilbert'") as error:
        Simulation(mixed_bed(side=4, wall_spheres=False), sort_curve="hilbert")
    assert error.value.key == "sort_curve" and "morton" in error.value.message


def test_scene_file_sort_interval_is_checked(tmp_path):
    from warpdem.scene.file import load_scene

    text = (tmp_path / "s.toml")
    text.write_text('[simulation]\nduration = 0.01\nsort_interval = "often"\n[materials.m]\ndensity = 2500.0\n'
                    'normal_stiffness = 1e5\nrestitution = 0.5\n[[particles]]\nmaterial = "m"\nradius = 0.005\n'
                    'position = [0, 0, 0]\n')
    with pytest.raises(SceneError) as error:
        load_scene(text)
    message = str(error.value)
    assert "s.toml" in message and "simulation.sort_interval" in message and "whole number of steps" in message
    text.write_text(text.read_text().replace('sort_interval = "often"', 'sort_curve = "hilbert"'))
    with pytest.raises(SceneError) as error:
        load_scene(text)
    message = str(error.value)
    assert "s.toml" in message and "simulation.sort_curve" in message and "allowed: rows, morton" in message
    text.write_text(text.read_text().replace('"hilbert"', '"morton"').replace("restitution = 0.5", "restitution = 0.5\nfriction = 0.5"))
    assert load_scene(text).settings.sort_curve == "morton"


def test_sort_cells_do_not_depend_on_the_skin():
    a = Simulation(mixed_bed(side=4, wall_spheres=False), neighbor_skin=0.0, sort_interval=0)
    b = Simulation(mixed_bed(side=4, wall_spheres=False), neighbor_skin=0.004, sort_interval=0)
    assert a.sorter.cell_width == b.sorter.cell_width == 2.0 * float(np.float32(RADIUS))  # (radii are float32)
    assert a.sorter.cells == b.sorter.cells and np.array_equal(a.sorter.origin, b.sorter.origin)


def test_morton_keys_coarsened_to_fit_31_bits():
    """A table too large for a 31-bit Morton key drops low bits of each coordinate: forced here
    on a small table (one bit dropped), against the NumPy keys."""
    sim = Simulation(mixed_bed(side=4, wall_spheres=False), sort_interval=0)
    sim.step(50)
    sorter = sim.sorter
    bits = [int(c - 1).bit_length() for c in sorter.cells]
    sorter.coarsen, sorter.key_bits = 1, tuple(b - 1 for b in bits)
    for curve in ("morton", "rows"):
        sorter.curve = curve
        sim.reorder()
        keys = sort_keys(sim)
        assert np.all(np.diff(keys) >= 0) and keys.max() < 2 ** (sum(bits) - 3), curve
