"""Flow regimes of a rotating drum: active layer, free flight, grains carried round the wall.

Measures of one snapshot (positions, velocities, contact counts) in the drum's transverse plane:
u along ``side`` and w up (``warpdem.analysis.surface.transverse_frame``), the drum turning at omega
(rad/s, about ``axis``, sign as for ``Simulation.set_wall_motion``). Documented choices:

* co-rotating: |v - omega x (x - c)| < ``CO_ROTATING_TOLERANCE`` |omega| R, i.e. moving as the
  drum would carry it, within a tenth of the wall speed;
* carried share: grains that co-rotate *above the axis* (w > 0), over all grains. A bed of fill
  below one half lies below the axis when it rolls, so ~0; a centrifuged ring has about half
  its grains above the axis, ~0.5; cataracting grains are carried above the axis by the wall
  before they are thrown, a few per cent;
* free-flight share: grains with no contact at all, over all grains (in a flowing layer of
  elastic grains a few per cent bounce free at any instant, whatever the regime);
* thrown share: grains in free flight more than ``THROWN_HEIGHT`` diameters above the bed's fitted
  surface line, over all grains: grains the wall has flung clear of the bed (cataracting);
* the bed: grains that are neither in free flight nor carried; its free surface gives the angle
  (``surface_angle``) and the bend (``surface_bend``);
* active layer: in the middle of the surface (``band`` of its chord), grains binned by depth below
  the fitted surface line (bins one mean diameter thick); the downhill speed of each bin's grains
  is averaged; the layer ends where that mean crosses zero (interpolated between bin means at
  their mean depths), because below it the passive bed moves uphill with the drum;
* surface speed: that downhill speed in the top bin.

A run's regime (``classify_regime``) follows from time averages of these over many snapshots,
with the thresholds of ``REGIME_RULES`` (tuned on nothing but their meaning; the sweep of
``tools/drum_regimes.py`` shows where each one falls).
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.analysis.surface import surface_angle, surface_bend, transverse_frame

CO_ROTATING_TOLERANCE = 0.1
"""Relative speed (of the wall speed |omega| R) within which a grain moves with the drum."""
THROWN_HEIGHT = 2.0
"""Height above the bed's surface line, in mean grain diameters, beyond which a grain in free
flight counts as thrown (saltating grains of a flowing layer stay within about one)."""

REGIME_RULES = dict(
    centrifuging_carried_share=0.3,
    cataracting_thrown_share=0.01,
    slumping_flowing_fraction=0.8,
    cascading_bend_degrees=10.0,
    flowing_surface_speed=0.5,
)
"""Thresholds of ``classify_regime``: carried share for centrifuging (most of the ring co-rotates),
thrown share for cataracting (grains flung clear of the bed), the fraction of snapshots in
which the surface flows below which the bed slumps (it stands still between avalanches), the
surface bend for cascading (a kidney-shaped surface), and the surface speed, in wall speeds
|omega| R, above which a snapshot's surface counts as flowing."""

REGIMES = ("slumping", "rolling", "cascading", "cataracting", "centrifuging")

MELLMANN_FROUDE_RANGES = dict(slipping=(0.0, 1e-4), slumping=(1e-5, 1e-3), rolling=(1e-4, 1e-2),
                              cascading=(1e-3, 1e-1), cataracting=(0.1, 1.0), centrifuging=(1.0, math.inf))
"""Froude ranges of the transverse-motion forms, Mellmann (2001), Powder Technol. 118, 251-270,
as usually reproduced (``shared/docs/reference-formulas.md``; they overlap, and the transitions
also depend on fill and friction)."""


def mellmann_regimes(froude: float) -> list[str]:
    """The forms of motion whose Mellmann range holds ``froude``."""
    return [name for name, (low, high) in MELLMANN_FROUDE_RANGES.items() if low <= froude < high]


def _plane(vectors, axis, gravity) -> tuple[np.ndarray, np.ndarray]:
    side, up = transverse_frame(axis, gravity)
    vectors = np.asarray(vectors, dtype=np.float64)
    return vectors @ side, vectors @ up


