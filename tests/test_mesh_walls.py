"""Mesh walls (``kernels.mesh_contact``): a triangle mesh must act as the surface it approximates.

References: the analytic plane (the same contact law against ``add_plane``, whose impacts and
incline are checked against the closed-form results in test_impacts.py and test_walls_and_rest.py),
and closed-form results where the issue states them (restitution, rolling at 5/7 g sin, slipping
at g (sin - mu cos)). A flat mesh's distance is the plane's, computed through the closest point of
a triangle in float64, so the two runs agree to round-off; the tolerances below are the issue's
(0.5 %, 1 % for the force at edge crossings) and each assert says what it would catch.
"""

import math

import numpy as np
import pytest

from helpers import linear_contact, sphere_mass
from warpdem import SceneBuilder, Simulation
from warpdem.cli import main
from warpdem.engine.mesh_walls import mesh_topology
from warpdem.errors import SceneError

K, R, RHO = 1e5, 0.005, 2500.0


def square(per_side: int, half: float = 0.05, z: float = 0.0):
    """A flat square of per_side^2 x 2 triangles in the plane z, normals up (vertices, triangles)."""
    xs = np.linspace(-half, half, per_side + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)])
    triangles = []
    for i in range(per_side):
        for j in range(per_side):
            a, b, c, d = i * (per_side + 1) + j, (i + 1) * (per_side + 1) + j, (i + 1) * (per_side + 1) + j + 1, \
                i * (per_side + 1) + j + 1
            triangles += [(a, b, c), (a, c, d)]
    return vertices, np.array(triangles)


def box(lower, upper):
    """A closed box, wound outwards (vertices, triangles): 6 patches, 12 sharp edges, 8 sharp vertices."""
    x0, y0, z0 = lower
    x1, y1, z1 = upper
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)
    t = [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7), (0, 1, 5), (0, 5, 4), (1, 2, 6), (1, 6, 5), (2, 3, 7),
         (2, 7, 6), (3, 0, 4), (3, 4, 7)]
    return v, np.array(t)


def one_grain(floor, position, velocity=(0.0, 0.0, 0.0), restitution=0.5, friction=0.3, gravity=(0.0, 0.0, 0.0),
              wall_velocity=(0.0, 0.0, 0.0), tilt=0.0, per_side=1, half=0.05):
    """A grain against a floor: "plane" or a mesh square of 2 per_side^2 triangles, tilted about y by
    ``tilt`` degrees (both), moving with ``wall_velocity``."""
    b = SceneBuilder(gravity=gravity)
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=restitution, friction=friction)
    b.add_particle("glass", radius=R, position=position, velocity=velocity)
    turn = math.radians(tilt)
    if floor == "plane":
        b.add_plane((0, 0, 0), (math.sin(turn), 0.0, math.cos(turn)), "glass", velocity=wall_velocity)
    else:
        vertices, triangles = square(per_side, half)
        b.add_mesh(vertices, triangles, "glass", rotate=(0.0, tilt, 0.0), velocity=wall_velocity)
    return b.finalize("cpu")


FLOORS = [("plane", 1), ("mesh", 1), ("mesh", 10)]
FLOOR_IDS = ["plane", "2 triangles", "200 triangles"]


def impact(floor, per_side, speed_x, phase, friction=0.3, e=0.5):
    """(restitution, contact duration s, tangential speed and spin after) of one impact on the floor."""
    m = sphere_mass(RHO, R)
    _, contact_time = linear_contact(K, m, e)
    gap, speed_z = 0.001, 0.5
    model = one_grain(floor, (0.0013, 0.0007, R + gap), (speed_x, 0.0, -speed_z), restitution=e, friction=friction,
                      per_side=per_side)
    sim = Simulation(model, dt=contact_time / (20.0 + phase))
    touch = gap / speed_z
    sim.step(int((touch + 1.6 * contact_time) / sim.dt))
    p, v = sim.state.position.numpy()[0].astype(np.float64), sim.state.velocity.numpy()[0].astype(np.float64)
    leave = sim.time - (p[2] - R) / v[2]
    return v[2] / speed_z, leave - touch, v[0], sim.state.angular_velocity.numpy()[0, 1], contact_time


