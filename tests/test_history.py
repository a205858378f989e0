"""The persistent tangential spring: carried by key, reset on separation, pair-symmetric."""

import math

import numpy as np
import pytest

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation

R = 0.005


def history(sim, particle):
    """{partner key: xi (m)} of one particle in the current contact table."""
    table = sim.current_contacts.to_numpy()
    count = table["count"][particle]
    return {int(table["partner"][s, particle]): table["tangential_displacement"][s, particle].astype(np.float64)
            for s in range(count)}


def sticking_pair(device="cpu"):
    """Particles 0 and 1 pressed together (and 0 on a plane, key -1), sliding slowly with spin.

    Released from these overlaps they fly apart after about half a contact time (~10 steps), so
    the tests look within the first few steps."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.9, poisson_ratio=0.3)
    b.add_particle("m", R, (0.0, 0.0, R - 1e-5), velocity=(0.002, 0.0, 0.0), angular_velocity=(0.0, 0.0, 1.0))
    direction = np.array([0.6, 0.0, 0.8])
    b.add_particle("m", R, np.array([0.0, 0.0, R - 1e-5]) + (2 * R - 2e-5) * direction, velocity=(-0.003, 0.001, 0.0),
                   angular_velocity=(0.5, 0.0, 0.0))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    return Simulation(b.finalize(device, check_overlaps=False), dt=1.2e-5)  # ~22 steps per contact


def test_spring_carries_the_rolling_friction_force_across_steps_and_grid_rebuilds(device):
    # A ball rolling down a 20 deg incline needs the static friction 2/7 m g sin(theta) at a
    # contact point at rest: only a spring carried from step to step (the neighbour grid is
    # rebuilt every step) can hold it, with k_t |xi| = 2/7 m g sin(theta). Tolerance 1%
    # (rolling acceleration is exact to 0.1% in test_walls_and_rest).
    theta = math.radians(20.0)
    normal = np.array([math.sin(theta), 0.0, math.cos(theta)])
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    # tangential_damping damps the spring's own ringing; it adds nothing once the contact point rests
    b.add_material("m", density=1000.0, normal_stiffness=2e4, tangential_stiffness=1e4, restitution=0.2, friction=0.3,
                   tangential_damping=300.0)
    b.add_particle("m", 0.01, normal * 0.01)
    b.add_plane((0.0, 0.0, 0.0), normal, "m")
    sim = Simulation(b.finalize(device))
    sim.step(int(0.1 / sim.dt))
    xi_early = history(sim, 0)[-1]
    sim.step(int(0.1 / sim.dt))
    xi_late = history(sim, 0)[-1]
    needed = 2.0 / 7.0 * sphere_mass(1000.0, 0.01) * 9.81 * math.sin(theta)
    assert 1e4 * np.linalg.norm(xi_late) == pytest.approx(needed, rel=0.01)
    assert abs(xi_late @ normal) < 1e-3 * np.linalg.norm(xi_late)  # in the tangent plane
    assert np.allclose(xi_early, xi_late, rtol=0.01, atol=0.0)  # held steady while rolling on


def test_history_is_found_by_key_not_by_slot(device):
    # Tables ascend by key (wall spheres, analytic walls, particles) and the lookup walks them by
    # the partner's stable id (or wall key), not by position: a previous table with a key that
    # is not touching now in between (here particle 0 itself, an impossible partner, with a junk
    # spring) must give bitwise the same forces and springs, its other entries one slot later.
    sim = sticking_pair(device)
    sim.step(4)
    before = history(sim, 0)
    table = sim.current_contacts
    count, partner, xi = table.count.numpy(), table.partner.numpy(), table.tangential_displacement.numpy()
    assert list(partner[: count[0], 0]) == [-1, 1], partner[:, 0]  # ascending: the plane, then particle 1
    assert sorted(before) == [-1, 1], before
    sim.evaluate_now(sim.state.position, sim.state.velocity, sim.state.angular_velocity, 0.0, sim.dt)
    force, spring = sim.forces.force.numpy().copy(), history_table(sim)
    plane, particle = xi[0, 0].copy(), xi[1, 0].copy()
    partner[:3, 0] = [-1, 0, 1]
    xi[:3, 0] = [plane, [1.0, 2.0, 3.0], particle]
    count[0] = 3
    table.partner.assign(partner)
    table.tangential_displacement.assign(xi)
    table.count.assign(count)
    sim.evaluate_now(sim.state.position, sim.state.velocity, sim.state.angular_velocity, 0.0, sim.dt)
    assert np.array_equal(sim.forces.force.numpy(), force)
    assert history_table(sim) == spring


def history_table(sim):
    """{key: xi tuple} of particle 0 in the spare table written by the last evaluate_now."""
    table = sim.contacts[1 - sim.current].to_numpy()
    return {int(table["partner"][s, 0]): tuple(table["tangential_displacement"][s, 0].tolist())
            for s in range(table["count"][0])}


def test_spring_resets_when_the_contact_breaks(device):
    # A contact missing from the previous table (it broke) starts a fresh spring: one increment
    # v_t dt, not the old xi. Evaluated twice at one state, with and without particle 1 in 0's
    # previous table: carried = old (rotated) + increment, fresh = increment. Tolerance 2% of
    # |old| for the rotation onto the current tangent plane. Then the pair is pulled apart and
    # its key leaves the table.
    sim = sticking_pair(device)
    sim.step(4)
    old = history(sim, 0)[1]
    state = (sim.state.position, sim.state.velocity, sim.state.angular_velocity)
    sim.evaluate_now(*state, 0.0, sim.dt)
    carried = np.array(history_table(sim)[1])
    table = sim.current_contacts
    count, partner, xi = table.count.numpy(), table.partner.numpy(), table.tangential_displacement.numpy()
    keep = [s for s in range(count[0]) if partner[s, 0] != 1]
    partner[: len(keep), 0], xi[: len(keep), 0] = partner[keep, 0], xi[keep, 0]
    count[0] = len(keep)
    table.count.assign(count)
    table.partner.assign(partner)
    table.tangential_displacement.assign(xi)
    sim.evaluate_now(*state, 0.0, sim.dt)
    fresh = np.array(history_table(sim)[1])
    assert np.linalg.norm(fresh - (carried - old)) < 0.02 * np.linalg.norm(old)
    assert np.linalg.norm(fresh) < 0.5 * np.linalg.norm(old)
    position = sim.state.position.numpy()
    position[1, 2] += 0.01
    sim.state.position.assign(position)
    sim.step(1)
    assert 1 not in history(sim, 0) and 0 not in history(sim, 1)


def antisymmetric(a, b, device) -> bool:
    """a == -b: bitwise on the CPU; on CUDA the compiler fuses multiply-adds differently in the two
    threads' (negated) arithmetic (measured on an H100: a 6e-11 m component of a 7.5e-7 m spring
    differed by 3e-15 m, 4e-9 of the spring), so there within 1e-4 of the vector's size."""
    if device == "cpu":
        return np.array_equal(a, -b)
    return np.linalg.norm(np.asarray(a, np.float64) + b) <= 1e-4 * np.linalg.norm(a)


