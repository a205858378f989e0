"""Contacts with walls: rest on a plane, incline rolling and slipping, oblique impact spin, moving
walls, cylinders and wall spheres."""

import math

import numpy as np
import pytest

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation

G = 9.81


def test_sphere_at_rest_on_plane_sits_at_overlap_mg_over_k(device):
    # Settled (damped), the normal spring carries the weight: k h = m g. Tolerance 1e-4 relative:
    # h = 0.6 mm on a 10 mm-high centre, float32 resolves the centre to 1e-9 m (2e-6 of h);
    # the residual motion after 1 s of e = 0.3 damping is far below that.
    radius, density, k = 0.01, 2000.0, 1.0e2 * 1.4
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=density, normal_stiffness=k, restitution=0.3, friction=0.5)
    b.add_particle("m", radius, (0.0, 0.0, radius))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    sim = Simulation(b.finalize(device))
    sim.step(int(1.0 / sim.dt))
    overlap = radius - float(sim.state.position.numpy()[0, 2])
    expected = sphere_mass(density, radius) * G / k
    assert overlap == pytest.approx(expected, rel=1e-4)


def incline_run(theta_deg, mu, device="cpu", duration=0.3):
    """Centre displacement along the slope (m) at sampled times (s) for a ball released at rest."""
    theta = math.radians(theta_deg)
    radius, density, k = 0.01, 1000.0, 2e4
    normal = np.array([math.sin(theta), 0.0, math.cos(theta)])
    downhill = np.array([math.cos(theta), 0.0, -math.sin(theta)])
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=density, normal_stiffness=k, restitution=0.2, friction=mu, poisson_ratio=0.3)
    b.add_particle("m", radius, normal * radius)  # touching; it settles to the rest overlap at once
    b.add_plane((0.0, 0.0, 0.0), normal, "m")
    sim = Simulation(b.finalize(device))
    times, along, spin = [], [], []
    frame = max(1, int(0.01 / sim.dt))
    while sim.time < duration:
        sim.step(frame)
        times.append(sim.time)
        x = sim.state.position.numpy()[0].astype(np.float64)
        along.append(float(x @ downhill))
        spin.append(float(sim.state.angular_velocity.numpy()[0, 1]))
    return np.array(times), np.array(along), np.array(spin), radius


def fitted_acceleration(times, along):
    # s(t) = s0 + v0 t + a t^2 / 2 fitted after the first 50 ms (the normal contact settles).
    keep = times > 0.05
    return 2.0 * np.polyfit(times[keep], along[keep], 2)[0]


def test_ball_rolls_down_gentle_incline_at_five_sevenths_g_sin(device):
    # tan 20 deg = 0.36 < 7/2 mu = 1.05: rolling without slipping, a = 5/7 g sin(theta), and the
    # spin follows omega R = v. Tolerance 1%: the tangential spring's elastic creep and the
    # float32 state change a by < 0.1% (measured); 1% tells rolling from sliding (28% apart here).
    times, along, spin, radius = incline_run(20.0, 0.3, device)
    a = fitted_acceleration(times, along)
    assert a == pytest.approx(5.0 / 7.0 * G * math.sin(math.radians(20.0)), rel=0.01)
    keep = times > 0.05
    speed_end = np.polyval(np.polyder(np.polyfit(times[keep], along[keep], 2)), times[-1])
    assert spin[-1] * radius == pytest.approx(speed_end, rel=0.01)


def test_ball_slips_down_steep_incline_at_g_sin_minus_mu_cos(device):
    # tan 50 deg = 1.19 > 7/2 mu = 0.70: gross sliding, a = g (sin - mu cos), and the spin grows
    # at 5 mu g cos / (2 R). Tolerance 1%, as above.
    theta = math.radians(50.0)
    times, along, spin, radius = incline_run(50.0, 0.2, device, duration=0.2)
    a = fitted_acceleration(times, along)
    assert a == pytest.approx(G * (math.sin(theta) - 0.2 * math.cos(theta)), rel=0.01)
    keep = times > 0.05
    spin_rate = np.polyfit(times[keep], spin[keep], 1)[0]
    assert spin_rate == pytest.approx(5.0 * 0.2 * G * math.cos(theta) / (2.0 * radius), rel=0.01)


def test_oblique_impact_in_gross_sliding_spins_at_5_mu_1_plus_e_vn_over_2R(device):
    # Sliding throughout (v_t = 2 m/s > 7/2 mu (1+e) v_n = 0.6 m/s), the friction impulse is
    # mu times the normal impulse m (1+e) v_n, so omega = 5 mu (1+e) v_n / (2 R). With
    # clip_normal_force the normal force never turns tensile (tensile force would add |F_n| to the
    # friction impulse but subtract from the normal impulse), and e is the measured rebound ratio.
    # Tolerance 1%: the torque's lever is R - h/2 (the contact point sits mid-overlap), not R,
    # which lowers the spin by about h/(2R) = 0.5% here (measured 0.52%); the tangential
    # velocity, free of that lever, matches to 1e-6.
    radius, vn, vt, mu = 0.01, 0.5, 2.0, 0.2
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=1200.0, normal_stiffness=5e4, tangential_stiffness=4e4, restitution=0.7,
                   friction=mu, clip_normal_force=True)
    b.add_particle("m", radius, (0.0, 0.0, radius + 0.0005), velocity=(vt, 0.0, -vn))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    sim = Simulation(b.finalize(device))
    sim.step(int(0.01 / sim.dt))
    v = sim.state.velocity.numpy()[0].astype(np.float64)
    w = sim.state.angular_velocity.numpy()[0].astype(np.float64)
    e = v[2] / vn
    assert 0.6 < e < 0.8
    assert w[1] == pytest.approx(5.0 * mu * (1.0 + e) * vn / (2.0 * radius), rel=0.01)
    assert v[0] == pytest.approx(vt - mu * (1.0 + e) * vn, rel=1e-5)
    assert v[0] - w[1] * radius > 0.0, "still sliding at the end"