@pytest.mark.parametrize("floor, per_side", FLOORS, ids=FLOOR_IDS)
def test_normal_and_oblique_impacts_on_a_mesh_floor_are_the_analytic_planes(floor, per_side):
    # Against the closed form (the same bound as test_impacts: gear5 at 20.x steps per contact is
    # within 0.3 % of e and 0.15 % of the contact time) and against the analytic plane's run, for
    # a floor of 2 and of 200 triangles, hit off any vertex. Tolerance 0.5 % (the issue's); the
    # runs agree to ~1e-12 (a flat mesh's distance is the plane's): a normal that tilts, a second
    # contact from a neighbouring triangle or a lost spring would show at the percent level.
    e = 0.5
    for phase in (0.0, 0.4, 0.8):
        rebound, duration, _, _, contact_time = impact(floor, per_side, 0.0, phase, e=e)
        assert rebound == pytest.approx(e, rel=0.005)
        assert duration == pytest.approx(contact_time, rel=0.005)
    # Oblique, sliding throughout (mu = 0.1): the spin gained is 5/2 of the tangential speed lost / R
    # (the friction's impulse J acts at the contact point: m dv = -J, (2/5) m R^2 w = J R), and J is at
    # least mu (1 + e) m v_n (the Coulomb cap on |F_n|, whose damping part pulls at the end).
    rebound, _, speed_x, spin, _ = impact(floor, per_side, 1.0, 0.3, friction=0.1, e=e)
    plane = impact("plane", 1, 1.0, 0.3, friction=0.1, e=e)
    assert rebound == pytest.approx(plane[0], rel=1e-6)
    assert speed_x == pytest.approx(plane[2], rel=1e-6) and spin == pytest.approx(plane[3], rel=1e-6)
    assert spin == pytest.approx(2.5 * (1.0 - speed_x) / R, rel=0.005)
    assert 1.0 - speed_x > 0.1 * (1.0 + rebound) * 0.5


@pytest.mark.parametrize("friction, rolls", [(0.5, True), (0.1, False)], ids=["rolls", "slips"])
def test_incline_of_200_triangles_rolls_and_slips_as_the_closed_form(friction, rolls):
    # 20 degrees; rolling (mu = 0.5 > 2/7 tan) at 5/7 g sin, slipping (mu = 0.1) at g (sin - mu cos).
    # The grain crosses 5-10 triangle edges (legs of 0.02 m, diagonals included) in 0.24 s; its
    # tangential spring carries the static friction of rolling, so a spring reset at an edge or a
    # second contact there would change the acceleration and make the normal force jump: the
    # normal force stays within 1 % of m g cos at every step (the bound).
    tilt, g = 20.0, 9.81
    turn = math.radians(tilt)
    normal = np.array([math.sin(turn), 0.0, math.cos(turn)])
    down = np.array([math.cos(turn), 0.0, -math.sin(turn)])
    start = -0.07 * down + (R - sphere_mass(RHO, R) * g * math.cos(turn) / K) * normal  # at rest on it
    model = one_grain("mesh", start, friction=friction, gravity=(0.0, 0.0, -g), tilt=tilt, per_side=10, half=0.1)
    sim = Simulation(model, dt=2e-5)
    m = sphere_mass(RHO, R)
    times, along, normal_force, keys = [], [], [], set()
    for _ in range(240):
        sim.step(50)
        times.append(sim.time)
        along.append(float((sim.state.position.numpy()[0] - start) @ down))
        normal_force.append(float(sim.forces.force.numpy()[0] @ normal))
        keys.update(sim.contacts(0).keys())
    times, along = np.array(times), np.array(along)
    acceleration = 2.0 * np.polyfit(times, along, 2)[0]
    expected = 5.0 / 7.0 * g * math.sin(turn) if rolls else g * (math.sin(turn) - friction * math.cos(turn))
    assert acceleration == pytest.approx(expected, rel=0.005)
    assert along[-1] > 0.05  # (past several edges: legs of 0.02 m)
    assert np.max(np.abs(np.array(normal_force) / (m * g * math.cos(turn)) - 1.0)) < 0.01
    assert len(keys) == 1, keys  # one contact, one key (the patch) all the way


