"""Conservation laws on free clouds of colliding spheres (no gravity, no walls)."""

import numpy as np

from helpers import free_cloud
from warpdem import Simulation


def energy_error(device, steps_per_contact):
    """Largest |kinetic + elastic - initial| / initial over ~80 collisions, and the contacts seen."""
    sim = Simulation(free_cloud(restitution=1.0, friction=0.0, device=device), min_steps_per_contact=steps_per_contact)
    start = sim.measure().kinetic_total
    worst, contacts_seen = 0.0, 0
    for _ in range(40):
        sim.step(int(round(25 * steps_per_contact / 20)))
        totals = sim.measure()
        contacts_seen += totals.particle_contacts
        worst = max(worst, abs(totals.kinetic_total + totals.elastic - start) / start)
    return worst, contacts_seen


def test_undamped_frictionless_collisions_conserve_energy(device):
    # restitution 1 (no dashpot), friction 0: only the normal springs act, so kinetic + elastic
    # energy is conserved up to the integrator's error, which must shrink with the step.
    # Measured (gear5, CPU): 3.0e-4 at 20 steps per contact, 4.2e-5 at 40 (the force's kink at
    # touching limits Gear's order there). Tolerances: 1e-3 at 20, and at least 4x smaller at 40
    # (a scheme that were not converging, or a leak of energy, fails one of them).
    coarse, contacts_seen = energy_error(device, 20)
    fine, _ = energy_error(device, 40)
    assert contacts_seen > 50, "the cloud must really collide for this test to mean anything"
    assert coarse < 1e-3
    assert fine < coarse / 4


def test_colliding_cloud_conserves_linear_momentum(device):
    # Damped, frictional collisions with spin: pair forces are equal and opposite by construction
    # (both threads evaluate the same pair from negated geometry), so total momentum stays at its
    # initial value (zero) up to float32 round-off of the per-particle momenta, ~1e-7 of the sum
    # of |m v|. Tolerance 1e-5 of that sum.
    model = free_cloud(restitution=0.5, friction=0.5, device=device)
    sim = Simulation(model)
    m = model.particle_mass_host

    def momentum():
        v = sim.state.velocity.numpy().astype(np.float64)
        return (m[:, None] * v).sum(axis=0), (m * np.linalg.norm(v, axis=1)).sum()

    p0, scale0 = momentum()
    sim.step(1000)
    p1, scale1 = momentum()
    assert scale1 < 0.95 * scale0, "collisions must have dissipated energy (the cloud really collided)"
    assert np.all(np.abs(p1 - p0) < 1e-5 * scale0), (p0, p1, scale0)
