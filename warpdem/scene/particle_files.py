"""Grains read from files: ``[[particles]] file = "bed.csv"`` and ``simulation.initial_state``.

CSV (``read_particle_csv``): one grain per row, SI units. A header row names the columns, any
of ``x, y, z, radius`` (required), ``vx, vy, vz`` and ``wx, wy, wz`` (each three together or
none), ``material`` (a material name); without a header the rows hold 4 (x, y, z, radius), 7
(and the velocity) or 10 (and the angular velocity) numbers. Lines starting with ``#`` and
blank lines are skipped.

State (``read_state``): a ``state.npz`` of an earlier run (``warpdem.io.STATE_ARRAYS``): the
grains' positions, velocities, angular velocities, orientations, radii and materials (by name
when the file has ``material_names``, else by index into the scene's materials), their stable
ids (the new run keeps their order), the drum species if the run had one, and the contacts'
tangential springs (``contact_pairs``, ``contact_springs``) so that a settled bed restarts with
its friction loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from warpdem.io.inputs import read_csv_rows, read_npz
from warpdem.scene import validate as schema
from warpdem.errors import SceneError

CSV_COLUMNS = ("x", "y", "z", "radius", "vx", "vy", "vz", "wx", "wy", "wz", "material")
_GROUPS = (("x", "y", "z"), ("vx", "vy", "vz"), ("wx", "wy", "wz"))


@dataclass
class Grains:
    """Grains read from a file (host arrays, SI units, float64)."""

    position: np.ndarray
    radius: np.ndarray
    material: list
    """Material name of each grain (None where the file names none: the entry's default)."""
    velocity: np.ndarray
    angular_velocity: np.ndarray
    orientation: np.ndarray | None = None
    """(N, 4) quaternions (x, y, z, w), or None (identity)."""
    species: np.ndarray | None = None
    contact_pairs: np.ndarray | None = None
    """(K, 2) int64: a grain's index in this file and its partner's (>= 0) or a wall key (< 0)."""
    contact_springs: np.ndarray | None = None
    """(K, 3) float64 springs xi seen from the first of each pair, m."""
    extra: dict = field(default_factory=dict)

    @property
    def count(self) -> int:
        return len(self.radius)


def _number(cell: str, name: str, line: int, key: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise SceneError(f"{name} of line {line} must be a number, got {cell!r}", key=key) from None
    if not math.isfinite(value):
        raise SceneError(f"{name} of line {line} must be finite, got {cell!r}", key=key)
    return value


def read_particle_csv(path, key: str) -> Grains:
    """Grains of a CSV file (see the module docstring); errors name the file, the line and the column."""
    path = Path(path)
    rows = []
    header = None
    for number, cells in read_csv_rows(path, what="particle file (CSV text)", key=key):
        if header is None and not rows:
            try:
                [float(c) for c in cells]
            except ValueError:
                unknown = [c for c in cells if c not in CSV_COLUMNS]
                if unknown:
                    raise SceneError(f"{path.name} line {number}: unknown column {unknown[0]!r}"
                                     f"{schema.suggestion(unknown[0], CSV_COLUMNS)}; columns: {', '.join(CSV_COLUMNS)}",
                                     key=key) from None
                for group in _GROUPS:
                    present = [c for c in group if c in cells]
                    if present and len(present) != 3 or (group[0] == "x" and len(present) != 3):
                        raise SceneError(f"{path.name} line {number}: columns {', '.join(group)} come together "
                                         f"({'required' if group[0] == 'x' else 'or none'})", key=key)
                if "radius" not in cells:
                    raise SceneError(f"{path.name} line {number}: the radius column is required", key=key)
                if len(set(cells)) != len(cells):
                    raise SceneError(f"{path.name} line {number}: a column is named twice", key=key)
                header = cells
                continue
        if header is None:
            if len(cells) not in (4, 7, 10):
                raise SceneError(f"{path.name} line {number}: expected 4 (x, y, z, radius), 7 (and vx, vy, vz) or 10 "
                                 f"(and wx, wy, wz) numbers, or a header row naming the columns; got {len(cells)}",
                                 key=key)
            header = list(CSV_COLUMNS[: len(cells)])
        if len(cells) != len(header):
            raise SceneError(f"{path.name} line {number}: {len(cells)} columns, the header has {len(header)}", key=key)
        rows.append((number, cells))
    if not rows:
        raise SceneError(f"{path.name} holds no grains", key=key)
    columns = {name: [cells[k] for _, cells in rows] for k, name in enumerate(header)}
    lines = [number for number, _ in rows]

    def numbers(name):
        return np.array([_number(c, name, line, key) for c, line in zip(columns[name], lines)], dtype=np.float64)

    def vectors(names):
        if names[0] not in columns:
            return np.zeros((len(rows), 3))
        return np.stack([numbers(n) for n in names], axis=1)

    radius = numbers("radius")
    bad = np.flatnonzero(~(radius > 0.0))
    if bad.size:
        raise SceneError(f"{path.name} line {lines[bad[0]]}: radius must be > 0 m, got {radius[bad[0]]:g}", key=key)
    materials = columns.get("material", [None] * len(rows))
    return Grains(position=vectors(_GROUPS[0]), radius=radius, material=list(materials), velocity=vectors(_GROUPS[1]),
                  angular_velocity=vectors(_GROUPS[2]), extra=dict(lines=lines, columns=list(header)))


def read_state(path, key: str, material_names: list[str]) -> Grains:
    """Grains of an earlier run's state.npz, their materials mapped onto the scene's by name."""
    path = Path(path)
    try:
        return _read_state(path, key, material_names)
    except (ValueError, TypeError, IndexError) as error:
        if isinstance(error, SceneError):
            raise
        raise SceneError(f"{path}: arrays of the wrong kind or shape for a warpdem state.npz ({error})",
                         key=key) from None


def _read_state(path: Path, key: str, material_names: list[str]) -> Grains:
    arrays = read_npz(path, what="state file (a state.npz written by warpdem run)", key=key)
    for name in ("position", "radius", "material"):
        if name not in arrays:
            raise SceneError(f"{path.name} has no {name!r} array: not a warpdem state.npz", key=key)
    position = np.asarray(arrays["position"], dtype=np.float64)
    count = len(arrays["radius"])
    if position.shape != (count, 3):
        raise SceneError(f"{path.name}: position has shape {position.shape}, expected ({count}, 3)", key=key)
    names = [str(n) for n in arrays["material_names"]] if "material_names" in arrays else None
    index = np.asarray(arrays["material"], dtype=np.int64)
    if names is not None:
        missing = sorted({names[k] for k in np.unique(index)} - set(material_names))
        if missing:
            raise SceneError(f"{path.name} holds grains of material '{missing[0]}', which this scene does not define "
                             f"(it defines {', '.join(material_names)})", key=key)
        material = [names[k] for k in index]
    else:
        if index.size and (index.min() < 0 or index.max() >= len(material_names)):
            raise SceneError(f"{path.name} holds material indices up to {int(index.max())}, the scene has "
                             f"{len(material_names)} materials", key=key)
        material = [material_names[k] for k in index]
    order = np.argsort(arrays["id"], kind="stable") if "id" in arrays else np.arange(count)

    def optional(name, shape):
        if name not in arrays:
            return None
        value = np.asarray(arrays[name], dtype=np.float64)
        if value.shape != shape:
            raise SceneError(f"{path.name}: {name} has shape {value.shape}, expected {shape}", key=key)
        return value[order]

    grains = Grains(position=position[order], radius=np.asarray(arrays["radius"], np.float64)[order],
                    material=[material[k] for k in order],
                    velocity=optional("velocity", (count, 3)) if "velocity" in arrays else np.zeros((count, 3)),
                    angular_velocity=optional("angular_velocity", (count, 3)) if "angular_velocity" in arrays
                    else np.zeros((count, 3)),
                    orientation=optional("orientation", (count, 4)),
                    species=np.asarray(arrays["species"])[order] if "species" in arrays else None)
    if "contact_pairs" in arrays and "contact_springs" in arrays:
        ids = np.asarray(arrays["id"], dtype=np.int64) if "id" in arrays else np.arange(count)
        position_of = np.full(int(ids.max(initial=0)) + 1, -1, dtype=np.int64)
        position_of[ids[order]] = np.arange(count)
        pairs = np.asarray(arrays["contact_pairs"], dtype=np.int64).reshape(-1, 2)
        springs = np.asarray(arrays["contact_springs"], dtype=np.float64).reshape(-1, 3)
        if len(pairs) != len(springs) or (len(pairs) and (pairs[:, 0].min() < 0 or pairs[:, 0].max() > ids.max())):
            raise SceneError(f"{path.name}: contact_pairs and contact_springs do not match its grains", key=key)
        first = position_of[pairs[:, 0]]
        second = np.where(pairs[:, 1] >= 0, position_of[np.maximum(pairs[:, 1], 0)], pairs[:, 1])
        grains.contact_pairs = np.stack([first, second], axis=1)
        grains.contact_springs = springs
    return grains
