"""CPU and CUDA agree (runs where a CUDA device is present; see tools/compare_devices.py)."""

import numpy as np
import pytest
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from compare_devices import box_scene, run  # noqa: E402


@pytest.mark.cuda
def test_cpu_and_cuda_agree_on_a_thousand_colliding_spheres():
    # Same kernels, same neighbour order; the CUDA compiler's fused multiply-adds make float32
    # round-off differ (~1e-7 relative) and collisions amplify it. After 200 steps (about 10
    # contact times, ~1000 contacts formed and broken) positions must agree to 1e-4 of the
    # radius and the kinetic energy to 1e-3 (measured on an H100: see the issue-2 note).
    builder = box_scene(1000)
    cpu, cuda = run(builder, "cpu", [200]), run(builder, "cuda:0", [200])
    a, b = cpu[200], cuda[200]
    assert np.abs(a["position"] - b["position"]).max() < 1e-4 * 0.002
    assert abs(a["kinetic"] - b["kinetic"]) < 1e-3 * a["kinetic"]
    assert abs(a["contacts"] - b["contacts"]) <= 0.01 * a["contacts"]


LAWS = {
    "Hertz-Mindlin, model A rolling": dict(normal_model="hertz", youngs_modulus=5e6, rolling_model="constant",
                                           rolling_friction=0.1),
    "Hertz-Mindlin, EPSD rolling, JKR": dict(normal_model="hertz", youngs_modulus=5e6, rolling_model="epsd",
                                             rolling_friction=0.1, cohesion_model="jkr", surface_energy=0.05),
    "linear, sjkr, LIGGGHTS' spring": dict(normal_stiffness=2e3, cohesion_model="sjkr", cohesion_energy_density=1e4,
                                           tangential_convention="liggghts"),
}


@pytest.mark.cuda
@pytest.mark.parametrize("law", list(LAWS))
def test_cpu_and_cuda_agree_with_the_contact_models(law):
    # The same box with each family of contact laws (each device compiles the kernel of the
    # scene's laws): the tolerances of the linear test above, for the same reason.
    material = dict(density=2500.0, poisson_ratio=0.25, restitution=0.6, friction=0.4, **LAWS[law])
    builder = box_scene(1000, material=material)
    cpu, cuda = run(builder, "cpu", [200]), run(builder, "cuda:0", [200])
    a, b = cpu[200], cuda[200]
    position = np.abs(a["position"] - b["position"]).max() / 0.002
    kinetic = abs(a["kinetic"] - b["kinetic"]) / a["kinetic"]
    print(f"{law}: position {position:.2e} R, kinetic {kinetic:.2e}, contacts {a['contacts']} / {b['contacts']}")
    assert a["contacts"] > 100  # (the law was exercised)
    assert position < 1e-4
    assert kinetic < 1e-3
    assert abs(a["contacts"] - b["contacts"]) <= 0.01 * a["contacts"]
