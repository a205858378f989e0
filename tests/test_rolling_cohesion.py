"""Rolling resistance (model A, ``rolling_model = "constant"``) and cohesion (simplified JKR)
against analytic motion.

Rolling on a plane with a rolling torque M = mu_r R m g (R_eff = R for a wall): the friction f
and M act at the contact; m a = -f, I alpha = f R - M with a = alpha R (rolling without slip),
I = 2/5 m R^2, so a = -M / (m R (1 + 2/5)) = -5/7 mu_r g, whatever the normal law.

Cohesion (sjkr) pulls with k_c A, A = 2 pi R_eff h: a sphere at rest on a plane with no
gravity settles where the contact law's force balances it. For Hertz,
4/3 E* sqrt(R) h^(3/2) = 2 pi k_c R h gives h_eq = (3 pi k_c sqrt(R) / (2 E*))^2.
"""

import math

import numpy as np
import pytest

from warpdem import SceneBuilder, Simulation

G, R, RHO = 9.81, 0.005, 2500.0


def rolling_scene(mu_r: float, speed: float, slope_deg: float = 0.0, normal_model="linear", rolling_model="constant"):
    b = SceneBuilder(gravity=(G * math.sin(math.radians(slope_deg)), 0.0, -G * math.cos(math.radians(slope_deg))))
    stiffness = dict(youngs_modulus=1e8, poisson_ratio=0.3) if normal_model == "hertz" else dict(normal_stiffness=1e5)
    b.add_material("grain", density=RHO, restitution=0.3, friction=0.5, rolling_model=rolling_model,
                   rolling_friction=mu_r, normal_model=normal_model, **stiffness)
    static = RHO * 4 / 3 * math.pi * R**3 * G / 1e5 if normal_model == "linear" else 0.0  # (resting overlap, linear)
    b.add_particle("grain", R, (0.0, 0.0, R - static), velocity=(speed, 0.0, 0.0),
                   angular_velocity=(0.0, speed / R, 0.0))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "grain")
    return Simulation(b.finalize("cpu"))


@pytest.mark.parametrize("normal_model", ["linear", "hertz"])
def test_constant_rolling_resistance_decelerates_at_five_sevenths_mu_r_g(normal_model):
    # Tolerance 1 %: the velocity after 0.1 s against v0 - 5/7 mu_r g t (a fall of 0.07 m/s in
    # 0.5 m/s); the resting overlap's small oscillation at the start and the float32 velocity
    # make the rest (measured 0.003 % linear, 0.23 % Hertz).
    mu_r, v0, t = 0.1, 0.5, 0.1
    sim = rolling_scene(mu_r, v0, normal_model=normal_model)
    sim.step(int(t / sim.dt))
    v = float(sim.state.velocity.numpy()[0, 0])
    expected = v0 - 5.0 / 7.0 * mu_r * G * sim.time
    assert (v0 - v) == pytest.approx(v0 - expected, rel=0.01)
    w = float(sim.state.angular_velocity.numpy()[0, 1])
    assert w * R == pytest.approx(v, rel=1e-3)  # still rolling, not sliding


def test_a_stopped_grain_stays_stopped_without_chatter():
    # v0 = 0.05 m/s stops after v0 / (5/7 mu_r g) = 0.071 s; 0.1 s later it is at rest: the
    # torque cap (I_r |w_r| / dt) leaves no sign-flipping torque, so |w| R stays far below the
    # 0.05 m/s it had (bare model A chatters at mu_r R m g dt / I_r per step, ~2e-4 m/s here).
    sim = rolling_scene(0.1, 0.05)
    sim.step(int(0.17 / sim.dt))
    v = sim.state.velocity.numpy()[0]
    w = sim.state.angular_velocity.numpy()[0]
    assert abs(v[0]) < 1e-5 and abs(w[1]) * R < 1e-5


