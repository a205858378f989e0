"""Mesh walls against the surfaces they approximate: the measurements behind docs/validation.md's
mesh table (tests/test_mesh_walls.py asserts their tolerances on the same functions).

    python tools/mesh_validation.py [--device cpu] [--out runs/mesh_validation]

Writes mesh_validation.json and mesh_validation.md (one row per check: measured, reference,
error). The checks, each a grain of radius 5 mm (glass, k_n = 1e5 N/m) against a mesh:

* ``impact``: normal and oblique impacts on a floor of 2 and of 200 triangles (``square_floor``)
  and on the analytic plane: restitution and contact time against the closed form of the linear
  spring-dashpot (3 phases of the contact within the step, 20.x steps a contact), the oblique
  rebound (mu = 0.1, sliding throughout) against the plane's run;
* ``incline``: a 20 degree floor of 200 triangles (legs of 2 cm): rolling (mu = 0.5) at 5/7 g sin
  and slipping (mu = 0.1) at g (sin - mu cos), the acceleration fitted over 0.24 s while the grain
  crosses the triangles' edges, the normal force at every step against m g cos, the number of
  contact keys seen (one: the patch);
* ``features``: a box's top face near its edge (one contact), beyond the edge (one, along the
  bisector), the concave corner of the box on a floor (two); a spring on the top face handed over
  to the edge's contact;
* ``moving``: a grain at rest on a floor of 200 triangles moving at 0.2 m/s: rolling at 2/7 of
  the floor's speed, and the moving analytic plane's run;
* ``turning``: a grain carried up the wall of a 400-facet tube turning at 2 rad/s against the
  turning analytic cylinder (its angle up the wall and its spin).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpdem import SceneBuilder, Simulation  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402
from warpdem.scene.meshes import box_mesh, drum_tube, square_floor  # noqa: E402

K, R, RHO = 1e5, 0.005, 2500.0
G = 9.81


def grain_mass(density: float = RHO, radius: float = R) -> float:
    return density * 4.0 / 3.0 * math.pi * radius ** 3


def linear_contact_time(k: float, m_eff: float, e: float) -> float:
    """Contact duration of the linear spring-dashpot with restitution e (s)."""
    log_e = math.log(e)
    return math.pi / math.sqrt(k / m_eff) * math.sqrt(1.0 + (log_e / math.pi) ** 2)


def one_grain(floor, position, velocity=(0.0, 0.0, 0.0), restitution=0.5, friction=0.3, gravity=(0.0, 0.0, 0.0),
              wall_velocity=(0.0, 0.0, 0.0), tilt=0.0, per_side=1, half=0.05, device="cpu"):
    """A grain against a floor: "plane" or a mesh square of 2 per_side^2 triangles, tilted about y
    by ``tilt`` degrees (both), moving with ``wall_velocity``."""
    b = SceneBuilder(gravity=gravity)
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=restitution, friction=friction)
    b.add_particle("glass", radius=R, position=position, velocity=velocity)
    turn = math.radians(tilt)
    if floor == "plane":
        b.add_plane((0, 0, 0), (math.sin(turn), 0.0, math.cos(turn)), "glass", velocity=wall_velocity)
    else:
        vertices, triangles = square_floor(per_side, half)
        b.add_mesh(vertices, triangles, "glass", rotate=(0.0, tilt, 0.0), velocity=wall_velocity)
    return b.finalize(device)


def impact(floor, per_side, speed_x, phase, friction=0.3, e=0.5, device="cpu") -> dict:
    """One impact on the floor: restitution, contact duration (s) and its closed form, and the
    tangential speed and spin after."""
    contact_time = linear_contact_time(K, grain_mass(), e)
    gap, speed_z = 0.001, 0.5
    model = one_grain(floor, (0.0013, 0.0007, R + gap), (speed_x, 0.0, -speed_z), restitution=e, friction=friction,
                      per_side=per_side, device=device)
    sim = Simulation(model, dt=contact_time / (20.0 + phase))
    touch = gap / speed_z
    sim.step(int((touch + 1.6 * contact_time) / sim.dt))
    p, v = sim.state.position.numpy()[0].astype(np.float64), sim.state.velocity.numpy()[0].astype(np.float64)
    leave = sim.time - (p[2] - R) / v[2]
    return dict(restitution=v[2] / speed_z, duration=leave - touch, contact_time=contact_time, speed_x=float(v[0]),
                spin=float(sim.state.angular_velocity.numpy()[0, 1]))


def incline(friction: float, tilt: float = 20.0, device="cpu") -> dict:
    """A grain released on a tilted floor of 200 triangles: fitted acceleration, closed form,
    the normal force's largest relative deviation from m g cos, distance, contact keys seen."""
    turn = math.radians(tilt)
    normal = np.array([math.sin(turn), 0.0, math.cos(turn)])
    down = np.array([math.cos(turn), 0.0, -math.sin(turn)])
    m = grain_mass()
    # At rest on it, off the lines of the grid (y = 3.7 mm): it crosses a grid edge and a diagonal
    # in each 2 cm square it rolls through.
    start = -0.07 * down + np.array([0.0, 0.0037, 0.0]) + (R - m * G * math.cos(turn) / K) * normal
    model = one_grain("mesh", start, friction=friction, gravity=(0.0, 0.0, -G), tilt=tilt, per_side=10, half=0.1,
                      device=device)
    sim = Simulation(model, dt=2e-5)
    times, along, normal_force, keys = [], [], [], set()
    for step in range(12000):  # (the normal force at every step: no edge crossing between samples)
        sim.step(1)
        normal_force.append(sim.forces.force.numpy()[0].astype(np.float64) @ normal)
        if step % 50 == 49:
            times.append(sim.time)
            along.append(float((sim.state.position.numpy()[0] - start) @ down))
            keys.update(sim.contacts(0).keys())
    acceleration = 2.0 * np.polyfit(np.array(times), np.array(along), 2)[0]
    rolls = friction > 2.0 / 7.0 * math.tan(turn)
    expected = 5.0 / 7.0 * G * math.sin(turn) if rolls else G * (math.sin(turn) - friction * math.cos(turn))
    return dict(acceleration=float(acceleration), expected=expected, rolls=rolls, distance=along[-1],
                normal_force_deviation=float(np.max(np.abs(np.array(normal_force) / (m * G * math.cos(turn)) - 1.0))),
                keys=len(keys))


