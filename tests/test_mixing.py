"""Lacey mixing index and radial segregation profile on synthetic beds with known answers."""

import numpy as np
import pytest

from warpdem.analysis.segregation import lacey_index, radial_profile

AXIS = (0.0, 1.0, 0.0)  # the drum axis: cells live in the x-z plane


def bed(count=6000, radius=0.04, seed=1):
    """Grain centres filling the lower half of a drum cross-section, spread along the axis."""
    rng = np.random.default_rng(seed)
    points = []
    while len(points) < count:
        x, z = rng.uniform(-radius, radius, 2)
        if x * x + z * z < radius * radius and z < 0.0:
            points.append((x, rng.uniform(0.0, 0.02), z))
    return np.array(points)


def test_two_cells_by_hand():
    # Cell A: 10 grains, 8 tracers; cell B: 10 grains, 2 tracers. p = 0.5, S^2 = 0.09,
    # S0^2 = 0.25, SR^2 = 0.25 / 10: M = (0.25 - 0.09) / (0.25 - 0.025) = 0.7111...
    positions = np.array([[0.0005, 0.0, 0.0005]] * 10 + [[0.0015, 0.0, 0.0005]] * 10)
    tracer = np.array([1] * 8 + [0] * 2 + [1] * 2 + [0] * 8, dtype=bool)
    result = lacey_index(positions, tracer, AXIS, cell=0.001)
    assert result["cells"] == 2 and result["fraction"] == 0.5
    assert result["index"] == pytest.approx(0.16 / 0.225, rel=1e-12)


def test_random_bed_is_mixed():
    # Species drawn at random: S^2 equals the random-mixture variance up to sampling noise, which
    # moves M by about 0.1 / (n - 1) (n ~ 30 grains per cell here): 0.05 is a safe tolerance.
    positions = bed()
    tracer = np.random.default_rng(2).random(len(positions)) < 0.4
    result = lacey_index(positions, tracer, AXIS, cell=0.006)
    assert result["grains_per_cell"] > 10
    assert result["index"] == pytest.approx(1.0, abs=0.05)


def test_segregated_bed_is_near_zero():
    # Tracers left of x = 0.0013 (not on a cell edge, so the cells on the boundary are mixed):
    # only those cells keep M above 0; with 6 mm cells across an 80 mm bed that is < 0.1.
    positions = bed()
    tracer = positions[:, 0] < 0.0013
    result = lacey_index(positions, tracer, AXIS, cell=0.006)
    assert 0.0 <= result["index"] < 0.1
    # A round core (radial segregation): its rim crosses many cells; 4 mm cells, a 20 mm core: < 0.15
    # (measured 0.086; a 10 mm core in 6 mm cells gives 0.27: the cell size must be reported).
    core = np.linalg.norm(positions[:, [0, 2]] - positions[:, [0, 2]].mean(axis=0), axis=1) < 0.02
    assert lacey_index(positions, core, AXIS, cell=0.004)["index"] < 0.15


def test_radial_profile_finds_a_core_of_tracers():
    positions = bed()
    center = positions[:, [0, 2]].mean(axis=0)
    core = np.linalg.norm(positions[:, [0, 2]] - center, axis=1) < 0.012
    profile = radial_profile(positions, core, AXIS, bins=6)
    assert profile["fraction"][0] == 1.0  # the innermost ring is all tracer
    assert profile["fraction"][-1] == 0.0
    assert profile["counts"].sum() == len(positions)


def test_one_species_or_too_few_cells_is_an_error():
    positions = bed(count=200)
    with pytest.raises(ValueError, match="one species"):
        lacey_index(positions, np.zeros(len(positions), dtype=bool), AXIS, cell=0.01)
    with pytest.raises(ValueError, match="cells"):
        lacey_index(positions, np.ones(len(positions), dtype=bool), AXIS, cell=1.0)
