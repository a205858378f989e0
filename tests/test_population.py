"""Grains that enter and leave (warpdem.engine.population, engine.flows, scene.flows)."""

from pathlib import Path

import numpy as np
import pytest

import warpdem as wd
from warpdem.cli import main

KILN = Path(__file__).resolve().parents[1] / "scenes" / "rotary_kiln.toml"


def _pile():
    b = wd.SceneBuilder(gravity=(0, 0, -9.81))
    b.add_material("glass", density=2500, normal_stiffness=2e3, restitution=0.5, friction=0.5)
    for i in range(4):
        for j in range(4):
            for k in range(6):
                b.add_particle("glass", radius=0.002, position=(0.0041 * i, 0.0041 * j, 0.0025 + 0.0041 * k))
    b.add_plane(point=(0, 0, 0), normal=(0, 0, 1), material="glass")
    sim = wd.Simulation(b.finalize("cpu"))
    sim.step(3000)  # a settled pile: every grain touches others and some the floor
    return sim


def test_removal_takes_the_grains_springs_from_its_partners_and_leaves_the_rest_bitwise():
    sim = _pile()
    pairs, springs = sim.contact_springs()
    particle_pairs = pairs[pairs[:, 1] >= 0]
    ids, counts = np.unique(particle_pairs, return_counts=True)
    victim = int(ids[np.argmax(counts)])  # the grain with most partners
    before = sim.particle_state()
    left = sim.population.remove([victim])
    assert left.ids.tolist() == [victim]
    assert np.array_equal(left.position[0], before["position"][before["id"] == victim][0])
    after_pairs, after_springs = sim.contact_springs()
    keep = (pairs[:, 0] != victim) & (pairs[:, 1] != victim)
    # (a column of the pile: the grain below holds their pair in its own row, the one above in the victim's)
    assert keep.sum() <= len(pairs) - 2 and ((pairs[:, 1] == victim) & (pairs[:, 0] >= 0)).any()
    assert np.array_equal(after_pairs, pairs[keep]) and np.array_equal(after_springs, springs[keep])
    for partner in particle_pairs[(particle_pairs == victim).any(axis=1)].ravel():
        if partner != victim:
            assert victim not in sim.contacts(int(partner))
    after = sim.particle_state()
    others = before["id"] != victim
    assert np.array_equal(after["id"], before["id"][others])
    for key in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(after[key], before[key][others]), key
    sim.step(500)  # and it runs on
    assert sim.particle_count == len(before["id"]) - 1 and np.all(np.isfinite(sim.particle_array("position")))


def test_an_inserted_grain_takes_a_new_id_falls_freely_and_ids_are_never_reused():
    sim = _pile()
    sim.population.remove([5])
    n = sim.particle_count
    ids = sim.population.insert([[0.006, 0.006, 0.06]], [[0.0, 0.0, 0.0]], [0.002], [0])
    assert ids.tolist() == [96] and sim.particle_count == n + 1
    steps = 300
    sim.step(steps)
    z = sim.particle_state()["position"][sim.particle_ids() == 96][0, 2]
    t = steps * sim.dt
    # Gear-5 with its acceleration row started at g: free fall exact to round-off (1e-9 m over 6 cm)
    assert z == pytest.approx(0.06 - 0.5 * 9.81 * t**2, abs=1e-9)
    more = sim.population.insert([[0.0, 0.0, 0.08]], [[0.0, 0.0, 0.0]], [0.002], [0])
    assert more.tolist() == [97] and 5 not in sim.particle_ids()


def test_blocked_candidates_are_those_that_would_overlap_a_grain():
    sim = _pile()
    state = sim.particle_state()
    on_a_grain = state["position"][0]
    free = np.array([0.1, 0.1, 0.1])
    beside = state["position"][0] + np.array([0.0, 0.0, 0.0039])  # 3.9 mm above a 2 mm grain's centre
    blocked = sim.population.blocked(np.array([on_a_grain, free, beside]), np.full(3, 0.002), 0.0)
    assert blocked.tolist() == [True, False, True]
    clear_of_it = sim.population.blocked(np.array([state["position"][0] + [0.05, 0.05, 0.05]]), [0.002], 0.0)
    assert clear_of_it.tolist() == [False]


def test_capacity_grows_and_max_particles_stops_the_run_with_a_message():
    sim = _pile()
    capacity = sim.state.capacity
    far = np.column_stack([np.linspace(0.05, 0.5, 60), np.full(60, 0.3), np.full(60, 0.3)])
    sim.population.insert(far, np.zeros((60, 3)), np.full(60, 0.002), np.zeros(60, int))
    assert sim.state.capacity > capacity and sim.particle_count == 96 + 60
    sim.step(10)
    sim.population.max_particles = sim.state.capacity
    with pytest.raises(wd.SimulationError, match="max_particles"):
        many = sim.state.capacity
        sim.population.insert(far[:1] + np.zeros((many, 3)) + np.arange(many)[:, None] * [0.0, 0.0, 0.005],
                              np.zeros((many, 3)), np.full(many, 0.002), np.zeros(many, int))


@pytest.mark.parametrize("override, message", [
    ("inflows.0.mass_rate=-1", "inflows[0].mass_rate"),
    ("inflows.0.mass_rate=nan", "inflows[0].mass_rate"),
    ("inflows.0.center=[0.0, -0.03, -0.03]", "reaches outside the drum"),
    ("inflows.0.center=[0.0, 0.2, 0.0]", "outside the drum"),
    ("drum.inclination=30", "friction angle"),
    ("drum.inclination=50", "drum.inclination"),
    ("inflows.0.species=[\"sand\"]", "no drum species"),
])
def test_bad_flows_get_one_line_and_exit_2(tmp_path, capsys, override, message):
    assert main(["run", str(KILN), "--out", str(tmp_path), "--quiet", "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_an_outlet_over_the_feed_is_refused(tmp_path, capsys):
    scene = KILN.read_text() + '\n[[outflows]]\ntype = "below"\npoint = [0.0, 0.0, 0.0]\n'
    path = tmp_path / "kiln.toml"
    path.write_text(scene)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "overlaps outflow" in capsys.readouterr().err
