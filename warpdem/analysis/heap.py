"""The static angle of repose of a heap resting on a horizontal floor.

Method (documented choice, the usual one of heap tests): grains are taken about the heap's axis
(the vertical through their median position) at radius r and height z above the floor; the
heap's surface at r is the top (z + R) of the highest grain in each ring of width one mean
diameter. The foot of the heap is where that surface falls to two grain diameters (the grains
that rolled away beyond it are a scattered layer, not the slope), and the angle is that of a
least-squares line through the surface between 20 % and 80 % of the foot's radius: the rounded
crest and the toe are left out. The same fit in ``sectors`` azimuthal sectors gives the spread,
which tells a symmetric heap from a lopsided one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

INNER, OUTER = 0.2, 0.8
"""The fitted span, as fractions of the foot's radius."""
FOOT_DIAMETERS = 2.0
"""The foot: where the surface falls to this many mean diameters above the floor."""


@dataclass(frozen=True)
class HeapAngle:
    angle_deg: float
    """The fitted slope's angle over all azimuths, degrees."""
    sector_angles_deg: list
    """The same fit per azimuthal sector, degrees (NaN where a sector has too few rings)."""
    spread_deg: float
    """Standard deviation of the sector angles, degrees."""
    foot_radius: float
    """m."""
    height: float
    """The heap's top above the floor, m."""
    rings: np.ndarray
    """Ring centres r (m) and the surface z (m) over all azimuths, shape (2, K), for plots."""
    fit: tuple
    """(slope, intercept) of the fit, z = slope r + intercept (m)."""


def _surface(r: np.ndarray, top: np.ndarray, width: float, r_max: float) -> tuple[np.ndarray, np.ndarray]:
    bins = max(2, int(math.ceil(r_max / width)))
    ring = np.minimum((r / width).astype(int), bins - 1)
    surface = np.full(bins, -np.inf)
    np.maximum.at(surface, ring, top)
    centres = (np.arange(bins) + 0.5) * width
    occupied = np.isfinite(surface)
    return centres[occupied], surface[occupied]


def _fit(centres, surface, foot):
    span = (centres >= INNER * foot) & (centres <= OUTER * foot)
    if span.sum() < 3:
        return None
    slope, intercept = np.polyfit(centres[span], surface[span], 1)
    return float(slope), float(intercept)


def heap_angle(positions, radii, floor_height: float = 0.0, up=(0.0, 0.0, 1.0), sectors: int = 8) -> HeapAngle:
    """The static angle of repose of the grains at ``positions`` (m, (N, 3)) with ``radii`` (m)
    resting on a floor at ``floor_height`` along the unit vector ``up`` (module docstring)."""
    x = np.asarray(positions, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    z = x @ up - floor_height
    horizontal = x - np.outer(x @ up, up)
    axis_point = np.median(horizontal, axis=0)
    offset = horizontal - axis_point
    r = np.linalg.norm(offset, axis=1)
    top = z + radii
    diameter = 2.0 * float(radii.mean())
    centres, surface = _surface(r, top, diameter, float(r.max()) + diameter)
    below = np.flatnonzero(surface < FOOT_DIAMETERS * diameter)
    foot = float(centres[below[0]]) if below.size else float(centres[-1])
    fit = _fit(centres, surface, foot)
    if fit is None:
        raise ValueError(f"the heap is too small to fit a slope: foot at {foot:.3g} m, rings "
                         f"{diameter:.3g} m wide")
    # Azimuthal sectors about the axis: the same fit on each.
    e1 = np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    azimuth = np.arctan2(offset @ e2, offset @ e1)
    sector = np.minimum(((azimuth + math.pi) / (2 * math.pi) * sectors).astype(int), sectors - 1)
    angles = []
    for s in range(sectors):
        inside = sector == s
        c, w = _surface(r[inside], top[inside], diameter, float(r.max()) + diameter)
        sector_fit = _fit(c, w, foot) if inside.sum() else None
        angles.append(math.degrees(math.atan(-sector_fit[0])) if sector_fit else math.nan)
    finite = [a for a in angles if math.isfinite(a)]
    return HeapAngle(angle_deg=math.degrees(math.atan(-fit[0])), sector_angles_deg=angles,
                     spread_deg=float(np.std(finite)) if finite else math.nan, foot_radius=foot,
                     height=float(top.max()), rings=np.vstack([centres, surface]), fit=fit)
