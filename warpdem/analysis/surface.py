"""Measurements of a rotating-drum bed in its cross-section: the free surface's dynamic angle of repose.

Method (documented choice). Grains are projected onto the drum's transverse plane with
horizontal coordinate u (along ``side`` of ``warpdem.scene.drum.drum_frame``) and height w (against
gravity). The bed's horizontal extent is cut into ``bins`` columns; in each column the free
surface is the top of its highest grain (w + R). The angle is that of a least-squares line through
the surface points of the central ``central`` fraction of the extent (0.6 by default): near the
wall the surface bends into the wall's curvature and the cascade's toe and shoulder, which are not
the slope. Returned with the fit's RMS residual divided by the fitted chord length, a measure of
how far the surface is from a plane (a rolling bed is flat; a cascading one is S-shaped).

The angle is signed: positive when the surface rises towards +u, the side a drum turning by
+omega about its axis carries the bed up when (axis, up, side) is right-handed as in drum_frame.
"""

from __future__ import annotations

import numpy as np

from warpdem.scene.drum import drum_frame


def transverse_frame(axis, gravity) -> tuple[np.ndarray, np.ndarray]:
    """Unit (side, up) vectors of the drum's cross-section: up against gravity, side horizontal."""
    up, side = drum_frame(np.asarray(axis, dtype=np.float64), np.asarray(gravity, dtype=np.float64))
    return side, up


def free_surface(positions, radii, axis, gravity, center=(0.0, 0.0, 0.0), bins: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Surface points (u, w) in m: for each occupied column of the bed, the top of its highest grain."""
    side, up = transverse_frame(axis, gravity)
    relative = np.asarray(positions, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    u, w = relative @ side, relative @ up + np.asarray(radii, dtype=np.float64)
    edges = np.linspace(u.min(), u.max(), bins + 1)
    column = np.clip(np.digitize(u, edges) - 1, 0, bins - 1)
    top = np.full(bins, -np.inf)
    np.maximum.at(top, column, w)
    occupied = np.isfinite(top)
    return 0.5 * (edges[:-1] + edges[1:])[occupied], top[occupied]


def surface_angle(positions, radii, axis, gravity, center=(0.0, 0.0, 0.0), bins: int = 24,
                  central: float = 0.6) -> dict:
    """Dynamic angle of repose (degrees) of the free surface, the fit's relative RMS residual,
    and the surface points used."""
    if not 0.0 < central <= 1.0:
        raise ValueError(f"central = {central!r}: must be a fraction in (0, 1]")
    u, w = free_surface(positions, radii, axis, gravity, center, bins)
    middle = 0.5 * (u.min() + u.max())
    half = 0.5 * central * (u.max() - u.min())
    used = np.abs(u - middle) <= half + 1e-12
    if used.sum() < 3:
        raise ValueError(f"only {int(used.sum())} surface points in the central {central:.0%} of the bed")
    slope, intercept = np.polyfit(u[used], w[used], 1)
    residual = w[used] - (slope * u[used] + intercept)
    chord = (u[used].max() - u[used].min()) * np.sqrt(1.0 + slope * slope)
    return dict(angle=float(np.degrees(np.arctan(slope))), relative_residual=float(np.sqrt(np.mean(residual**2)) / chord),
                slope=float(slope), intercept=float(intercept), u=u[used], w=w[used])


def surface_bend(positions, radii, axis, gravity, center=(0.0, 0.0, 0.0), bins: int = 24, central: float = 0.8) -> float:
    """How much steeper (degrees) the free surface is at its upper end than at its lower end: the
    slopes of a parabola through the surface points of the central ``central`` fraction, taken at
    that span's two ends. About 0 for a flat (rolling) surface; a cascading bed's surface bends
    into a kidney (steep shoulder, flat toe), tens of degrees."""
    u, w = free_surface(positions, radii, axis, gravity, center, bins)
    middle, half = 0.5 * (u.min() + u.max()), 0.5 * central * (u.max() - u.min())
    used = np.abs(u - middle) <= half + 1e-12
    if used.sum() < 4:
        return float("nan")
    a, b, _ = np.polyfit(u[used], w[used], 2)
    low, high = u[used].min(), u[used].max()
    slope_low, slope_high = 2.0 * a * low + b, 2.0 * a * high + b
    mean_slope = a * (low + high) + b  # the chord's direction tells which end is the upper one
    upper, lower = (slope_high, slope_low) if mean_slope >= 0.0 else (-slope_low, -slope_high)
    return float(np.degrees(np.arctan(upper) - np.arctan(lower)))
