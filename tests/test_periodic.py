"""Periodic boundary: contacts, springs and momentum across it."""

import numpy as np
import pytest

from test_history import history
from warpdem import SceneBuilder, SceneError, Simulation

R, L = 0.005, 0.05


def pressed_pair(start_x, periodic, device="cpu"):
    """Particles 0 and 1 pressed together and sliding with spin, drifting at 2 m/s along x."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.9, poisson_ratio=0.3)
    direction = np.array([0.8, 0.0, 0.6])
    a = np.array([start_x, 0.0, 0.0])
    b.add_particle("m", R, a, velocity=(2.0, 0.001, 0.002), angular_velocity=(0.0, 0.0, 1.0))
    b.add_particle("m", R, a + (2 * R - 2e-5) * direction, velocity=(2.0 - 0.003, 0.0, 0.001),
                   angular_velocity=(0.5, 0.0, 0.0))
    if periodic:
        b.set_periodic((1.0, 0.0, 0.0), L)
    return Simulation(b.finalize(device, check_overlaps=False), dt=1e-5)


def test_contact_across_the_boundary_keeps_its_spring(device):
    # The pair straddles the boundary and particle 0 crosses it during the contact. Step by step,
    # its spring and velocity must follow the same pair far from any boundary (no periodicity).
    # Tolerance 1e-3 of the spring and of the velocity change: the 2e-5 m overlap is a
    # difference of float32 positions rounded at 4e-9 m near 0.05 m and 2e-9 m near 0.02 m.
    crossing, reference = pressed_pair(L - 2e-5, True, device), pressed_pair(0.02, False, device)
    wrapped = False
    for _ in range(6):
        crossing.step(1)
        reference.step(1)
        x0 = crossing.state.position.numpy()[0, 0]
        wrapped |= x0 < 0.01
        assert 0.0 <= x0 < L and 0.0 <= crossing.state.position.numpy()[1, 0] < L
        xi, xi_ref = history(crossing, 0)[1], history(reference, 0)[1]
        assert np.linalg.norm(xi - xi_ref) <= 1e-3 * np.linalg.norm(xi_ref)
        v, v_ref = crossing.state.velocity.numpy(), reference.state.velocity.numpy()
        change = np.abs(v_ref - [[2.0, 0.001, 0.002], [1.997, 0.0, 0.001]]).max()
        assert np.abs(v - v_ref).max() <= 1e-3 * change + 2.4e-7  # + float32 ulp of 2 m/s
    assert wrapped, "particle 0 must have crossed the boundary"


def test_momentum_is_conserved_across_the_boundary(device):
    # Pair forces across the boundary are computed from (x_i - x_j) + shift, exactly negated for
    # the partner: total momentum stays at its start to float32 round-off (1e-6 of |p|).
    sim = pressed_pair(L - 2e-5, True, device)
    m = sim.model.particle_mass_host
    p0 = (m[:, None] * sim.state.velocity.numpy()).sum(axis=0)
    sim.step(40)
    p1 = (m[:, None] * sim.state.velocity.numpy()).sum(axis=0)
    assert np.abs(p1 - p0).max() < 1e-6 * np.linalg.norm(p0)


def test_head_on_impact_across_the_boundary_matches_one_inside():
    # Restitution across the boundary is the same as away from it. Tolerance 3e-3: the same
    # impact run at different places away from any boundary already differs by 1e-3 (float32
    # rounding of the positions enters the contact-event estimate).
    def rebound(periodic):
        b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
        b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.3)
        x = L - 0.003 if periodic else 0.02
        b.add_particle("m", R, (x, 0.0, 0.0), velocity=(0.5, 0.0, 0.0))
        b.add_particle("m", R, ((x + 2 * R + 0.001) % L if periodic else x + 2 * R + 0.001, 0.0, 0.0),
                       velocity=(-0.5, 0.0, 0.0))
        if periodic:
            b.set_periodic((1.0, 0.0, 0.0), L)
        sim = Simulation(b.finalize(), dt=1.2e-5)
        sim.step(400)
        v = sim.state.velocity.numpy()
        return v[0, 0] - v[1, 0]
    assert rebound(True) == pytest.approx(rebound(False), rel=3e-3)
    assert rebound(False) == pytest.approx(-0.5, rel=0.01)


def test_overlap_across_the_boundary_and_too_short_period_are_refused():
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.3)
    b.add_particle("m", R, (L - 0.002, 0.0, 0.0))
    b.add_particle("m", R, (0.002, 0.0, 0.0))
    b.set_periodic((1.0, 0.0, 0.0), L)
    with pytest.raises(SceneError, match="across the periodic boundary"):
        b.finalize()
    b.set_periodic((1.0, 0.0, 0.0), 0.015)
    with pytest.raises(SceneError, match="too short") as error:
        b.finalize()
    assert error.value.key == "periodic.length"
