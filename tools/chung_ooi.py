"""Chung & Ooi (2011, Granular Matter 13, 643) benchmark tests 1-8 in the Hertz-Mindlin configuration.

    python tools/chung_ooi.py [--out runs/chung_ooi] [--quick]

Each test is run in warpdem (CPU or GPU, ``--device``) with ``normal_model = "hertz"`` and
compared with

* the analytic Hertz numbers (tests 1-2: maximum overlap, maximum force, contact time; test 3:
  the restitution asked for, which the Hertz dashpot gives exactly, ``kernels.contact_law``);
* for the oblique tests 4-8, an independent float64 integration of the same contact law
  (``reference_impact``: 2-D, symplectic Euler at 20,000 steps a contact, no event
  correction: what the law means, not how warpdem steps it; its own step error, against
  80,000 steps, is below 0.1 %), and the rigid-body limit of gross sliding throughout the
  contact (``sliding_limit``: the tangential impulse mu (1 + e) m v_n), which the curves must
  meet at large incidence.

warpdem runs at ``--steps-per-contact`` (default 200) steps of the elastic Hertz time. Where the
contact sticks and slips within one impact (small incidence) its post-impact spin converges at
first order in dt (the spring integrates the predicted slip over each step): measured for test 4,
aluminium oxide at 10 deg, 2.3 % (100 steps), 1.2 % (200), 0.3 % (800) of the reference.

The tests' inputs are those of the paper as the public implementations of the benchmark in
Yade (its ``Test1.py``-``Test4.py``) and PySPH (``test_5``, ``test_7``, ``test_8``) give them:
materials, radii, speeds, restitution, friction; walls 1000 times stiffer than the sphere, as
they do. Test 6's are KratosMultiphysics' (its DEM benchmark 6: an aluminium-alloy or nylon
sphere of R = 0.1 m on a rigid plane at v_n = 0.2 m/s, no tangential velocity, spin varied,
mu = 0.4, e = 0.5). Tests 4-6 are also held to the paper's own curves, read off its figures
as KratosMultiphysics' DEM benchmark tests distribute them (good to about 1 % of each axis; the
points within each curve's range, interpolated linearly), rows whose source is "Chung & Ooi
(2011), digitised" (for tests 5, 6 and 8 only in gross sliding, as Kratos holds them: below it
tests 5 and 6's curves disagree in sign with test 4's and with the law, ``STICK_SOURCE``): test 4 (``tools/data/chung_ooi_test4_published.json``) the tangential
restitution of alumina and of the aluminium alloy, alumina's spin and rebound angle against the
incident angle, drawn with Kharaz et al.'s experiment in chung_ooi_test4.png; tests 5 and 6
(``tools/data/chung_ooi_tests5_6_published.json``) in the normalised variables Kratos compares
with them: test 5's recoil (v_t' + R w') / (mu v_n') and spin R w' / (mu v_n) against
v_t / (mu v_n), test 6's tangential restitution of the contact point, beta = -V_s' / V_s,
against 3.5 mu (1 + e) v_n / V_s (V_s = R w), and test 8's tangent of the recoil angle
V_s' / |v_n'| against that of the incident one, V_s / v_n, on case A of its figure (the sources
read name its cases A and B without defining them; the digitised sets coincide but for B's
between 1.19 and 1.73), all in chung_ooi_tests5_6.png. Test 7 is not overlaid: the
implementations read disagree on its spins (PySPH's slip on each other, Kratos' roll on each
other, a null result).

Writes ``chung_ooi.json`` (every point: inputs, warpdem's numbers, the reference's, the
deviation), ``chung_ooi.md`` (the table of docs/validation.md) and ``chung_ooi.png`` (tests 4-8's
curves, warpdem's points on the reference's lines).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MATERIALS = {  # E (Pa), nu, rho (kg/m^3)
    "glass": (4.8e10, 0.20, 2800.0),
    "limestone": (2.0e10, 0.25, 2500.0),
    "aluminium alloy": (7.0e10, 0.30, 2699.0),  # test 2 (tests 4, 7, 8: nu 0.33, rho 2700)
    "magnesium alloy": (4.0e10, 0.35, 1800.0),
    "aluminium oxide": (3.8e11, 0.23, 4000.0),
    "cast iron": (1.0e11, 0.25, 7000.0),
    "aluminium alloy (4, 7, 8)": (7.0e10, 0.33, 2700.0),
    "steel": (2.08e11, 0.30, 7850.0),
    "polyethylene": (1.0e9, 0.40, 1400.0),
    "copper": (1.2e11, 0.35, 8900.0),
    "nylon": (2.5e9, 0.40, 1000.0),
}
RIGID = 1000.0
"""Walls (and test 8's large sphere) are this many times stiffer (denser) than the grain."""


# --------------------------------------------------------------------------- the float64 law


def pair_constants(a: tuple, b: tuple) -> tuple[float, float]:
    """(E*, G*) of two materials (E, nu, rho)."""
    (e_a, nu_a, _), (e_b, nu_b, _) = a, b
    g_a, g_b = e_a / (2 * (1 + nu_a)), e_b / (2 * (1 + nu_b))
    return (1.0 / ((1 - nu_a**2) / e_a + (1 - nu_b**2) / e_b),
            1.0 / ((2 - nu_a) / g_a + (2 - nu_b) / g_b))


def reference_impact(body_a: dict, body_b: dict | None, e_star: float, g_star: float, restitution: float,
                     friction: float, steps_per_contact: int = 20000) -> dict:
    """Two spheres (or sphere ``body_a`` and the plane y = 0 when ``body_b`` is None) in the x-y
    plane, each a dict of radius, mass, position (2), velocity (2), spin (rad/s about z), under
    the Hertz-Mindlin law of ``warpdem.kernels.contact_law`` in float64. Returns A's (and B's)
    velocity and spin after the contact, its peak overlap and force and its duration, and the
    fraction of its steps in which the friction force points along the slip (``along_slip``: the
    default convention's capped spring, set to -(F_t + gamma_t m v_t) / k_t, points forwards
    where the dashpot alone exceeds mu |F_n|, and k_t ~ sqrt(h) then grows it)."""
    ra, ma = body_a["radius"], body_a["mass"]
    ia = 0.4 * ma * ra**2
    xa, va, wa = np.array(body_a["position"], float), np.array(body_a["velocity"], float), float(body_a["spin"])
    if body_b is not None:
        rb, mb = body_b["radius"], body_b["mass"]
        ib = 0.4 * mb * rb**2
        xb, vb, wb = np.array(body_b["position"], float), np.array(body_b["velocity"], float), float(body_b["spin"])
        r_star, m_star = ra * rb / (ra + rb), ma * mb / (ma + mb)
    else:
        rb = mb = ib = 0.0
        xb, vb, wb = np.zeros(2), np.zeros(2), 0.0
        r_star, m_star = ra, ma
    zeta = -math.log(restitution) / math.sqrt(math.pi**2 + math.log(restitution) ** 2)
    ratio = 4.0 * g_star / e_star
    speed = abs(float((va - vb) @ (xa - xb) / np.linalg.norm(xa - xb))) if body_b is not None else abs(va[1])
    duration = 2.868 * (m_star**2 / (r_star * e_star**2 * speed)) ** 0.2
    dt = duration / steps_per_contact
    xi = np.zeros(2)
    touched = False
    time = contact_start = contact_end = 0.0
    h_max = f_max = 0.0
    contact_steps = along_slip = 0
    for _ in range(50 * steps_per_contact):
        if body_b is not None:
            separation = xa - xb
            distance = math.hypot(*separation)
            n = separation / distance
            h = ra + rb - distance
        else:
            n = np.array([0.0, 1.0])
            h = ra - xa[1]
        force_a = np.zeros(2)
        torque_a = torque_b = 0.0
        if h > 0.0:
            if not touched:
                touched, contact_start = True, time
            arm_a, arm_b = ra - 0.5 * h, rb - 0.5 * h
            perp = np.array([-n[1], n[0]])  # z x n
            v = (va - vb) - (arm_a * wa + arm_b * wb) * perp
            v_n = float(v @ n)
            v_t = v - v_n * n
            s_n = 2.0 * e_star * math.sqrt(r_star * h)
            k_n, k_t = 2.0 / 3.0 * s_n, ratio * s_n
            dash_n = 2.0 * zeta * math.sqrt(5.0 / 6.0 * s_n * m_star)
            dash_t = math.sqrt(ratio) * dash_n
            f_n = k_n * h - dash_n * v_n
            length = math.hypot(*xi)
            xi = xi - float(xi @ n) * n
            if math.hypot(*xi) > 0.0:
                xi *= length / math.hypot(*xi)
            xi = xi + v_t * dt
            f_t = -k_t * xi - dash_t * v_t
            limit = friction * abs(f_n)
            if math.hypot(*f_t) > limit:
                f_t *= limit / math.hypot(*f_t)
                xi = (-dash_t * v_t - f_t) / k_t
            force_a = f_n * n + f_t
            contact_steps += 1
            along_slip += int(float(f_t @ v_t) > 0.0)
            turn = n[0] * f_t[1] - n[1] * f_t[0]  # (n x f_t) . z
            torque_a, torque_b = -arm_a * turn, -arm_b * turn
            h_max, f_max = max(h_max, h), max(f_max, abs(f_n))
        elif touched:
            contact_end = time
            break
        va = va + force_a / ma * dt
        wa += torque_a / ia * dt
        xa = xa + va * dt
        if body_b is not None:
            vb = vb - force_a / mb * dt
            wb += torque_b / ib * dt
            xb = xb + vb * dt
        time += dt
    return dict(velocity_a=va, spin_a=wa, velocity_b=vb, spin_b=wb, overlap=h_max, force=f_max,
                duration=contact_end - contact_start, along_slip=along_slip / max(contact_steps, 1))


def sliding_limit(tangential: float, spin: float, normal: float, radius: float, restitution: float,
                  friction: float) -> tuple[float, float] | None:
    """Rigid-body result of a sphere (radius R, spin about z) hitting the plane y = 0 at
    velocity (tangential, -normal) if it slides throughout: the tangential impulse is
    mu (1 + e) m v_n against the contact point's slip. None if it would stop slipping (the slip
    v_t - w R is at most 7/2 mu (1 + e) v_n). Returns (v_t', w')."""
    slip = tangential + spin * radius  # (contact point at -R y: its x-velocity is v_t + w R)
    impulse = friction * (1.0 + restitution) * normal  # per unit mass
    if abs(slip) <= 3.5 * impulse:
        return None
    direction = math.copysign(1.0, slip)
    return tangential - direction * impulse, spin - direction * 2.5 * impulse / radius


# --------------------------------------------------------------------------- warpdem's run


STEPS_PER_CONTACT = 200.3
"""warpdem's steps per elastic Hertz contact time (not an integer: touching and leaving fall at
different points of a step, as in the suite's impact tests)."""


def warpdem_impact(body_a: dict, body_b: dict | None, materials: tuple, restitution: float, friction: float,
                   device: str, steps_per_contact: float = STEPS_PER_CONTACT) -> dict:
    """The same impact in warpdem (3-D, x-y plane): A's (B's) velocity and spin after it, the
    peak overlap and normal force, and the duration (free flight extrapolated back to zero gap)."""
    from warpdem import SceneBuilder, Simulation

    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    mat_a, mat_b = materials
    for name, (e, nu, rho) in (("a", mat_a), ("b", mat_b)):
        b.add_material(name, density=rho, youngs_modulus=e, poisson_ratio=nu, restitution=restitution,
                       friction=friction, normal_model="hertz")
    ra = body_a["radius"]
    b.add_particle("a", ra, (*body_a["position"], 0.0), velocity=(*body_a["velocity"], 0.0),
                   angular_velocity=(0.0, 0.0, body_a["spin"]))
    if body_b is None:
        b.add_plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), "b")
        speed = abs(body_a["velocity"][1])
    else:
        b.add_particle("b", body_b["radius"], (*body_b["position"], 0.0), velocity=(*body_b["velocity"], 0.0),
                       angular_velocity=(0.0, 0.0, body_b["spin"]))
        axis = np.subtract(body_a["position"], body_b["position"])
        speed = abs(float(np.subtract(body_a["velocity"], body_b["velocity"]) @ axis / np.linalg.norm(axis)))
    model = b.finalize(device)
    e_star, _ = pair_constants(mat_a, mat_b)
    if body_b is None:
        r_star, m_star = ra, body_a["mass"]
    else:
        r_star = ra * body_b["radius"] / (ra + body_b["radius"])
        m_star = body_a["mass"] * body_b["mass"] / (body_a["mass"] + body_b["mass"])
    duration = analytic_hertz(e_star, r_star, m_star, speed)["duration"]
    sim = Simulation(model, dt=duration / steps_per_contact)
    h_max = f_max = 0.0
    touched = False
    start = None
    for _ in range(int(60 * steps_per_contact)):
        sim.step(1)
        p = sim.state.position.numpy().astype(np.float64)
        if body_b is None:
            gap = p[0, 1] - ra
        else:
            gap = float(np.linalg.norm(p[0, :2] - p[1, :2])) - ra - body_b["radius"]
        if gap < 0.0:
            if not touched:
                touched = True
                v = sim.state.velocity.numpy().astype(np.float64)
                closing = (-v[0, 1] if body_b is None else float(
                    (v[1, :2] - v[0, :2]) @ (p[0, :2] - p[1, :2]) / np.linalg.norm(p[0, :2] - p[1, :2])))
                start = sim.time - (-gap) / closing  # it touched this far back within the step
            h_max = max(h_max, -gap)
            f_max = max(f_max, float(np.linalg.norm(sim.forces.force.numpy()[0])))
        elif touched:
            v = sim.state.velocity.numpy().astype(np.float64)
            if body_b is None:
                opening = v[0, 1]
            else:
                opening = float((v[0, :2] - v[1, :2]) @ (p[0, :2] - p[1, :2]) / np.linalg.norm(p[0, :2] - p[1, :2]))
            end = sim.time - gap / opening
            w = sim.state.angular_velocity.numpy().astype(np.float64)
            return dict(velocity_a=v[0, :2], spin_a=w[0, 2], velocity_b=v[1, :2] if body_b else np.zeros(2),
                        spin_b=w[1, 2] if body_b else 0.0, overlap=h_max, force=f_max, duration=end - start)
    raise RuntimeError("the contact did not end")