def test_pair_forces_and_springs_are_equal_and_opposite(device):
    # Both threads evaluate the pair from exactly negated geometry, so F_01 = -F_10 and
    # xi_01 = -xi_10 bitwise on the CPU (IEEE subtraction is antisymmetric); the plane acts on 0 only.
    sim = sticking_pair(device)
    sim.step(5)
    assert antisymmetric(history(sim, 0)[1], history(sim, 1)[0], device)
    b = sim.model.builder
    # The pair force alone: evaluate without the plane's share by differencing a plane-free copy.
    b2 = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b2.materials, b2.pair_overrides = b.materials, b.pair_overrides
    arrays = sim.particle_state()
    b2.add_particles("m", R, arrays["position"], velocities=arrays["velocity"],
                     angular_velocities=arrays["angular_velocity"])
    pair_only = Simulation(b2.finalize(device, check_overlaps=False))
    pair_only.contacts[pair_only.current].count.assign(np.array([1, 1], dtype=np.int32))
    partner = np.zeros_like(pair_only.current_contacts.partner.numpy())
    partner[0] = [1, 0]
    pair_only.current_contacts.partner.assign(partner)
    xi = np.zeros_like(pair_only.current_contacts.tangential_displacement.numpy())
    xi[0, 0], xi[0, 1] = history(sim, 0)[1], history(sim, 1)[0]
    pair_only.current_contacts.tangential_displacement.assign(xi)
    pair_only.evaluate_now(pair_only.state.position, pair_only.state.velocity, pair_only.state.angular_velocity, 0.0,
                           pair_only.dt)
    force = pair_only.forces.force.numpy()
    assert np.linalg.norm(force[0]) > 0.0
    assert antisymmetric(force[0], force[1], device)
