"""The kiln's models and estimators (warpdem.analysis.kiln) against cases with known answers."""

import math

import numpy as np

from warpdem.analysis.kiln import cohort_residence, normal_depth, saeman_slope


def _cohort(seed: int, grains: int, horizon: float):
    """Grains fed uniformly over [0, 5] s, residence 2 s + an exponential of mean 3 s (true mean
    5 s), watched until ``horizon``: those still inside then are censored."""
    rng = np.random.default_rng(seed)
    entry = rng.uniform(0.0, 5.0, grains)
    residence = 2.0 + rng.exponential(3.0, grains)
    exit_time = entry + residence
    exit_time[exit_time > horizon] = np.nan
    return entry, exit_time, residence


def test_the_cohort_mean_counts_the_grains_still_inside():
    entry, exit_time, residence = _cohort(1, 40_000, 15.0)
    result = cohort_residence(entry, exit_time, 15.0)
    assert result["censored"] > 0.01 * len(entry)  # (a tail as a kiln's slow grains make one)
    # The estimator against the sample's own mean: Kaplan-Meier is unbiased where grains are
    # watched, the tail is exponential here; its spread is that of the grains in the tail (20
    # exits past a0 and the censored ones, each weighing ~3 s, the rate known to 1/sqrt(20)):
    # ~0.03 s over 40,000 grains, within 1 %.
    assert abs(result["mean"] - residence.mean()) < 0.01 * residence.mean()
    assert result["mean_of_exits"] < 0.97 * residence.mean()  # (the exits alone miss the slow ones)
    assert result["lower_bound"] < residence.mean()


def test_grains_fed_until_the_end_are_counted_as_watched_for_less_time():
    """Fed over the whole span [0, 20] s and watched to 20 s: the last ones are censored young, so
    most censored grains are not slow ones; Kaplan-Meier weighs each by the time it was watched."""
    rng = np.random.default_rng(3)
    entry = rng.uniform(0.0, 20.0, 40_000)
    residence = 2.0 + rng.exponential(3.0, entry.size)
    exit_time = np.where(entry + residence <= 20.0, entry + residence, np.nan)
    result = cohort_residence(entry, exit_time, 20.0)
    assert result["censored"] > 0.2 * entry.size
    # (as above, with fewer exits past 10 s: within 2 %, 4 standard errors)
    assert abs(result["mean"] - residence.mean()) < 0.02 * residence.mean()
    assert result["mean_of_exits"] < 0.9 * residence.mean()


def test_without_censoring_the_cohort_mean_is_the_plain_mean():
    entry, exit_time, residence = _cohort(2, 2_000, 1e9)
    result = cohort_residence(entry, exit_time, 1e9)
    assert result["censored"] == 0
    assert math.isclose(result["mean"], residence.mean(), rel_tol=1e-12)
    assert math.isclose(result["mean_of_exits"], residence.mean(), rel_tol=1e-12)


def test_saeman_normal_depth_makes_the_slope_vanish():
    q, n, radius, theta, beta = 2e-4, 40 / 60, 0.08, math.radians(28.0), math.radians(5.0)
    h = normal_depth(q, n, radius, theta, beta)
    # dh/dz = 3 q tan(theta) / (4 pi n R^3) [2h/R - (h/R)^2]^(-3/2) - tan(beta) / cos(theta) = 0:
    # solved in closed form for the chord function, then for h (float64: 1e-9 relative).
    chord = (3 * q * math.tan(theta) * math.cos(theta) / (4 * math.pi * n * radius**3 * math.tan(beta))) ** (2 / 3)
    expected = radius * (1.0 - math.sqrt(1.0 - chord))
    assert math.isclose(h, expected, rel_tol=1e-6)
    assert abs(saeman_slope(h, q, n, radius, theta, beta)) < 1e-6