def features(device="cpu") -> dict:
    """Contacts and force directions of three grains just touching a box: over its top face
    0.05 mm from an edge (the edge overlaps it too, and must not count), beyond the edge at 45
    degrees, in the concave corner of the box on a floor."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=0.5, friction=0.3)
    depth, s = 1e-5, math.sqrt(0.5)
    for p in [(0.00995, -0.007, 0.01 + R - depth), (0.01 + s * (R - depth), 0.007, 0.01 + s * (R - depth)),
              (-0.01 - R + depth, 0.0, R - depth)]:
        b.add_particle("glass", radius=R, position=p)
    b.add_mesh(*box_mesh((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01)), "glass")
    b.add_mesh(*square_floor(4, 0.05), "glass")
    sim = Simulation(b.finalize(device, max_initial_overlap=0.01), dt=1e-6)
    sim.step(1)
    force = sim.forces.force.numpy().astype(np.float64)
    return dict(contacts=sim.contact_counts().tolist(),
                directions=(force / np.linalg.norm(force, axis=1, keepdims=True)).tolist(),
                expected_directions=[[0, 0, 1], [s, 0, s], [-s, 0, s]])


def spring_over_edge(device="cpu") -> dict:
    """The spring handed over from a face to a sharp edge: a grain at rest just beyond a box's
    edge (its closest point on the edge) starts with a spring of 0.1 um along the edge on the top
    face's patch (``SceneBuilder.set_initial_contacts``, the top face's key), which no longer
    touches; after one step its one contact is the edge's, with the spring taken over (rotated
    onto the new tangent plane; along the edge it is in both) or, were it not, from zero."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=0.5, friction=0.5)
    s = math.sqrt(0.5)
    b.add_particle("glass", radius=R, position=(0.01 + s * (R - 1e-6), 0.0, 0.01 + s * (R - 1e-6)))
    b.add_mesh(*box_mesh((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01)), "glass")
    top_face = -(1 + 1 + 0 + 1)  # -(1 + walls + wall spheres + key): the box's patch 1 (its triangles 2, 3: z = z1)
    spring = np.array([0.0, 1e-7, 0.0])
    b.set_initial_contacts(np.array([[0, top_face]]), spring[None, :])
    sim = Simulation(b.finalize(device), dt=2e-6)
    sim.step(1)
    found = sim.contacts(0)
    (key, xi), = found.items()
    return dict(start_key=top_face, key=int(key), start_spring=spring.tolist(), spring=np.asarray(xi).tolist())


