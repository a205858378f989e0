"""Mixing of a two-species bed: the Lacey index and the radial segregation profile.

Lacey (1954), "Developments in the theory of particle mixing", J. Appl. Chem. 4, 257:

    M = (S0^2 - S^2) / (S0^2 - SR^2)

with p the overall number fraction of the tracer species, S0^2 = p (1 - p) the variance of a fully
segregated bed (every sample all one species), SR^2 = p (1 - p) / n the variance of a random
mixture sampled n grains at a time (n: the mean grains per sample), and S^2 = sum_k w_k (c_k - p)^2
the measured variance of the sample concentrations c_k, weighted by w_k = N_k / N. M = 0 fully
segregated, M = 1 random.

Samples (documented choice): square cells of the drum's cross-section (the transverse plane),
each spanning the whole (periodic) length, ``cell`` wide (default 3 largest diameters); cells
holding fewer than ``min_grains`` grains (default 5) are left out, since their concentration is
mostly sampling noise. Fine cells push M down (a finite mixture looks segregated grain by grain),
coarse cells up; report the cell size with the index.
"""

from __future__ import annotations

import numpy as np


def transverse_coordinates(positions, axis, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(N, 2) coordinates of the positions in the plane through ``center`` normal to ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    first = np.cross(axis, helper)
    first /= np.linalg.norm(first)
    second = np.cross(axis, first)
    relative = np.asarray(positions, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    return np.stack([relative @ first, relative @ second], axis=1)


def lacey_index(positions, is_tracer, axis, cell: float, center=(0.0, 0.0, 0.0), min_grains: int = 5) -> dict:
    """Lacey's mixing index of the tracer grains (``is_tracer`` True) in transverse cells of width
    ``cell`` (m). Returns M with p, n (mean grains per counted cell), the variances and the
    number of cells counted."""
    tracer = np.asarray(is_tracer, dtype=bool)
    plane = transverse_coordinates(positions, axis, center)
    keys = np.floor(plane / float(cell)).astype(np.int64)
    _, cell_of = np.unique(keys, axis=0, return_inverse=True)
    cell_of = cell_of.reshape(-1)
    grains = np.bincount(cell_of)
    tracers = np.bincount(cell_of, weights=tracer.astype(np.float64), minlength=grains.size)
    counted = grains >= min_grains
    if counted.sum() < 2:
        raise ValueError(f"only {int(counted.sum())} cells of width {cell:g} m hold >= {min_grains} grains")
    n_k, t_k = grains[counted].astype(np.float64), tracers[counted]
    p = t_k.sum() / n_k.sum()
    if p <= 0.0 or p >= 1.0:
        raise ValueError("the counted cells hold only one species")
    concentration = t_k / n_k
    weights = n_k / n_k.sum()
    variance = float(np.sum(weights * (concentration - p) ** 2))
    segregated = p * (1.0 - p)
    n_mean = float(n_k.mean())
    random = segregated / n_mean
    return dict(index=(segregated - variance) / (segregated - random), fraction=float(p), grains_per_cell=n_mean,
                variance=variance, segregated_variance=segregated, random_variance=random, cells=int(counted.sum()))


def radial_profile(positions, is_tracer, axis, bins: int = 8, center=None) -> dict:
    """Tracer fraction against the distance from the bed's centroid in the transverse plane (the
    classic radial-segregation core: small grains gather at the centre of the circulation).
    ``center`` defaults to the bed's centroid. Returns bin edges (m), fractions and counts."""
    plane = transverse_coordinates(positions, axis)
    origin = plane.mean(axis=0) if center is None else transverse_coordinates([center], axis)[0]
    distance = np.linalg.norm(plane - origin, axis=1)
    edges = np.linspace(0.0, distance.max() * (1.0 + 1e-9), bins + 1)
    which = np.clip(np.digitize(distance, edges) - 1, 0, bins - 1)
    counts = np.bincount(which, minlength=bins)
    tracers = np.bincount(which, weights=np.asarray(is_tracer, dtype=np.float64), minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(counts > 0, tracers / np.maximum(counts, 1), np.nan)
    return dict(edges=edges, fraction=fraction, counts=counts)
