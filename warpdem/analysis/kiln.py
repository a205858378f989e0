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