# --------------------------------------------------------------------------- the tests


def sphere(radius, material, position, velocity, spin=0.0, density_factor=1.0):
    rho = MATERIALS[material][2] * density_factor
    return dict(radius=radius, mass=rho * 4.0 / 3.0 * math.pi * radius**3, position=position, velocity=velocity,
                spin=spin)


def rigid(material: str) -> tuple:
    e, nu, rho = MATERIALS[material]
    return (RIGID * e, nu, rho)


def deviation(value: float, reference: float, scale: float) -> float:
    """|value - reference| over max(|reference|, scale): relative, but absolute near zero crossings."""
    return abs(value - reference) / max(abs(reference), scale)


def run_tests(device: str, quick: bool, steps_per_contact: float = STEPS_PER_CONTACT) -> list[dict]:
    rows = []

    impact = functools.partial(warpdem_impact, steps_per_contact=steps_per_contact)

    def record(test, what, value, reference, scale, source, **inputs):
        rows.append(dict(test=test, quantity=what, warpdem=float(value), reference=float(reference),
                         deviation=deviation(value, reference, scale), reference_source=source, inputs=inputs))

    # Test 1: two identical spheres, elastic, head-on at 10 m/s each (R = 0.01 m).
    for name in ("glass", "limestone"):
        r = 0.01
        a = sphere(r, name, (-r - 1e-6, 0.0), (10.0, 0.0))
        b = sphere(r, name, (r + 1e-6, 0.0), (-10.0, 0.0))
        got = impact(a, b, (MATERIALS[name], MATERIALS[name]), 1.0, 0.35, device)
        e_star, _ = pair_constants(MATERIALS[name], MATERIALS[name])
        analytic = analytic_hertz(e_star, r / 2, a["mass"] / 2, 20.0)
        for key in ("overlap", "force", "duration"):
            record(1, f"{name}: {key}", got[key], analytic[key], 0.0, "Hertz (analytic)")
    # Test 2: a sphere against a rigid plane, elastic, 0.2 m/s (R = 0.1 m).
    for name in ("aluminium alloy", "magnesium alloy"):
        r = 0.1
        a = sphere(r, name, (0.0, r + 1e-6), (0.0, -0.2))
        got = impact(a, None, (MATERIALS[name], rigid(name)), 1.0, 0.0, device)
        e_star, _ = pair_constants(MATERIALS[name], rigid(name))
        analytic = analytic_hertz(e_star, r, a["mass"], 0.2)
        for key in ("overlap", "force", "duration"):
            record(2, f"{name}: {key}", got[key], analytic[key], 0.0, "Hertz (analytic)")
    # Test 3: restitution against a plane at 3.9 m/s (R = 2.5 mm).
    for name in ("aluminium oxide", "cast iron"):
        for e in ((0.5,) if quick else (0.2, 0.4, 0.6, 0.8, 1.0)):
            r = 0.0025
            a = sphere(r, name, (0.0, r + 1e-7), (0.0, -3.9))
            got = impact(a, None, (MATERIALS[name], rigid(name)), e, 0.0, device)
            record(3, f"{name}: restitution at e = {e:g}", got["velocity_a"][1] / 3.9, e, 0.0, "input e")
    # Test 4: oblique impact on a plane at 3.9 m/s, incident angle varied (e = 0.98, mu = 0.092).
    angles = (10, 45) if quick else (5, 10, 15, 20, 25, 30, 40, 50, 60, 70, 80)
    for name in ("aluminium oxide", "aluminium alloy (4, 7, 8)"):
        for angle in angles:
            r, e, mu = 0.0025, 0.98, 0.092
            vt, vn = 3.9 * math.sin(math.radians(angle)), 3.9 * math.cos(math.radians(angle))
            a = sphere(r, name, (0.0, r + 1e-7), (vt, -vn))
            materials = (MATERIALS[name], rigid(name))
            oblique_rows(record, 4, name, f"{angle} deg", a, None, materials, e, mu, device, vt, vn, r,
                         dict(angle_deg=angle), steps_per_contact)
    # Test 5: constant normal speed 5 m/s, tangential speed varied (e = 1, mu = 0.3, R = 0.01 m).
    tangential = (0.5, 15.0) if quick else (0.1, 0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 20.0)
    for name in ("steel", "polyethylene"):
        for vt in tangential:
            r = 0.01
            a = sphere(r, name, (0.0, r + 1e-7), (vt, -5.0))
            oblique_rows(record, 5, name, f"v_t = {vt:g} m/s", a, None, (MATERIALS[name], rigid(name)), 1.0, 0.3,
                         device, vt, 5.0, r, dict(tangential_speed=vt), steps_per_contact)
    # Test 6 (Kratos' inputs): normal speed 0.2 m/s, no tangential speed, spin varied (e = 0.5,
    # mu = 0.4, R = 0.1 m): the contact point slips at R w, 3.5 mu (1 + e) v_n / (R w) = 0.18 ... 24.
    spins = (0.5, 9.0) if quick else (0.175, 0.3, 0.5, 0.9, 1.3, 2.0, 4.0, 7.0, 12.0, 22.0)
    for name in ("aluminium alloy (4, 7, 8)", "nylon"):
        for w in spins:
            r = 0.1
            a = sphere(r, name, (0.0, r + 1e-7), (0.0, -0.2), spin=w)
            oblique_rows(record, 6, name, f"w = {w:g} rad/s", a, None, (MATERIALS[name], rigid(name)), 0.5, 0.4,
                         device, 0.0, 0.2, r, dict(spin=w), steps_per_contact)
    # Test 7: two identical spheres head-on at 0.2 m/s each, both spinning at w (their contact
    # points then slip at 2 w R; opposite spins would roll on each other), e = 0.5, mu = 0.4, R = 0.1 m.
    spins = (0.5, 9.0) if quick else (0.175, 0.3, 0.5, 0.9, 1.3, 2.0, 4.0, 7.0, 12.0, 22.0)
    for name in ("aluminium alloy (4, 7, 8)", "copper"):
        for w in spins:
            r = 0.1
            a = sphere(r, name, (-r - 1e-7, 0.0), (0.2, 0.0), spin=w)
            b = sphere(r, name, (r + 1e-7, 0.0), (-0.2, 0.0), spin=w)
            oblique_rows(record, 7, name, f"w = {w:g} rad/s", a, b, (MATERIALS[name], MATERIALS[name]), 0.5, 0.4,
                         device, None, None, r, dict(spin=w), steps_per_contact)
    # Test 8: a sphere (R = 0.1 m) on a large heavy one (5 R, 1000 times as dense), 0.2 m/s, spin varied.
    for name in ("aluminium alloy (4, 7, 8)", "nylon"):
        for w in ((0.5, 9.0) if quick else (0.175, 0.3, 0.5, 0.9, 1.3, 2.0, 4.0, 7.0, 12.0)):
            r = 0.1
            a = sphere(r, name, (-r - 1e-7, 0.0), (0.2, 0.0), spin=w)
            b = sphere(5 * r, name, (5 * r + 1e-7, 0.0), (0.0, 0.0), density_factor=1000.0)
            e, nu, rho = MATERIALS[name]
            oblique_rows(record, 8, name, f"w = {w:g} rad/s", a, b, (MATERIALS[name], (e, nu, 1000.0 * rho)), 0.5,
                         0.4, device, None, None, r, dict(spin=w), steps_per_contact)
    return rows


