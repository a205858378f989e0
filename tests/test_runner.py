"""One runner for every scene: the Python API equals the scene file bitwise, interrupted runs
resume bitwise (their trajectories readable up to the last frame), plain scenes get the same
outputs, the ParaView series holds the state, frames are never kept in memory."""

import csv
import json
import re
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

import warpdem as wd
from warpdem.cli import main
from warpdem.io.usd import read_frames
from warpdem.run.scene_runs import resume_run, run_scene
from warpdem.scene.file import load_scene

ROOT = Path(__file__).resolve().parents[1]
QUIET = dict(progress=False, log=lambda s: None)
STATE_KEYS = ("position", "velocity", "angular_velocity", "orientation", "time", "contact_pairs", "contact_springs")
# A shorter run of the same scene: settle to half the peak after 0.02 s, then 0.02 revolutions.
SHORT_FILE = ["stages.0.relative_kinetic_energy_below=0.5", "stages.0.min_duration=0.02", "stages.1.revolutions=0.02",
              "simulation.device=\"cpu\""]
SHORT_SCRIPT = {"relative_kinetic_energy_below=1e-3, min_duration=0.2": "relative_kinetic_energy_below=0.5, "
                "min_duration=0.02", "revolutions=2)": "revolutions=0.02)", 'finalize("auto")': 'finalize("cpu")'}


def assert_same_state(a: Path, b: Path) -> None:
    x, y = np.load(a), np.load(b)
    for key in STATE_KEYS:
        assert np.array_equal(x[key], y[key]), key


def test_readme_python_drum_script_equals_the_scene_file_bitwise(tmp_path, monkeypatch):
    # The README shows scenes/rotating_drum.py; run shortened (the same edits on both sides) it
    # must give bitwise the state of scenes/rotating_drum.toml: the same builder calls, stages and
    # writers in the same order, the same kernels.
    script = (ROOT / "scenes" / "rotating_drum.py").read_text()
    readme = (ROOT / "README.md").read_text()
    assert script.split('"""', 2)[2].strip() in readme, "README shows scenes/rotating_drum.py as it is"
    for old, new in SHORT_SCRIPT.items():
        assert old in script, old
        script = script.replace(old, new)
    monkeypatch.chdir(tmp_path)
    exec(compile(script, "rotating_drum.py", "exec"), {"__name__": "__main__"})
    scene = load_scene(ROOT / "scenes" / "rotating_drum.toml", SHORT_FILE)
    run_scene(scene, tmp_path / "file", **QUIET)
    assert_same_state(tmp_path / "runs" / "rotating_drum_py" / "state.npz", tmp_path / "file" / "state.npz")
    python_rows = (tmp_path / "runs" / "rotating_drum_py" / "energy.csv").read_text()
    assert python_rows == (tmp_path / "file" / "energy.csv").read_text()


