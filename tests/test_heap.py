"""The heap's angle of repose (``warpdem.analysis.heap``) on synthetic heaps of known slope, and the
tool's refusal of a folder without a run."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from warpdem.analysis.heap import heap_angle

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))


def cone_of_grains(angle_deg: float, radius=0.0015, foot=0.05, seed=0):
    """Grain centres scattered through a cone of the given slope (apex on the z axis; the grains'
    tops at most on its surface), a layer of single grains beyond its foot, all off the origin."""
    rng = np.random.default_rng(seed)
    height = foot * math.tan(math.radians(angle_deg))
    points = rng.uniform([-foot, -foot, radius], [foot, foot, height], size=(60000, 3))
    r = np.hypot(points[:, 0], points[:, 1])
    points = points[points[:, 2] + radius <= height * (1 - r / foot)]
    scattered = rng.uniform(-2 * foot, 2 * foot, size=(300, 2))
    scattered = scattered[np.hypot(*scattered.T) > 1.05 * foot]
    floor = np.column_stack([scattered, np.full(len(scattered), radius)])
    grains = np.vstack([points, floor]) + np.array([0.013, -0.007, 0.0])
    return grains, np.full(len(grains), radius)


@pytest.mark.parametrize("angle", [20.0, 30.0, 40.0])
def test_heap_angle_recovers_a_cone(angle):
    # Tolerance 1 deg: the surface is the top of the highest of the grains scattered in each ring
    # one diameter wide, a little below the cone (measured within 0.52 deg). The foot is where
    # the surface falls to two diameters, short of the cone's base by 2 d / tan(angle).
    positions, radii = cone_of_grains(angle)
    heap = heap_angle(positions, radii)
    assert heap.angle_deg == pytest.approx(angle, abs=1.0)
    assert heap.spread_deg < 1.5
    foot = 0.05 - 2 * 0.003 / math.tan(math.radians(angle))
    assert heap.foot_radius == pytest.approx(foot, abs=0.006)


def test_tool_refuses_a_folder_without_a_run(tmp_path, capsys):
    import angle_of_repose

    assert angle_of_repose.main([str(tmp_path)]) == 2
    message = capsys.readouterr().err
    assert "state.npz" in message and len(message.strip().splitlines()) == 1