def analytic_hertz(e_star, r_star, m_star, v) -> dict:
    h = (15.0 * m_star * v**2 / (16.0 * e_star * math.sqrt(r_star))) ** 0.4
    return dict(overlap=h, force=4.0 / 3.0 * e_star * math.sqrt(r_star) * h**1.5,
                duration=2.868 * (m_star**2 / (r_star * e_star**2 * v)) ** 0.2)


def oblique_rows(record, test, name, label, a, b, materials, e, mu, device, vt, vn, r, inputs,
                 steps_per_contact=STEPS_PER_CONTACT):
    """Post-impact tangential velocity and spin of A, warpdem against the float64 law (and, on a
    plane in gross sliding, the rigid-body limit)."""
    got = warpdem_impact(a, b, materials, e, mu, device, steps_per_contact)
    published_rows(record, test, name, label, got, a, b, vn, e, mu, inputs)
    e_star, g_star = pair_constants(*materials)
    ref = reference_impact(a, b, e_star, g_star, e, mu)
    # Normal along y on a plane, along x between spheres: A's tangential velocity is the other.
    tangential_index = 0 if b is None else 1
    scale_v = mu * (abs(a["velocity"][1 - tangential_index]) or 0.2)  # mu v_n: the tangential impulse's scale
    scale_w = scale_v / r
    record(test, f"{name}, {label}: v_t'", got["velocity_a"][tangential_index], ref["velocity_a"][tangential_index],
           scale_v, "float64 law", **inputs)
    record(test, f"{name}, {label}: w'", got["spin_a"], ref["spin_a"], scale_w, "float64 law", **inputs)
    if b is None:
        # With damping the law itself leaves the rigid limit: where the tangential dashpot alone
        # exceeds mu |F_n| (at small overlaps, the slip fast against the normal speed) the capped
        # spring points forwards and friction acts along the slip in some steps (``along_slip``;
        # the default convention, as LAMMPS' history update), so the tangential impulse falls
        # short of mu (1 + e) m v_n (test 6, e = 0.5: 2.6 % at 3.5 mu (1 + e) v_n / slip = 0.19,
        # float64 law and warpdem alike). Held to the limit: the nearly elastic tests 4-5 only.
        limit = sliding_limit(vt, a["spin"], vn, r, e, mu)
        if limit is not None:
            source = "rigid-body sliding" if e >= 0.9 else "rigid-body sliding, damped (not held)"
            note = "" if e >= 0.9 else f"; friction along the slip in {100 * ref['along_slip']:.1f} % of the law's steps"
            record(test, f"{name}, {label}: v_t' (rigid sliding{note})", got["velocity_a"][0], limit[0], scale_v,
                   source, **inputs)
            record(test, f"{name}, {label}: w' (rigid sliding{note})", got["spin_a"], limit[1], scale_w,
                   source, **inputs)


