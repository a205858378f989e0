"""Mesh walls (``kernels.mesh_contact``): a triangle mesh must act as the surface it approximates.

References: the analytic plane (the same contact law against ``add_plane``, whose impacts and
incline are checked against the closed-form results in test_impacts.py and test_walls_and_rest.py),
and closed-form results where the issue states them (restitution, rolling at 5/7 g sin, slipping
at g (sin - mu cos)). A flat mesh's distance is the plane's, computed through the closest point of
a triangle in float64, so the two runs agree to round-off; the tolerances below are the issue's
(0.5 %, 1 % for the force at edge crossings) and each assert says what it would catch.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from warpdem.cli import main
from warpdem.engine.mesh_walls import mesh_topology
from warpdem.errors import SceneError
from warpdem.scene.meshes import box_mesh, drum_tube, square_floor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import mesh_validation as mv  # noqa: E402  (the measurements of docs/validation.md's mesh table)

R = mv.R
FLOORS = [("plane", 1), ("mesh", 1), ("mesh", 10)]
FLOOR_IDS = ["plane", "2 triangles", "200 triangles"]


@pytest.mark.parametrize("floor, per_side", FLOORS, ids=FLOOR_IDS)
def test_normal_and_oblique_impacts_on_a_mesh_floor_are_the_analytic_planes(floor, per_side):
    # Against the closed form (the same bound as test_impacts: gear5 at 20.x steps per contact is
    # within 0.3 % of e and 0.15 % of the contact time) and against the analytic plane's run, for
    # a floor of 2 and of 200 triangles, hit off any vertex. Tolerance 0.5 % (the issue's); the
    # runs agree to ~1e-12 (a flat mesh's distance is the plane's): a normal that tilts, a second
    # contact from a neighbouring triangle or a lost spring would show at the percent level.
    e = 0.5
    for phase in (0.0, 0.4, 0.8):
        r = mv.impact(floor, per_side, 0.0, phase, e=e)
        assert r["restitution"] == pytest.approx(e, rel=0.005)
        assert r["duration"] == pytest.approx(r["contact_time"], rel=0.005)
    # Oblique, sliding throughout (mu = 0.1): the spin gained is 5/2 of the tangential speed lost / R
    # (the friction's impulse J acts at the contact point: m dv = -J, (2/5) m R^2 w = J R), and J is at
    # least mu (1 + e) m v_n (the Coulomb cap on |F_n|, whose damping part pulls at the end).
    o = mv.impact(floor, per_side, 1.0, 0.3, friction=0.1, e=e)
    plane = mv.impact("plane", 1, 1.0, 0.3, friction=0.1, e=e)
    assert o["restitution"] == pytest.approx(plane["restitution"], rel=1e-6)
    assert o["speed_x"] == pytest.approx(plane["speed_x"], rel=1e-6)
    assert o["spin"] == pytest.approx(plane["spin"], rel=1e-6)
    assert o["spin"] == pytest.approx(2.5 * (1.0 - o["speed_x"]) / R, rel=0.005)
    assert 1.0 - o["speed_x"] > 0.1 * (1.0 + o["restitution"]) * 0.5


@pytest.mark.parametrize("friction, rolls", [(0.5, True), (0.1, False)], ids=["rolls", "slips"])
def test_incline_of_200_triangles_rolls_and_slips_as_the_closed_form(friction, rolls):
    # 20 degrees; rolling (mu = 0.5 > 2/7 tan) at 5/7 g sin, slipping (mu = 0.1) at g (sin - mu cos).
    # The grain crosses 6 triangle edges (3 of the grid, legs of 0.02 m, and 3 diagonals) in 0.24 s; its
    # tangential spring carries the static friction of rolling, so a spring reset at an edge or a
    # second contact there would change the acceleration and make the normal force jump: the
    # normal force stays within 1 % of m g cos at every step (the bound).
    r = mv.incline(friction)
    assert r["rolls"] == rolls
    assert r["acceleration"] == pytest.approx(r["expected"], rel=0.005)
    assert r["distance"] > 0.05  # (past several edges: legs of 0.02 m)
    assert r["normal_force_deviation"] < 0.01
    assert r["keys"] == 1  # one contact, one key (the patch) all the way


def test_a_sharp_edge_gives_one_contact_and_a_concave_corner_two():
    # A box 2 cm wide; grains just touching: over the top face near the edge (one contact, the
    # face's normal), beyond the edge (one contact along the bisector), in the concave corner of
    # the box on a floor (two: the floor and the box's side).
    f = mv.features()
    assert f["contacts"] == [1, 1, 2]
    for direction, expected in zip(f["directions"], f["expected_directions"]):
        # the face alone (the edge behind it dropped); the edge once, not once per face; floor + side
        assert np.allclose(direction, np.array(expected) / np.linalg.norm(expected), atol=1e-3)


def test_spring_follows_a_grain_over_a_sharp_edge_and_a_moving_mesh_drags_it():
    # A grain whose top-face contact gives way to the box's edge: the new contact takes the
    # spring of the one that vanished on the same mesh (seeded on the face, read on the edge). Then a floor of 200 triangles moving at 0.2 m/s under a grain at
    # rest: friction accelerates it to the rolling speed 2/7 of the floor's (closed form) and the
    # mesh run equals the moving analytic plane's.
    e = mv.spring_over_edge()
    assert e["key"] != e["start_key"]  # the edge's own contact now
    assert e["spring"][1] == pytest.approx(1e-7, rel=1e-3)  # taken over (from zero it would be ~0)
    m = mv.moving()
    assert m["mesh"][0] == pytest.approx(m["expected"], rel=0.005)
    assert np.allclose(m["mesh"], m["plane"], rtol=0, atol=1e-9)


def test_mesh_topology_finds_patches_and_refuses_bad_meshes():
    vertices, triangles = square_floor(10, 0.05)
    t = mesh_topology(vertices, triangles)
    assert t.patch_count == 1 and not t.edge_sharp.any() and not t.vertex_sharp.any()
    vertices, triangles = box_mesh((0, 0, 0), (1, 1, 1))
    t = mesh_topology(vertices, triangles)
    assert t.patch_count == 6 and t.edge_sharp.sum() == 12 and t.vertex_sharp.sum() == 8
    angles = np.linspace(0, 2 * np.pi, 201)[:-1]  # a 200-facet tube: one patch at the default 20 degrees
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    tube = np.concatenate([np.column_stack([ring, np.zeros(200)]), np.column_stack([ring, np.ones(200)])])
    facets = [(k, (k + 1) % 200, 200 + (k + 1) % 200) for k in range(200)] + \
        [(k, 200 + (k + 1) % 200, 200 + k) for k in range(200)]
    assert mesh_topology(tube, np.array(facets)).patch_count == 1
    cases = [(np.zeros((0, 3)), np.zeros((0, 3), int), "empty"),
             (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.array([[0, 1, 2]]), "degenerate"),
             (np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0.0]]), np.array([[0, 1, 2]]), "not finite"),
             (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]]),
              np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]), "not manifold"),
             (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]), np.array([[0, 1, 2], [1, 3, 2][::-1]]),
              "wound against")]
    for vertices, triangles, message in cases:
        with pytest.raises(SceneError, match=message):
            mesh_topology(vertices, triangles)


MESH_SCENE = """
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

