"""Drum-regime measures on synthetic beds with known layers, shares and shapes, and the rules."""

import math

import numpy as np
import pytest

from test_drum_analysis import AXIS, GRAVITY, cut_bed
from warpdem.analysis.surface import surface_angle, surface_bend, transverse_frame
from warpdem.analysis.regimes import (active_layer, classify_regime, co_rotating, mellmann_regimes, snapshot_measures,
                                  summarize)

GRAIN = 0.001


def plane_velocities(u_component, w_component):
    side, up = transverse_frame(AXIS, GRAVITY)
    return np.outer(u_component, side) + np.outer(w_component, up)


def sheared_bed(angle, layer, speed=0.2):
    """A bed cut at ``angle`` whose grains move along the fitted surface, downhill at
    speed (1 - depth / layer) (a linear profile: downhill in the layer, uphill below it)."""
    positions, radii = cut_bed(angle, grain=GRAIN)
    fit = surface_angle(positions, radii, AXIS, GRAVITY)
    side, up = transverse_frame(AXIS, GRAVITY)
    u, w = positions @ side, positions @ up
    norm = math.hypot(1.0, fit["slope"])
    depth = ((fit["slope"] * u + fit["intercept"]) - w) / norm
    downhill = -np.sign(fit["slope"]) * np.array([1.0, fit["slope"]]) / norm
    along = speed * (1.0 - depth / layer)
    return positions, radii, plane_velocities(along * downhill[0], along * downhill[1])


@pytest.mark.parametrize("angle", [30.0, -30.0])
def test_active_layer_is_where_the_downhill_speed_changes_sign(angle):
    # The profile is linear, so interpolating between bin means (taken at their mean depths)
    # finds the zero exactly up to float round-off: 1e-6 m on a 6 mm layer.
    layer = 0.006
    positions, radii, velocities = sheared_bed(angle, layer)
    result = active_layer(positions, velocities, radii, AXIS, GRAVITY)
    assert result["thickness"] == pytest.approx(layer, abs=1e-6)
    assert result["surface_speed"] > 0.0
    assert np.all(np.diff(result["profile_speed"]) < 0.0)


def test_a_bed_turning_as_a_rigid_body_has_no_active_layer():
    # omega about +axis carries the grains on the rising (+u) side upwards: at the surface they
    # move uphill, so the layer is 0 (and a bed flowing all the way down has none that ends).
    positions, radii = cut_bed(30.0, grain=GRAIN)
    rigid = np.cross(2.0 * np.asarray(AXIS), positions)
    assert active_layer(positions, rigid, radii, AXIS, GRAVITY)["thickness"] == 0.0
    _, _, flowing = sheared_bed(30.0, layer=1.0)  # the zero lies far below the bed
    assert math.isnan(active_layer(positions, flowing, radii, AXIS, GRAVITY)["thickness"])


def parabola_bed(a, b, half_width=0.03, radius=0.04, columns=24):
    """Columns of grains whose tops lie exactly on w = a u^2 + b u, one at each of the surface
    finder's bin centres (two deep grains at +-half_width fix the bins' extent)."""
    side, up = transverse_frame(AXIS, GRAVITY)
    centres = -half_width + (np.arange(columns) + 0.5) * (2.0 * half_width / columns)
    positions = [u * side + w * up for u in centres
                 for w in np.arange(a * u * u + b * u - GRAIN, -0.7 * radius, -2.0 * GRAIN)]
    positions += [x * side - 0.7 * radius * up for x in (-half_width, half_width)]
    return np.array(positions), np.full(len(positions), GRAIN), centres