DATA = Path(__file__).resolve().parent / "data"
PUBLISHED = json.loads((DATA / "chung_ooi_test4_published.json").read_text())
PUBLISHED_5_6 = json.loads((DATA / "chung_ooi_tests5_6_published.json").read_text())
PUBLISHED_MATERIAL = {"aluminium oxide": "aluminium oxide", "aluminium alloy (4, 7, 8)": "aluminium alloy",
                      "steel": "steel", "polyethylene": "polyethylene", "nylon": "nylon"}
PUBLISHED_SCALE = dict(tangential_restitution=0.05, spin=50.0, rebound_angle=5.0,  # 1 % of each axis: 0.6, 800, 120
                       test5_recoil=0.5, test5_spin=0.3, test6_beta=0.1, test8_recoil=0.5)  # 10, 6, 1.6, 12
"""Deviations from a digitised curve are relative, but over at least this: about 5 digitising
steps of its axis, so that a curve's zero crossing does not blow them up."""


def incident_slip(test: int, body: dict, vn: float | None) -> tuple[float, float]:
    """(the contact point's initial tangential velocity, the normal speed) of test 4-6's impact
    on the plane (tangential x) or test 8's on the larger sphere (normal x, tangential y)."""
    if test == 8:
        return body["radius"] * body["spin"], abs(body["velocity"][0])
    return body["velocity"][0] + body["radius"] * body["spin"], vn


