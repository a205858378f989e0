"""Starting from touching or overlapping grains, from a CSV of grains and from an earlier run's state."""

import json

import numpy as np
import pytest

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation
from warpdem.cli import main
from warpdem.errors import SceneError
from warpdem.scene.file import load_scene

G = 9.81

SCENE = """
[simulation]
duration = {duration}
output_interval = 0.01
{simulation}

[materials.glass]
density = 2500.0
normal_stiffness = 1.0e3
restitution = 0.5
friction = 0.5

[[walls]]
type = "plane"
material = "glass"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
{more}
"""


def scene_file(tmp_path, simulation="", more="", duration=0.05, name="scene.toml"):
    path = tmp_path / name
    path.write_text(SCENE.format(simulation=simulation, more=more, duration=duration))
    return path


def stacked(overlap_fraction: float, radius: float = 0.002):
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("glass", density=2500.0, normal_stiffness=1e3, restitution=0.5, friction=0.5)
    h = overlap_fraction * radius
    b.add_particle("glass", radius, (0.0, 0.0, radius - h))
    b.add_particle("glass", radius, (0.0, 0.0, 3.0 * radius - 2.0 * h))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "glass")
    return b


def test_touching_and_slightly_overlapping_starts_are_measured_and_run():
    # Touching placements (or within 4.8e-7 of a radius: the float32 radii's rounding) count as
    # no overlap; overlaps up to max_initial_overlap are counted, the deepest reported, and run.
    for fraction in (0.0, 1e-8, 1e-4, 0.01):
        model = stacked(fraction).finalize("cpu")
        report = model.initial_overlaps
        if fraction < 1e-6:
            assert report.contacts == 0 and report.largest == 0.0
        else:
            r = model.initial["radius"][0]  # (0.002 rounded to float32, as the grains are built)
            h = fraction * 0.002
            deepest = 2 * r - (2 * 0.002 - h)  # the pair's (the plane's is r - (0.002 - h), a hair less)
            assert report.contacts == 2  # grain-grain and grain-plane
            assert report.largest == pytest.approx(deepest, rel=1e-9)
            assert report.largest_fraction == pytest.approx(deepest / r, rel=1e-9)
        sim = Simulation(model)
        sim.step(200)
        assert np.all(np.isfinite(sim.particle_state()["position"]))


def test_too_deep_an_initial_overlap_is_refused_with_the_limit():
    with pytest.raises(SceneError) as error:
        stacked(0.1).finalize("cpu")
    message = str(error.value)
    assert "overlaps" in message and "max_initial_overlap = 0.05" in message and "10 % of the smaller radius" in message
    stacked(0.1).finalize("cpu", max_initial_overlap=0.2)  # a larger limit lets it through


