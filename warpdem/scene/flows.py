"""[[inflows]] and [[outflows]] of a scene file (and ``SceneBuilder.add_inflow`` / ``add_outflow``),
checked here; the engine's side is ``warpdem.engine.flows``.

    [[inflows]]                 # the feed chute of a kiln
    name = "feed"
    shape = "disc"              # or "box" with low = [...], high = [...]
    center = [0.0, -0.12, 0.0]  # m
    normal = [0.0, 1.0, 0.0]
    radius = 0.02               # m
    mass_rate = 0.01            # kg/s (or number_rate, grains/s)
    velocity = [0.0, 0.05, 0.0] # m/s
    start = 0.0                 # s (optional), stop (optional)
    species = ["small"]         # drum species fed (default: all, in the drum's fractions)

    [[outflows]]
    name = "discharge"
    type = "plane"              # "plane" (point, normal: out of the domain), "box" (low, high),
    point = [0.0, 0.12, 0.0]    #   "below" (point: grains falling below it along gravity)
    normal = [0.0, 1.0, 0.0]

A drum with ``ends = "open"`` gets its discharge outlet itself (the plane across its lower end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.errors import SceneError
from warpdem.scene import validate as schema

INFLOW_KEYS = ("name", "shape", "low", "high", "center", "normal", "radius", "mass_rate", "number_rate", "velocity",
               "start", "stop", "species", "seed")
OUTFLOW_KEYS = ("name", "type", "point", "normal", "low", "high")
INFLOW_SHAPES = ("box", "disc")
OUTFLOW_TYPES = ("plane", "box", "below")


def disc_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane of a disc with this unit normal."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


@dataclass
class InflowSpec:
    name: str
    shape: str
    mass_rate: float | None
    number_rate: float | None
    velocity: np.ndarray
    start: float
    stop: float
    species: list
    """Drum species indices fed."""
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    center: np.ndarray | None = None
    normal: np.ndarray | None = None
    radius: float = 0.0
    seed: int = 0

    def corners(self) -> np.ndarray:
        """Points that bound the region (its box's corners, or its disc's rim samples), m."""
        if self.shape == "box":
            return np.array([[x, y, z] for x in (self.low[0], self.high[0]) for y in (self.low[1], self.high[1])
                             for z in (self.low[2], self.high[2])])
        u, v = disc_axes(self.normal)
        angles = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
        return self.center + self.radius * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)


@dataclass
class OutflowSpec:
    name: str
    kind: str
    point: np.ndarray
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    high: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def beyond(self, points: np.ndarray) -> np.ndarray:
        """Which points (k, 3) this outlet would take."""
        points = np.asarray(points).reshape(-1, 3)
        if self.kind == "plane":
            return (points - self.point) @ self.direction > 0.0
        if self.kind == "below":
            return (points - self.point) @ self.direction < 0.0
        return np.all((points >= self.point) & (points <= self.high), axis=1)


def parse_inflow(entry: dict, where: str, species_names: list[str], seed: int) -> InflowSpec:
    if not isinstance(entry, dict):
        raise SceneError("must be a table", key=where)
    schema.check_keys(entry, INFLOW_KEYS, required=("shape",), where=where)
    shape = schema.string(entry["shape"], f"{where}.shape", INFLOW_SHAPES)
    rates = [k for k in ("mass_rate", "number_rate") if k in entry]
    if len(rates) != 1:
        raise SceneError("give the feed as one of mass_rate (kg/s) or number_rate (grains/s)",
                         key=f"{where}.mass_rate | number_rate")
    rate = schema.number(entry[rates[0]], f"{where}.{rates[0]}", low=0.0, low_open=True,
                         allowed="a number > 0 (kg/s)" if rates[0] == "mass_rate" else "a number > 0 (grains/s)")
    start = schema.non_negative(entry.get("start", 0.0), f"{where}.start", "s")
    stop = schema.number(entry.get("stop", math.inf), f"{where}.stop", low=0.0, allowed="a time in s") \
        if "stop" in entry else math.inf
    if stop <= start:
        raise SceneError(f"{stop:g} s is not after start = {start:g} s", key=f"{where}.stop")
    names = entry.get("species", species_names)
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise SceneError("must be a list of [[drum.species]] names", key=f"{where}.species")
    unknown = [n for n in names if n not in species_names]
    if unknown:
        raise SceneError(f"{unknown[0]!r} is no drum species: the drum has {', '.join(map(repr, species_names))}",
                         key=f"{where}.species")
    spec = InflowSpec(name=schema.string(entry.get("name", where), f"{where}.name"), shape=shape,
                      mass_rate=rate if rates[0] == "mass_rate" else None,
                      number_rate=rate if rates[0] == "number_rate" else None,
                      velocity=schema.vec3(entry.get("velocity", [0.0, 0.0, 0.0]), f"{where}.velocity", "m/s"),
                      start=start, stop=stop, species=[species_names.index(n) for n in names],
                      seed=schema.integer(entry.get("seed", seed), f"{where}.seed", low=0, allowed="an integer >= 0"))
    if shape == "box":
        for key in ("low", "high"):
            if key not in entry:
                raise SceneError("missing (required for a box): low and high corners, m", key=f"{where}.{key}")
        spec.low, spec.high = schema.vec3(entry["low"], f"{where}.low", "m"), schema.vec3(entry["high"],
                                                                                           f"{where}.high", "m")
        if not np.all(spec.high > spec.low):
            raise SceneError(f"{spec.high.tolist()} is not above low = {spec.low.tolist()} on every axis",
                             key=f"{where}.high")
    else:
        for key in ("center", "normal", "radius"):
            if key not in entry:
                raise SceneError("missing (required for a disc): center, normal and radius", key=f"{where}.{key}")
        spec.center = schema.vec3(entry["center"], f"{where}.center", "m")
        spec.normal = schema.unit_vector(entry["normal"], f"{where}.normal")
        spec.radius = schema.positive(entry["radius"], f"{where}.radius", "m")
    return spec


def parse_outflow(entry: dict, where: str, gravity: np.ndarray) -> OutflowSpec:
    if not isinstance(entry, dict):
        raise SceneError("must be a table", key=where)
    schema.check_keys(entry, OUTFLOW_KEYS, required=("type",), where=where)
    kind = schema.string(entry["type"], f"{where}.type", OUTFLOW_TYPES)
    name = schema.string(entry.get("name", where), f"{where}.name")
    needs = dict(plane=("point", "normal"), box=("low", "high"), below=("point",))[kind]
    for key in needs:
        if key not in entry:
            raise SceneError(f"missing (required for type = {kind!r}): {' and '.join(needs)}", key=f"{where}.{key}")
    if kind == "plane":
        return OutflowSpec(name, kind, schema.vec3(entry["point"], f"{where}.point", "m"),
                           schema.unit_vector(entry["normal"], f"{where}.normal"))
    if kind == "box":
        low, high = schema.vec3(entry["low"], f"{where}.low", "m"), schema.vec3(entry["high"], f"{where}.high", "m")
        if not np.all(high > low):
            raise SceneError(f"{high.tolist()} is not above low = {low.tolist()} on every axis", key=f"{where}.high")
        return OutflowSpec(name, kind, low, high=high)
    g = np.linalg.norm(gravity)
    if g == 0.0:
        raise SceneError("a level outlet needs gravity (it removes grains below a height)", key=f"{where}.type")
    return OutflowSpec(name, kind, schema.vec3(entry["point"], f"{where}.point", "m"), -gravity / g)


def check_flows(builder, where_in: list[str], where_out: list[str]) -> None:
    """Refuse an inflow whose region (its grains' full size) is not inside the drum, or that an
    outlet would take at once."""
    drum = builder.drum
    r_max = max((s.diameter / 2.0 for s in drum.spec.species), default=0.0) if drum is not None else 0.0
    for inflow, where in zip(builder.inflows, where_in):
        points = inflow.corners()
        if drum is not None:
            spec = drum.spec
            offset = points - spec.center
            along = offset @ spec.axis
            radial = np.linalg.norm(offset - np.outer(along, spec.axis), axis=1)
            if np.any(radial > spec.radius - r_max) or np.any(np.abs(along) > 0.5 * spec.length - r_max):
                raise SceneError(f"the region of inflow '{inflow.name}' reaches outside the drum (radius "
                                 f"{spec.radius:g} m, length {spec.length:g} m about {spec.center.tolist()}): its "
                                 f"grains (radius up to {r_max:g} m) must enter wholly inside", key=where)
        for outflow in builder.outflows:
            if np.any(outflow.beyond(points)):
                raise SceneError(f"the region of inflow '{inflow.name}' overlaps outflow '{outflow.name}': its grains "
                                 "would be taken out as they enter", key=where)
    if builder.inflows and not builder.outflows:
        pass  # (a filling: allowed, max_particles bounds it)