def published_quantities(test: int, got: dict, body: dict, partner: dict | None, vn: float, e: float,
                         mu: float) -> dict:
    """The published quantities of one impact, each as (x, y) in the variables of its figure
    (module docstring). On the plane (normal y, tangential x, spin z) the contact point's
    tangential velocity is v_x + R w_z; in test 8 (normal x, the larger sphere at +x) A's contact
    point moves at v_y + R w_z and the partner's at v_y - R_b w_b."""
    vx, vy = got["velocity_a"][0], got["velocity_a"][1]
    r, w = body["radius"], got["spin_a"]
    if test == 8:
        slip, normal = incident_slip(test, body, vn)
        slip_after = (vy + r * w) - (got["velocity_b"][1] - partner["radius"] * got["spin_b"])
        normal_after = abs(vx - got["velocity_b"][0])
        return dict(test8_recoil=(slip / normal, slip_after / normal_after))
    if test == 4:
        angle = math.degrees(math.atan2(body["velocity"][0], vn))
        return dict(tangential_restitution=(angle, vx / body["velocity"][0]), spin=(angle, w),
                    rebound_angle=(angle, math.degrees(math.atan2(vx + r * w, vy))))
    if test == 5:
        incident = body["velocity"][0] / (mu * vn)
        return dict(test5_recoil=(incident, (vx + r * w) / (mu * vy)), test5_spin=(incident, r * w / (mu * vn)))
    if test == 6:
        slip = body["velocity"][0] + r * body["spin"]
        return dict(test6_beta=(3.5 * mu * (1.0 + e) * vn / slip, -(vx + r * w) / slip))
    return {}