def test_initial_overlaps_in_the_first_lines_and_the_summary_and_too_deep_exits_2(tmp_path, capsys):
    grains = '[[particles]]\nmaterial = "glass"\nradius = 0.002\nposition = [0.0, 0.0, {z}]\n'
    path = scene_file(tmp_path, more=grains.format(z=0.00199))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert "1 initial contacts overlap, the deepest 1e-05 m (0.5 % of the smaller radius" in capsys.readouterr().err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["initial_overlaps"]["contacts"] == 1
    assert summary["initial_overlaps"]["largest"] == pytest.approx(1e-5, rel=1e-4)  # (+ the radius rounding)
    path = scene_file(tmp_path, more=grains.format(z=0.0015))
    assert main(["run", str(path), "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scene.toml" in err[0] and "max_initial_overlap" in err[0]
    path = scene_file(tmp_path, simulation="max_initial_overlap = 0.3", more=grains.format(z=0.0015))
    assert main(["run", str(path), "--out", str(tmp_path / "allowed"), "--quiet"]) == 0


def test_grains_from_a_csv_file(tmp_path):
    (tmp_path / "bed.csv").write_text("# x, y, z, radius, velocity\n"
                                      "x,y,z,radius,vx,vy,vz,material\n"
                                      "0.0,0.0,0.002,0.002,0.1,0,0,glass\n"
                                      "0.01,0.0,0.002,0.001,0,0,0,glass\n")
    scene = load_scene(scene_file(tmp_path, more='[[particles]]\nfile = "bed.csv"\nangular_velocity = [0, 3, 0]\n'))
    host = scene.builder.particle_arrays()
    np.testing.assert_array_equal(host["position"], [[0.0, 0.0, 0.002], [0.01, 0.0, 0.002]])
    np.testing.assert_array_equal(host["radius"], np.float32([0.002, 0.001]).astype(np.float64))
    np.testing.assert_array_equal(host["velocity"], [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(host["angular_velocity"], [[0.0, 3.0, 0.0]] * 2)  # the entry's, for every grain
    (tmp_path / "plain.csv").write_text("0.0,0.0,0.002,0.002\n0.01,0.0,0.002,0.002\n")
    scene = load_scene(scene_file(tmp_path, more='[[particles]]\nfile = "plain.csv"\nmaterial = "glass"\n'))
    assert scene.builder.particle_count == 2


@pytest.mark.parametrize("content, message", [
    (b"x,y,z,radius,colour\n0,0,0,0.002,red\n", "unknown column 'colour'"),
    (b"x,y,radius\n0,0,0.002\n", "columns x, y, z come together"),
    (b"0,0,0\n", "expected 4 (x, y, z, radius)"),
    (b"0,0,0,0.002\n0,0,0.01,zero\n", "radius of line 2 must be a number"),
    (b"0,0,0,-0.002\n", "line 1: radius must be > 0 m"),
    (b"\x89PNG\r\n\x1a\n\x00\x00", "is a PNG image, not a particle file"),
    (b"# nothing\n", "holds no grains"),
])
def test_bad_grain_files_get_one_clear_error(tmp_path, content, message):
    (tmp_path / "bed.csv").write_bytes(content)
    path = scene_file(tmp_path, more='[[particles]]\nfile = "bed.csv"\nmaterial = "glass"\n')
    with pytest.raises(SceneError) as error:
        load_scene(path)
    text = str(error.value)
    assert message in text and "scene.toml" in text and "particles[0].file" in text


def settled_bed(tmp_path):
    """A bed of 3 x 3 x 3 grains settled in a box with verlet, and the state.npz it leaves."""
    walls = "".join(f'[[walls]]\ntype = "plane"\nmaterial = "glass"\npoint = {p}\nnormal = {n}\n'
                    for p, n in (("[-0.0066, 0, 0]", "[1, 0, 0]"), ("[0.0066, 0, 0]", "[-1, 0, 0]"),
                                 ("[0, -0.0066, 0]", "[0, 1, 0]"), ("[0, 0.0066, 0]", "[0, -1, 0]")))
    lattice = ('[[lattices]]\nmaterial = "glass"\nradius = 0.002\norigin = [-0.0042, -0.0042, 0.0025]\n'
               'counts = [3, 3, 3]\nspacing = 0.0042\nrandom_speed = 0.02\n')
    settle = scene_file(tmp_path, simulation='integrator = "verlet"', more=walls + lattice, duration=1.0,
                        name="settle.toml")
    assert main(["run", str(settle), "--out", str(tmp_path / "settled"), "--quiet"]) == 0
    return walls, tmp_path / "settled" / "state.npz"


def test_a_settled_bed_restarted_from_its_state_continues_where_it_was(tmp_path):
    # The state.npz holds the grains and their contacts' springs: restarted from it, the bed's
    # kinetic energy stays at the settled level (below 1e-3 of the weight's work over one grain
    # radius per grain, the bed's energy scale; released without its springs the bed would
    # slip until friction loads again).
    walls, state_file = settled_bed(tmp_path)
    state = np.load(state_file)
    assert state["position"].dtype == np.float64 and len(state["contact_pairs"]) > 27
    assert list(state["material_names"]) == ["glass"]
    restart = scene_file(tmp_path, simulation='initial_state = "settled/state.npz"', more=walls)
    scene = load_scene(restart)
    sim = Simulation(scene.builder.finalize("cpu"))
    springs_before = {tuple(p): s for p, s in zip(state["contact_pairs"], state["contact_springs"])}
    restored_pairs, restored_springs = sim.contact_springs()
    restored = {tuple(p): s for p, s in zip(restored_pairs, restored_springs)}
    assert set(restored) == set(springs_before)
    for pair, spring in springs_before.items():  # (the start-up's evaluations read the springs, float32)
        np.testing.assert_allclose(restored[pair], spring, rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(sim.particle_state()["position"], state["position"])
    scale = 27 * sphere_mass(2500.0, 0.002) * G * 0.002
    energies = []
    for _ in range(10):
        sim.step(int(0.02 / sim.dt))
        energies.append(sim.measure().kinetic_total)
    assert max(energies) < 1e-3 * scale, energies


def test_initial_state_errors_name_the_file_and_the_key(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    path = scene_file(tmp_path, simulation='initial_state = "junk.npz"')
    with pytest.raises(SceneError) as error:
        load_scene(path)
    assert "simulation.initial_state" in str(error.value) and "not a state file" in str(error.value)
    np.savez(tmp_path / "other.npz", position=np.zeros((1, 3)), radius=np.full(1, 0.002), material=np.zeros(1),
             material_names=np.array(["steel"]))
    path = scene_file(tmp_path, simulation='initial_state = "other.npz"')
    with pytest.raises(SceneError) as error:
        load_scene(path)
    assert "material 'steel', which this scene does not define" in str(error.value)
    path = scene_file(tmp_path, simulation='initial_state = "other.npz"',
                      more='[[particles]]\nmaterial = "glass"\nradius = 0.002\nposition = [0, 0, 0.01]\n')
    with pytest.raises(SceneError) as error:
        load_scene(path)
    assert "remove [[particles]]" in str(error.value)
