"""The drum workflow: filling, wall spheres, stages, outputs (USD, plots), checkpoints, resume."""

import csv
import json
import math

import numpy as np
import pytest

from warpdem.cli import main
from warpdem.scene.drum import DrumSpec, Species, build_drum, particle_counts
from warpdem.scene.file import load_scene
from warpdem.run.scene_runs import resume_run, run_scene, scene_run, simulation_for, model_for
from warpdem import RunInterrupted
from warpdem import SceneBuilder, SimulationError

TINY = """
[simulation]
device = "cpu"
gravity = [0.0, 0.0, -9.81]
output_interval = 0.01
fps = 50
seed = 3

[materials.glass]
density = 2500.0
normal_stiffness = 1.0e3
poisson_ratio = 0.25
restitution = 0.7
friction = 0.5

[drum]
radius = 0.02
length = 0.012
axis = [0.0, 1.0, 0.0]
rpm = 20.0
material = "glass"
wall = "spheres"
wall_sphere_radius = 0.0015
ends = "periodic"
fill_fraction = 0.3

[[drum.species]]
name = "small"
diameter = 0.003
fraction = 0.5
material = "glass"
color = "blue"

[[drum.species]]
name = "large"
diameter = 0.004
fraction = 0.5
material = "glass"
color = [0.9, 0.5, 0.1]

[[stages]]
type = "settle"
relative_kinetic_energy_below = 0.02
min_duration = 0.05
max_duration = 0.5

[[stages]]
type = "rotate"
duration = 0.08
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def test_counts_follow_fill_fraction_and_size_distribution():
    # number basis: n_i = w_i phi f pi R^2 L / sum_j w_j pi d_j^3/6 (module docstring); mass basis:
    # n_i rho_i V_i proportional to w_i with the volumes adding up to phi f pi R^2 L. Exact
    # arithmetic, rounded to integers.
    species = [Species("a", 0.003, 0.5, "m"), Species("b", 0.004, 0.5, "m")]
    spec = DrumSpec(radius=0.05, length=0.02, species=species, material="m", fill_fraction=0.3,
                    packing_fraction=0.6)
    solid = 0.6 * 0.3 * math.pi * 0.05**2 * 0.02
    v = np.pi * np.array([0.003, 0.004]) ** 3 / 6
    total = solid / (0.5 * v).sum()
    assert particle_counts(spec, [2500, 2500]) == [round(0.5 * total)] * 2
    spec.fraction_basis = "mass"
    n = particle_counts(spec, [2500.0, 7800.0])
    mass = np.array(n) * v * [2500.0, 7800.0]
    assert mass[0] / mass.sum() == pytest.approx(0.5, abs=0.01)
    assert (np.array(n) * v).sum() == pytest.approx(solid, rel=0.01)


def test_bed_is_placed_inside_without_overlaps_and_wall_gaps_stop_the_smallest_grain(tiny):
    scene = load_scene(tiny)
    drum = scene.drum
    model = scene.builder.finalize("cpu")  # refuses any initial overlap (tested in test_bad_input)
    x = model.initial["position"]
    radial = np.hypot(x[:, 0], x[:, 2])
    r = model.initial["radius"]
    assert np.all(radial + r <= 0.02 + 1e-12)
    assert sorted(np.bincount(drum.species_index).tolist()) == sorted(drum.counts)
    # Independent check of the wall: a grain of radius r crosses the wall only if its centre can
    # reach the surface of the wall spheres' centres (radius R + r_w) at distance >= r_w + r from
    # every wall sphere. Sample that surface densely: the widest hole must be below the smallest grain.
    centers = model.wall_sphere_position.numpy().astype(np.float64)
    r_w, r_min = 0.0015, 0.0015
    theta = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    ys = np.linspace(-0.006, 0.006, 49)
    t, y = np.meshgrid(theta, ys)
    samples = np.stack([(0.02 + r_w) * np.cos(t).ravel(), y.ravel(), (0.02 + r_w) * np.sin(t).ravel()], axis=1)
    # periodic along y: compare with the wall spheres' images one period away
    images = np.concatenate([centers + [0.0, k * 0.012, 0.0] for k in (-1, 0, 1)])
    nearest = np.min(np.linalg.norm(samples[:, None, :] - images[None, :, :], axis=2), axis=1)
    assert nearest.max() - r_w < r_min
    assert drum.wall_gap_radius == pytest.approx(nearest.max() - r_w, rel=0.05)


def test_too_coarse_wall_spheres_are_refused(tiny):
    from warpdem.errors import SceneError

    with pytest.raises(SceneError, match="wall_sphere_radius <"):
        load_scene(tiny, ["drum.wall_sphere_radius=0.006"])


def test_wall_spheres_follow_the_prescribed_rotation_exactly(tiny):
    # After settling and part of a rotation, every wall sphere sits at R(omega (t - t_s)) x0 about
    # the drum centre, computed here in float64: within float32 rounding (1e-6 of the radius).
    scene = load_scene(tiny)
    result = run_scene(scene, tiny.parent / "out", progress=False, log=lambda s: None)
    sim = result.simulation
    rotate = result.summary["stages"][1]
    omega = 20.0 * 2 * math.pi / 60
    angle = omega * (sim.time - rotate["start_time"])
    c, s = math.cos(angle), math.sin(angle)
    rotation_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    expected = sim.model.wall_sphere_position.numpy().astype(np.float64) @ rotation_y.T
    assert np.abs(sim.wall_sphere_positions() - expected).max() < 1e-6 * 0.02
    assert result.summary["drum_angle"] == pytest.approx(angle % (2 * math.pi), abs=1e-6)
    # the contact velocity of the wall is the rigid one: omega about the axis through the centre
    assert np.allclose(sim.state.wall_angular_velocity.numpy()[scene.drum.drum_wall], [0.0, omega, 0.0])
    # settle reached its threshold (2% of the peak) and the rotation kept every grain inside
    settle = result.summary["stages"][0]
    assert settle["final_kinetic_total"] < 0.02 * settle["peak_kinetic_total"]


def test_staged_run_writes_energy_plots_usd_and_checkpoints(tiny, tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(tiny), "--out", str(out), "--quiet"]) == 0
    with open(out / "energy.csv") as file:
        rows = list(csv.DictReader(file))
    assert {r["stage"] for r in rows} == {"settle", "rotate"} and "stage" in rows[0]
    for name in ("energy.png", "snapshot.png", "trajectory.usdc", "state.npz", "summary.json",
                 "checkpoints/stage-1-settle.ckpt.npz", "checkpoints/stage-2-rotate.ckpt.npz",
                 "checkpoints/latest.ckpt.npz"):
        assert (out / name).is_file(), name
    from pxr import Usd, UsdGeom

    from warpdem.io.usd import read_frames, validate

    assert validate(out / "trajectory.usdc") == []
    stage = Usd.Stage.Open(str(out / "trajectory.usdc"))
    summary = json.loads((out / "summary.json").read_text())
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == pytest.approx(summary["fps"])
    frames = read_frames(out / "trajectory.usdc")
    assert stage.GetEndTimeCode() == len(frames["times"]) - 1 == summary["frames"] - 1
    state = np.load(out / "state.npz")
    # the last frame is the final state: the float64 centres as float32 offsets from the
    # trajectory's origin (the Grains prim's translate, here the drum's centre)
    origin = np.asarray(UsdGeom.Xformable(stage.GetPrimAtPath("/World/Grains")).ComputeLocalToWorldTransform(0.0))[3, :3]
    assert np.array_equal(origin, summary["drum"]["center"])

    def as_frame(position):
        return (position - origin).astype(np.float32).astype(np.float64) + origin

    assert state["position"].dtype == np.float64
    assert float(frames["times"][-1]) == pytest.approx(float(state["time"]), abs=1e-12)
    assert np.array_equal(frames["positions"][-1], as_frame(state["position"]))
    assert stage.GetRootLayer().customLayerData["warpdem"]["drum.radius"] == 0.02
    # ... and the frame at the end of settling is the state its checkpoint holds
    from warpdem.run.checkpoint import load_checkpoint

    _, saved = load_checkpoint(out / "checkpoints" / "stage-1-settle.ckpt.npz")
    settled = float(saved["state.time"][0])
    k = int(np.flatnonzero(np.isclose(frames["times"], settled, rtol=0, atol=1e-12))[0])
    assert np.array_equal(frames["positions"][k], as_frame(saved["state.position"]))
    grains = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Grains"))
    colors = [UsdGeom.Sphere(stage.GetPrimAtPath(p)).GetDisplayColorAttr().Get()[0]
              for p in grains.GetPrototypesRel().GetTargets()]
    assert tuple(round(c, 3) for c in colors[1]) == (0.9, 0.5, 0.1)
    assert stage.GetPrimAtPath("/World/Drum/WallSpheres").IsValid()


def test_resume_is_bit_identical_to_an_uninterrupted_run(tiny, tmp_path):
    # On the CPU the same kernels run in the same order on the same state: a run stopped
    # mid-rotation and resumed from its checkpoint must end bitwise where the uninterrupted run ends.
    scene = load_scene(tiny)
    whole = run_scene(scene, tmp_path / "whole", progress=False, log=lambda s: None)
    steps = whole.simulation.step_count
    with pytest.raises(RunInterrupted) as stop:
        run_scene(load_scene(tiny), tmp_path / "cut", progress=False, log=lambda s: None,
                   interrupt_after_step=steps - 1000)
    resumed = resume_run(stop.value.checkpoint, progress=False, log=lambda s: None)
    assert resumed.simulation.step_count == steps
    a, b = np.load(tmp_path / "whole" / "state.npz"), np.load(tmp_path / "cut" / "state.npz")
    for key in ("position", "velocity", "angular_velocity", "orientation", "time"):
        assert np.array_equal(a[key], b[key]), key
    assert (tmp_path / "whole" / "energy.csv").read_text() == (tmp_path / "cut" / "energy.csv").read_text()


def test_settle_time_limit_stops_with_a_message_and_resume_goes_on(tiny, tmp_path, capsys):
    out = tmp_path / "short"
    code = main(["run", str(tiny), "--out", str(out), "--quiet", "--set", "stages.0.relative_kinetic_energy_below=1e-9",
                 "--set", "stages.0.max_duration=0.03", "--set", "stages.0.min_duration=0.01"])
    assert code == 1
    message = capsys.readouterr().err
    assert "did not settle" in message and "warpdem resume" in message and "Traceback" not in message
    assert main(["resume", str(out / "checkpoints" / "latest.ckpt.npz"), "--quiet", "--set",
                 "stages.0.relative_kinetic_energy_below=0.02", "--set", "stages.0.max_duration=0.5"]) == 0
    assert json.loads((out / "summary.json").read_text())["complete"] is True


def test_a_grain_outside_the_drum_stops_the_run(tiny, tmp_path):
    scene = load_scene(tiny)
    sim = simulation_for(scene, model_for(scene, "cpu"))
    position = sim.state.position.numpy()
    position[0] = [0.0, 0.0, -0.05]  # through the wall
    sim.state.position.assign(position)
    run = scene_run(scene, sim, "cpu", progress=False, log=lambda s: None)
    with pytest.raises(SimulationError, match="left the drum"):
        run.execute(tmp_path / "escape")
    assert (tmp_path / "escape" / "checkpoints" / "latest.ckpt.npz").is_file()


@pytest.mark.parametrize("wall", ["spheres", "cylinder"])
def test_grain_at_rest_is_carried_up_by_the_turning_wall(wall, tmp_path):
    # Below the critical speed (Fr = 0.01), one grain at the bottom is dragged by friction
    # through the moving-wall contact velocity and carried up in the sense of rotation.
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("m", density=2500.0, normal_stiffness=1e3, restitution=0.5, friction=0.8, poisson_ratio=0.3)
    spec = DrumSpec(radius=0.02, length=0.02, species=[Species("g", 0.004, 1.0, "m")], material="m",
                    fill_fraction=0.001, wall=wall, wall_sphere_radius=0.0015, angular_speed=math.sqrt(0.01 * 9.81 / 0.02),
                    initial_speed=0.0)
    layout = build_drum(b, spec)
    assert sum(layout.counts) == 1
    from warpdem import Simulation

    sim = Simulation(b.finalize("cpu"))
    sim.step(int(0.2 / sim.dt))  # settle onto the wall
    for w in layout.rotating_walls:
        sim.set_wall_motion(w, (0, 0, 0), spec.axis * spec.angular_speed)
    sim.step(int(0.3 / sim.dt))
    x = sim.state.position.numpy()[0]
    # omega = +y turns the bottom towards -x: the grain is carried up on the -x side, here by
    # more than 3 degrees from the bottom (without friction through the wall velocity: 0)
    assert math.degrees(math.atan2(-x[0], -x[2])) > 3.0


def test_closed_drum_with_turning_end_caps_and_smooth_wall(tiny, tmp_path):
    # ends = "walls" (plane caps turning with the drum) and a smooth cylinder: the run completes
    # and every grain stays between the caps and inside the wall (the runner checks each row).
    scene = load_scene(tiny, ['drum.ends="walls"', "drum.end_caps_rotate=true", 'drum.wall="cylinder"'])
    assert len(scene.drum.rotating_walls) == 3
    result = run_scene(scene, tmp_path / "closed", progress=False, log=lambda s: None)
    x = result.simulation.state.position.numpy()
    assert np.all(np.abs(x[:, 1]) <= 0.006) and np.all(np.hypot(x[:, 0], x[:, 2]) <= 0.02)
