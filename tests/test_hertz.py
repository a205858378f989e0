"""Hertz-Mindlin contacts against the analytic Hertz impact and float64 references.

Elastic Hertz impact (Johnson, Contact Mechanics, 1985, sec. 11.4; the figures of Chung & Ooi's
test 1 and 2): two bodies of effective mass m* and radius R* meeting at v with F = 4/3 E* sqrt(R*)
h^(3/2) reach

    h_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5),   F_max = 4/3 E* sqrt(R*) h_max^(3/2),
    T_c   = 2.868 (m*^2 / (R* E*^2 v))^(1/5)      (2.9432 h_max / v, the same number)

and, with the h^(1/4) dashpot of the restitution e, rebound at e v: that this damping gives e
exactly (not only approximately) is checked against a float64 integration of the contact's ODE
here too, so the simulation's restitution is held to the ODE's number and the ODE's to e.
"""

import math

import numpy as np
import pytest

from warpdem import SceneBuilder, Simulation
from warpdem.errors import SceneError

GLASS = dict(density=2800.0, youngs_modulus=4.8e10, poisson_ratio=0.20)  # Chung & Ooi test 1
LIMESTONE = dict(density=2500.0, youngs_modulus=2.0e10, poisson_ratio=0.25)
ALUMINIUM = dict(density=2699.0, youngs_modulus=7.0e10, poisson_ratio=0.30)  # test 2
MAGNESIUM = dict(density=1800.0, youngs_modulus=4.0e10, poisson_ratio=0.35)
RIGID_FACTOR = 1000.0  # Chung & Ooi's walls: 1000 times the sphere's modulus


def effective_modulus(a: dict, b: dict) -> float:
    return 1.0 / ((1 - a["poisson_ratio"] ** 2) / a["youngs_modulus"] + (1 - b["poisson_ratio"] ** 2) / b["youngs_modulus"])


def hertz_reference(e_star: float, r_star: float, m_star: float, v: float) -> tuple[float, float, float]:
    h = (15.0 * m_star * v**2 / (16.0 * e_star * math.sqrt(r_star))) ** 0.4
    return h, 4.0 / 3.0 * e_star * math.sqrt(r_star) * h**1.5, 2.868 * (m_star**2 / (r_star * e_star**2 * v)) ** 0.2


