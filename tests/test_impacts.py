"""Normal impacts against the analytic linear spring-dashpot: restitution and contact duration.

For h'' = -(k/m_eff) h - gamma_n h' with h(0) = 0, h'(0) = v: the overlap is
h(t) = v/omega_d e^(-gamma t/2) sin(omega_d t), so the contact lasts T_c = pi/omega_d and the
rebound speed is e v with gamma_n = 2 sqrt(k/m_eff) (-ln e)/sqrt(pi^2 + ln^2 e).

The step counts per contact are deliberately not integers: with an integer count the errors of
touching and separating mid-step cancel, which hides them. Each case is run at several phases of
the contact within the step (20 + phase steps per contact).
"""

import math

import numpy as np
import pytest

from helpers import head_on, linear_contact, sphere_mass
from warpdem import SceneBuilder, Simulation

K, R, RHO, V, GAP = 1e5, 0.005, 2500.0, 0.5, 0.001
PHASES = np.linspace(0.0, 0.875, 8)


def measure_impact(e, wall, steps_per_contact, integrator="gear5", device="cpu"):
    """(restitution, contact duration s, analytic contact time s) of one impact."""
    m = sphere_mass(RHO, R)
    m_eff = m if wall else m / 2
    _, contact_time = linear_contact(K, m_eff, e)
    model = head_on(e, wall=wall, k=K, radius=R, density=RHO, speed=V, gap=GAP, device=device)
    sim = Simulation(model, integrator=integrator, dt=contact_time / steps_per_contact)
    approach = V if wall else 2 * V
    touch = GAP / approach  # exact: free flight before the contact
    sim.step(int((touch + 1.6 * contact_time) / sim.dt))
    p, v = sim.state.position.numpy().astype(np.float64), sim.state.velocity.numpy().astype(np.float64)
    if wall:
        gap, separation_speed, rebound = p[0, 2] - R, v[0, 2], v[0, 2] / V
    else:
        gap, separation_speed, rebound = (p[1, 2] - p[0, 2]) - 2 * R, v[1, 2] - v[0, 2], (v[1, 2] - v[0, 2]) / (2 * V)
    # The free flight after the contact is a straight line: extrapolate it back to zero gap.
    leave = sim.time - gap / separation_speed
    return rebound, leave - touch, contact_time


@pytest.mark.parametrize("wall", [False, True], ids=["pair", "wall"])
@pytest.mark.parametrize("e", [0.9, 0.5])
def test_gear5_restitution_and_duration_within_1_percent_at_20_steps(e, wall, device):
    # Tolerance 1% (the requirement at 20 steps per contact). Measured worst cases over
    # these phases: 0.3% (restitution), 0.15% (duration); without the contact-event correction
    # the restitution error reaches 5.2% at e = 0.5 (see kernels/contact_forces.py).
    worst_e = worst_t = 0.0
    for phase in PHASES:
        rebound, duration, contact_time = measure_impact(e, wall, 20.0 + phase, device=device)
        worst_e = max(worst_e, abs(rebound - e) / e)
        worst_t = max(worst_t, abs(duration - contact_time) / contact_time)
    assert worst_e < 0.01, f"restitution error {worst_e:.2%}"
    assert worst_t < 0.01, f"contact-duration error {worst_t:.2%}"


@pytest.mark.parametrize("integrator", ["verlet", "euler"])
@pytest.mark.parametrize("wall", [False, True], ids=["pair", "wall"])
def test_comparison_integrators_resolve_a_mildly_damped_impact(integrator, wall):
    # e = 0.9: 1% as for gear5 (measured worst 0.2%). At strong damping they carry an O(gamma dt)
    # bias of their own (velocity Verlet -0.9%, Euler -1.6% at e = 0.5): that is the integrator study.
    for phase in PHASES[::2]:
        rebound, duration, contact_time = measure_impact(0.9, wall, 20.0 + phase, integrator)
        assert abs(rebound - 0.9) / 0.9 < 0.01
        assert abs(duration - contact_time) / contact_time < 0.01


