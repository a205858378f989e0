"""The free-surface angle of a drum bed, on synthetic beds cut at known angles."""

import math

import numpy as np
import pytest

from warpdem.analysis.surface import surface_angle, transverse_frame

AXIS, GRAVITY = (0.0, 1.0, 0.0), (0.0, 0.0, -9.81)


def cut_bed(angle_deg, radius=0.04, grain=0.001, count=40000, seed=0):
    """Grain centres (radius ``grain``) scattered at random over a drum cross-section of ``radius``,
    kept below the plane through the axis rising at ``angle_deg`` towards +side (their tops touch
    it at most), spread over 1 cm of the axis. Random, not a lattice: a lattice's rows alias with
    the slope and tilt the column tops by ~ pitch / chord."""
    side, up = transverse_frame(AXIS, GRAVITY)
    rng = np.random.default_rng(seed)
    u, w = rng.uniform(-radius, radius, (2, count))
    slope = math.tan(math.radians(angle_deg))
    keep = (u * u + w * w < (radius - grain) ** 2) & (w + grain <= slope * u)
    y = rng.uniform(0.0, 0.01, keep.sum())
    positions = np.outer(u[keep], side) + np.outer(w[keep], up) + np.outer(y, AXIS)
    return positions, np.full(len(positions), grain)


@pytest.mark.parametrize("angle", [-35.0, 10.0, 25.0, 40.0])
def test_surface_angle_recovers_the_cut(angle):
    # Each column's surface point is its highest grain's top, a little below the cut (about the
    # column's area over its grains, ~0.3 mm here) and varying from column to column by as much;
    # over a chord of ~50 mm that moves the fitted angle by well under 1 degree: 1 degree.
    positions, radii = cut_bed(angle)
    result = surface_angle(positions, radii, AXIS, GRAVITY)
    assert result["angle"] == pytest.approx(angle, abs=1.0)
    assert result["relative_residual"] < 0.01


def test_a_curved_surface_has_a_larger_residual():
    # An S-shaped surface (a cascading bed): w = 0.35 u + 400 u^3 (m) against a plane cut.
    side, up = transverse_frame(AXIS, GRAVITY)
    rng = np.random.default_rng(4)
    u = rng.uniform(-0.035, 0.035, 20000)
    w = rng.uniform(-0.04, 0.04, 20000)
    keep = (u * u + w * w < 0.038**2) & (w < 0.35 * u + 400.0 * u**3)
    positions = np.outer(u[keep], side) + np.outer(w[keep], up)
    curved = surface_angle(positions, np.full(keep.sum(), 0.001), AXIS, GRAVITY)
    flat = surface_angle(*cut_bed(19.3), AXIS, GRAVITY)
    assert curved["relative_residual"] > 2.0 * flat["relative_residual"]


def test_frame_is_horizontal_and_vertical():
    side, up = transverse_frame(AXIS, GRAVITY)
    assert np.allclose(up, [0.0, 0.0, 1.0]) and abs(side @ [0.0, 0.0, 1.0]) < 1e-12 and abs(side @ AXIS) < 1e-12
