"""Measurements of a continuous rotary kiln's bed, and the models they are checked against.

Conventions (``../shared/docs/reference-formulas.md``, "Rotary kiln: axial transport"): z is the
axial coordinate from the discharge end towards the feed end; h the bed depth at the middle of
the chord; R the inner radius; beta the slope of the axis; theta the dynamic angle of repose;
n the speed in revolutions per second; q the volumetric flow of bulk solids (mass rate /
(rho_p phi), phi the bed's solid fraction).

* ``bed_depth_profile``: h(z) from the grains of a state: the solid volume of each axial slice
  over (phi x the slice's length) is the bed's cross-section A, and h solves
  A = R^2 acos(1 - h/R) - (R - h) sqrt(2 R h - h^2) (a flat chord; the bed's tilted surface has
  the same area). phi is given (0.6 by default, a settled random bed); the model's q takes the
  same phi, so an error in it shifts the measured and the modelled depth alike.
* ``saeman_profile``: Saeman (1951) / Kramers & Croockewit (1952),
  dh/dz = 3 q tan(theta) / (4 pi n R^3) [(2h/R) - (h/R)^2]^(-3/2) - tan(beta) / cos(theta),
  integrated from z = 0 with the outlet's depth h(0) (RK4, fixed steps).
* ``sullivan_minutes``: Sullivan, Maier & Ralston (1927),
  tau [min] = 1.77 L sqrt(theta_deg) F / (S_deg D N).
* ``bed_turning``: how the bed turns with the drum (v_t / (omega r) by layer from the wall),
  the passive bed turning with the drum that Saeman's model assumes.
* ``cohort_residence``: the mean residence time of the grains fed over a span, those still
  inside counted (censored: Kaplan-Meier), the last exits' tail taken as exponential: what
  Little's law compares with hold-up / feed rate.
"""

from __future__ import annotations

import math

import numpy as np


def segment_area(h, radius: float):
    """Area (m^2) of the circular segment of depth h (m) in a circle of radius R."""
    h = np.clip(np.asarray(h, dtype=np.float64), 0.0, 2.0 * radius)
    return radius**2 * np.arccos(1.0 - h / radius) - (radius - h) * np.sqrt(np.maximum(2.0 * radius * h - h * h, 0.0))


def depth_of_area(area, radius: float):
    """The depth h whose segment has this area (bisection; vectorised)."""
    area = np.asarray(area, dtype=np.float64)
    low, high = np.zeros_like(area), np.full_like(area, 2.0 * radius)
    for _ in range(60):
        mid = 0.5 * (low + high)
        below = segment_area(mid, radius) < area
        low, high = np.where(below, mid, low), np.where(below, high, mid)
    return 0.5 * (low + high)


def axial_coordinates(positions, center, axis, length: float) -> np.ndarray:
    """z (m) of each grain from the discharge end (center + L/2 axis) towards the feed end."""
    along = (np.asarray(positions, dtype=np.float64) - np.asarray(center)) @ np.asarray(axis)
    return 0.5 * length - along


def bed_depth_profile(positions, radii, center, axis, radius: float, length: float, bins: int = 20,
                      solid_fraction: float = 0.6) -> dict:
    """h(z): bin centres z (m, from the discharge end), bed cross-section A (m^2) and depth h (m)."""
    z = axial_coordinates(positions, center, axis, length)
    volume = (4.0 / 3.0) * math.pi * np.asarray(radii, dtype=np.float64) ** 3
    edges = np.linspace(0.0, length, bins + 1)
    solid = np.histogram(z, bins=edges, weights=volume)[0]
    width = np.diff(edges)
    area = solid / (solid_fraction * width)
    return dict(z=0.5 * (edges[:-1] + edges[1:]), area=area, h=depth_of_area(area, radius), edges=edges)


def saeman_slope(h, q: float, n: float, radius: float, theta: float, beta: float) -> float:
    """dh/dz of Saeman's model (SI; angles in radians)."""
    x = min(max(h / radius, 1e-9), 2.0 - 1e-9)
    return 3.0 * q * math.tan(theta) / (4.0 * math.pi * n * radius**3) * (2.0 * x - x * x) ** -1.5 - \
        math.tan(beta) / math.cos(theta)


