"""Material-pair table: mixing rules, overrides and the device copy used by the contact law."""

import math

import pytest

from helpers import linear_contact, sphere_mass
from warpdem import SceneBuilder, SceneError, Simulation
from warpdem.scene.materials import damping_ratio_from_restitution, make_material, mix


def test_mixing_rules_reduce_to_the_material_and_follow_the_documented_means():
    a = make_material("a", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.4, poisson_ratio=0.25)
    b = make_material("b", density=7800, normal_stiffness=3e5, restitution=0.5, friction=0.1, poisson_ratio=0.3)
    same = mix(a, a)
    assert same.normal_stiffness == 1e5 and same.friction == pytest.approx(0.4)
    assert same.tangential_stiffness_ratio == pytest.approx(2 * (1 - 0.25) / (2 - 0.25))
    pair = mix(a, b)
    assert pair.normal_stiffness == pytest.approx(2 * 1e5 * 3e5 / 4e5)
    assert pair.friction == pytest.approx(math.sqrt(0.04))
    assert pair.normal_damping_ratio == pytest.approx(damping_ratio_from_restitution(math.sqrt(0.45)))


def test_youngs_modulus_gives_two_e_star_r_eff_and_the_mindlin_ratio():
    e, nu = 1e7, 0.3
    m = make_material("m", density=2500, youngs_modulus=e, poisson_ratio=nu, restitution=0.8, friction=0.3)
    pair = mix(m, m)
    e_star = 1.0 / (2 * (1 - nu**2) / e)
    r_eff = 0.005 / 2
    assert pair.normal_stiffness_at(r_eff) == pytest.approx(2 * e_star * r_eff)
    assert pair.tangential_stiffness_ratio == pytest.approx(2 * (1 - nu) / (2 - nu))


def test_damping_from_restitution_uses_each_pairs_effective_mass():
    # gamma_n = 2 sqrt(k/m_eff) (-ln e)/sqrt(pi^2 + ln^2 e): pair (m/2) and wall (m) differ by sqrt(2).
    m = make_material("m", density=2500, normal_stiffness=1e5, restitution=0.6, friction=0.3)
    pair = mix(m, m)
    mass = sphere_mass(2500, 0.005)
    gamma_pair, _ = linear_contact(1e5, mass / 2, 0.6)
    gamma_wall, _ = linear_contact(1e5, mass, 0.6)
    assert pair.normal_damping_at(0.0025, mass / 2) == pytest.approx(gamma_pair, rel=1e-12)
    assert pair.normal_damping_at(0.005, mass) == pytest.approx(gamma_wall, rel=1e-12)


def test_pair_override_reaches_the_contact():
    # Glass on glass mixes to e = 0.9; the override sets 0.4 for the pair, and the impact shows it
    # (1%: the impact accuracy at 20 steps per contact).
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("glass", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.0)
    b.add_material("steel", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.0)
    b.set_material_pair("glass", "steel", restitution=0.4)
    b.add_particle("glass", 0.005, (0.0, 0.0, -0.0055), velocity=(0.0, 0.0, 0.5))
    b.add_particle("steel", 0.005, (0.0, 0.0, 0.0055), velocity=(0.0, 0.0, -0.5))
    sim = Simulation(b.finalize())
    sim.step(int(0.004 / sim.dt))
    v = sim.state.velocity.numpy()
    assert (v[1, 2] - v[0, 2]) == pytest.approx(0.4, rel=0.01)


def test_mismatched_materials_need_a_pair_entry():
    b = SceneBuilder()
    b.add_material("a", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.3)
    b.add_material("b", density=2500, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.9, friction=0.3)
    b.add_particle("a", 0.005, (0.0, 0.0, 0.0))
    b.add_particle("b", 0.005, (0.0, 0.0, 0.02))
    with pytest.raises(SceneError, match=r"\[\[material_pairs\]\]"):
        b.finalize()
    b.set_material_pair("a", "b", normal_stiffness=2e5)
    assert b.finalize().pair("a", "b").normal_stiffness == 2e5


def test_tangential_conventions_of_two_materials_need_a_pair_entry():
    b = SceneBuilder()
    b.add_material("a", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.3,
                   tangential_convention="liggghts")
    b.add_material("b", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.3)
    b.add_particle("a", 0.005, (0.0, 0.0, 0.0))
    b.add_particle("b", 0.005, (0.0, 0.0, 0.02))
    with pytest.raises(SceneError, match="tangential_convention"):
        b.finalize()
    b.set_material_pair("a", "b", tangential_convention="liggghts")
    model = b.finalize()
    assert [model.pair(x, y).tangential_convention for x, y in (("a", "a"), ("a", "b"), ("b", "b"))] == [
        "liggghts", "liggghts", "lammps"]
    assert model.contact_models.projected_spring


def test_free_spinning_sphere_orientation_follows_omega_t():
    # A free sphere spinning at omega about z: the orientation quaternion is advanced from omega
    # each step and renormalised; after t it is a rotation by omega t about z. Tolerance 1e-5 rad
    # (float32 quaternion arithmetic over ~1000 steps).
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.3)
    b.add_particle("m", 0.005, (0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 30.0))
    sim = Simulation(b.finalize())
    sim.step(1000)
    x, y, z, w = sim.state.orientation.numpy()[0]
    angle = 2.0 * math.atan2(z, w)
    expected = math.remainder(30.0 * sim.time, 2 * math.pi)
    assert abs(math.remainder(angle - expected, 2 * math.pi)) < 1e-5
    assert abs(x) < 1e-6 and abs(y) < 1e-6
    assert x * x + y * y + z * z + w * w == pytest.approx(1.0, abs=1e-6)
