"""The study tools run (quick mode, CPU): outputs only, never timings (those are measured, not tested)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))


def test_scaling_tool_quick_mode_writes_csv_json_and_plot(tmp_path):
    import scaling

    code = scaling.main([str(ROOT / "scenes" / "rotating_drum.toml"), "--vary", "drum.length=0.02,0.03",
                         "--set", 'simulation.device="cpu"', "--warmup", "5", "--steps", "10", "--out", str(tmp_path)])
    assert code == 0
    report = json.loads((tmp_path / "scaling.json").read_text())
    assert [p["particles"] for p in report["points"]][0] < report["points"][1]["particles"]
    assert all(p["bytes_per_particle"] > 0 for p in report["points"])
    assert (tmp_path / "scaling.csv").read_text().startswith("label,device,particles")
    assert (tmp_path / "scaling.png").stat().st_size > 0


def test_scaling_tool_tiles_a_settled_slice(tmp_path):
    import scaling

    # the README's drum with a settle stage cut short (quick mode)
    text = (ROOT / "scenes" / "rotating_drum.toml").read_text()
    scene = tmp_path / "drum.toml"
    scene.write_text(text.replace("min_duration = 0.2", "min_duration = 0.005").replace("max_duration = 1.5",
                                                                                          "max_duration = 0.01"))
    code = scaling.main([str(scene), "--vary", "drum.length=0.01,0.02", "--tile", "0.01",
                         "--set", 'simulation.device="cpu"', "--warmup", "5", "--steps", "5", "--out", str(tmp_path)])
    assert code == 0
    points = json.loads((tmp_path / "scaling.json").read_text())["points"]
    assert points[1]["particles"] == 2 * points[0]["particles"]
    # copies of one bed in copies of its wall: the same contacts per grain (10 steps on, the
    # copies' rounding differs a little: 5 %)
    a, b = points[0]["contacts_per_particle"], points[1]["contacts_per_particle"]
    assert a > 0 and abs(b - a) < 0.05 * a, (a, b)


def test_scrambled_slice_permutes_every_grain_array_alike():
    import scaling

    rng = np.random.default_rng(1)
    n = 50
    tile = dict(position=rng.normal(size=(n, 3)), velocity=rng.normal(size=(n, 3)),
                angular_velocity=rng.normal(size=(n, 3)), orientation=rng.normal(size=(n, 4)),
                radius=rng.uniform(1, 2, n), id=np.arange(n), material=rng.integers(0, 2, n), length=0.01,
                wall_sphere_positions=rng.normal(size=(n, 3)), wall_sphere_radii=rng.uniform(1, 2, n))
    out = scaling.scrambled(tile)
    order = out["id"]
    assert sorted(order) == list(range(n)) and not np.array_equal(order, np.arange(n))
    for key in ("position", "velocity", "angular_velocity", "orientation", "radius", "material"):
        assert np.array_equal(out[key], tile[key][order]), key
    # the wall is not the grains': it keeps its order even where it has as many spheres
    assert out["wall_sphere_positions"] is tile["wall_sphere_positions"] and out["length"] == 0.01


def test_memory_report_adds_up():
    from helpers import free_cloud
    from warpdem import Simulation

    sim = Simulation(free_cloud())
    report = sim.memory_report()
    parts = ("model", "state", "forces", "evaluation_state", "neighbor_lists", "wall_sphere_cells", "mesh_walls")
    assert report["total"] == sum(report[p] for p in parts)
    assert report["wall_sphere_cells"] <= 16 and report["mesh_walls"] <= 16  # no sphere wall, no mesh: placeholders
    # E entries (int32 key, vec3 spring, uint8 flag), S stash entries (int32 key, vec3 spring),
    # per particle a row count and start; plus a few words. The build's scratch (cell list, the
    # stash's row index) lives in the force and torque arrays; the evaluation state holds the
    # displacement since the build (no reference positions).
    n, lists = sim.model.particle_count, sim.neighbors
    assert lists.lent and lists.cells_borrowed
    assert report["neighbor_entries"] == lists.capacity and report["stash_entries"] == lists.stash_capacity
    floor = lists.capacity * (4 + 12 + 1) + lists.stash_capacity * (4 + 12) + n * (4 + 4)
    assert floor <= report["neighbor_lists"] <= floor + 256
    assert report["forces"] == n * 24 + 8  # (+ the totals' float64)
    assert report["evaluation_state"] == n * (24 + 12 + 12 + 12) + 4  # x_p float64, v_p, omega_p, displacement; flag
    rows = sim.state.translational_derivatives.shape[0]  # x, v, omega float64, quaternion, R, material, Gear rows, time, step
    assert report["state"] == n * (3 * 24 + 16 + 4 + 4 + 2 * rows * 12) + 16  # (+ radius, material)


def test_memory_report_counts_the_wall_spheres_cell_table():
    # A drum of wall spheres: its cell table is in the report, at most WALL_GRID_CELLS_PER_SPHERE
    # buckets per sphere (4 bytes each) and the sorted sphere indices (4 bytes each).
    from warpdem.engine.model import WALL_GRID_CELLS_PER_SPHERE
    from warpdem.run.scene_runs import simulation_for
    from warpdem.scene.file import load_scene

    scene = load_scene(ROOT / "scenes" / "rotating_drum.toml", ["drum.length=0.05", 'simulation.device="cpu"'])
    sim = simulation_for(scene, scene.builder.finalize("cpu"))
    report = sim.memory_report()
    spheres = sim.model.wall_sphere_count
    assert spheres > 500
    assert 4 * spheres <= report["wall_sphere_cells"] <= (4 * WALL_GRID_CELLS_PER_SPHERE + 4) * spheres + 256


def test_step_profile_and_bandwidth_tools_run(tmp_path):
    import bandwidth
    import step_profile

    assert step_profile.main([str(ROOT / "scenes" / "rotating_drum.toml"), "--set", "drum.length=0.01", "--set",
                              'simulation.device="cpu"', "--warmup", "2", "--steps", "3", "--out", str(tmp_path)]) == 0
    profile = json.loads((tmp_path / "step_profile.json").read_text())
    assert "particle_contact_forces" in profile["seconds_per_step"]
    assert bandwidth.main(["--device", "cpu", "--mib", "4", "--repeats", "2", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "bandwidth.json").read_text())["bytes_per_second"] > 0


@pytest.mark.slow
def test_integrator_study_quick_mode_and_its_reference(tmp_path):
    import math

    import integrator_study

    # The oblique-impact reference: in gross sliding the spin is mu times the normal impulse
    # m (1 + e) v_n times the lever over I, plus the tensile end of the unclipped force and the
    # shorter lever R - h/2; both shift it by well under 2 % here (h/2R ~ 0.3 %).
    p = integrator_study.OBLIQUE
    rough = 5.0 * p["mu"] * (1.0 + p["e"]) * p["vn"] / (2.0 * p["radius"])
    assert math.isclose(integrator_study.oblique_reference_spin(), rough, rel_tol=0.02)
    assert integrator_study.main(["--quick", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "integrator_study.csv").read_text().splitlines()
    assert text[0] == "case,integrator,steps_per_contact,error"
    assert len(text) == 1 + 3 * 3 * 5  # 3 integrators x 3 step counts x 5 cases
    assert "## What the data say" in (tmp_path / "integrator_study.md").read_text()
    assert (tmp_path / "integrator_study.png").stat().st_size > 0


def test_mixing_tool_on_a_short_bidisperse_run(tmp_path):
    import mixing
    from warpdem.cli import main as warpdem_main

    text = (ROOT / "scenes" / "bidisperse_drum.toml").read_text()
    # quick mode: a settle stage that ends after 5 ms whatever the energy, a few degrees of turn
    text = text.replace("min_duration = 0.2", "min_duration = 0.005").replace("max_duration = 1.5", "max_duration = 0.01")
    text = text.replace("relative_kinetic_energy_below = 1e-3", "kinetic_energy_below = 1.0")
    scene = tmp_path / "bidisperse.toml"
    scene.write_text(text.replace("revolutions = 1", "revolutions = 0.02"))
    run = tmp_path / "run"
    assert warpdem_main(["run", str(scene), "--out", str(run), "--device", "cpu", "--quiet"]) == 0
    assert mixing.main([str(run), "--device", "cpu"]) == 0
    rows = (run / "mixing.csv").read_text().splitlines()
    assert rows[0].startswith("frame,time,time_turning,lacey_index")
    indices = [float(line.split(",")[3]) for line in rows[1:]]
    assert all(-0.5 < m < 1.5 for m in indices)  # grains placed at random on the grid: a mixed bed
    assert (run / "segregation.png").stat().st_size > 0 and "Lacey" in (run / "mixing.md").read_text()
    assert mixing.main([str(run), "--tracer", "nope"]) == 2


@pytest.mark.slow
def test_drum_regimes_quick_mode(tmp_path):
    # A slow and an over-critical drum from one settled bed (two Froude numbers, a few degrees):
    # the fast one must centrifuge (most grains ride the wall at 2.5 times the critical Fr);
    # the outputs exist; bad input is refused.
    import drum_regimes

    assert drum_regimes.main(["--quick", "--device", "cpu", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "drum_regimes.json").read_text())["rows"]
    assert [r["froude"] for r in rows] == [0.01, 2.5]
    assert rows[1]["regime"] == "centrifuging" and rows[1]["carried_share"] > 0.3
    assert rows[0]["carried_share"] < 0.05 and 20.0 < rows[0]["angle"] < 45.0
    for name in ("drum_regimes.csv", "angle_vs_froude.png", "regime_map.png", "cross_sections.png", "drum_regimes.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    with pytest.raises(SystemExit):
        drum_regimes.main(["--froude", "fast", "--out", str(tmp_path)])


def test_tiled_scene_built_at_the_tile_length_is_the_long_drum_tiled():
    # tools/scaling.py builds a tiled point at the tile's length and stretches it (the long
    # drum's own grid of grains is thrown away by the tiling): the model must be the same as
    # tiling the long drum itself, grains, wall spheres and period.
    import numpy as np
    import scaling
    from warpdem.scene.file import load_scene

    path, over = ROOT / "scenes" / "rotating_drum.toml", ['simulation.device="cpu"']
    slice_ = load_scene(path, [*over, "drum.length=0.02"])
    model = slice_.builder.finalize("cpu")
    wall = slice_.builder.walls[slice_.drum.drum_wall]
    tile = dict(length=0.02, position=model.initial["position"], radius=model.initial["radius"],
                material=model.initial["material"], velocity=model.initial["velocity"],
                angular_velocity=np.zeros_like(model.initial["velocity"]), wall_sphere_positions=wall.sphere_positions,
                wall_sphere_radii=wall.sphere_radii)
    long = load_scene(path, [*over, "drum.length=0.06"])
    scaling.tile_particles(long, tile)
    stretched = scaling.load_tiled(path, [*over, "drum.length=0.06"], tile)
    a = long.builder.finalize("cpu", check_overlaps=False)
    b = stretched.builder.finalize("cpu", check_overlaps=False)
    assert a.particle_count == b.particle_count == 3 * model.particle_count
    for key in a.initial:
        assert np.array_equal(a.initial[key], b.initial[key]), key
    assert np.array_equal(a.wall_sphere_position.numpy(), b.wall_sphere_position.numpy())
    assert a.periodic_length == b.periodic_length == 0.06
    assert np.array_equal(a.periodic_origin, b.periodic_origin)
    assert stretched.drum.spec.length == 0.06


def _kernel_tree(root: Path, factor: str) -> Path:
    """A two-module kernels/ folder: a kernel calling a wp.func of another module (which has no kernel)."""
    (root / "kernels").mkdir(parents=True)
    (root / "kernels" / "__init__.py").write_text("")
    (root / "kernels" / "scaling_law.py").write_text(
        f"import warp as wp\n\n\n@wp.func\ndef scaled(x: float):\n    return x * {factor}\n")
    (root / "kernels" / "stage.py").write_text(
        "import warp as wp\n\nfrom .scaling_law import scaled\n\n\n@wp.kernel\n"
        "def scale_in_place(values: wp.array(dtype=float)):\n    i = wp.tid()\n    values[i] = scaled(values[i])\n")
    return root


def test_ptx_diff_tells_identical_kernels_from_changed_ones(tmp_path, capsys):
    from helpers import nvrtc_available

    import ptx_diff

    if not nvrtc_available():
        pytest.skip("no NVRTC in this Warp build")
    original = _kernel_tree(tmp_path / "a", "2.0")
    same = _kernel_tree(tmp_path / "b", "2.0")
    changed = _kernel_tree(tmp_path / "c", "3.0")
    # b's module hash equals a's (same source); c's differs and must not count as a change by
    # itself: the kernel's symbol carries the hash, which the tool removes
    assert ptx_diff.main([str(original), str(same), "--out", str(tmp_path / "same")]) == 0
    report = json.loads((tmp_path / "same" / "ptx_diff.json").read_text())
    assert {"stage/scale_in_place_cuda_kernel_forward", "stage/scale_in_place_cuda_kernel_backward",
            "stage/(before the kernels)"} == set(report["identical"]), report
    assert ptx_diff.main([str(original), str(changed), "--out", str(tmp_path / "changed")]) == 1
    report = json.loads((tmp_path / "changed" / "ptx_diff.json").read_text())
    assert "stage/scale_in_place_cuda_kernel_forward" in report["differ"], report
    with pytest.raises(SystemExit) as bad:
        ptx_diff.main([str(tmp_path), str(original)])
    assert bad.value.code == 2
    assert f"{tmp_path} holds no kernels/__init__.py" in capsys.readouterr().err


def test_drum_contact_study_plans_its_runs_and_reports_the_verdicts(tmp_path):
    """The plan (cases, the spread's seeds and far centre, no repeats) and the report's verdict:
    gear5 settled below 1e-6 of its peak and within 1 degree of Verlet's angle, per case."""
    import argparse

    import drum_contact_study as study

    plan = study.planned(argparse.Namespace(integrators="gear5,verlet", far="0,0,500", seeds="3,4", cases="gammas",
                                            no_spread=False))
    assert len(plan) == 6 + 3  # three cases x two integrators, and the issue case at 500 m (seed 3) and seed 4 twice
    assert len(set(plan)) == len(plan) and ("gear5", study.ISSUE_CASE, (0.0, 0.0, 500.0), 4) in plan
    assert len(study.cases("corners")) == 4 and len(study.cases("full")) == 18

    def run(integrator, case, angle, ratio, center="0 0 0", seed=3):
        e, kt, gt = case
        row = dict(integrator=integrator, restitution=e, k_t_ratio=kt, damping_ratio=gt, center=center, seed=seed,
                   particles=100, dt=1e-5, steps_per_contact=50.0, peak_kinetic=1.0, final_kinetic=ratio,
                   final_ratio=ratio, settled_at=0.5, angle=angle, angle_std=0.5, wall_seconds=1.0, device="cpu",
                   settle_times=[0.1, 0.2], settle_kinetic=[1.0, ratio], angles=[angle])
        (tmp_path / "runs").mkdir(exist_ok=True)
        (tmp_path / "runs" / f"{integrator}{gt}{center}{seed}.json").write_text(json.dumps(row))

    run("gear5", study.ISSUE_CASE, 27.5, 4e-7)
    run("verlet", study.ISSUE_CASE, 27.0, 3e-7)
    run("gear5", (0.5, 2 / 7, 0.0), 29.5, 4e-7)  # 2 degrees off Verlet's
    run("verlet", (0.5, 2 / 7, 0.0), 27.5, 3e-7)
    run("gear5", study.ISSUE_CASE, 26.9, 4e-7, center="0 0 500")
    study.report(tmp_path)
    text = (tmp_path / "drum_contact_study.md").read_text()
    assert "within 1 deg in 1 of 2 cases" in text
    assert "Centred at (0 0 500) m: 26.90 deg, -0.35 deg from the origin" in text and (tmp_path / "drum_contact_study.png").stat().st_size > 0


def test_anywhere_study_report_takes_the_largest_deviation_per_distance(tmp_path):
    import anywhere_study

    def result(label, deviations):
        rows = [dict(axis=a, distance=d, scene="stack", quantity="wall overlap", value=1.0, origin=1.0, deviation=v)
                for d, values in deviations.items() for a, v in zip("xyz", values)]
        path = tmp_path / f"{label}.json"
        path.write_text(json.dumps(dict(label=label, rows=rows, inclines=[], refused={})))
        return str(path)

    files = [result("a", {10.0: (1e-9, 0.0, 3e-8), 1e4: (0.0, 2e-6, 0.0)}), result("b", {10.0: (0.0, 0.0, 0.9),
                                                                                       1e4: (0.0, 0.0, 110.0)})]
    anywhere_study.report(files, tmp_path)
    lines = (tmp_path / "anywhere.md").read_text().splitlines()
    assert "| 10 | 3.0e-08 | 9.0e-01 |" in lines and "| 10000 | 2.0e-06 | 1.1e+02 |" in lines


@pytest.fixture(scope="module")
def quick_kiln_study(tmp_path_factory):
    """tools/kiln_study.py --quick, once for the tests that read its files."""
    import kiln_study

    out = tmp_path_factory.mktemp("kiln") / "study"
    assert kiln_study.main(["--quick", "--out", str(out)]) == 0
    return out


def test_kiln_study_and_flow_cost_quick_modes_write_their_reports(tmp_path, quick_kiln_study):
    import flow_cost

    result = json.loads((quick_kiln_study / "kiln_study.json").read_text())["results"][0]
    assert result["holdup_kg"] > 0 and result["saeman_holdup_kg"] > 0 and result["tau_little"] > 0
    assert len(result["along_kiln"]["filling_degree"]) == len(result["h"]) == 10
    # 40 rpm in a 6 cm drum: omega^2 R / g = 0.107, past the rolling regime Saeman's model takes
    assert abs(result["bed_motion"]["froude"] - (40 * np.pi / 30) ** 2 * 0.06 / 9.81) < 1e-9
    assert len(result["bed_motion"]["speed_over_drum_by_layer"]) == 4
    # Saeman's model at the bed's measured turning rate: a bed carried round more slowly than the
    # drum moves less axially a turn, so the model stands deeper and holds more (the diagnostic)
    turning, bed = result["bed_motion"]["turning_with_drum"], result["saeman_bed_turning"]
    assert bed["turns_per_second"] == pytest.approx(40 / 60 * turning, rel=1e-12)
    assert 0 < turning < 1 and bed["holdup_kg"] > result["saeman_holdup_kg"]
    assert (quick_kiln_study / "profiles.png").stat().st_size > 0 and (quick_kiln_study / "kiln_study.md").is_file()
    assert flow_cost.main(["--warm", "200", "--steps", "200", "--rounds", "1", "--parts", "--out",
                           str(tmp_path / "cost")]) == 0
    cost = json.loads((tmp_path / "cost" / "flow_cost.json").read_text())
    assert cost["passes"] == 2 and cost["layout_changes"] == 0 and cost["graphs"]
    assert cost["parts"]["Population.mark"]["calls"] == 2 and cost["pass_over_interval_steps"] > 0


def test_kiln_rtd_reads_the_grains_inside_or_finds_their_entry_times_from_the_ids(tmp_path, quick_kiln_study, capsys):
    import shutil

    import kiln_rtd

    run = tmp_path / "point-1"
    shutil.copytree(quick_kiln_study / "point-1", run, ignore=shutil.ignore_patterns("checkpoints"))
    state = np.load(run / "state.npz")
    initial = json.loads((run / "summary.json").read_text())["particles_at_start"]
    inside = np.loadtxt(run / "inside.csv", delimiter=",", skiprows=1).reshape(-1, 2)
    fed = np.sort(state["id"][state["id"] >= initial])
    assert fed.size > 0 and np.array_equal(inside[:, 0].astype(np.int64), fed)  # every fed grain inside, by id
    assert kiln_rtd.main([str(run), "--from", "0", "--json", str(tmp_path / "a.json")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["inside_from"] == "inside.csv" and a["cohort"]["censored"] == inside.shape[0]
    assert a["holdup_kg"] > 0 and a["tau_little"] > 0
    # A run written before inside.csv: the entry times of the grains inside come from their ids
    # (fed grains take ids in entry order): from half the fed grains, the others' within one pass.
    ids, times = inside[:, 0], inside[:, 1]
    known = np.arange(ids.size) % 2 == 0
    found = kiln_rtd.entry_times_by_id(ids[~known], ids[known], times[known])
    interval = np.diff(np.unique(times)).max() if np.unique(times).size > 1 else 0.0
    assert np.all(np.abs(found - times[~known]) <= interval + 1e-12)
    (run / "inside.csv").rename(run / "inside.kept")
    with pytest.raises(SystemExit, match="no inside.csv and no fed grain has left"):
        kiln_rtd.main([str(run)])
    assert kiln_rtd.main([str(tmp_path / "nowhere")]) == 2  # (not a run: one line, no traceback)
    err = capsys.readouterr().err
    assert "mass.csv" in err and "Traceback" not in err


def test_chung_ooi_quick_mode_meets_the_analytic_and_float64_references(tmp_path):
    # Tests 1-3 against the analytic Hertz numbers within 0.5 % (measured below 0.06 %); the
    # oblique tests 4-8 against the float64 law within 2 % of their scale (measured 1.3 %, the
    # stick-slip regime's first-order step error at 200 steps a contact, tools/chung_ooi.py).
    import chung_ooi

    assert chung_ooi.main(["--quick", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "chung_ooi.json").read_text())
    assert {r["test"] for r in rows} == set(range(1, 9))
    assert max(r["deviation"] for r in rows if r["test"] <= 3) < 0.005
    held = [r for r in rows if "not held" not in r["reference_source"]]
    assert max(r["deviation"] for r in held if not r["reference_source"].startswith("Chung & Ooi")) < 0.02
    # Test 4 against the paper's digitised curves (good to ~1 % of each axis): at 45 deg (gross
    # sliding) within the digitising, at 10 deg (stick-slip, where the Hertz-Mindlin law itself
    # sits up to 4 % off the paper's spin curve) within twice what was measured (1.4 %, 4.9 %, 1.3 deg).
    published = {(r["inputs"]["angle_deg"], r["quantity"].split(": ")[-1]): r for r in rows
                 if r["reference_source"].startswith("Chung & Ooi") and r["quantity"].startswith("aluminium oxide")}
    limits = {45: (0.01, 0.03, 1.0), 10: (0.03, 0.10, 2.5)}
    for angle, (restitution, spin, rebound) in limits.items():
        for quantity, limit in (("tangential restitution", restitution), ("spin", spin)):
            row = published[(angle, f"{quantity} (published)")]
            assert abs(row["warpdem"] - row["reference"]) <= limit * abs(row["reference"]), row
        row = published[(angle, "rebound angle (published)")]
        assert abs(row["warpdem"] - row["reference"]) <= rebound, row
    # Tests 5, 6 and 8 against the paper's curves in gross sliding (the stick-slip points are
    # drawn, not held: tools/chung_ooi.py STICK_SOURCE): test 5 at v_t = 15 m/s within twice the
    # measured 1.8 %; tests 6 and 8 at w = 9 rad/s within 10 % (measured 6.8 % and 5.2 %: the
    # default convention's friction along the slip where its dashpot alone exceeds the cap,
    # docs/validation.md)
    sliding = [r for r in rows if r["reference_source"] == "Chung & Ooi (2011), digitised" and r["test"] > 4]
    assert {r["test"] for r in sliding} == {5, 6, 8}, sliding
    for r in sliding:
        assert r["deviation"] < (0.04 if r["test"] == 5 else 0.10), r
    assert {r["test"] for r in rows if "stick-slip" in r["reference_source"]} == {5, 6, 8}
    assert (tmp_path / "chung_ooi_tests5_6.png").stat().st_size > 0
    assert (tmp_path / "chung_ooi_test4.png").stat().st_size > 0
    assert (tmp_path / "chung_ooi.png").stat().st_size > 0
    assert "worst deviation" in (tmp_path / "chung_ooi.md").read_text()


def test_cohesion_sweep_quick_mode_writes_its_table_and_plots(tmp_path):
    # A 66-grain drum, two surface energies: outputs only (the sweep's numbers are in docs/validation.md).
    import cohesion_sweep

    assert cohesion_sweep.main(["--quick", "--set", "drum.radius=0.02", "--set", "drum.length=0.0084",
                                "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "cohesion_sweep.json").read_text())["points"]
    assert [r["surface_energy"] for r in rows] == [0.001, 1.5]
    assert rows[1]["bond_number"] == pytest.approx(1500 * rows[0]["bond_number"])
    assert all(np.isfinite(r["angle_deg"]) for r in rows)
    assert (tmp_path / "cohesion_sweep.png").stat().st_size > 0 and (tmp_path / "cohesion_sweep_beds.png").exists()


def test_liggghts_extrapolation_recovers_the_limit_of_first_order_runs(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "tools" / "peers"))
    import compare_liggghts

    # Q(n) = limit + c / n exactly (first order in dt ~ 1/n): the extrapolation must return the
    # limit to round-off and the observed order 1, for each code separately
    def run(steps):
        rows = [dict(case="pair", sphere=0, quantity="w_z", liggghts=-1.9315 + 40.0 / steps,
                     warpdem=-1.9317 - 90.0 / steps)]
        folder = tmp_path / f"run_{steps}"
        folder.mkdir()
        (folder / "compare_liggghts.json").write_text(json.dumps(dict(steps_per_contact=steps, rows=rows)))
        return str(folder)

    folders = [run(n) for n in (2000.0, 8000.0, 32000.0)]
    assert compare_liggghts.main(["--extrapolate", *folders, "--out", str(tmp_path / "x")]) == 0
    row = json.loads((tmp_path / "x" / "compare_liggghts_extrapolated.json").read_text())["rows"][0]
    assert row["liggghts"]["extrapolated"] == pytest.approx(-1.9315, abs=1e-12)
    assert row["warpdem"]["extrapolated"] == pytest.approx(-1.9317, abs=1e-12)
    assert row["liggghts"]["observed_order"] == pytest.approx(1.0, abs=1e-9)
    # relative to LIGGGHTS' finest value, as at each resolution
    assert row["relative_difference_extrapolated"] == pytest.approx(0.0002 / abs(-1.9315 + 40.0 / 32000.0), rel=1e-6)
    # runs not a constant factor apart are refused with the step counts named
    uneven = [folders[0], folders[1], run(16000.0)]
    assert compare_liggghts.main(["--extrapolate", *uneven]) == 2
    assert "a constant factor apart, got [2000.0, 8000.0, 16000.0]" in capsys.readouterr().err


@pytest.mark.slow  # (20 s: the suite stays under its 20 minutes on the 2-core CI machine; pytest -m slow runs it)
def test_mesh_tools_run_in_quick_mode(tmp_path):
    # tools/mesh_cost.py, tools/flighted_drum.py and tools/mesh_drum_study.py on the CPU, cut short
    # (their measurements are in docs/performance.md and docs/validation.md): their files only.
    import flighted_drum
    import mesh_cost
    import mesh_drum_study

    assert mesh_cost.main(["--settle", "100", "--warm", "50", "--steps", "50", "--rounds", "1",
                           "--out", str(tmp_path / "cost")]) == 0
    cost = json.loads((tmp_path / "cost" / "mesh_cost.json").read_text())
    assert cost["drums"]["lifters"]["triangles"] > 0 and cost["drums"]["none"]["triangles"] == 0
    assert cost["mesh_kernels"]["contact_ms"] > 0
    assert flighted_drum.main(["--rpm", "30", "--spin-up", "0.02", "--window", "0.02", "--samples", "2",
                               "--out", str(tmp_path / "flights")]) == 0
    rows = json.loads((tmp_path / "flights" / "flighted_drum.json").read_text())
    assert rows[0]["rpm"] == 30 and 0.0 <= rows[0]["held"] <= 1.0
    assert (tmp_path / "flights" / "flighted_drum.png").stat().st_size > 0
    assert mesh_drum_study.main(["--device", "cpu", "--processes", "2", "--seeds", "3", "--settle", "0.03",
                                 "--spin-up", "0.001", "--window", "0.001", "--samples", "2",
                                 "--out", str(tmp_path / "drum")]) == 0
    report = json.loads((tmp_path / "drum" / "mesh_drum.json").read_text())
    assert set(report["walls"]) == {"cylinder", "stl"} and report["stl_minus_cylinder"] is not None


def test_deme_comparison_lays_the_slice_out_whole_and_measures_both_codes_alike():
    # tools/peers/compare_deme.py: the bed both codes start from, and the physics taken from
    # either code's arrays by one function (DEME itself needs a GPU: docs/performance.md)
    sys.path.insert(0, str(ROOT / "tools" / "peers"))
    import compare_deme

    rng = np.random.default_rng(3)
    n = 50
    tile = dict(position=np.column_stack([rng.uniform(-0.05, 0.05, n), rng.uniform(-0.01, 0.01, n),
                                          rng.uniform(-0.09, -0.02, n)]),
                velocity=rng.normal(size=(n, 3)), angular_velocity=rng.normal(size=(n, 3)),
                radius=np.full(n, 0.002), length=np.float64(0.02), dt=np.float64(1e-6))
    bed = compare_deme.laid_out(tile, 5 * n + 20)
    assert bed["copies"] == 5 and bed["position"].shape == (5 * n, 3)
    # copy k is the slice shifted by a whole period along y, centred on the drum's middle
    shifts = bed["position"].reshape(5, n, 3) - tile["position"][None]
    assert np.allclose(shifts[..., [0, 2]], 0.0) and np.allclose(shifts[..., 1], (np.arange(5) - 2)[:, None] * 0.02)
    assert bed["length"] == pytest.approx(5 * 0.02 + 2 * compare_deme.DIAMETER)
    assert np.array_equal(bed["velocity"][3 * n:4 * n], tile["velocity"])
    # kinetic energy against the sum written out (solid spheres: I = 2/5 m r^2)
    m = compare_deme.DENSITY * 4 / 3 * np.pi * 0.002**3
    expected = sum(0.5 * m * v @ v + 0.5 * 0.4 * m * 0.002**2 * w @ w
                   for v, w in zip(tile["velocity"], tile["angular_velocity"]))
    flow = compare_deme.physics(tile["position"], tile["velocity"], tile["angular_velocity"], tile["radius"])
    assert flow["kinetic_energy_J"] == pytest.approx(expected, rel=1e-12)
    # a bed whose surface is a plane tilted 30 degrees about the axis reads 30 degrees (within the
    # grains' packing: the fit's sample of surface grains, 1 degree)
    x, y = np.meshgrid(np.linspace(-0.06, 0.06, 61), np.linspace(-0.01, 0.01, 6))
    layers = [np.column_stack([x.ravel(), y.ravel(), np.tan(np.radians(30)) * x.ravel() - 0.02 - 0.004 * k])
              for k in range(5)]
    bed_points = np.concatenate(layers)
    angle = compare_deme.physics(bed_points, np.zeros_like(bed_points), np.zeros_like(bed_points),
                                 np.full(len(bed_points), 0.002))["angle_of_repose_deg"]
    assert angle == pytest.approx(30.0, abs=1.0)
    with pytest.raises(SystemExit) as stop:
        compare_deme.main(["--grains", "1e5", "--codes", "warpdem,liggghts"])
    assert stop.value.code == 2


@pytest.mark.slow  # (25 s on the 2-core CI machine)
def test_deme_comparison_runs_warpdem_and_reports_a_peer_that_cannot_run(tmp_path):
    # Without a GPU the deme wheel does not load: its row says it failed, the tool exits 1, and
    # warpdem's row is complete.
    sys.path.insert(0, str(ROOT / "tools" / "peers"))
    import compare_deme

    code = compare_deme.main(["--grains", "4000", "--device", "cpu", "--codes", "warpdem,deme", "--rest", "0.002",
                              "--warm", "0.002", "--steps", "50", "--slice", "0.01", "--settle-max", "0.01",
                              "--out", str(tmp_path)])
    report = json.loads((tmp_path / "compare_deme.json").read_text())
    ours, peer = report["rows"]
    assert ours["particles"] == report["grains"] and ours["particle_steps_per_second"] > 0
    assert ours["bytes_per_grain"] > 0 and np.isfinite(ours["kinetic_energy_J"])
    if peer.get("failed"):
        assert code == 1 and "failed" in (tmp_path / "compare_deme.md").read_text()
