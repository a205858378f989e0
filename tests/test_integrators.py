"""Integrator accuracy on an undamped sphere oscillating on a plane (exact solution known)."""

import math

import numpy as np
import pytest

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation

G, RADIUS, DENSITY, K = 9.81, 0.01, 2500.0, 100.0


def oscillation_error(integrator, steps_per_period, periods=4, device="cpu"):
    """max |z - z_exact| / amplitude of a sphere bouncing in permanent contact on a plane.

    Weight and spring balance at the overlap h0 = m g / k; released at rest at overlap 1.5 h0
    it oscillates as h(t) = h0 + 0.5 h0 cos(omega t), omega = sqrt(k/m), never leaving the
    plane (no contact events: a smooth problem, which shows the schemes' orders).
    """
    m = sphere_mass(DENSITY, RADIUS)
    omega = math.sqrt(K / m)
    h0 = m * G / K
    amplitude = 0.5 * h0
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=DENSITY, normal_stiffness=K, restitution=1.0, friction=0.0)
    # The plane lies at z = -R so that the centre stays near z = 0, where float32 is finest.
    b.add_particle("m", RADIUS, (0.0, 0.0, -h0 - amplitude))
    b.add_plane((0.0, 0.0, -RADIUS), (0.0, 0.0, 1.0), "m")
    period = 2.0 * math.pi / omega
    sim = Simulation(b.finalize(device, check_overlaps=False), integrator=integrator, dt=period / steps_per_period)
    worst = 0.0
    chunk = max(1, steps_per_period // 8)
    for _ in range(periods * 8):
        sim.step(chunk)
        z = float(sim.state.position.numpy()[0, 2])
        exact = -h0 - amplitude * math.cos(omega * sim.time)
        worst = max(worst, abs(z - exact) / amplitude)
    return worst


def test_gear5_error_shows_its_order_and_beats_verlet():
    # Measured on the CPU (errors / amplitude at 30, 42, 60 steps per period): gear5 1.0e-4,
    # 1.9e-5, 3.9e-6 (order 4.7; below ~2e-6 float32 round-off of the position takes over, so
    # finer steps are not used); verlet 3.5e-2, 2.1e-2, 1.1e-2 and at 60, 84, 120: order 1.99.
    # Asserted: gear5 order > 4, verlet order 2 +- 0.15 in its asymptotic range, and gear5 at
    # least 100x more accurate than verlet at every common dt.
    counts = np.array([30, 42, 60])
    gear = np.array([oscillation_error("gear5", n) for n in counts])
    verlet = np.array([oscillation_error("verlet", n) for n in counts])
    gear_order = -np.polyfit(np.log(counts), np.log(gear), 1)[0]
    assert gear_order > 4.0, f"gear5 errors {gear}, order {gear_order:.2f}"
    assert np.all(verlet / gear > 100.0), f"gear5 {gear} vs verlet {verlet}"
    fine = np.array([60, 84, 120])
    verlet_fine = np.array([oscillation_error("verlet", n) for n in fine])
    verlet_order = -np.polyfit(np.log(fine), np.log(verlet_fine), 1)[0]
    assert verlet_order == pytest.approx(2.0, abs=0.15), f"verlet errors {verlet_fine}"


def test_gear5_corrector_reading_or_recomputing_the_prediction_gives_the_same_bits():
    # The CPU's corrector reads this step's predicted x, v, omega (written by the last corrector
    # or the predictor); CUDA's recomputes them from the rows. Same arithmetic on the same values:
    # the same bits, on a bed with contacts, walls and list rebuilds, over several runs of steps.
    from helpers import free_cloud
    from warpdem.engine.integrators import Gear5Integrator

    model = free_cloud(restitution=0.5, friction=0.5, speed=0.5)
    runs = []
    for reuse in (True, False):
        sim = Simulation(model, integrator="gear5")
        sim.integrator.reuse_prediction = reuse
        for chunk in (1, 50, 400):
            sim.step(chunk)
        runs.append(sim)
    assert Gear5Integrator.reuse_prediction is None  # the class default: the device's choice
    assert runs[0].measure().contacts > 0
    for name in ("position", "velocity", "angular_velocity", "orientation"):
        assert np.array_equal(getattr(runs[0].state, name).numpy(), getattr(runs[1].state, name).numpy()), name


@pytest.mark.parametrize("integrator", ["gear5", "verlet", "euler"])
def test_untracked_orientations_change_nothing_else(integrator):
    # A sphere's orientation feeds nothing back into its motion: with track_orientation off the
    # quaternions stay as built and every other state array has the same bits as with it on.
    from helpers import free_cloud

    model = free_cloud(restitution=0.5, friction=0.5, speed=0.5)
    runs = {}
    for track in (True, False):
        sim = Simulation(model, integrator=integrator, track_orientation=track)
        initial_spin = sim.state.angular_velocity.numpy().copy()
        sim.step(300)
        runs[track] = sim
    # frictional collisions happened (they changed the spins)
    assert not np.allclose(runs[True].state.angular_velocity.numpy(), initial_spin)
    q_off = runs[False].state.orientation.numpy()
    q_on = runs[True].state.orientation.numpy()
    assert np.array_equal(q_off, np.tile([0.0, 0.0, 0.0, 1.0], (len(q_off), 1)).astype(np.float32))
    assert not np.array_equal(q_on, q_off)  # the tracked run did turn them
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(runs[True].state, name).numpy(), getattr(runs[False].state, name).numpy()), name
