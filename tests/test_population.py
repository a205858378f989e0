"""Grains that enter and leave (warpdem.engine.population, engine.flows, scene.flows)."""

import json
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


def test_a_growth_past_the_device_memory_stops_the_run_with_a_message():
    sim = _pile()
    sim.max_memory = sim.memory_report()["total"] + 1000  # (room for the run as it is, not for a grown storage)
    many = sim.state.capacity
    with pytest.raises(wd.SimulationError, match="room for .* grains .*max_memory"):
        sim.population.insert(np.array([[0.05, 0.3, 0.3]]) + np.arange(many)[:, None] * [0.0, 0.0, 0.005],
                              np.zeros((many, 3)), np.full(many, 0.002), np.zeros(many, int))


@pytest.mark.parametrize("override, message", [
    ("inflows.0.mass_rate=-1", "inflows[0].mass_rate"),
    ("inflows.0.mass_rate=nan", "inflows[0].mass_rate"),
    ("inflows.0.center=[0.0, -0.03, -0.05]", "reaches outside the drum"),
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


def _kiln_run(tmp_path, *overrides):
    out = tmp_path / "kiln"
    quick = ["stages.0.duration=0.1", "inflows.0.start=0.05", "stages.1.window=0.15", "stages.1.min_duration=0.15",
             "stages.1.tolerance=0.9", "stages.1.max_duration=0.4"]
    assert main(["run", str(KILN), "--out", str(out), "--device", "cpu", "--quiet",
                 *sum((["--set", o] for o in quick + list(overrides)), [])]) == 0
    import csv

    with open(out / "mass.csv") as file:
        return out, list(csv.DictReader(file))


def test_a_dam_holds_the_bed_back_and_a_step_in_feed_changes_the_rate(tmp_path):
    # a narrow chute (room for 5 grains a pass) and a feed of 12 grains a pass: grains wait
    out, rows = _kiln_run(tmp_path, "drum.dam_height=0.025", "inflows.0.radius=0.006", "stages.2.duration=0.2",
                          "stages.2.feed_rate={ feed = 0.5 }")
    assert int(rows[-1]["removed"]) == 0  # nothing over a 25 mm dam (the fill's bed is ~12 mm deep)
    rotate = [r for r in rows if r["stage"] == "rotate"]
    span = float(rotate[-1]["time"]) - float(rotate[0]["time"])
    # grains owed at the new rate (0.5 kg/s, 7x the scene's): those fed plus those still waiting for
    # room in the chute (reported, never dropped), within a pass's grains at each end of the span
    # (the rows fall between passes: 100 steps, ~7 grains at this rate)
    owed = sum(int(rotate[-1][k]) - int(rotate[0][k]) for k in ("inserted", "waiting"))
    grain = float(np.float32(2500.0 * 4.0 / 3.0 * np.pi)) * float(np.float32(0.0025)) ** 3
    per_pass = 0.5 * 100 * json.loads((out / "summary.json").read_text())["dt"] / grain
    assert abs(owed - 0.5 * span / grain) <= 2.0 * per_pass + 1.0 and int(rotate[-1]["waiting"]) > 0
    for r in rows:
        assert int(r["initial"]) + int(r["inserted"]) == int(r["inside"]) + int(r["removed"])


def test_a_grain_that_escapes_the_drum_stops_the_run_with_its_id(tmp_path):
    from warpdem.run.scene_runs import _simulation
    from warpdem.scene.file import load_scene

    sim = _simulation(load_scene(KILN), "cpu")
    ids = sim.population.insert([[0.0, 0.0, 0.2]], [[0.0, 0.0, 0.0]], [0.0025], [0])  # far outside the drum wall
    with pytest.raises(wd.SimulationError, match=f"grain {int(ids[0])} left the drum"):
        sim.step(sim.flows.interval)


def test_steady_stage_ends_when_the_hold_up_is_within_its_tolerance():
    from types import SimpleNamespace

    from warpdem.run.flow_writers import FlowBooks
    from warpdem.run.stages import Steady

    books = FlowBooks()
    stage = Steady(window=1.0, tolerance=0.02, max_duration=10.0)
    run = SimpleNamespace(writers=[books], sim=SimpleNamespace(time=0.0), stage_start_time=0.0)

    def at(time, masses):
        books.rows = [dict(time=t, inside_kg=m) for t, m in masses]
        run.sim.time = time
        return stage.finished(run, 0.0)

    assert not at(0.5, [(0.0, 1.0), (0.25, 1.0), (0.5, 1.0)])  # younger than its window
    assert not at(2.0, [(1.0, 1.0), (1.25, 1.0), (1.5, 1.05), (2.0, 1.0)])  # 3.5 % off the mean
    assert not at(2.0, [(1.0, 0.99), (1.25, 0.995), (1.5, 1.005), (2.0, 1.01)])  # within 1 %, creeping up 1.5 %
    assert at(2.0, [(1.0, 1.0), (1.25, 1.005), (1.5, 1.01), (2.0, 1.0)])  # within 2 %, no drift to speak of


@pytest.mark.parametrize("override, message", [
    ("drum.dam_height=0.07", "not below the drum's radius"),
    ("drum.feed_opening=-0.01", "drum.feed_opening"),
    ("stages.2.feed_rate={ chute = 0.1 }", "no inflow"),
    ("stages.2.feed_rate={ feed = 0 }", "feed_rate.feed"),
])
def test_bad_kiln_settings_get_one_line_and_exit_2(tmp_path, capsys, override, message):
    assert main(["run", str(KILN), "--out", str(tmp_path), "--quiet", "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def _gear_rows(sim):
    state = sim.state
    return [derivatives[k].numpy().copy() for derivatives in (state.translational_derivatives,
                                                              state.rotational_derivatives)
            for k in range(state.derivative_rows)]


def test_removing_grains_of_the_last_rows_and_of_the_middle_moves_only_the_tail_and_keeps_every_state():
    """The last rows that stay fill the holes (``ParticleSorter.fill_holes``): grains flagged in the
    middle of memory and among the last rows (holes and flagged movers mixed) leave every other
    grain's state and springs exact, keyed by stable id, and the rows below the holes in place."""
    sim = _pile()
    lists = sim.neighbors  # (a pile at rest has near-zero floor springs: give each its own value)
    marks = np.arange(3 * lists.wall_displacement.size, dtype=np.float32).reshape(lists.wall_displacement.shape + (3,))
    lists.wall_displacement.assign(1e-6 * (1.0 + marks))
    pairs, springs = sim.contact_springs()
    assert (pairs[:, 1] < 0).sum() >= 16 and len(np.unique(springs[pairs[:, 1] < 0], axis=0)) >= 16
    before = sim.particle_state()
    gear_before = _gear_rows(sim)
    order = sim.state.particle_order.copy()
    n = len(order)
    rows = [3, 17, 40, n - 5, n - 2, n - 1]  # (the last two rows leave: a mover is not simply row n - 1)
    victims = order[rows]
    sim.population.remove(victims)
    kept = n - len(rows)
    assert np.array_equal(sim.state.particle_order[:3], order[:3])  # (rows below the first hole stay put)
    assert np.array_equal(np.sort(sim.state.particle_order), np.sort(np.setdiff1d(order, victims)))
    assert sim.state.particle_order[3] == order[n - 6] and len(sim.state.particle_order) == kept
    after = sim.particle_state()
    others = ~np.isin(before["id"], victims)
    for key in ("id", "position", "velocity", "angular_velocity"):
        assert np.array_equal(after[key], before[key][others]), key
    for rows_before, rows_after in zip(gear_before, _gear_rows(sim)):  # (the Gear rows moved with their grains)
        by_id = dict(zip(order.tolist(), rows_before[:n].tolist()))
        assert rows_after[:kept].tolist() == [by_id[g] for g in sim.state.particle_order.tolist()]
    keep = ~np.isin(pairs, victims).any(axis=1)
    after_pairs, after_springs = sim.contact_springs()
    assert np.array_equal(after_pairs, pairs[keep]) and np.array_equal(after_springs, springs[keep])
    sim.step(300)
    assert sim.particle_count == kept and np.all(np.isfinite(sim.particle_array("position")))


def test_grains_removed_and_fed_in_one_pass_keep_every_spring(tmp_path):
    """A removal leaves the lists' build (from the stash) to the next step; grains fed in the same
    pass get empty stash rows, so the next build hands no spring to them and keeps every other."""
    sim = _pile()
    pairs, springs = sim.contact_springs()
    victim = 40
    sim.population.remove([victim])  # (the API's removal rebuilds at once)
    where = np.flatnonzero(sim.state.particle_order == 41)
    sim.population._leaving[int(where[0]):int(where[0]) + 1].fill_(1)
    sim.population._count.assign(np.array([1, 0], dtype=np.int32))
    sim.population.remove_marked(rebuild=False)
    n = sim.particle_count
    sim.neighbors._stash_rows[n:n + 2].fill_(3)  # (the scratch rows past the count as earlier builds may leave them)
    ids = sim.population.insert([[0.2, 0.2, 0.2], [0.3, 0.3, 0.3]], np.zeros((2, 3)), [0.002, 0.002], [0, 0])
    kept = ~np.isin(pairs, [victim, 41]).any(axis=1)
    after_pairs, after_springs = sim.contact_springs()  # (the host view builds the lists first)
    assert np.array_equal(after_pairs, pairs[kept]) and np.array_equal(after_springs, springs[kept])
    assert not np.isin(after_pairs, ids).any()


def test_the_paraview_series_follows_the_grains_in_and_out(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    out, rows = _kiln_run(tmp_path, "simulation.vtk=true", "stages.2.duration=0.1", "inflows.0.mass_rate=0.1")
    frames = sorted((out / "vtk").glob("grains_*.vtp"))

    def ids(path):
        reader = vtk.vtkXMLPolyDataReader()
        reader.SetFileName(str(path))
        reader.Update()
        return vtk_to_numpy(reader.GetOutput().GetPointData().GetArray("id"))

    first, last = ids(frames[0]), ids(frames[-1])
    assert len(first) == int(rows[0]["inside"]) and np.array_equal(last, np.load(out / "state.npz")["id"])
    assert last.max() >= int(rows[0]["initial"]) and len(set(first) - set(last)) > 0  # some fed in, some left


def test_fed_grains_enter_clear_of_every_grain_and_wall():
    """At each pass the grains just fed overlap no grain (gap >= 0 to every other centre; the
    clearance asked is 2 % of a radius) and lie inside the drum (its wall at R, with the grains'
    radius to spare)."""
    from warpdem.run.scene_runs import _simulation
    from warpdem.scene.file import load_scene

    sim = _simulation(load_scene(KILN, overrides=["inflows.0.start=0.0", "inflows.0.mass_rate=0.2"]), "cpu")
    spec = sim.model.drum.spec
    fed = 0
    for _ in range(15):
        before = sim.population.next_id
        sim.step(sim.flows.interval)
        state = sim.particle_state()
        new = state["id"] >= before
        fed += int(new.sum())
        x, r = state["position"], state["radius"]
        for i in np.flatnonzero(new):
            gap = np.linalg.norm(x - x[i], axis=1) - r - r[i]
            gap[i] = np.inf
            assert gap.min() >= 0.0, (int(state["id"][i]), float(gap.min()))
            offset = x[i] - spec.center
            radial = np.linalg.norm(offset - (offset @ spec.axis) * spec.axis)
            assert radial <= spec.radius - r[i]
    assert fed >= 10 and sim.flows.books(sim)["waiting"] > 0  # a saturated chute: some had to wait