def moving(device="cpu") -> dict:
    """A grain at rest on a floor moving at 0.2 m/s: its final velocity on the mesh and on the plane."""
    runs = {}
    for floor in ("plane", "mesh"):
        model = one_grain(floor, (0.003, 0.001, R - grain_mass() * G / K), friction=0.5, gravity=(0.0, 0.0, -G),
                          wall_velocity=(0.2, 0.0, 0.0), per_side=10, half=0.5, device=device)
        sim = Simulation(model, dt=2e-5)
        sim.step(2000)
        runs[floor] = sim.state.velocity.numpy()[0].astype(np.float64).tolist()
    return dict(mesh=runs["mesh"], plane=runs["plane"], expected=2.0 / 7.0 * 0.2)


def turning(device="cpu") -> dict:
    """A grain at the bottom of a drum turning at 2 rad/s, carried a few degrees up its wall by
    friction while it rolls: 400-facet tube against the cylinder, every 0.05 s for 0.15 s (its
    angle up the wall from the bottom, deg, and its spin, rad/s)."""
    radius, axis, up, side = 0.1, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    runs = {}
    for wall in ("cylinder", "mesh"):
        b = SceneBuilder(gravity=(0.0, 0.0, -G))
        b.add_material("steel", density=7800.0, normal_stiffness=K, restitution=0.5, friction=0.8)
        sag = grain_mass(7800.0) * G / K
        b.add_particle("steel", radius=R, position=(0.0, 0.0, -radius + R - sag))
        omega = (0.0, 2.0, 0.0)
        if wall == "cylinder":
            b.add_cylinder((0, 0, 0), axis, radius, "steel", angular_velocity=omega, rotation_center=(0, 0, 0))
        else:
            vertices, triangles = drum_tube(np.zeros(3), axis, up, side, radius, -0.05, 0.05, 400)
            b.add_mesh(vertices, triangles, "steel", angular_velocity=omega, rotation_center=(0, 0, 0))
        sim = Simulation(b.finalize(device), dt=2e-5)
        angles, spins = [], []
        for _ in range(3):
            sim.step(2500)
            p = sim.state.position.numpy()[0].astype(np.float64)
            angles.append(math.degrees(math.atan2(-p[0], -p[2])))
            spins.append(float(sim.state.angular_velocity.numpy()[0, 1]))
        runs[wall] = dict(angles=angles, spins=spins)
    c, m = runs["cylinder"], runs["mesh"]
    return dict(cylinder=c, mesh=m,
                angle_error=max(abs(a - b) for a, b in zip(m["angles"], c["angles"])) / abs(c["angles"][-1]),
                spin_error=max(abs(a - b) / abs(b) for a, b in zip(m["spins"], c["spins"])))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="runs/mesh_validation")
    args = parser.parse_args(argv)
    d = args.device
    rows, results = [], {}
    for floor, per_side, name in (("plane", 1, "analytic plane"), ("mesh", 1, "2 triangles"), ("mesh", 10, "200 triangles")):
        worst_e = worst_t = 0.0
        for phase in (0.0, 0.4, 0.8):
            r = impact(floor, per_side, 0.0, phase, device=d)
            worst_e = max(worst_e, abs(r["restitution"] - 0.5) / 0.5)
            worst_t = max(worst_t, abs(r["duration"] - r["contact_time"]) / r["contact_time"])
        oblique = impact(floor, per_side, 1.0, 0.3, friction=0.1, device=d)
        results[name] = dict(worst_restitution_error=worst_e, worst_duration_error=worst_t, oblique=oblique)
        rows.append((f"normal impact, {name}: restitution, contact time", "closed form (e = 0.5)",
                     f"largest error {100 * worst_e:.3f} %, {100 * worst_t:.3f} %"))
    plane = results["analytic plane"]["oblique"]
    for name in ("2 triangles", "200 triangles"):
        o = results[name]["oblique"]
        rows.append((f"oblique impact, {name}: rebound speed, spin", "the analytic plane's run",
                     f"{abs(o['speed_x'] - plane['speed_x']) / abs(plane['speed_x']):.1e}, "
                     f"{abs(o['spin'] - plane['spin']) / abs(plane['spin']):.1e} relative"))
    for friction in (0.5, 0.1):
        r = incline(friction, device=d)
        results[f"incline mu {friction}"] = r
        law = "5/7 g sin" if r["rolls"] else "g (sin - mu cos)"
        rows.append((f"incline of 200 triangles, mu = {friction} ({'rolls' if r['rolls'] else 'slips'}), "
                     f"{100 * r['distance']:.1f} cm", law,
                     f"{r['acceleration']:.4f} vs {r['expected']:.4f} m/s^2 "
                     f"({100 * (r['acceleration'] / r['expected'] - 1):+.3f} %); normal force within "
                     f"{100 * r['normal_force_deviation']:.3f} % of m g cos at every step; {r['keys']} key"))
    f = features(d)
    results["features"] = f
    angles = [math.degrees(math.acos(min(1.0, float(np.dot(a, b))))) for a, b in
              zip(f["directions"], np.array(f["expected_directions"]) / np.linalg.norm(f["expected_directions"],
                                                                                         axis=1, keepdims=True))]
    rows.append(("box: over the top face / beyond the edge / concave corner on a floor", "1 / 1 / 2 contacts",
                 f"{' / '.join(map(str, f['contacts']))} contacts, force directions within "
                 f"{max(angles):.3f} deg of face normal / bisector / bisector"))
    e = spring_over_edge(d)
    results["spring over edge"] = e
    rows.append(("a face's spring when the contact moves onto a sharp edge", "taken over (0.1 um along the edge)",
                 f"key {e['start_key']} -> {e['key']}, spring {1e9 * e['spring'][1]:.3f} nm along the edge, "
                 f"{1e9 * math.hypot(e['spring'][0], e['spring'][2]):.2g} nm across"))
    mv = moving(d)
    results["moving"] = mv
    rows.append(("grain on a floor of 200 triangles moving at 0.2 m/s", "2/7 of 0.2 m/s; the moving plane's run",
                 f"{mv['mesh'][0]:.5f} m/s ({100 * (mv['mesh'][0] / mv['expected'] - 1):+.3f} %); differs from the "
                 f"plane's by {max(abs(a - b) for a, b in zip(mv['mesh'], mv['plane'])):.1e} m/s"))
    tr = turning(d)
    results["turning"] = tr
    rows.append(("grain carried up a 400-facet tube turning at 2 rad/s", "the turning analytic cylinder's run",
                 f"angle up the wall {tr['mesh']['angles'][-1]:.3f} vs {tr['cylinder']['angles'][-1]:.3f} deg "
                 f"(largest difference {100 * tr['angle_error']:.2f} % of it), spin within "
                 f"{100 * tr['spin_error']:.2f} %"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "mesh_validation.json", dict(device=d, results=results))
    table = ["| check | reference | measured |", "| --- | --- | --- |"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]
    (out / "mesh_validation.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
