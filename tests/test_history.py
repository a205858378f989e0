"""The persistent tangential spring: carried by key, reset on separation, pair-symmetric."""

import math

import numpy as np
import pytest

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation

R = 0.005


def history(sim, particle):
    """{partner key: xi (m)} of one particle's contacts at the last step, seen from it."""
    return sim.contacts(particle)


def snapshot(sim):
    """Host copies of the lists with their history (to evaluate twice from the same start)."""
    return {name: array.numpy().copy() for name, array in sim.neighbors.arrays().items()}


def put_back(sim, saved):
    for name, array in sim.neighbors.arrays().items():
        array.assign(saved[name])


def step_forces(sim):
    """One evaluation at the current state that advances and stores the springs (as a step does)."""
    sim.load_state()
    sim.forces.evaluate(sim.evaluation, sim.state, 0.0, sim.dt, sim.status, store_history=True)
    assert sim.status.numpy()[0] == 0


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


def test_a_rebuild_carries_every_spring_by_key(device):
    # A list rebuild hands rows out anew (their places depend on the build's atomics) and takes
    # each touching pair's spring back from the stash by key: every particle's springs must be
    # bitwise the same after a forced rebuild, and the rows ascend by key (wall spheres, then
    # particles; analytic walls keep their own rows).
    sim = sticking_pair(device)
    sim.step(4)
    before = [history(sim, p) for p in range(2)]
    assert sorted(before[0]) == [-1, 1] and sorted(before[1]) == [0], before
    builds = int(sim.neighbors.builds.numpy()[0])
    sim.neighbors.request_rebuild()
    sim.load_state()
    sim.evaluate_now(0.0, sim.dt)
    assert int(sim.neighbors.builds.numpy()[0]) == builds + 1
    after = [history(sim, p) for p in range(2)]
    for b, a in zip(before, after):
        assert sorted(b) == sorted(a)
        for key in b:
            assert np.array_equal(b[key], a[key]), key


def test_spring_resets_when_the_contact_breaks(device):
    # A contact that did not touch at the previous evaluation starts a fresh spring: one
    # increment v_t dt, not whatever its entry holds. Evaluated twice from one state, once with
    # the pair's history and once with its touching flag cleared (and junk left in its spring):
    # carried = old (rotated) + increment, fresh = increment. Tolerance 2% of |old| for the
    # rotation onto the current tangent plane. Then the pair is pulled apart and its spring
    # leaves both particles' histories.
    sim = sticking_pair(device)
    sim.step(4)
    old = history(sim, 0)[1]
    saved = snapshot(sim)
    step_forces(sim)
    carried = history(sim, 0)[1]
    put_back(sim, saved)
    count, first, key = saved["pair_count"], saved["pair_first"], saved["pair_key"]
    entry = next(e for e in range(first[0], first[0] + count[0]) if key[e] == 1)
    touching, xi = saved["pair_touching"].copy(), saved["pair_displacement"].copy()
    touching[entry], xi[entry] = 0, [1.0, 2.0, 3.0]
    sim.neighbors.pair_touching.assign(touching)
    sim.neighbors.pair_displacement.assign(xi)
    step_forces(sim)
    fresh = history(sim, 0)[1]
    assert np.linalg.norm(fresh - (carried - old)) < 0.02 * np.linalg.norm(old)
    assert np.linalg.norm(fresh) < 0.5 * np.linalg.norm(old)
    put_back(sim, saved)
    position = sim.state.position.numpy()
    position[1, 2] += 0.01
    sim.state.position.assign(position)
    sim.step(1)
    assert 1 not in history(sim, 0) and 0 not in history(sim, 1)


def unequal_pair(device, swapped: bool):
    """A small and a large sphere pressed together, sliding and spinning (no gravity, no walls),
    listed in either order: the pair belongs to whichever has the lower id."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.4, poisson_ratio=0.3)
    direction = np.array([0.6, 0.0, 0.8])
    grains = [(R, np.zeros(3), (0.002, 0.0, 0.0), (0.0, 0.0, 1.0)),
              (1.5 * R, (2.5 * R - 2e-5) * direction, (-0.003, 0.001, 0.0), (0.5, 0.0, 0.0))]
    for radius, x, v, w in (grains[::-1] if swapped else grains):
        b.add_particle("m", radius, x, velocity=v, angular_velocity=w)
    return Simulation(b.finalize(device, check_overlaps=False), dt=1.2e-5)


def test_who_owns_a_pair_does_not_matter(device):
    # Each pair is computed once, by its lower id, which gives the partner -F and the torque
    # from the partner's own lever arm (radius 1.5 R here, so a wrong lever would show). Listing
    # the two spheres the other way round makes the other one compute it, from exactly negated
    # geometry: positions, velocities and spins after the contact (40 steps, ~2 contact times of
    # sticking then sliding) must agree. Tolerance 1e-6 relative to each quantity's scale:
    # float32 round-off of the integrated state; a wrong sign or lever arm is off by order 1.
    a, b = unequal_pair(device, False), unequal_pair(device, True)
    a.step(40)
    b.step(40)
    assert a.measure().contacts == 0  # it broke: the whole impulse, both ways, is in the state
    for name in ("position", "velocity", "angular_velocity"):
        x, y = getattr(a.state, name).numpy().astype(np.float64), getattr(b.state, name).numpy()[::-1]
        scale = np.abs(x).max()
        assert np.abs(x - y).max() <= 1e-6 * scale, (name, x, y)
    spin = a.state.angular_velocity.numpy()
    assert np.linalg.norm(spin[1] - (0.5, 0.0, 0.0)) > 1e-3  # friction did act on the large one
