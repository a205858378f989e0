"""Bad scene files: one line naming the file, the key and what is allowed; exit code 2; no
traceback."""

import subprocess
import sys
import textwrap

import pytest

from warpdem.cli import main

GOOD = """
[simulation]
gravity = [0.0, 0.0, -9.81]
duration = 0.001

[materials.glass]
density = 2500.0
normal_stiffness = 1.0e5
restitution = 0.5
friction = 0.3

[[particles]]
material = "glass"
radius = 0.005
position = [0.0, 0.0, 0.01]

[[particles]]
material = "glass"
radius = 0.005
position = [0.0, 0.0, 0.03]

[[walls]]
type = "plane"
material = "glass"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
"""

CASES = {
    "unknown key with suggestion": (("density = 2500.0", "densty = 2500.0"), "materials.glass.densty",
                                    "did you mean 'density'"),
    "wrong type": (("radius = 0.005\nposition = [0.0, 0.0, 0.01]", 'radius = "big"\nposition = [0.0, 0.0, 0.01]'),
                   "particles[0].radius", "must be a number > 0"),
    "missing key": (("duration = 0.001", ""), "simulation.duration", "missing"),
    "radius <= 0": (("radius = 0.005\nposition = [0.0, 0.0, 0.01]", "radius = -0.005\nposition = [0.0, 0.0, 0.01]"),
                    "particles[0].radius", "> 0"),
    "restitution above 1": (("restitution = 0.5", "restitution = 1.5"), "materials.glass.restitution", "(0, 1]"),
    "restitution 0": (("restitution = 0.5", "restitution = 0.0"), "materials.glass.restitution", "(0, 1]"),
    "negative friction": (("friction = 0.3", "friction = -0.1"), "materials.glass.friction", ">= 0"),
    "poisson ratio out of range": (("normal_stiffness = 1.0e5", "normal_stiffness = 1.0e5\npoisson_ratio = 0.7"),
                                   "materials.glass.poisson_ratio", "(-1, 0.5)"),
    "overlapping particles": (("position = [0.0, 0.0, 0.03]", "position = [0.0, 0.0, 0.015]"), "particles",
                              "overlap"),
    "nan position": (("position = [0.0, 0.0, 0.03]", "position = [0.0, nan, 0.03]"), "particles[1].position",
                     "finite"),
    "unknown material": (('material = "glass"\npoint', 'material = "glas"\npoint'), "walls[0].material",
                         "did you mean 'glass'"),
    "unknown wall type": (('type = "plane"', 'type = "plain"'), "walls[0].type", "did you mean 'plane'"),
    "unknown integrator": (("duration = 0.001", 'duration = 0.001\nintegrator = "gear"'), "simulation.integrator",
                           "allowed: gear5, verlet, euler"),
    "dt too large": (("duration = 0.001", "duration = 0.001\ndt = 1e-3"), "simulation.dt", "dt <="),
    "bad device": (("duration = 0.001", 'duration = 0.001\ndevice = "gpu"'), "simulation.device", '"cuda:N"'),
    "zero normal": (("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 0.0]"), "walls[0].normal", "non-zero"),
    "both stiffness forms": (("normal_stiffness = 1.0e5", "normal_stiffness = 1.0e5\nyoungs_modulus = 1e7"),
                             "materials.glass.youngs_modulus", "not both"),
    "bad toml": (("duration = 0.001", "duration = = 0.001"), None, "not valid TOML"),
    "orientation flag not a boolean": (("duration = 0.001", 'duration = 0.001\ntrack_orientation = "no"'),
                                       "simulation.track_orientation", "must be true or false"),
    "decomposition not a grid": (("duration = 0.001", 'duration = 0.001\ndecomposition = [2, 0]'),
                                 "simulation.decomposition", '"auto", "slabs", or [boxes along the axis, boxes across'),
    # the contact models (issue 22)
    "unknown normal model": (("friction = 0.3", 'friction = 0.3\nnormal_model = "hertzian"'),
                             "materials.glass.normal_model", 'one of "linear", "hertz"'),
    "hertz with a stiffness": (("friction = 0.3", 'friction = 0.3\nnormal_model = "hertz"'),
                               "materials.glass.normal_stiffness", 'not allowed with normal_model = "hertz"'),
    "youngs modulus <= 0": (("normal_stiffness = 1.0e5", "youngs_modulus = 0.0\npoisson_ratio = 0.3"),
                            "materials.glass.youngs_modulus", "> 0 Pa"),
    "negative rolling friction": (("friction = 0.3", 'friction = 0.3\nrolling_model = "constant"\nrolling_friction = -0.1'),
                                  "materials.glass.rolling_friction", ">= 0"),
    "unknown rolling model": (("friction = 0.3", 'friction = 0.3\nrolling_model = "cdt"\nrolling_friction = 0.1'),
                              "materials.glass.rolling_model", 'one of "none", "constant", "epsd"'),
    "negative surface energy": (("normal_stiffness = 1.0e5", 'youngs_modulus = 1e7\npoisson_ratio = 0.3\n'
                                 'normal_model = "hertz"\ncohesion_model = "jkr"\nsurface_energy = -0.1'),
                                "materials.glass.surface_energy", "> 0 J/m^2"),
    "negative cohesion energy density": (("friction = 0.3", 'friction = 0.3\ncohesion_model = "sjkr"\n'
                                          'cohesion_energy_density = -1.0'),
                                         "materials.glass.cohesion_energy_density", ">= 0 J/m^3"),
    "unknown cohesion model": (("friction = 0.3", 'friction = 0.3\ncohesion_model = "dmt"'),
                               "materials.glass.cohesion_model", 'one of "none", "sjkr", "jkr"'),
    "unknown tangential convention": (("friction = 0.3", 'friction = 0.3\ntangential_convention = "edem"'),
                                      "materials.glass.tangential_convention", 'one of "lammps", "liggghts"'),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_scene_gives_one_clear_error(name, tmp_path, capsys):
    (old, new), key, allowed = CASES[name]
    assert old in GOOD, name
    scene = tmp_path / "bad.toml"
    scene.write_text(GOOD.replace(old, new, 1))
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert message.startswith(f"warpdem: error: {scene}: "), message
    if key:
        assert f": {key}: " in message, message
    assert allowed in message, message
    assert "Traceback" not in message


def test_good_scene_runs(tmp_path):
    scene = tmp_path / "good.toml"
    scene.write_text(GOOD)
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"]) == 0


def test_missing_file_and_bad_set_from_the_real_command(tmp_path):
    # The installed entry point, as a user runs it: exit 2, one line, no traceback.
    result = subprocess.run([sys.executable, "-m", "warpdem", "run", str(tmp_path / "nope.toml")],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "no such scene file" in result.stderr and "Traceback" not in result.stderr
    scene = tmp_path / "good.toml"
    scene.write_text(GOOD)
    result = subprocess.run([sys.executable, "-m", "warpdem", "run", str(scene), "--set", "simulaton.duration=1"],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "did you mean 'simulation'" in result.stderr and "Traceback" not in result.stderr
    result = subprocess.run([sys.executable, "-m", "warpdem", "run", str(scene), "--set", "simulation.duration=-1",
                             "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert result.returncode == 2 and "simulation.duration" in result.stderr


def test_wall_sphere_csv_errors_name_the_file(tmp_path, capsys):
    csv_file = tmp_path / "spheres.csv"
    csv_file.write_text("x,y,z\n0,0,0\n0.01,0,oops\n")
    scene = tmp_path / "s.toml"
    scene.write_text(GOOD.replace('[[walls]]\ntype = "plane"', textwrap.dedent('''\
        [[walls]]
        type = "spheres"
        file = "spheres.csv"
        radius = 0.002
        material = "glass"

        [[walls]]
        type = "plane"''')))
    assert main(["run", str(scene), "--quiet", "--out", str(tmp_path / "o")]) == 2
    message = capsys.readouterr().err
    assert "walls[0].file: spheres.csv line 3" in message, message


def test_scene_can_leave_orientations_untracked(tmp_path):
    from warpdem.run.scene_runs import simulation_for
    from warpdem.scene.file import load_scene

    scene_path = tmp_path / "still.toml"
    scene_path.write_text(GOOD.replace("duration = 0.001", "duration = 0.001\ntrack_orientation = false", 1))
    scene = load_scene(scene_path)
    assert scene.settings.track_orientation is False
    assert simulation_for(scene, scene.builder.finalize("cpu")).integrator.track_orientation is False