def test_moving_plane_kicks_resting_sphere_to_one_plus_e_times_its_speed():
    # A plane moving at u into a free sphere: in the plane's frame this is a normal impact at u,
    # so the sphere leaves at (1 + e) u. Tolerance 1%, as for the fixed-wall impacts.
    u, e, radius = 0.4, 0.8, 0.005
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=e, friction=0.3)
    b.add_particle("m", radius, (0.0, 0.0, radius + 0.0004))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m", velocity=(0.0, 0.0, u))
    sim = Simulation(b.finalize())
    sim.step(int(0.004 / sim.dt))
    assert float(sim.state.velocity.numpy()[0, 2]) == pytest.approx((1.0 + e) * u, rel=0.01)


def test_ball_on_a_moving_belt_ends_rolling_at_two_sevenths_of_belt_speed(device):
    # A plane sliding along itself at u under a ball at rest: sliding friction mu m g drives the
    # centre and spins the ball until the contact point moves with the belt, v + R |omega| = u,
    # after which it rolls at v = 2/7 u. The wall's translation enters only through the
    # contact-point velocity. Tolerance 1% (the spring's creep at the end of slip, < 0.2% measured).
    u, radius = 0.3, 0.005
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=2500.0, normal_stiffness=1e4, restitution=0.3, friction=0.4, poisson_ratio=0.3)
    b.add_particle("m", radius, (0.0, 0.0, radius))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m", velocity=(u, 0.0, 0.0))
    sim = Simulation(b.finalize(device))
    sim.step(int(0.1 / sim.dt))  # slip ends at 2u / (7 mu g) = 22 ms
    v = sim.state.velocity.numpy()[0].astype(np.float64)
    w = sim.state.angular_velocity.numpy()[0].astype(np.float64)
    assert v[0] == pytest.approx(2.0 * u / 7.0, rel=0.01)
    assert -w[1] * radius == pytest.approx(5.0 * u / 7.0, rel=0.01)


@pytest.mark.parametrize("wall", ["cylinder", "spheres"])
def test_rotating_drum_wall_drags_a_grain_without_slip(wall, device):
    # A grain at rest at the bottom of a slowly turning drum (omega^2 R / g = 0.004): friction
    # through the moving-wall contact velocity first slides it, then it rolls on the wall, its
    # contact point moving with the wall, and is carried up in the sense of rotation. With a
    # fixed wall it would stay at rest. Checked 0.05 s in: the contact-point velocity equals the
    # wall's within 5% of the wall speed (a sphere wall is bumpy: 160 spheres on the ring).
    drum_radius, r, omega = 0.05, 0.004, 0.9
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=2500.0, normal_stiffness=1e4, restitution=0.3, friction=0.8, poisson_ratio=0.3)
    if wall == "cylinder":
        b.add_cylinder((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), drum_radius, "m", angular_velocity=(0.0, omega, 0.0))
        contact_radius = drum_radius
    else:
        sphere_radius, count = 0.002, 160
        angles = 2 * np.pi * np.arange(count) / count
        centers = np.stack([drum_radius * np.cos(angles), np.zeros(count), drum_radius * np.sin(angles)], axis=1)
        b.add_wall_spheres(centers, sphere_radius, "m", angular_velocity=(0.0, omega, 0.0),
                           rotation_center=(0.0, 0.0, 0.0))
        contact_radius = drum_radius - sphere_radius
    b.add_particle("m", r, (0.0, 0.0, -(contact_radius - r) + (0.0002 if wall == "spheres" else 0.0)))
    sim = Simulation(b.finalize(device))
    sim.step(int(0.05 / sim.dt))
    x = sim.state.position.numpy()[0].astype(np.float64)
    v = sim.state.velocity.numpy()[0].astype(np.float64)
    w = sim.state.angular_velocity.numpy()[0].astype(np.float64)
    outward = x / np.linalg.norm(x)
    lever = r * outward
    contact_point = x + lever
    wall_velocity = np.cross([0.0, omega, 0.0], contact_point)
    grain_contact_velocity = v + np.cross(w, lever)
    wall_speed = omega * contact_radius
    assert np.linalg.norm(grain_contact_velocity - wall_velocity) < 0.05 * wall_speed
    # carried up in the sense of rotation: omega = +y turns the bottom (0, 0, -R) towards -x
    assert x[0] < -0.05 * r