def saeman_profile(q: float, n: float, radius: float, theta: float, beta: float, h0: float, length: float,
                   steps: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """(z, h) from z = 0 (h = h0) to the feed end, RK4."""
    dz = length / steps
    z = np.linspace(0.0, length, steps + 1)
    h = np.empty(steps + 1)
    h[0] = h0
    f = lambda y: saeman_slope(y, q, n, radius, theta, beta)  # noqa: E731
    for k in range(steps):
        y = h[k]
        k1 = f(y)
        k2 = f(y + 0.5 * dz * k1)
        k3 = f(y + 0.5 * dz * k2)
        k4 = f(y + dz * k3)
        h[k + 1] = min(max(y + dz * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0, 1e-9 * radius), 2.0 * radius)
    return z, h


def normal_depth(q: float, n: float, radius: float, theta: float, beta: float) -> float:
    """The depth where Saeman's slope vanishes (far from both ends)."""
    low, high = 1e-9 * radius, radius
    for _ in range(100):
        mid = 0.5 * (low + high)
        if saeman_slope(mid, q, n, radius, theta, beta) > 0.0:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def sullivan_minutes(length: float, diameter: float, theta_deg: float, slope_deg: float, rpm: float,
                     constriction: float = 1.0) -> float:
    """Mean residence time (min) of Sullivan's correlation (L and D in the same unit)."""
    return 1.77 * length * math.sqrt(theta_deg) * constriction / (slope_deg * diameter * rpm)


def bed_turning(position, velocity, radii, center, axis, radius: float, length: float, angular_speed: float,
                layers: int = 4) -> dict:
    """How a bed turns with its drum, away from both ends (three grain diameters): each grain's
    speed along the drum's rotation over the drum's own at its centre, v_t / (omega r) (1 in a
    passive bed turning with the drum, as Saeman's model takes it), as the median of each layer
    one diameter thick from the wall (``speed_over_drum_by_layer``), and the angular speed of the
    grains moving with the drum over the drum's (``turning_with_drum``, their moments r v_t over
    omega r^2)."""
    x, v = np.asarray(position, dtype=np.float64), np.asarray(velocity, dtype=np.float64)
    axis = np.asarray(axis, dtype=np.float64)
    rel = x - np.asarray(center, dtype=np.float64)
    along = rel @ axis
    radial = rel - np.outer(along, axis)
    distance = np.linalg.norm(radial, axis=1)
    rigid = np.cross(angular_speed * axis, radial)
    rigid_speed = np.linalg.norm(rigid, axis=1)
    moving = np.sum(v * rigid, axis=1) / np.maximum(rigid_speed, 1e-300)
    d = 2.0 * float(np.max(radii))
    middle = np.abs(along) < 0.5 * length - 3.0 * d
    by_layer = []
    for k in range(layers):
        layer = middle & (radius - distance >= k * d) & (radius - distance < (k + 1) * d)
        by_layer.append(float(np.median(moving[layer] / rigid_speed[layer])) if layer.any() else math.nan)
    with_drum = middle & (moving > 0)
    turning = float(np.sum(moving[with_drum] * distance[with_drum]) / np.sum(rigid_speed[with_drum] * distance[with_drum])) \
        if with_drum.any() else math.nan
    return dict(speed_over_drum_by_layer=by_layer, turning_with_drum=turning)


TAIL_EXITS = 20
"""Exits past the start of a residence-time tail taken as exponential (``cohort_residence``): its
rate then has a standard error of ~1 / sqrt(20), on a small share of the mean."""


def cohort_residence(entry, exit_time, horizon: float, tail_exits: int = TAIL_EXITS) -> dict:
    """Mean residence time of the grains fed over a span (entry times ``entry``, s; ``exit_time``
    NaN for a grain still inside at the time ``horizon``), the slow ones not dropped.

    A grain still inside is censored: it has stayed at least ``horizon - entry``. Grains fed late
    are watched for less time than those fed early, so the survival S(a) (the share of the fed
    grains still inside at age a) is the Kaplan-Meier product over the exit ages a_i,
    S = prod (1 - d_i / n_i), n_i the grains watched to age a_i and still inside (Kaplan & Meier
    1958, J. Am. Stat. Assoc. 53, 457); where every grain was watched to an age, S is the plain
    share up to it. Past the age a0 beyond which ``tail_exits`` exits remain, S is taken as
    exponential, S(a0) exp(-lambda (a - a0)), lambda the exits past a0 over the time the grains
    spent inside past a0 (censored time counted): the tail extrapolation of tracer RTDs
    (Levenspiel, Chemical Reaction Engineering, 3rd ed., ch. 11). The mean is
    integral_0^a0 S(a) da + S(a0) / lambda. Also: the mean of the grains that left (biased low
    where slow grains are still inside: an RTD of the exits alone) and the lower bound that
    counts each censored grain at its age so far."""
    entry = np.asarray(entry, dtype=np.float64)
    exit_time = np.asarray(exit_time, dtype=np.float64)
    n = entry.size
    if n == 0:
        return dict(grains=0, censored=0, mean=math.nan, mean_of_exits=math.nan, lower_bound=math.nan)
    left = np.isfinite(exit_time)
    age = np.where(left, exit_time - entry, horizon - entry)
    censored = int((~left).sum())
    exits = np.sort(age[left])
    if exits.size == 0:
        return dict(grains=n, censored=censored, mean=math.nan, mean_of_exits=math.nan,
                    lower_bound=float(np.mean(age)))
    a0 = float(exits[max(0, exits.size - tail_exits - 1)]) if exits.size > tail_exits else 0.0
    # Kaplan-Meier over the exit ages up to a0 (ties taken one by one: the same product)
    order = np.lexsort((~left, age))  # by age, an exit before a censoring at the same age
    ages, exited = age[order], left[order]
    at_risk = n - np.arange(n)
    factors = np.where(exited, 1.0 - 1.0 / at_risk, 1.0)
    survival = np.cumprod(factors)  # S just after each age in ``ages``
    within = ages <= a0
    steps = np.diff(np.concatenate([[0.0], ages[within], [a0]]))
    levels = np.concatenate([[1.0], survival[within]])
    body = float(np.sum(levels * steps))
    survival_a0 = float(levels[-1])
    beyond = age > a0
    exposure = float(np.sum(age[beyond] - a0))
    exits_beyond = int(np.sum(beyond & left))
    rate = exits_beyond / exposure if exposure > 0 else math.inf
    tail = survival_a0 / rate if exits_beyond else (0.0 if survival_a0 == 0 else math.nan)
    mean = body + tail
    return dict(grains=n, censored=censored, mean=mean, mean_of_exits=float(np.mean(exits)),
                lower_bound=float(np.mean(age)), tail_start=a0, survival_at_tail_start=survival_a0, tail_rate=rate,
                tail_share=tail / mean if mean > 0 else 0.0, tail_exits=exits_beyond)