def hertz_impact(material: dict, wall: bool, speed: float, radius: float, restitution=1.0, steps_per_contact=300.3):
    """Measured (h_max m, F_max N, contact time s, rebound ratio) of a head-on impact at relative
    speed ``speed``, and the analytic (h_max, F_max, T_c). Positions are read every step."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("grain", normal_model="hertz", restitution=restitution, friction=0.3, **material)
    mass = material["density"] * 4.0 / 3.0 * math.pi * radius**3
    gap = 1e-3 * radius
    if wall:
        rigid = dict(material, youngs_modulus=RIGID_FACTOR * material["youngs_modulus"])
        b.add_material("wall", normal_model="hertz", restitution=restitution, friction=0.3, **rigid)
        b.add_particle("grain", radius, (0.0, 0.0, radius + gap), velocity=(0.0, 0.0, -speed))
        b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "wall")
        e_star, r_star, m_star = effective_modulus(material, rigid), radius, mass
    else:
        b.add_particle("grain", radius, (0.0, 0.0, -(radius + gap / 2)), velocity=(0.0, 0.0, speed / 2))
        b.add_particle("grain", radius, (0.0, 0.0, radius + gap / 2), velocity=(0.0, 0.0, -speed / 2))
        e_star, r_star, m_star = effective_modulus(material, material), radius / 2, mass / 2
    h_ref, f_ref, t_ref = hertz_reference(e_star, r_star, m_star, speed)
    sim = Simulation(b.finalize("cpu"), dt=t_ref / steps_per_contact)
    touch = gap / speed
    sim.step(int(touch / sim.dt))
    h_max = f_max = 0.0
    for _ in range(int(1.3 * steps_per_contact)):
        sim.step(1)
        p = sim.state.position.numpy().astype(np.float64)
        h = radius - p[0, 2] if wall else 2 * radius - (p[1, 2] - p[0, 2])
        h_max = max(h_max, h)
        f_max = max(f_max, abs(float(sim.forces.force.numpy()[0, 2])))
    p, v = sim.state.position.numpy().astype(np.float64), sim.state.velocity.numpy().astype(np.float64)
    if wall:
        gap_after, separating = p[0, 2] - radius, v[0, 2]
    else:
        gap_after, separating = (p[1, 2] - p[0, 2]) - 2 * radius, v[1, 2] - v[0, 2]
    leave = sim.time - gap_after / separating  # free flight after the contact: a straight line back to zero gap
    return (h_max, f_max, leave - touch, separating / speed), (h_ref, f_ref, t_ref)


CASES = [("glass", GLASS, False, 0.01), ("limestone", LIMESTONE, False, 0.01),
         ("aluminium", ALUMINIUM, True, 0.1), ("magnesium", MAGNESIUM, True, 0.1)]


@pytest.mark.parametrize("speed", [0.2, 5.0])
@pytest.mark.parametrize("name, material, wall, radius", CASES, ids=[c[0] + ("-wall" if c[2] else "-pair") for c in CASES])
def test_elastic_hertz_impact_matches_the_analytic_overlap_force_and_time(name, material, wall, radius, speed):
    # Tolerance 0.5 % (the issue's). Sampling the peak at 300 steps per contact misses at most
    # (pi/300)^2/2 = 5e-5 of it; measured errors: below 0.006 % (overlap), 0.002 % (force),
    # 0.014 % (time: the constant 2.868 has four digits), 3e-7 (rebound).
    (h, f, t, rebound), (h_ref, f_ref, t_ref) = hertz_impact(material, wall, speed, radius)
    assert h == pytest.approx(h_ref, rel=0.005)
    assert f == pytest.approx(f_ref, rel=0.005)
    assert t == pytest.approx(t_ref, rel=0.005)
    assert rebound == pytest.approx(1.0, rel=0.005)  # elastic: the speed comes back


def hertz_ode_restitution(e: float) -> float:
    """Rebound ratio of m x'' = -4/3 E sqrt(R) x^(3/2) - 2 sqrt(5/6) zeta sqrt(2 E sqrt(R x) m) x',
    integrated in float64 (RK4, 20,000 steps a contact) until x returns to 0: dimensionless (E = R = m
    = v = 1), since the rebound ratio of this law depends on zeta alone."""
    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)

    def accel(x, v):
        x = max(x, 0.0)
        return -(4.0 / 3.0 * x**1.5 + 2.0 * math.sqrt(5.0 / 6.0) * zeta * math.sqrt(2.0 * math.sqrt(x)) * v)

    x, v, dt = 0.0, 1.0, 3.3 / 20000
    while True:
        k1 = (v, accel(x, v))
        k2 = (v + 0.5 * dt * k1[1], accel(x + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1]))
        k3 = (v + 0.5 * dt * k2[1], accel(x + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1]))
        k4 = (v + dt * k3[1], accel(x + dt * k3[0], v + dt * k3[1]))
        x_new = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v_new = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if x_new < 0.0 and v_new < 0.0:
            return -(v + (v_new - v) * x / (x - x_new))  # the speed where x crosses 0
        x, v = x_new, v_new


@pytest.mark.parametrize("e", [0.3, 0.7, 0.9])
def test_hertz_damping_gives_the_restitution(e):
    # The float64 ODE gives e to 1e-6 (its own step error); the simulation within 1 % of e (the
    # issue's tolerance), measured within 0.05 % at 300 steps a contact, pair and wall.
    assert hertz_ode_restitution(e) == pytest.approx(e, rel=1e-5)
    for name, material, wall, radius in (CASES[0], CASES[2]):
        (_, _, _, rebound), _ = hertz_impact(material, wall, 1.0, radius, restitution=e)
        assert rebound == pytest.approx(e, rel=0.01), name


def test_auto_time_step_of_a_hertz_scene_names_its_limit():
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    b.add_material("glass", normal_model="hertz", restitution=0.9, friction=0.3, density=2500.0,
                   youngs_modulus=6.3e10, poisson_ratio=0.22)
    b.add_particle("glass", 0.002, (0.0, 0.0, 0.002))
    b.add_particle("glass", 0.002, (0.0, 0.0, 0.1))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "glass")
    model = b.finalize("cpu")
    shear = 6.3e10 / (2 * 1.22)
    rayleigh = math.pi * 0.002 * math.sqrt(2500.0 / shear) / (0.1631 * 0.22 + 0.8766)
    # Glass at its own modulus: 0.2 T_R (4.3e-7 s) is shorter than T_c / 20 of a 2.8 m/s impact
    # (5.1e-7 s) and than what the impact's and a resting bed's stability allow.
    sim = Simulation(model)
    assert sim.dt == pytest.approx(0.2 * rayleigh, rel=1e-9)
    assert sim.time_step.limited_by.startswith("Rayleigh time")
    assert Simulation(model, rayleigh_fraction=0.05).dt == pytest.approx(0.05 * rayleigh, rel=1e-9)
    # A given impact speed sets the Hertz contact kinds: far faster impacts are shorter, so they set dt.
    fast = Simulation(model, max_impact_speed=1e4, rayleigh_fraction=1.0)
    assert fast.time_step.limited_by == "contact time"
    assert fast.dt == pytest.approx(fast.contact_time.seconds / 20.0, rel=1e-12)
    assert "Hertz, at 1e+04 m/s" in fast.contact_time.description
    m = 2500.0 * 4 / 3 * math.pi * 0.002**3
    e_star = 6.3e10 / (2 * (1 - 0.22**2))
    pair_time = 2.868 * ((m / 2) ** 2 / (0.001 * e_star**2 * 1e4)) ** 0.2
    wall_time = 2.868 * (m**2 / (0.002 * (e_star / 2) ** 2 * 1e4)) ** 0.2
    assert fast.contact_time.seconds == pytest.approx(min(pair_time, wall_time), rel=1e-9)


@pytest.mark.parametrize("props, key", [
    (dict(normal_model="hertz", normal_stiffness=1e5, restitution=0.5), "normal_stiffness"),
    (dict(normal_model="hertz", youngs_modulus=1e9, poisson_ratio=0.3, normal_damping=3.0), "normal_damping"),
    (dict(normal_model="hertz", youngs_modulus=1e9, poisson_ratio=0.3, restitution=0.5,
          tangential_model="linear"), "tangential_model"),
    (dict(normal_model="hertzian", youngs_modulus=1e9, poisson_ratio=0.3, restitution=0.5), "normal_model"),
    (dict(normal_stiffness=1e5, restitution=0.5, rolling_friction=0.1), "rolling_friction"),
    (dict(normal_stiffness=1e5, restitution=0.5, rolling_model="constant"), "rolling_friction"),
    (dict(normal_stiffness=1e5, restitution=0.5, cohesion_model="sjkr"), "cohesion_energy_density"),
])
def test_bad_model_keys_name_the_key(props, key):
    b = SceneBuilder()
    with pytest.raises(SceneError) as error:
        b.add_material("m", density=2500.0, friction=0.3, **props)
    assert error.value.key == f"materials.m.{key}"


def test_mixed_normal_models_need_a_pair_entry():
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("hertz", normal_model="hertz", restitution=0.5, friction=0.3, **GLASS)
    b.add_material("linear", youngs_modulus=1e9, poisson_ratio=0.3, restitution=0.5, friction=0.3, density=2500.0)
    b.add_particle("hertz", 0.01, (0.0, 0.0, 0.0))
    b.add_particle("linear", 0.01, (0.0, 0.0, 0.05))
    with pytest.raises(SceneError, match="different normal_model"):
        b.finalize("cpu")
    b.set_material_pair("hertz", "linear", normal_model="hertz")
    model = b.finalize("cpu")
    pair = model.pair("hertz", "linear")
    assert pair.is_hertz
    assert pair.effective_modulus == pytest.approx(effective_modulus(GLASS, dict(youngs_modulus=1e9, poisson_ratio=0.3)))
