"""The contact kernels compiled per set of laws (``warpdem.kernels.contact_law.ContactModels``):
a scene gets the kernel of the laws its pair table uses, and that kernel gives the same bits as
the kernel carrying every law (a law's code only adds branches that pairs of other laws skip)."""

import numpy as np
import pytest

from test_reorder import assert_same, mixed_bed, snapshot
from warpdem import Simulation
from warpdem.kernels.contact_forces import analytic_wall_kernel, particle_contact_kernel
from warpdem.kernels.contact_law import ALL_MODELS, LINEAR_ONLY, ContactModels


def with_every_law(sim: Simulation) -> Simulation:
    """The same simulation, its force stage running the kernels compiled with every law."""
    sim.set_contact_models(ALL_MODELS)
    assert sim.forces.pair_kernel is particle_contact_kernel(ALL_MODELS, sim.forces.pair_kernel_walks_wall_spheres)
    assert sim.forces.analytic_wall_kernel is analytic_wall_kernel(ALL_MODELS)
    return sim


@pytest.mark.parametrize("material, models", [
    (dict(), LINEAR_ONLY),
    (dict(rolling_model="constant", rolling_friction=0.1),
     ContactModels(hertz=False, rolling_constant=True, rolling_epsd=False, sjkr=False, jkr=False,
                   projected_spring=False)),
    (dict(rolling_model="epsd", rolling_friction=0.1, tangential_convention="liggghts"),
     ContactModels(hertz=False, rolling_constant=False, rolling_epsd=True, sjkr=False, jkr=False,
                   projected_spring=True)),
])
def test_a_scene_runs_the_kernel_of_its_laws_with_the_bits_of_every_law(material, models):
    """A bed of particles, planes and wall spheres (every kind of contact), 400 steps, bitwise on
    the CPU: the kernel of the scene's laws against the kernel of every law."""
    own = Simulation(mixed_bed(side=5, **material), integrator="gear5", dt=2e-6)
    assert own.model.contact_models == models
    every = with_every_law(Simulation(mixed_bed(side=5, **material), integrator="gear5", dt=2e-6))
    assert own.forces.pair_kernel is not every.forces.pair_kernel
    for sim in (own, every):
        sim.step(400)
    compared = assert_same(snapshot(own), snapshot(every))
    assert compared > 50, compared  # (the bed is pressed together: the laws were exercised)
    if material.get("rolling_model") == "epsd":
        np.testing.assert_array_equal(own.neighbors.pair_rolling.numpy(), every.neighbors.pair_rolling.numpy())


def test_contact_models_that_lack_a_law_of_the_scene_are_refused():
    sim = Simulation(mixed_bed(side=3, rolling_model="constant", rolling_friction=0.1), integrator="gear5", dt=2e-6)
    with pytest.raises(ValueError, match="lacks a contact law"):
        sim.set_contact_models(LINEAR_ONLY)