def test_interrupted_box_fill_resumes_bitwise_and_its_usd_is_readable_to_the_last_frame(tmp_path):
    scene = ROOT / "scenes" / "box_fill.toml"
    overrides = ["simulation.duration=0.03", "simulation.device=\"cpu\"", "simulation.vtk=true"]
    whole = run_scene(load_scene(scene, overrides), tmp_path / "whole", **QUIET)
    steps = whole.simulation.step_count
    with pytest.raises(wd.RunInterrupted) as stop:
        run_scene(load_scene(scene, overrides), tmp_path / "cut", interrupt_after_step=steps // 2, **QUIET)
    # the run stopped: the trajectory written so far opens, every frame up to the last one
    frames = read_frames(tmp_path / "cut" / "trajectory.usdc")
    assert 2 <= len(frames["times"]) < len(read_frames(tmp_path / "whole" / "trajectory.usdc")["times"])
    assert np.all(np.isfinite(frames["positions"]))
    resumed = resume_run(stop.value.checkpoint, **QUIET)
    assert resumed.simulation.step_count == steps
    assert_same_state(tmp_path / "whole" / "state.npz", tmp_path / "cut" / "state.npz")
    for name in ("energy.csv", "trajectory.pvd"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "cut" / name).read_text(), name
    a, b = read_frames(tmp_path / "whole" / "trajectory.usdc"), read_frames(tmp_path / "cut" / "trajectory.usdc")
    assert np.array_equal(a["times"], b["times"]) and np.array_equal(a["positions"], b["positions"])


def test_a_resume_drops_frames_written_after_its_checkpoint(tmp_path):
    # A run killed after its checkpoint wrote more frames; resuming from the checkpoint rewrites
    # them (the checkpoint says how many frames it had), so the trajectory has each frame once.
    scene = ROOT / "scenes" / "box_fill.toml"
    overrides = ["simulation.duration=0.02", "simulation.device=\"cpu\""]
    whole = run_scene(load_scene(scene, overrides), tmp_path / "run", **QUIET)
    expected = read_frames(tmp_path / "run" / "trajectory.usdc")
    with pytest.raises(wd.RunInterrupted) as stop:
        run_scene(load_scene(scene, overrides), tmp_path / "other", interrupt_after_step=whole.simulation.step_count // 3,
                  **QUIET)
    # put the complete run's frames into the interrupted run's folder, as if it had gone on and died
    shutil.rmtree(tmp_path / "other" / "trajectory.frames")
    shutil.copytree(tmp_path / "run" / "trajectory.frames", tmp_path / "other" / "trajectory.frames")
    resume_run(stop.value.checkpoint, **QUIET)
    again = read_frames(tmp_path / "other" / "trajectory.usdc")
    assert np.array_equal(again["times"], expected["times"])
    assert np.array_equal(again["positions"], expected["positions"])


def test_paraview_series_holds_every_array_of_the_state(tmp_path):
    from warpdem.io.vtk import read_polydata

    out = tmp_path / "drum"
    assert main(["run", str(ROOT / "scenes" / "rotating_drum.toml"), "--out", str(out), "--quiet", "--vtk",
                 *[x for s in SHORT_FILE for x in ("--set", s)]]) == 0
    collection = (out / "trajectory.pvd").read_text()
    entries = re.findall(r'timestep="([^"]+)" part="(\d)" name="([a-z_]+)" file="([^"]+)"', collection)
    summary = json.loads((out / "summary.json").read_text())
    grains = [e for e in entries if e[2] == "grains"]
    assert len(grains) == summary["vtk_frames"] == summary["frames"]
    assert {e[2] for e in entries} == {"grains", "wall_spheres"}  # a drum of wall spheres, periodic: no planes
    times = [float(e[0]) for e in grains]
    assert times == sorted(times) and times[0] == 0.0
    state = np.load(out / "state.npz")
    last = read_polydata(out / grains[-1][3])
    assert float(grains[-1][0]) == float(state["time"])
    assert last["points"].dtype == np.float64 and np.array_equal(last["points"], state["position"])
    for key in ("radius", "velocity", "angular_velocity", "orientation", "material", "id"):
        assert np.array_equal(last[key], state[key]), key
    assert np.array_equal(last["species"], state["species"])
    # contact counts: each touching pair counts for both grains, a wall contact for the grain
    pairs = state["contact_pairs"]
    expected = np.bincount(pairs[:, 0], minlength=len(state["id"])) + np.bincount(
        pairs[pairs[:, 1] >= 0, 1], minlength=len(state["id"]))
    assert np.array_equal(last["contacts"], expected)
    walls = read_polydata(out / [e for e in entries if e[2] == "wall_spheres"][-1][3])
    assert len(walls["radius"]) == summary["wall_spheres"] and np.allclose(walls["radius"], 0.002)
    # the wall spheres sit on the drum's circle of radius R + r_w about the axis (y)
    assert np.allclose(np.hypot(walls["points"][:, 0], walls["points"][:, 2]), 0.042, rtol=1e-6)


def test_plane_walls_are_drawn_where_they_are(tmp_path):
    from warpdem.io.vtk import read_polydata

    out = tmp_path / "box"
    assert main(["run", str(ROOT / "scenes" / "box_fill.toml"), "--out", str(out), "--quiet", "--vtk",
                 "--set", "simulation.duration=0.005"]) == 0
    walls = read_polydata(out / "vtk" / "walls_000000.vtp")
    scene = load_scene(ROOT / "scenes" / "box_fill.toml")
    planes = scene.builder.walls
    assert sorted(set(walls["wall"].tolist())) == list(range(len(planes)))
    corners = walls["points"].reshape(len(planes), 4, 3)
    for w, wall in enumerate(planes):
        distance = (corners[w] - wall.point) @ wall.direction
        assert np.allclose(distance, 0.0, atol=1e-12), w  # each square lies in its plane


def test_python_run_without_a_drum_refuses_drum_stages_and_runs_for_a_duration(tmp_path):
    b = wd.SceneBuilder()
    b.add_material("glass", density=2500.0, normal_stiffness=1e4, restitution=0.5, friction=0.3)
    b.add_lattice("glass", radius=0.002, origin=(0.0, 0.0, 0.01), counts=(3, 3, 3), random_speed=0.1, seed=1)
    b.add_plane(point=(0, 0, 0), normal=(0, 0, 1), material="glass")
    sim = wd.Simulation(b.finalize("cpu"))
    with pytest.raises(wd.SceneError, match="has none"):
        wd.Run(sim, stages=[wd.Rotate(revolutions=1)])
    run = wd.Run(sim, stages=[wd.RunFor(duration=0.01)], writers=[wd.EnergyCsv(every=0.002), wd.StateFile()], **QUIET)
    result = run.execute(tmp_path / "plain")
    assert result.simulation.step_count == sim.steps_for(0.01)
    with open(tmp_path / "plain" / "energy.csv") as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == 6 and {r["stage"] for r in rows} == {"run"}
    other = wd.Simulation(b.finalize("cpu"))
    other.run(duration=0.01)
    assert np.array_equal(other.particle_state()["position"], np.load(tmp_path / "plain" / "state.npz")["position"])


@pytest.mark.parametrize("kwargs, key", [
    (dict(relative_kinetic_energy_below=2.0), "relative_kinetic_energy_below"),
    (dict(kinetic_energy_below=1e-6, relative_kinetic_energy_below=1e-3), "kinetic_energy_below"),
    (dict(relative_kinetic_energy_below=1e-3, min_duration=2.0, max_duration=1.0), "min_duration")])
def test_settle_refuses_what_the_scene_file_refuses(kwargs, key, tmp_path):
    with pytest.raises(wd.SceneError) as python:
        wd.Settle(**kwargs)
    assert python.value.key == key
    text = (ROOT / "scenes" / "rotating_drum.toml").read_text()
    table = "\n".join(f"{k} = {v!r}" for k, v in kwargs.items())
    text = re.sub(r"relative_kinetic_energy_below = 1e-3.*\nmin_duration = 0.2\nmax_duration = 1.5", table, text)
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(wd.SceneError) as file:
        load_scene(tmp_path / "bad.toml")
    assert file.value.key == f"stages[0].{key}" and file.value.message == python.value.message


@pytest.mark.parametrize("change, key", [(dict(packing_fraction=0.95), "packing_fraction"), (dict(wall="cyl"), "wall"),
                                         (dict(fill_fraction=1.2), "fill_fraction"), (dict(length=0.006), "length")])
def test_drum_spec_refuses_what_the_scene_file_refuses(change, key, tmp_path):
    def spec(**extra):
        options = dict(radius=0.04, length=0.02, rpm=30.0, material="steel", fill_fraction=0.35,
                       species=[wd.Species("glass", 0.004, material="glass")])
        return wd.DrumSpec(**dict(options, **extra))

    b = wd.SceneBuilder()
    b.add_material("glass", density=2500.0, normal_stiffness=1e3, restitution=0.7, friction=0.5)
    b.add_material("steel", density=7800.0, normal_stiffness=1e3, restitution=0.7, friction=0.6)
    with pytest.raises(wd.SceneError) as python:
        b.add_drum(spec(**change))
    name, value = next(iter(change.items()))
    with pytest.raises(wd.SceneError) as file:
        load_scene(ROOT / "scenes" / "rotating_drum.toml", [f"drum.{name}={json.dumps(value)}"])
    assert python.value.key.removeprefix("drum.") == key and file.value.key == f"drum.{key}"
    assert python.value.message == file.value.message


def test_drum_module_docstring_example_runs():
    # warpdem/scene/drum.py's example (rpm= once raised a TypeError)
    import warpdem.scene.drum as drum_module

    example = drum_module.__doc__.split("\n\n")[1]
    assert "DrumSpec(" in example and "rpm=10" in example
    builder = wd.SceneBuilder()
    builder.add_material("glass", density=2500.0, normal_stiffness=1e3, restitution=0.7, friction=0.5)
    builder.add_material("steel", density=7800.0, normal_stiffness=1e3, restitution=0.7, friction=0.6)
    namespace = dict(DrumSpec=wd.DrumSpec, Species=wd.Species, builder=builder)
    exec(textwrap.dedent(example), namespace)
    assert namespace["layout"].spec.angular_speed == pytest.approx(2 * 3.141592653589793 * 10 / 60)
    assert builder.drum is namespace["layout"] and sum(namespace["layout"].counts) > 0


def test_a_checkpoint_of_the_runner_before_is_refused_clearly(tmp_path, capsys):
    # Format 3 (frames inside, no writers' progress) cannot be resumed by this runner: one clear line.
    import io

    meta = dict(format="warpdem-checkpoint", version=3, warpdem_version="0.1.0")
    buffer = io.BytesIO()
    np.savez(buffer, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    (tmp_path / "old.ckpt.npz").write_bytes(buffer.getvalue())
    assert main(["resume", str(tmp_path / "old.ckpt.npz"), "--quiet"]) == 2
    message = capsys.readouterr().err
    assert "format version 3" in message and "before its runner" in message and "Traceback" not in message