[[walls]]
type = "mesh"
material = "glass"
file = "floor.obj"
"""


def _write_obj(path, vertices, triangles):
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
    path.write_text("\n".join(lines) + "\n")


def test_mesh_files_run_from_a_scene_and_bad_ones_give_one_line(tmp_path, capsys):
    import trimesh

    vertices, triangles = square_floor(3, 0.05)
    _write_obj(tmp_path / "floor.obj", vertices, triangles)
    scene = tmp_path / "mesh.toml"
    scene.write_text(MESH_SCENE)
    assert main(["run", str(scene), "--out", str(tmp_path / "ok"), "--quiet"]) == 0
    # the same floor as binary and ASCII STL (trimesh writes them; corners welded on reading)
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    (tmp_path / "floor.stl").write_bytes(trimesh.exchange.stl.export_stl(mesh))
    (tmp_path / "ascii.stl").write_text(trimesh.exchange.stl.export_stl_ascii(mesh))
    for name in ("floor.stl", "ascii.stl"):
        scene.write_text(MESH_SCENE.replace("floor.obj", name))
        assert main(["run", str(scene), "--out", str(tmp_path / f"out-{name}"), "--quiet"]) == 0
    bad = {"empty.obj": ("# nothing\n", "holds no triangles"),
           "text.stl": ("hello, not a mesh\n", "holds no triangles"),
           "nan.obj": ("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n", "not finite"),
           "flat.obj": ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate"),
           "fin.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 2 1 4\nf 1 2 5\n", "not manifold"),
           "floor.txt": ("v 0 0 0\n", "not a mesh file"),
           "missing.obj": (None, "no such mesh file")}
    for name, (text, message) in bad.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        scene.write_text(MESH_SCENE.replace("floor.obj", name))
        assert main(["run", str(scene), "--out", str(tmp_path / "bad"), "--quiet"]) == 2
        line = capsys.readouterr().err.strip().splitlines()[-1]
        assert line.startswith(f"warpdem: error: {scene}: ") and "walls[0]" in line, line
        assert message in line and "Traceback" not in line, (name, line)
    # a mesh through the bed: the floor raised to the grain's centre
    _write_obj(tmp_path / "high.obj", vertices + [0.0, 0.0, 0.01], triangles)
    scene.write_text(MESH_SCENE.replace("floor.obj", "high.obj"))
    assert main(["run", str(scene), "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "overlaps" in line and "mesh high.obj" in line, line


def test_a_turning_mesh_drum_carries_a_grain_as_the_turning_cylinder():
    # The wall velocity at a mesh contact comes from the mesh's rotation about its centre: a grain
    # at the bottom of a 400-facet tube turning at 2 rad/s is carried ~4 degrees up the wall while
    # it rolls (spin ~36 rad/s), as in the analytic cylinder turning alike. Measured: angle within
    # 0.3 %, spin within 0.1 % over 0.15 s; bound 1 % for both (the facets, 0.9 degrees apart and
    # 3 um inside the circle at their middle, are the only difference). A contact-point velocity
    # without the mesh's rotation would leave the grain at the bottom, unspun.
    t = mv.turning()
    assert t["cylinder"]["angles"][-1] > 2.0 and t["cylinder"]["spins"][-1] > 20.0  # (it climbs and spins)
    assert t["angle_error"] < 0.01 and t["spin_error"] < 0.01


def test_a_tube_in_rings_is_one_smooth_patch_open_only_at_its_ends_and_faces_the_axis():
    # drum.wall_segments: the generated tube in rings along the axis (for a mesh of many
    # triangles). Exact checks: 2 F S triangles; welded rings, so that the only border edges are
    # the 2 F at its ends (a ring not joined to the next would add 2 F more and split the patch
    # the contact takes); every normal points at the axis (a flipped ring would push grains out).
    facets, rings = 40, 5
    axis, up, side = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    vertices, faces = drum_tube(np.zeros(3), axis, up, side, 0.1, -0.2, 0.3, facets, rings)
    assert faces.shape == (2 * facets * rings, 3) and vertices.shape == (facets * (rings + 1), 3)
    topology = mesh_topology(vertices, faces)
    assert topology.patch_count == 1
    assert int((topology.edge_patches[:, 1] < 0).sum()) == 2 * facets
    a, b, c = (vertices[faces[:, j]] for j in range(3))
    normal = np.cross(b - a, c - a)
    middle = (a + b + c) / 3.0
    to_axis = -(middle - np.outer(middle @ axis, axis))
    assert np.all(np.einsum("ij,ij->i", normal, to_axis) > 0.0)
    assert np.allclose(np.unique(np.round(vertices @ axis, 12)), np.linspace(-0.2, 0.3, rings + 1))


def _moved(device_meshes, rotation, reference, shift, skin):
    """kernels.mesh_contact.mesh_walls_moved for one mesh wall: whether it asks for a list build."""
    import warp as wp
    from warpdem.kernels.mesh_contact import mesh_walls_moved

    rebuild = wp.zeros(1, dtype=wp.int32, device="cpu")
    quat = lambda q: wp.array([wp.quatd(*q)], dtype=wp.quatd, device="cpu")  # noqa: E731
    vec = lambda v: wp.array([wp.vec3d(*v)], dtype=wp.vec3d, device="cpu")  # noqa: E731
    wp.launch(mesh_walls_moved, 1, inputs=[device_meshes.wall_mesh, device_meshes.walls, vec(shift), quat(rotation),
                                           vec((0.0, 0.0, 0.0)), quat(reference), float(skin)],
              outputs=[rebuild], device="cpu")
    return bool(rebuild.numpy()[0])


def _quaternion(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([np.sin(0.5 * angle) * axis, [np.cos(0.5 * angle)]])  # (x, y, z, w), Warp's order


def _rotated(q, points):
    v, w = q[:3], q[3]
    t = 2.0 * np.cross(v, points)
    return points + w * t + np.cross(v, t)


def test_a_long_tube_turning_about_its_axis_rebuilds_by_its_radius_and_no_mesh_moves_unseen():
    # mesh_walls_moved bounds how far a turning mesh moved since the build. A tube 1 m long of
    # radius 0.05 turning about its own axis moves its points by the chord at 0.05 m, not at its
    # farthest vertex (0.5 m away): a build is asked for between 0.99 and 1.01 of that angle
    # (a bound by the farthest vertex alone asked at a tenth of it, rebuilding a long kiln's
    # lists 4x as often as its grains needed). And for any motion (random axes, angles, shifts,
    # from a turned reference pose) it never stays silent while some vertex moved more than
    # skin / 2 (brute force over the vertices, float64), for the tube and for L lifters.
    from warpdem import SceneBuilder
    from warpdem.engine.mesh_walls import DeviceMeshes
    from warpdem.scene.meshes import lifter_meshes

    axis, up, side = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    tube = drum_tube(np.zeros(3), axis, up, side, 0.05, -0.5, 0.5, 64, 8)
    lifters = lifter_meshes(np.zeros(3), axis, up, side, 0.05, -0.5, 0.5, 6, 0.015, 0.003, "L", 1.0, 2)[:2]
    skin = 4.0e-4
    rng = np.random.default_rng(5)
    for vertices, triangles in (tube, lifters):
        builder = SceneBuilder(gravity=(0.0, 0.0, 0.0))
        builder.add_material("steel", density=7800.0, normal_stiffness=1.0e3, restitution=0.5, friction=0.5)
        builder.add_mesh(vertices, triangles, "steel", rotation_center=(0.0, 0.0, 0.0), turning_axis=axis)
        meshes = DeviceMeshes(builder.walls, "cpu")
        arm = float(np.linalg.norm(np.cross(vertices, axis), axis=1).max())
        threshold = 2.0 * np.arcsin(0.25 * skin / arm)  # 2 sin(theta / 2) arm = skin / 2
        reference = _quaternion(rng.normal(size=3), 1.0)
        for factor, expected in ((0.99, False), (1.01, True)):
            turned = _quaternion(axis @ np.eye(3), factor * threshold)
            # (the turn about the axis in the mesh's own frame, after the reference pose)
            q = np.array(wp_multiply(reference, turned))
            assert _moved(meshes, q, reference, (0.0, 0.0, 0.0), skin) == expected, (factor, arm)
        for _ in range(300):
            angle = rng.uniform(0.0, 4.0 * skin / arm)
            q = np.array(wp_multiply(_quaternion(rng.normal(size=3), angle), reference))
            shift = rng.normal(size=3) * rng.uniform(0.0, 0.3 * skin)
            moved = np.linalg.norm(_rotated(q, vertices) + shift - _rotated(reference, vertices), axis=1).max()
            if moved > 0.5 * skin:
                assert _moved(meshes, q, reference, shift, skin), moved


def wp_multiply(a, b):
    """Hamilton product of (x, y, z, w) quaternions: the rotation b, then a."""
    va, wa, vb, wb = np.asarray(a[:3]), a[3], np.asarray(b[:3]), b[3]
    return np.concatenate([wa * vb + wb * va + np.cross(va, vb), [wa * wb - va @ vb]])


def test_the_lifters_turn_in_the_usd_trajectory_the_paraview_series_and_the_renders(tmp_path):
    # The flighted drum briefly (settled to half its peak, 0.05 revolution): the lifters' mesh in
    # the USD trajectory, posed by its time-sampled transform, lands where the ParaView series puts
    # its triangles at the same frame (two writers of one pose: the quaternion's order and the
    # point frame x0 - c0 both checked), and it has turned since the first frame; the ray caster
    # shows it (pixels of MESH_HIT) in front of some grains.
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    from warpdem.io.render import Trajectory, frame_camera, make_frame, render_frame
    from warpdem.kernels.raycast import MESH_HIT

    scene = Path(__file__).resolve().parents[1] / "scenes" / "flighted_drum.toml"
    out = tmp_path / "flighted"
    assert main(["run", str(scene), "--out", str(out), "--device", "cpu", "--quiet", "--vtk", "--set",
                 "stages.0.relative_kinetic_energy_below=0.5", "--set", "stages.0.min_duration=0.02", "--set",
                 "stages.1.revolutions=0.05"]) == 0
    trajectory = Trajectory(out / "trajectory.usdc")
    last = trajectory.frame_count - 1
    vertices, triangles = trajectory.mesh_triangles(last)
    first, _ = trajectory.mesh_triangles(0)
    walls = sorted((out / "vtk").glob("walls_*.vtp"))[-1]
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(walls))
    reader.Update()
    polydata = reader.GetOutput()
    points = vtk_to_numpy(polydata.GetPoints().GetData()).astype(np.float64)
    owner = vtk_to_numpy(polydata.GetCellData().GetArray("wall"))
    mesh_wall = int(owner.max())  # (the cylinder's tube first, the lifters' triangles after it)
    cells = vtk_to_numpy(polydata.GetPolys().GetConnectivityArray()).reshape(-1)
    mesh_points = points[np.unique(cells[-3 * int((owner == mesh_wall).sum()):])]
    assert len(triangles) == int((owner == mesh_wall).sum())
    assert np.abs(np.sort(mesh_points, axis=0) - np.sort(vertices, axis=0)).max() < 1e-6  # float32 in the USD
    assert np.abs(vertices - first).max() > 1e-3  # (it turned)
    frame, _ = make_frame(trajectory, last, "species")
    extent = 0.06
    camera = frame_camera("axis", np.zeros(3), extent, trajectory.axis, trajectory.up, 160, 120)
    _, index = render_frame(frame, camera, 160, 120)
    assert (index == MESH_HIT).sum() > 100 and (index >= 0).sum() > 100


@pytest.mark.parametrize("override, key, message", [
    ("drum.lifters={ count = 0, height = 0.012, thickness = 0.003 }", "drum.lifters.count", "integer >= 1"),
    ("drum.lifters={ count = 6, height = 0.03, thickness = 0.003 }", "drum.lifters.height", "half the drum"),
    ('drum.lifters={ count = 6, height = 0.012, thickness = 0.003, shape = "T" }', "drum.lifters.shape", "L"),
    ("drum.lifters={ count = 60, height = 0.012, thickness = 0.006 }", "drum.lifters.count", "do not fit"),
    ("drum.lifters={ count = 6, height = 0.012 }", "drum.lifters.thickness", "missing"),
    ('drum.lifters={ count = 6, height = 0.012, thickness = 0.003, made_of = "bricks" }', "drum.lifters.made_of",
     "spheres"),
    ('drum.wall_file="tube.stl"', "drum.wall_file", 'wall = "mesh"'),
    ('drum.wall="mesh"', None, None),
])
def test_bad_lifters_and_drum_meshes_give_one_line(override, key, message, tmp_path, capsys):
    scene = Path(__file__).resolve().parents[1] / "scenes" / "flighted_drum.toml"
    code = main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet", "--set", override, "--set",
                 "stages.0.max_duration=0.001", "--set", "stages.0.min_duration=0.0005", "--set",
                 "stages.1.revolutions=0.0001"])
    if key is None:  # (a generated 200-facet tube as the drum's wall: runs)
        assert code in (0, 1)  # (the settle's max_duration may end the run: 1, with its message)
        return
    assert code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert f": {key}: " in line and message in line and "Traceback" not in line, line


def test_a_mesh_that_follows_no_drum_is_refused(tmp_path, capsys):
    _write_obj(tmp_path / "floor.obj", *square_floor(3, 0.05))
    scene = tmp_path / "mesh.toml"
    scene.write_text(MESH_SCENE + "follows_drum = true\n")
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert ": walls[0].follows_drum: " in line and "needs a [drum]" in line, line


def test_a_reorder_and_a_checkpoint_keep_the_mesh_contacts():
    # The flighted drum turning (its grains in the lifters' pockets hold mesh contacts with
    # springs): a reorder by cell is an exact relabelling of the mesh slots too (keys and springs
    # by stable id, bitwise: test_reorder.assert_same), and the checkpoint's arrays put them back.
    from test_reorder import assert_same, snapshot
    from warpdem.run.runner import turn_drum
    from warpdem.run.scene_runs import model_for, simulation_for
    from warpdem.scene.file import load_scene

    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "flighted_drum.toml")
    sim = simulation_for(scene, model_for(scene, "cpu"))
    sim.sort_interval = 0
    sim.step(3000)
    turn_drum(sim, scene.drum, True)
    sim.step(6000)
    before = snapshot(sim)
    mesh_keys = -(1 + sim.model.wall_count + sim.model.wall_sphere_count)
    mesh_contacts = [xi for found in before["contacts"].values() for key, xi in found.items() if key <= mesh_keys]
    assert len(mesh_contacts) > 20 and np.mean([np.linalg.norm(xi) > 0 for xi in mesh_contacts]) > 0.5
    saved = {name: array.numpy().copy() for name, array in sim.neighbors.arrays().items()}
    sim.reorder()
    assert not np.array_equal(sim.state.particle_order, np.sort(sim.state.particle_order))
    assert_same(before, snapshot(sim))
    assert "mesh_feature" in saved and (saved["mesh_feature"] >= 0).sum() == len(mesh_contacts)


def test_the_mesh_contact_kernel_gives_the_same_forces_in_any_number_of_threads(monkeypatch):
    # On CUDA the kernel runs about as many threads as the GPU holds and each takes list entries a
    # round apart (warpdem.engine.forces.mesh_contact_threads); on the CPU one round covers the
    # list. Here 3 threads of 2 grains each take ~10 rounds of the flighted drum's near list: a
    # round that skipped or repeated an entry would change or double a grain's mesh force.
    import warpdem.engine.forces as forces_module
    from warpdem.run.runner import turn_drum
    from warpdem.run.scene_runs import model_for, simulation_for
    from warpdem.scene.file import load_scene

    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "flighted_drum.toml")
    sim = simulation_for(scene, model_for(scene, "cpu"))
    sim.step(3000)
    turn_drum(sim, scene.drum, True)
    sim.step(1000)
    forces, flags = sim.forces, [sim.dt, -1.0, 0, 0]

    def mesh_forces():
        forces.force.zero_()
        forces.torque.zero_()
        forces.mesh_wall_contacts(sim.evaluation, sim.state, sim.status, flags, forces._no_totals)
        return forces.force.numpy().copy(), forces.torque.numpy().copy()

    listed = int(sim.neighbors.mesh_near_count.numpy()[0])
    force, torque = mesh_forces()
    assert listed > 40 and np.count_nonzero(np.linalg.norm(force, axis=1)) > 10
    monkeypatch.setattr(forces_module, "mesh_contact_threads", lambda device, grains: (2, 3))
    strided_force, strided_torque = mesh_forces()
    np.testing.assert_array_equal(strided_force, force)
    np.testing.assert_array_equal(strided_torque, torque)


def test_lifters_of_wall_spheres_fill_the_mesh_lifters_shape_and_the_bed_starts_clear_of_them():
    # The wall-sphere build of the flighted drum's lifters (the cross-check of docs/validation.md):
    # every sphere inside the lifter's profile (clearance 0 at its centre, its surface reaching the
    # profile's faces: the tip at R - h), no point of a face farther than a radius from a sphere's
    # centre (a face with holes would let grains into the lifter), a periodic slice's rows evenly
    # over the period, and no grain placed overlapping a sphere.
    from warpdem.run.scene_runs import model_for, simulation_for
    from warpdem.scene.file import load_scene
    from warpdem.scene.meshes import lifter_clearance, lifter_spheres

    axis, up = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    side = np.cross(axis, up)
    for shape in ("straight", "L"):
        centres, r_w, frames, boxes = lifter_spheres(np.zeros(3), axis, up, side, 0.05, -0.01, 0.01, 6, 0.015, 0.003,
                                                     shape, 1.0, True)
        assert r_w == 0.0015
        assert np.all(lifter_clearance(centres, np.zeros(3), frames, boxes) == 0.0)
        rho = np.linalg.norm(centres[:, [0, 2]], axis=1)
        assert abs(rho.min() - r_w - 0.035) < 1e-12
        rows = np.unique(np.round(centres[:, 1], 12))
        assert np.allclose(np.diff(rows), 0.02 / len(rows)) and abs(rows[0] + 0.01 - 0.01 / len(rows)) < 1e-12
        # points on the flat of the web's trailing face (tangential -t/2, from a radius in from the
        # tip to the wall): centres on the web's midplane no more than r_w apart both ways leave
        # every such point within sqrt(r_w^2 + (r_w / sqrt 2)^2) of one (a hole of at most 0.29 r_w)
        radial, tangential = frames[0]
        face = [rad * radial - 0.0015 * tangential + y * axis for rad in np.linspace(0.035 + r_w, 0.05, 31)
                for y in np.linspace(-0.01, 0.01, 41)]
        nearest = np.min(np.linalg.norm(np.asarray(face)[:, None, :] - centres[None, :, :], axis=2), axis=1)
        assert nearest.max() <= r_w * np.sqrt(1.5) * (1.0 + 1e-9)
    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "flighted_drum.toml",
                       overrides=['drum.lifters.made_of="spheres"'])
    sim = simulation_for(scene, model_for(scene, "cpu"))
    spheres, sphere_radius = sim.model.wall_sphere_position.numpy(), sim.model.wall_sphere_radius.numpy()
    lifter = sphere_radius < 0.0019  # (the lining's spheres are the grains' 2 mm)
    assert lifter.sum() == 6 * 14 * 15  # 6 lifters, 14 rows along the 2 cm period, 12 web + 3 flange spheres
    x, r = sim.state.position.numpy(), sim.state.radius.numpy()
    gap = np.linalg.norm(x[:, None, :] - spheres[lifter][None, :, :], axis=2) - r[:, None] - sphere_radius[lifter]
    assert gap.min() > 0.0


def test_the_snapshot_draws_mesh_and_sphere_lifters_where_the_drum_has_turned_them(tmp_path):
    # snapshot.png and the ParaView series pose each mesh as the USD trajectory does (centre +
    # R(q) (v - c0), q as x, y, z, w: WallSpec.posed_vertices): a quarter turn about z takes x to y
    # (a sign slip would mirror the lifters); the plot takes meshes and one radius per wall sphere.
    from warpdem.io.plots import bed_snapshot
    from warpdem.scene.meshes import quaternion_rotate

    quarter = (0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4))
    np.testing.assert_allclose(quaternion_rotate(quarter, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
                               [[0, 1, 0], [-1, 0, 0]], atol=1e-15)
    axis, up = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    triangle = np.array([[[0.0, 0.0, -0.04], [0.01, 0.0, -0.04], [0.0, 0.0, -0.03]]])
    bed_snapshot(tmp_path / "snapshot.png", np.zeros((1, 3)), [0.002], [0], ["orange"], ["glass"], np.zeros(3), axis,
                 up, 0.05, wall_spheres=np.array([[0.0, 0.0, 0.04], [0.0, 0.01, 0.04]]),
                 wall_sphere_radius=np.array([0.0015, 0.002]), mesh_triangles=[triangle])
    assert (tmp_path / "snapshot.png").stat().st_size > 1000