STICK_SOURCE = "Chung & Ooi (2011), digitised, stick-slip (drawn, not held)"
"""Tests 5, 6 and 8 below gross sliding: test 5's material curves have the contact point recoil
backwards (v_t' + R w' ~ -0.8 v_t at v_t / (mu v_n) < 3) and its FEM curve slightly backwards,
where test 4's published curve, the float64 law, warpdem and LIGGGHTS (4 digits on such an
impact, tools/peers/compare_liggghts.py) have it go on forwards (test 4 at 5 deg: +0.7 v_t);
test 6's beta levels at -0.34 (alloy) and -0.12 (nylon) where the law gives -0.05. Which
tangential law the curves come from is not stated in the sources read, so these points are drawn
and tabled but not held (Kratos' own checks compare the gross-sliding points only)."""


def published_curve(quantity: str, material: str):
    table = PUBLISHED.get(quantity) or PUBLISHED_5_6.get(quantity) or {}
    return table.get(material)


def published_rows(record, test, name, label, got, body, partner, vn, e, mu, inputs) -> None:
    """Rows against Chung & Ooi's digitised curves (tests 4-6 and 8; module docstring)."""
    material = "case A" if test == 8 else PUBLISHED_MATERIAL.get(name)
    if material is None or test not in (4, 5, 6, 8):
        return
    slip, normal = incident_slip(test, body, vn)
    # rigid-body gross sliding throughout the contact (on a plane; test 8's partner is heavy)
    sliding = abs(slip) > 3.5 * mu * (1.0 + e) * normal
    source = "Chung & Ooi (2011), digitised"
    if test != 4 and not sliding:
        source = STICK_SOURCE
    for quantity, (at, value) in published_quantities(test, got, body, partner, vn, e, mu).items():
        curve = published_curve(quantity, material)
        if curve is None:
            continue
        x, y = np.array(curve).T
        if not x.min() <= at <= x.max():
            continue
        record(test, f"{name}, {label}: {quantity.replace('_', ' ')} (published)", value, float(np.interp(at, x, y)),
               PUBLISHED_SCALE[quantity], source, **inputs, published_x=at)