def co_rotating(positions, velocities, center, axis, omega: float, drum_radius: float) -> np.ndarray:
    """Which grains move with the drum (see the module notes), bool (N,)."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    relative = np.asarray(positions, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    rigid = np.cross(omega * axis, relative)
    slip = np.linalg.norm(np.asarray(velocities, dtype=np.float64) - rigid, axis=1)
    return slip < CO_ROTATING_TOLERANCE * abs(omega) * drum_radius


def active_layer(positions, velocities, radii, axis, gravity, center=(0.0, 0.0, 0.0), bins: int = 24,
                 central: float = 0.6, band: float = 0.5) -> dict:
    """Active-layer thickness (m; 0 when the surface does not flow, NaN when no bin moves uphill),
    the surface speed (m/s, downhill positive), the depth profile (bin mean depths, mean downhill
    speeds) and the surface fit, for a bed of grains (see the module notes)."""
    radii = np.asarray(radii, dtype=np.float64)
    fit = surface_angle(positions, radii, axis, gravity, center, bins, central)
    slope, intercept = fit["slope"], fit["intercept"]
    norm = math.hypot(1.0, slope)
    along_u, along_w = 1.0 / norm, slope / norm  # up the slope when slope > 0
    downhill = -1.0 if slope >= 0.0 else 1.0
    u, w = _plane(np.asarray(positions, dtype=np.float64) - np.asarray(center, dtype=np.float64), axis, gravity)
    vu, vw = _plane(velocities, axis, gravity)
    depth = ((slope * u + intercept) - w) / norm
    along = u * along_u + w * along_w
    surface_along = fit["u"] * along_u + fit["w"] * along_w
    middle, chord = 0.5 * (surface_along.min() + surface_along.max()), surface_along.max() - surface_along.min()
    speed = downhill * (vu * along_u + vw * along_w)
    chosen = (np.abs(along - middle) <= 0.5 * band * chord) & (depth >= 0.0)
    width = 2.0 * radii.mean()
    index = np.floor(depth[chosen] / width).astype(int)
    depths, speeds = [], []
    for k in range(index.max() + 1 if index.size else 0):
        members = index == k
        if members.sum() < 3:
            break  # the bed ends (or too few grains to average)
        depths.append(depth[chosen][members].mean())
        speeds.append(speed[chosen][members].mean())
    depths, speeds = np.array(depths), np.array(speeds)
    thickness = math.nan
    if speeds.size:
        if speeds[0] <= 0.0:
            thickness = 0.0
        else:
            below = np.flatnonzero(speeds <= 0.0)
            if below.size:
                k = below[0]
                d0, d1, s0, s1 = depths[k - 1], depths[k], speeds[k - 1], speeds[k]
                thickness = float(d0 + (d1 - d0) * s0 / (s0 - s1))
    return dict(thickness=thickness, surface_speed=float(speeds[0]) if speeds.size else math.nan,
                profile_depth=depths, profile_speed=speeds, angle=fit["angle"], slope=slope, intercept=intercept)


def snapshot_measures(positions, velocities, radii, contact_counts, axis, gravity, center, omega: float,
                      drum_radius: float) -> dict:
    """Every measure of one snapshot: shares (carried, free flight), and of the bed the angle
    (degrees), bend (degrees), active-layer thickness (m) and surface speed (m/s); the bed's
    measures are NaN when less than a fifth of the grains form it."""
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    u, height = _plane(positions - np.asarray(center, dtype=np.float64), axis, gravity)
    moving_with_drum = co_rotating(positions, velocities, center, axis, omega, drum_radius)
    carried = moving_with_drum & (height > 0.0)
    flying = np.asarray(contact_counts) == 0
    bed = ~(carried | flying)
    measures = dict(carried_share=float(carried.sum() / n), free_flight_share=float(flying.sum() / n),
                    bed_share=float(bed.sum() / n), thrown_share=math.nan, angle=math.nan, bend=math.nan,
                    thickness=math.nan, surface_speed=math.nan)
    if bed.sum() >= max(20, n // 5):
        radii = np.asarray(radii, dtype=np.float64)
        try:
            layer = active_layer(positions[bed], np.asarray(velocities)[bed], radii[bed], axis, gravity, center)
        except ValueError:
            return measures  # too few surface points: no bed to speak of
        slope, intercept = layer["slope"], layer["intercept"]
        above_surface = (height - (slope * u + intercept)) / math.hypot(1.0, slope)
        thrown = flying & (above_surface > THROWN_HEIGHT * 2.0 * radii.mean())
        measures.update(angle=layer["angle"], thickness=layer["thickness"], surface_speed=layer["surface_speed"],
                        bend=surface_bend(positions[bed], radii[bed], axis, gravity, center),
                        thrown_share=float(thrown.sum() / n))
    return measures


def summarize(snapshots: list[dict], omega: float, drum_radius: float) -> dict:
    """Time averages (NaN-aware) of a run's snapshots, with the fraction of snapshots whose
    surface flows (surface speed above ``flowing_surface_speed`` wall speeds)."""
    def mean(key):
        values = np.array([s[key] for s in snapshots], dtype=np.float64)
        return float(np.nanmean(values)) if np.isfinite(values).any() else math.nan

    def spread(key):
        values = np.array([s[key] for s in snapshots], dtype=np.float64)
        return float(np.nanstd(values)) if np.isfinite(values).any() else math.nan

    speeds = np.array([s["surface_speed"] for s in snapshots], dtype=np.float64)
    known = np.isfinite(speeds)
    flowing = speeds[known] > REGIME_RULES["flowing_surface_speed"] * abs(omega) * drum_radius
    summary = {key: mean(key) for key in ("carried_share", "free_flight_share", "thrown_share", "bed_share", "angle",
                                          "bend", "thickness", "surface_speed")}
    summary.update(angle_std=spread("angle"), thickness_std=spread("thickness"),
                   flowing_fraction=float(flowing.mean()) if known.any() else math.nan, snapshots=len(snapshots))
    return summary


def classify_regime(summary: dict) -> str:
    """Slumping, rolling, cascading, cataracting or centrifuging from a run's ``summarize``
    (rules in order, thresholds ``REGIME_RULES``)."""
    rules = REGIME_RULES
    if summary["carried_share"] >= rules["centrifuging_carried_share"]:
        return "centrifuging"
    if summary["thrown_share"] >= rules["cataracting_thrown_share"]:
        return "cataracting"
    if not summary["flowing_fraction"] >= rules["slumping_flowing_fraction"]:
        return "slumping"
    if summary["bend"] >= rules["cascading_bend_degrees"]:
        return "cascading"
    return "rolling"