def test_a_sharp_edge_gives_one_contact_and_a_concave_corner_two():
    # A box 2 cm wide; grains just touching: over the top face near the edge (one contact, the
    # face's normal), beyond the edge (one contact along the bisector), in the concave corner of
    # the box on a floor (two: the floor and the box's side).
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=0.5, friction=0.3)
    depth = 1e-5
    s = math.sqrt(0.5)
    grains = [(0.0095, -0.007, 0.01 + R - depth),  # over the top face, 0.5 mm from the edge at x = 0.01
              (0.01 + s * (R - depth), 0.007, 0.01 + s * (R - depth)),  # beyond the edge, at 45 degrees
              (-0.01 - R + depth, 0.0, R - depth)]  # on the floor against the box's side
    for p in grains:
        b.add_particle("glass", radius=R, position=p)
    vertices, triangles = box((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01))
    b.add_mesh(vertices, triangles, "glass")
    floor, floor_triangles = square(4, 0.05)
    b.add_mesh(floor, floor_triangles, "glass")
    sim = Simulation(b.finalize("cpu", max_initial_overlap=0.01), dt=1e-6)
    sim.step(1)
    counts = sim.contact_counts()
    assert counts.tolist() == [1, 1, 2]
    force = sim.forces.force.numpy().astype(np.float64)
    unit = force / np.linalg.norm(force, axis=1, keepdims=True)
    assert np.allclose(unit[0], [0, 0, 1], atol=1e-3)  # the face alone (the edge behind it dropped)
    assert np.allclose(unit[1], [s, 0, s], atol=1e-3)  # the edge once, not once per face
    assert np.allclose(unit[2], np.array([-1, 0, 1]) / math.sqrt(2), atol=1e-3)  # floor + side, equal overlaps


def test_spring_follows_a_grain_over_a_sharp_edge_and_a_moving_mesh_drags_it():
    # A grain sliding over a box's edge from the top face onto the beyond-the-edge feature: the
    # new contact takes the spring of the one that vanished (same mesh), so the key changes and
    # the spring is not zeroed. Then a floor of 200 triangles moving at 0.2 m/s under a grain at
    # rest: friction accelerates it to the rolling speed 2/7 of the floor's (closed form) and the
    # mesh run equals the moving analytic plane's.
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=0.5, friction=0.5)
    b.add_particle("glass", radius=R, position=(0.0085, 0.0, 0.01 + R - 2e-6), velocity=(0.2, 0.0, 0.0))
    vertices, triangles = box((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01))
    b.add_mesh(vertices, triangles, "glass")
    sim = Simulation(b.finalize("cpu"), dt=2e-6)
    keys, springs = [], []
    for _ in range(60):
        sim.step(100)
        found = sim.contacts(0)
        if found:
            (key, xi), = found.items()
            keys.append(key)
            springs.append(np.linalg.norm(xi))
    changes = [k for k in range(1, len(keys)) if keys[k] != keys[k - 1]]
    assert changes, "the grain never reached the edge"
    k = changes[0]
    assert springs[k] > 0.3 * springs[k - 1] > 0.0  # carried over, not restarted from zero
    runs = {}
    for floor in ("plane", "mesh"):
        model = one_grain(floor, (0.003, 0.001, R - sphere_mass(RHO, R) * 9.81 / K), friction=0.5,
                          gravity=(0.0, 0.0, -9.81), wall_velocity=(0.2, 0.0, 0.0), per_side=10, half=0.5)
        sim = Simulation(model, dt=2e-5)
        sim.step(2000)
        runs[floor] = sim.state.velocity.numpy()[0].astype(np.float64)
    assert runs["mesh"][0] == pytest.approx(2.0 / 7.0 * 0.2, rel=0.005)
    assert np.allclose(runs["mesh"], runs["plane"], rtol=0, atol=1e-9)


def test_mesh_topology_finds_patches_and_refuses_bad_meshes():
    vertices, triangles = square(10)
    t = mesh_topology(vertices, triangles)
    assert t.patch_count == 1 and not t.edge_sharp.any() and not t.vertex_sharp.any()
    vertices, triangles = box((0, 0, 0), (1, 1, 1))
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

    vertices, triangles = square(3)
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
