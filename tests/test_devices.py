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