@pytest.mark.parametrize("rising", [1.0, -1.0])
def test_surface_bend_is_the_upper_minus_the_lower_slope(rising):
    # Column tops exactly on a parabola: the quadratic fit is exact, so the bend is the angle
    # between its tangents at the used span's ends (the central 80 %), the upper end's minus the
    # lower end's, whichever way the surface rises (tolerance: round-off).
    a, b = 10.0, rising * 0.6
    positions, radii, centres = parabola_bed(a, b)
    used = centres[np.abs(centres) <= 0.8 * 0.5 * (centres.max() - centres.min()) + 1e-12]  # of the points' span
    tangent = {x: math.degrees(math.atan(rising * (2.0 * a * x + b))) for x in (used.min(), used.max())}
    upper, lower = (used.max(), used.min()) if rising > 0 else (used.min(), used.max())
    expected = tangent[upper] - tangent[lower]
    assert expected > 30.0  # convex from below: steeper at the top, as a cascading kidney
    assert surface_bend(positions, radii, AXIS, GRAVITY) == pytest.approx(expected, abs=1e-6)
    assert surface_bend(*cut_bed(30.0), AXIS, GRAVITY) == pytest.approx(0.0, abs=2.0)  # a plane cut: ~0


def test_shares_of_carried_thrown_and_resting_grains():
    # 1,000-odd resting bed grains with contacts, 30 grains moving exactly with the drum above the
    # axis (carried), 10 grains with no contact 20 diameters above the surface (thrown) and 5 with
    # no contact inside the bed (bouncing): the shares are counts over all grains, exactly.
    positions, radii = cut_bed(0.0, grain=GRAIN, count=6000)
    bed = len(positions)
    side, up = transverse_frame(AXIS, GRAVITY)
    omega, radius = 3.0, 0.04
    angles = np.linspace(0.3, 2.8, 30)
    ring = np.outer(0.038 * np.cos(angles), side) + np.outer(0.038 * np.sin(angles), up)
    flyers = np.outer(np.linspace(-0.01, 0.01, 10), side) + 0.02 * up
    positions = np.concatenate([positions, ring, flyers])
    velocities = np.zeros_like(positions)
    velocities[bed: bed + 30] = np.cross(omega * np.asarray(AXIS), ring)
    velocities[bed + 30:] = 0.5 * up  # not co-rotating
    counts = np.ones(len(positions), dtype=int)
    counts[bed + 30:] = 0
    counts[:5] = 0
    radii = np.full(len(positions), GRAIN)
    assert co_rotating(positions, velocities, (0, 0, 0), AXIS, omega, radius)[bed: bed + 30].all()
    m = snapshot_measures(positions, velocities, radii, counts, AXIS, GRAVITY, (0, 0, 0), omega, radius)
    n = len(positions)
    assert m["carried_share"] == pytest.approx(30 / n)
    assert m["free_flight_share"] == pytest.approx(15 / n)
    assert m["thrown_share"] == pytest.approx(10 / n)
    assert m["angle"] == pytest.approx(0.0, abs=1.0)


def summary(**changes):
    base = dict(carried_share=0.0, free_flight_share=0.05, thrown_share=0.0, flowing_fraction=1.0, bend=0.0)
    return dict(base, **changes)


def test_rules_in_order():
    assert classify_regime(summary()) == "rolling"
    assert classify_regime(summary(bend=25.0)) == "cascading"
    assert classify_regime(summary(flowing_fraction=0.3, bend=25.0)) == "slumping"
    assert classify_regime(summary(flowing_fraction=math.nan)) == "slumping"
    assert classify_regime(summary(thrown_share=0.05, flowing_fraction=0.3)) == "cataracting"
    assert classify_regime(summary(carried_share=0.45, thrown_share=0.05)) == "centrifuging"


def test_summary_counts_flowing_snapshots_against_the_wall_speed():
    # omega R = 0.1 m/s: a surface moving downhill faster than half of it flows.
    snaps = [dict(carried_share=0.0, free_flight_share=0.0, thrown_share=0.0, bed_share=1.0, angle=30.0 + k, bend=0.0,
                  thickness=0.004, surface_speed=speed) for k, speed in enumerate([0.2, 0.06, 0.01, -0.01])]
    s = summarize(snaps, omega=1.0, drum_radius=0.1)
    assert s["flowing_fraction"] == 0.5
    assert s["angle"] == pytest.approx(31.5) and s["angle_std"] == pytest.approx(np.std([30, 31, 32, 33]))


def test_mellmann_ranges():
    assert mellmann_regimes(3e-3) == ["rolling", "cascading"]
    assert mellmann_regimes(2.0) == ["centrifuging"]
    assert "slumping" in mellmann_regimes(5e-5) and "slipping" in mellmann_regimes(5e-5)