def test_rolling_resistance_holds_a_grain_on_a_slope_below_mu_r():
    # tan(3 deg) = 0.052 < mu_r = 0.1: the grain, put down at rest, must not roll away. Model A
    # has no spring, so it holds a grain only to within a creep: gravity's push of each step is
    # taken back by the next one's capped torque. Measured: 3e-5 m/s, 1.2e-3 R in 0.2 s, against
    # 0.5 (5/7) g sin(3 deg) t^2 = 1.5 R of free rolling; held here to 1e-2 R (a creep ten times
    # faster fails). An elastic rolling spring (Ai's model C) would hold it exactly.
    sim = rolling_scene(0.1, 0.0, slope_deg=3.0)
    sim.step(int(0.2 / sim.dt))
    x = float(sim.state.position.numpy()[0, 0])
    assert abs(x) < 1e-2 * R
    steep = rolling_scene(0.1, 0.0, slope_deg=8.0)  # tan(8 deg) = 0.14 > mu_r: rolls away
    steep.step(int(0.2 / steep.dt))
    assert float(steep.state.position.numpy()[0, 0]) > 0.1 * R


def test_pair_rolling_torques_are_equal_and_opposite():
    # Two grains pressed together by a cohesive contact in free space, spun against each other:
    # the rolling torque on one is minus the other's, so the total angular momentum about the
    # centre of mass (spin plus orbit) is conserved to float32 round-off while the relative spin decays.
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("grain", density=RHO, normal_model="hertz", youngs_modulus=1e8, poisson_ratio=0.3,
                   restitution=0.5, friction=0.0, rolling_model="constant", rolling_friction=0.2,
                   cohesion_model="sjkr", cohesion_energy_density=5e5)  # holds the pair at h_eq = 4.6e-6 m
    b.add_particle("grain", R, (0.0, 0.0, -R + 2e-6), angular_velocity=(5.0, 0.0, 0.0))
    b.add_particle("grain", R, (0.0, 0.0, R - 2e-6), angular_velocity=(-5.0, 0.0, 0.0))
    sim = Simulation(b.finalize("cpu"), max_impact_speed=0.01)
    sim.step(int(0.05 / sim.dt))
    w = sim.state.angular_velocity.numpy().astype(np.float64)
    assert abs(w[0, 0]) < 4.0  # the relative spin has decayed
    assert abs(w[0, 0] + w[1, 0]) < 1e-5 * 5.0  # equal and opposite torques (friction 0: no orbit)


def test_sjkr_cohesion_holds_a_hertz_grain_at_its_equilibrium_overlap():
    # Tolerance 0.5 %: the overlap after the contact's oscillation has died out (e = 0.3, 200
    # contact times) against h_eq = 2.3e-6 m; float32 positions near z = R resolve it to 5e-10 m.
    e_modulus, nu, k_c = 1e8, 0.3, 5e5
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("grain", density=RHO, normal_model="hertz", youngs_modulus=e_modulus, poisson_ratio=nu,
                   restitution=0.3, friction=0.5, cohesion_model="sjkr", cohesion_energy_density=k_c)
    b.add_material("wall", density=RHO, normal_model="hertz", youngs_modulus=1e3 * e_modulus, poisson_ratio=nu,
                   restitution=0.3, friction=0.5, cohesion_model="sjkr", cohesion_energy_density=k_c)
    b.add_particle("grain", R, (0.0, 0.0, R - 1e-7))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "wall")
    sim = Simulation(b.finalize("cpu"), max_impact_speed=0.01)
    e_star = 1.0 / ((1 - nu**2) / e_modulus + (1 - nu**2) / (1e3 * e_modulus))
    h_eq = (3 * math.pi * k_c * math.sqrt(R) / (2 * e_star)) ** 2
    sim.step(int(200 * sim.contact_time.seconds / sim.dt))
    h = R - float(sim.state.position.numpy().astype(np.float64)[0, 2])
    assert h == pytest.approx(h_eq, rel=0.005)