def test_pair_and_wall_use_their_own_effective_mass():
    # Same material, same speed: the wall contact (m_eff = m) lasts sqrt(2) longer than the pair
    # (m_eff = m/2). The two analytic times differ by 41%, far beyond the 1% accuracy above.
    _, pair_time, pair_exact = measure_impact(0.9, False, 20.4)
    _, wall_time, wall_exact = measure_impact(0.9, True, 20.4)
    assert wall_exact / pair_exact == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert wall_time / pair_time == pytest.approx(math.sqrt(2.0), rel=0.01)


def test_auto_time_step_is_contact_time_over_min_steps():
    model = head_on(0.9, wall=False, k=K, radius=R, density=RHO)
    _, contact_time = linear_contact(K, sphere_mass(RHO, R) / 2, 0.9)
    sim = Simulation(model, dt="auto", min_steps_per_contact=25)
    assert sim.dt == pytest.approx(contact_time / 25, rel=1e-9)  # float64 arithmetic of the same formula
    assert sim.time_step.limited_by == "contact time"


@pytest.mark.parametrize("target", ["cylinder", "wall_sphere"])
def test_impact_on_cylinder_and_wall_sphere(target, device):
    # The same law against a drum wall (particle inside a cylinder) and a kinematic wall sphere:
    # m_eff = m (infinite wall mass), so T_c and e as for the plane. Tolerance 1% (as above).
    e, m = 0.7, sphere_mass(RHO, R)
    _, contact_time = linear_contact(K, m, e)
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=RHO, normal_stiffness=K, restitution=e, friction=0.3)
    if target == "cylinder":
        drum = 0.05
        b.add_cylinder((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), drum, "m")
        b.add_particle("m", R, (0.0, 0.0, -(drum - R - GAP)), velocity=(0.0, 0.0, -V))
    else:
        b.add_wall_spheres([(0.0, 0.0, 0.0)], 0.003, "m")
        b.add_particle("m", R, (0.0, 0.0, 0.003 + R + GAP), velocity=(0.0, 0.0, -V))
    for phase in PHASES[::3]:
        sim = Simulation(b.finalize(device), dt=contact_time / (20.0 + phase))
        sim.step(int((GAP / V + 1.6 * contact_time) / sim.dt))
        rebound = abs(float(sim.state.velocity.numpy()[0, 2])) / V
        assert rebound == pytest.approx(e, rel=0.01)


def test_strongly_damped_impact_with_auto_step():
    # e = 0.1: gear5 is unstable at 20 steps per contact with this much damping (gamma dt = 0.23),
    # so dt = "auto" takes the largest stable step instead (about 29 steps per contact here);
    # the restitution is then within 1% as for the others.
    model = head_on(0.1, wall=False, k=K, radius=R, density=RHO, speed=V, gap=GAP)
    sim = Simulation(model)
    assert sim.steps_per_contact > 20.0 and "stability" in sim.time_step.limited_by
    sim.step(int((GAP / (2 * V) + 1.6 * sim.contact_time.seconds) / sim.dt))
    v = sim.state.velocity.numpy()
    assert (v[1, 2] - v[0, 2]) / (2 * V) == pytest.approx(0.1, rel=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("wall", [False, True], ids=["pair", "wall"])
def test_gear5_restitution_over_a_fine_phase_scan(wall):
    # 16 phases x 4 restitutions: the worst case of the event correction, not a lucky phase.
    # Tolerance 1% (the requirement); measured worst 0.39% (restitution), 0.15% (duration).
    for e in (0.95, 0.8, 0.6, 0.5):
        for phase in np.linspace(0.0, 15.0 / 16.0, 16):
            rebound, duration, contact_time = measure_impact(e, wall, 20.0 + phase)
            assert abs(rebound - e) / e < 0.01, (e, phase, rebound)
            assert abs(duration - contact_time) / contact_time < 0.01, (e, phase, duration)
