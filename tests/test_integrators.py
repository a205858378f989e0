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
    sim = Simulation(b.finalize(device, check_overlaps=False), integrator, dt=period / steps_per_period)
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