PUBLISHED_AXES = {
    "tangential_restitution": ("test 4: incident angle (deg)", "tangential restitution v_t'/v_t"),
    "spin": ("test 4: incident angle (deg)", "spin after (rad/s)"),
    "rebound_angle": ("test 4: incident angle (deg)", "rebound angle (deg)"),
    "test5_recoil": ("test 5: v_t / (mu v_n)", "(v_t' + R w') / (mu v_n')"),
    "test5_spin": ("test 5: v_t / (mu v_n)", "R w' / (mu v_n)"),
    "test6_beta": ("test 6: 3.5 mu (1 + e) v_n / (R w)", "beta = -V_s' / V_s"),
    "test8_recoil": ("test 8: V_s / v_n (tangent of the incident angle)", "V_s' / |v_n'| (tangent of the recoil angle)"),
}


def plot_published(rows: list[dict], path: Path, quantities: tuple, title: str) -> None:
    """warpdem's points on the paper's digitised curves (and, for test 4, Kharaz et al.'s experiment)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(quantities), figsize=(4.4 * len(quantities), 4))
    for ax, quantity in zip(np.atleast_1d(axes), quantities):
        table = PUBLISHED.get(quantity) or PUBLISHED_5_6[quantity]
        colours = {}
        for label, curve in table.items():
            if label == "meaning":
                continue
            x, y = np.array(curve).T
            dashed = "experiment" in label or label == "FEM"
            line, = ax.plot(x, y, "x--" if dashed else "-", label=f"{label} (paper)")
            colours[label] = line.get_color()
        tag = f"{quantity.replace('_', ' ')} (published)"
        for material, short in PUBLISHED_MATERIAL.items():
            points = sorted((r["inputs"]["published_x"], r["warpdem"]) for r in rows
                            if r["quantity"].startswith(material + ",") and r["quantity"].endswith(tag))
            if points:
                x, y = np.array(points).T
                ax.plot(x, y, "o", color=colours.get(short), label=f"{short} (warpdem)")
        ax.set_xlabel(PUBLISHED_AXES[quantity][0])
        ax.set_ylabel(PUBLISHED_AXES[quantity][1])
        if quantity == "test6_beta":
            ax.set_xscale("log")
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def table(rows: list[dict]) -> str:
    lines = ["| test | quantity | warpdem | reference | deviation | reference from |", "|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['test']} | {row['quantity']} | {row['warpdem']:.6g} | {row['reference']:.6g} | "
                     f"{100 * row['deviation']:.3f} % | {row['reference_source']} |")
    worst, count = {}, {}
    for row in rows:
        key = (row["test"], row["reference_source"])
        worst[key] = max(worst.get(key, 0.0), row["deviation"])
        count[key] = count.get(key, 0) + 1
    summary = ["| test | against | points | worst deviation |", "|---|---|---|---|"]
    for (test, source), value in sorted(worst.items()):
        summary.append(f"| {test} | {source} | {count[(test, source)]} | {100 * value:.3f} % |")
    return "\n".join(summary) + "\n\n" + "\n".join(lines) + "\n"


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tests = [4, 5, 6, 7, 8]
    fig, axes = plt.subplots(2, len(tests), figsize=(4 * len(tests), 7))
    for column, test in enumerate(tests):
        for row_index, suffix in enumerate(("v_t'", "w'")):
            ax = axes[row_index, column]
            by_material = {}
            for row in rows:
                if row["test"] == test and row["quantity"].endswith(": " + suffix):
                    material = row["quantity"].split(",")[0]
                    x = next(iter(row["inputs"].values()))
                    by_material.setdefault(material, []).append((x, row["warpdem"], row["reference"]))
            for material, points in by_material.items():
                points.sort()
                x, got, ref = (np.array(c) for c in zip(*points))
                line, = ax.plot(x, ref, "-", label=f"{material} (float64 law)")
                ax.plot(x, got, "o", color=line.get_color(), label=f"{material} (warpdem)")
            ax.set_title(f"test {test}: {suffix}")
            ax.set_xlabel(next(iter(rows[[r["test"] for r in rows].index(test)]["inputs"])))
            ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/chung_ooi")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="two points a test (the suite's check)")
    parser.add_argument("--steps-per-contact", type=float, default=STEPS_PER_CONTACT)
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_tests(args.device, args.quick, args.steps_per_contact)
    for name, text in (("chung_ooi.json", json.dumps(rows, indent=1)), ("chung_ooi.md", table(rows))):
        tmp = out / (name + ".tmp")
        tmp.write_text(text)
        tmp.replace(out / name)
    plot(rows, out / "chung_ooi.png")
    published = [r for r in rows if r["reference_source"].startswith("Chung & Ooi")]
    if any(r["test"] == 4 for r in published):
        plot_published(rows, out / "chung_ooi_test4.png", ("tangential_restitution", "spin", "rebound_angle"),
                       "Chung & Ooi (2011) test 4: the paper's curves and warpdem")
    if any(r["test"] in (5, 6, 8) for r in published):
        plot_published(rows, out / "chung_ooi_tests5_6.png",
                       ("test5_recoil", "test5_spin", "test6_beta", "test8_recoil"),
                       "Chung & Ooi (2011) tests 5, 6 and 8: the paper's curves and warpdem")
    worst = max(r["deviation"] for r in rows)
    print(f"{len(rows)} quantities, worst deviation {100 * worst:.3f} %: {out / 'chung_ooi.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
