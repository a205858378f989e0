"""Rotating drums as in the seed: a packed bed on an orthogonal grid inside a cylinder of
kinematic wall spheres (or a smooth cylinder), periodic along the axis or closed by end caps.

    spec = DrumSpec(radius=0.05, length=0.02, species=[Species("glass", 0.004, 1.0, "glass")],
                    material="steel", fill_fraction=0.3, rpm=10)
    layout = builder.add_drum(spec)

DrumSpec and Species check their values themselves (keys as in a scene file's [drum], which adds
the ``drum.`` prefix), so that a script and a scene file refuse the same values with the same
messages.

Particle numbers. The bed fills ``fill_fraction`` of the cross-section, A = f pi R^2 (R the
inner radius of the drum), over the drum length L, at the solid ``packing_fraction`` phi of a
settled bed, so the grains' total volume is V_s = phi A L. This is the seed's
n_i = f w_i A / (pi d_i^2 / 4) (areas of a 2-D bed) carried to three dimensions:

* ``fraction_basis = "number"``: w_i are number fractions, N = V_s / sum_i w_i (pi d_i^3 / 6),
  n_i = w_i N (the seed's Figure 3: two sizes "at equal number concentrations" is w = 0.5, 0.5);
* ``"volume"``: w_i are fractions of the solid volume, n_i = w_i V_s / (pi d_i^3 / 6) (the
  seed's formula as written, with a volume per grain for the area per grain);
* ``"mass"``: w_i are mass fractions, n_i = w_i M / (rho_i pi d_i^3 / 6) with M such that the
  volumes add up to V_s.

Each n_i is rounded to the nearest integer (at least 1).

Placement (the seed): an orthogonal grid of pitch equal to the largest diameter, in the drum's
own frame (axis, and two directions across it, one of them "up" against gravity), keeping the
cells whose sphere of the largest size lies wholly inside the drum; the lowest cells (against
gravity) take the grains, their species shuffled with the seed so the bed starts mixed, and
every grain gets a random velocity of magnitude ``initial_speed`` in a random direction.

Wall spheres. Rings of spheres of radius r_w with centres on the circle of radius R + r_w (so
that the wall's inner envelope is the drum radius R), touching or overlapping their neighbours
around the ring and along the axis (pitches a, b <= 2 r_w). The widest gap is at the middle of
four neighbours: a grain passes it only if its radius is below sqrt(a^2 + b^2) / 2 - r_w, which
must be smaller than the smallest grain radius (r_w < 2.41 r_min for touching spheres); the
builder refuses anything else. They rotate rigidly with the drum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from warpdem.scene import validate as schema
from warpdem.errors import SceneError

WALL_KINDS = ("spheres", "cylinder", "mesh")
"""``mesh``: a triangle mesh turning with the drum: ``wall_file`` (STL/OBJ, placed as given), or a
tube of ``wall_facets`` flat facets, its vertices on the radius."""
END_KINDS = ("periodic", "walls", "open")
"""``open``: a kiln's ends, the feed end (at center - L/2 axis) closed by a plane, the discharge
end (center + L/2 axis) open, its plane the outlet."""
FRACTION_BASES = ("number", "volume", "mass")
DEFAULT_PACKING_FRACTION = 0.6
"""Solid fraction of a settled random bed of spheres (random loose to close packing: 0.55-0.64)."""

NAMED_COLORS = {
    "red": (0.85, 0.15, 0.15), "blue": (0.15, 0.35, 0.85), "green": (0.2, 0.7, 0.3), "yellow": (0.95, 0.85, 0.2),
    "orange": (0.95, 0.55, 0.1), "white": (0.95, 0.95, 0.95), "gray": (0.5, 0.5, 0.5), "grey": (0.5, 0.5, 0.5),
    "black": (0.08, 0.08, 0.08), "purple": (0.55, 0.25, 0.7), "cyan": (0.2, 0.8, 0.85), "brown": (0.55, 0.35, 0.2),
}
DEFAULT_COLORS = ("orange", "blue", "green", "red", "purple", "yellow")


def parse_color(value, key: str) -> tuple[float, float, float]:
    """A colour as [r, g, b] in 0..1, "#rrggbb" or a name (NAMED_COLORS)."""
    if isinstance(value, str):
        text = value.strip().lower()
        if text in NAMED_COLORS:
            return NAMED_COLORS[text]
        if len(text) == 7 and text.startswith("#"):
            try:
                return tuple(int(text[k:k + 2], 16) / 255.0 for k in (1, 3, 5))
            except ValueError:
                pass
        raise SceneError(f"{value!r} is not a colour: give [r, g, b] in 0..1, \"#rrggbb\" or one of "
                         f"{', '.join(NAMED_COLORS)}", key=key)
    rgb = schema.vec3(value, key)
    if np.any(rgb < 0.0) or np.any(rgb > 1.0):
        raise SceneError(f"{list(rgb)} is not allowed: components in 0..1", key=key)
    return tuple(float(c) for c in rgb)


@dataclass
class Species:
    """One size class of grains."""

    name: str
    diameter: float
    """m."""
    fraction: float = 1.0
    """Share of the bed by ``DrumSpec.fraction_basis`` (normalised over the species)."""
    material: str = ""
    color: tuple | str = (0.85, 0.5, 0.1)
    """Display colour (r, g, b) in 0..1, or a name of ``NAMED_COLORS``."""

    def __post_init__(self):
        self.name = schema.string(self.name, "name")
        self.diameter = schema.positive(self.diameter, "diameter", "m")
        self.fraction = schema.number(self.fraction, "fraction", low=0.0, low_open=True, allowed="a number > 0")
        self.material = schema.string(self.material, "material")
        self.color = parse_color(self.color, "color")


@dataclass
class DrumSpec:
    radius: float
    """Inner radius R of the drum (the wall's inner envelope), m."""
    length: float
    """Length L along the axis (the period for periodic ends), m."""
    species: list
    material: str
    """Wall material (also of the end caps)."""
    fill_fraction: float
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Centre of the drum (middle of its length, on the axis), m."""
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    angular_speed: float | None = None
    """Rotation rate omega (rad/s) of the rotate stages, right-handed about ``axis``; or give
    ``rpm`` (rev/min) or ``froude`` (omega^2 R / g), one of the three (none: at rest)."""
    rpm: float | None = None
    froude: float | None = None
    wall: str = "spheres"
    wall_file: str | None = None
    """With ``wall = "mesh"``: the drum's mesh file (STL/OBJ), in the scene's coordinates."""
    wall_facets: int = 200
    """With ``wall = "mesh"`` and no ``wall_file``: facets of the generated polygonal tube."""
    wall_segments: int = 1
    """With ``wall = "mesh"`` and no ``wall_file``: rings of triangles along the tube's axis."""
    wall_sphere_radius: float | None = None
    """r_w, m (default: the smallest grain radius)."""
    ends: str = "periodic"
    end_caps_rotate: bool = False
    packing_fraction: float = DEFAULT_PACKING_FRACTION
    fraction_basis: str = "number"
    initial_speed: float = 0.05
    """Magnitude of the random initial velocities, m/s."""
    seed: int = 0
    inclination: float = 0.0
    """Slope of the axis, degrees: the axis is tilted so that its feed end (center - L/2 axis)
    is higher; gravity stays as given."""
    dam_height: float = 0.0
    """m: with ``ends = "open"``, an annular dam at the discharge end, from the wall inwards by
    this height (a ring of wall spheres turning with the drum); 0: none."""
    feed_opening: float = 0.0
    """m: with ``ends = "open"``, the feed end is a ring wall (of wall spheres) with a central hole
    of this radius for the feed chute; 0: a plane."""
    lifters: dict | None = None
    """Lifters (flights) along the wall, turning with it, as one mesh wall: ``count``, ``height``
    (m, from the wall inwards), ``thickness`` (m), ``shape`` = "straight" | "L" (an L's flange,
    half the height long, points the way the drum turns), ``segments`` (triangles along the
    axis per face: a finer mesh, the same shape), ``material`` (default the drum's),
    ``made_of`` = "mesh" (default) | "spheres" (the same lifters as wall spheres of radius
    thickness / 2: ``warpdem.scene.meshes.lifter_spheres``). None: no lifters."""

    def __post_init__(self):
        self.radius = schema.positive(self.radius, "radius", "m")
        self.length = schema.positive(self.length, "length", "m")
        if not isinstance(self.species, (list, tuple)) or not self.species:
            raise SceneError("must hold at least one species (Species, or a [[drum.species]] table)", key="species")
        for k, species in enumerate(self.species):
            if not isinstance(species, Species):
                raise SceneError(f"must be a Species, got {type(species).__name__}", key=f"species[{k}]")
        self.species = list(self.species)
        self.material = schema.string(self.material, "material")
        self.fill_fraction = schema.number(self.fill_fraction, "fill_fraction", low=0.0, high=1.0, low_open=True,
                                           high_open=True, allowed="a number in (0, 1)")
        self.center = schema.vec3(self.center, "center", "m")
        self.axis = schema.unit_vector(self.axis, "axis")
        given = [k for k in ("angular_speed", "rpm", "froude") if getattr(self, k) is not None]
        if len(given) > 1:
            raise SceneError("give the rotation as either rpm or froude (= omega^2 R / g)", key="rpm | froude")
        if self.rpm is not None:
            self.rpm = schema.number(self.rpm, "rpm", allowed="a number (rev/min; sign = sense about the axis)")
        if self.froude is not None:
            self.froude = schema.number(self.froude, "froude", low=0.0, allowed="a number >= 0")
        if self.angular_speed is not None:
            self.angular_speed = schema.number(self.angular_speed, "angular_speed", allowed="a number (rad/s)")
        self.wall = schema.string(self.wall, "wall", WALL_KINDS)
        if self.wall_file is not None:
            self.wall_file = schema.string(str(self.wall_file), "wall_file")
            if self.wall != "mesh":
                raise SceneError('a wall file needs wall = "mesh"', key="wall_file")
        self.wall_facets = schema.integer(self.wall_facets, "wall_facets", low=3, allowed="an integer >= 3")
        self.wall_segments = schema.integer(self.wall_segments, "wall_segments", low=1, allowed="an integer >= 1")
        if self.wall_sphere_radius is not None:
            self.wall_sphere_radius = schema.positive(self.wall_sphere_radius, "wall_sphere_radius", "m")
        self.ends = schema.string(self.ends, "ends", END_KINDS)
        self.end_caps_rotate = schema.boolean(self.end_caps_rotate, "end_caps_rotate")
        self.packing_fraction = schema.number(self.packing_fraction, "packing_fraction", low=0.0, high=0.74,
                                              low_open=True, allowed="a number in (0, 0.74]")
        self.fraction_basis = schema.string(self.fraction_basis, "fraction_basis", FRACTION_BASES)
        self.initial_speed = schema.non_negative(self.initial_speed, "initial_speed", "m/s")
        self.seed = schema.integer(self.seed, "seed", low=0, allowed="an integer >= 0")
        self.inclination = schema.number(self.inclination, "inclination", low=0.0, high=45.0, high_open=True,
                                         allowed="degrees in [0, 45)")
        self.dam_height = schema.non_negative(self.dam_height, "dam_height", "m")
        self.feed_opening = schema.non_negative(self.feed_opening, "feed_opening", "m")
        for key in ("dam_height", "feed_opening"):
            value = getattr(self, key)
            if value > 0.0 and self.ends != "open":
                raise SceneError(f"a {key.replace('_', ' ')} needs ends = \"open\" (a kiln's ends)", key=key)
            if value >= self.radius:
                raise SceneError(f"{value:g} m is not below the drum's radius {self.radius:g} m", key=key)
        if self.lifters is not None:
            self.lifters = _checked_lifters(self.lifters, self.radius, self.material)
        if self.inclination > 0.0 and self.ends == "periodic":
            raise SceneError("an inclined drum needs ends (\"walls\" or \"open\"): a periodic slice has no slope "
                             "along its axis", key="inclination")


LIFTER_KEYS = ("count", "height", "thickness", "shape", "segments", "material", "made_of")


def _checked_lifters(table, radius: float, material: str) -> dict:
    from warpdem.scene.meshes import LIFTER_BUILDS, LIFTER_SHAPES

    if not isinstance(table, dict):
        raise SceneError("must be a table: lifters = { count = 6, height = 0.02, thickness = 0.004 }", key="lifters")
    schema.check_keys(table, LIFTER_KEYS, required=("count", "height", "thickness"), where="lifters")
    out = dict(count=schema.integer(table["count"], "lifters.count", low=1, allowed="an integer >= 1"),
               height=schema.positive(table["height"], "lifters.height", "m"),
               thickness=schema.positive(table["thickness"], "lifters.thickness", "m"),
               shape=schema.string(table.get("shape", "straight"), "lifters.shape", LIFTER_SHAPES),
               segments=schema.integer(table.get("segments", 1), "lifters.segments", low=1,
                                       allowed="an integer >= 1"),
               material=schema.string(table.get("material", material), "lifters.material"),
               made_of=schema.string(table.get("made_of", "mesh"), "lifters.made_of", LIFTER_BUILDS))
    if out["height"] >= 0.5 * radius:
        raise SceneError(f"{out['height']:g} m reaches past half the drum's radius {radius:g} m", key="lifters.height")
    reach = out["thickness"] + (0.5 * out["height"] if out["shape"] == "L" else 0.0)
    if out["count"] * reach >= 2.0 * math.pi * (radius - out["height"]):
        raise SceneError(f"{out['count']} lifters {reach:g} m wide do not fit around the drum", key="lifters.count")
    return out


@dataclass
class DrumLayout:
    """What ``build_drum`` added: wall indices and which particles belong to which species."""

    spec: DrumSpec
    rotating_walls: list
    """Walls that turn with the drum during rotate stages."""
    drum_wall: int
    first_particle: int
    species_index: np.ndarray
    """Species of each drum grain, (N,)."""
    counts: list
    wall_sphere_pitch: tuple = (0.0, 0.0)
    """(around the ring, along the axis) centre distances of neighbouring wall spheres, m."""
    wall_gap_radius: float = 0.0
    """Largest sphere radius that fits through the widest gap of the sphere wall, m."""

    @property
    def colors(self) -> list:
        return [s.color for s in self.spec.species]

    def grain_species(self, particle_count: int) -> np.ndarray:
        """The species of every grain of the scene (N,), int32: the fill's from ``species_index``;
        grains added besides the fill (a scene's [[particles]] or [[lattices]]) are one more
        species, ``OTHER_GRAINS`` (index len(spec.species))."""
        out = np.full(particle_count, len(self.spec.species), dtype=np.int32)
        fill = np.asarray(self.species_index, dtype=np.int32)
        out[self.first_particle:self.first_particle + len(fill)] = fill[: max(0, particle_count - self.first_particle)]
        return out

    def species_by_size(self, material_names: list[str], material: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """The species of grains by their material and (float32) radius (grains fed in carry no
        build index); a grain of no species is ``OTHER_GRAINS`` (index len(spec.species))."""
        out = np.full(len(material), len(self.spec.species), dtype=np.int32)
        radius32 = np.asarray(radius, dtype=np.float32)
        for k, s in enumerate(self.spec.species):
            match = (np.asarray(material) == material_names.index(s.material)) & (radius32 == np.float32(s.diameter / 2))
            out[match & (out == len(self.spec.species))] = k
        return out

    def species_of(self, state: dict, material_names: list[str], fed: bool) -> np.ndarray:
        """The species of the grains of a host state (``Simulation.particle_state``): by build
        order, or by material and size where grains are fed in (``fed``: their ids follow no block)."""
        if fed:
            return self.species_by_size(material_names, state["material"], state["radius"])
        return self.grain_species(len(state["radius"]))

    def has_other_grains(self, particle_count: int) -> bool:
        return particle_count != len(self.species_index)

    def species_names(self, particle_count: int) -> list[str]:
        names = [s.name for s in self.spec.species]
        return names + [OTHER_GRAINS] if self.has_other_grains(particle_count) else names

    def species_colors(self, particle_count: int) -> list:
        colors = self.colors
        return colors + [OTHER_GRAINS_COLOR] if self.has_other_grains(particle_count) else colors


OTHER_GRAINS = "other grains"
"""The species name of a drum scene's grains that are not from its fill."""
OTHER_GRAINS_COLOR = (0.55, 0.55, 0.55)


def drum_frame(axis: np.ndarray, gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(up, side): unit vectors across the axis, ``up`` as close to -gravity as the axis allows."""
    down = gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.array([0.0, 0.0, -1.0])
    up = -down - (-down @ axis) * axis
    if np.linalg.norm(up) < 1e-9:  # gravity along the axis: any transverse direction
        up = np.cross(axis, [1.0, 0.0, 0.0])
        if np.linalg.norm(up) < 1e-9:
            up = np.cross(axis, [0.0, 1.0, 0.0])
    up /= np.linalg.norm(up)
    return up, np.cross(up, axis)


def particle_counts(spec: DrumSpec, densities: list[float]) -> list[int]:
    """Grains of each species (see the module docstring for the formulas)."""
    w = np.array([s.fraction for s in spec.species], dtype=np.float64)
    w = w / w.sum()
    d = np.array([s.diameter for s in spec.species])
    grain_volume = math.pi * d**3 / 6.0
    solid_volume = spec.packing_fraction * spec.fill_fraction * math.pi * spec.radius**2 * spec.length
    if spec.fraction_basis == "number":
        n = w * solid_volume / float(w @ grain_volume)
    elif spec.fraction_basis == "volume":
        n = w * solid_volume / grain_volume
    else:
        rho = np.array(densities)
        total_mass = solid_volume / float((w / rho).sum())
        n = w * total_mass / (rho * grain_volume)
    return [max(1, int(round(x))) for x in n]


def grid_cells(spec: DrumSpec, gravity: np.ndarray) -> np.ndarray:
    """Centres (m) of the orthogonal grid's cells inside the drum, lowest (against gravity) first."""
    pitch = placement_pitch(spec)
    r_max = max(s.diameter for s in spec.species) / 2.0
    up, side = drum_frame(spec.axis, gravity)
    reach = spec.radius - r_max * (1.0 + 1e-6)
    count = int(math.floor(reach / pitch))
    transverse = pitch * np.arange(-count, count + 1)
    if spec.ends == "periodic":
        rows = int(math.floor(spec.length / pitch))
        along = -spec.length / 2.0 + pitch * (np.arange(rows) + 0.5)
    else:
        rows = int(math.floor((spec.length - 2 * r_max) / pitch)) + 1
        along = -spec.length / 2.0 + r_max * (1.0 + 1e-6) + pitch * np.arange(rows)
    u, s = np.meshgrid(transverse, transverse, indexing="ij")
    inside = u**2 + s**2 <= reach**2
    u, s = u[inside], s[inside]
    order = np.lexsort((s, u))  # lowest first, then across
    u, s = u[order], s[order]
    cells = (spec.center[None, None, :] + u[:, None, None] * up + s[:, None, None] * side
             + along[None, :, None] * spec.axis)
    return cells.reshape(-1, 3)


def wall_sphere_counts(spec: DrumSpec) -> tuple[int, int]:
    """(spheres per ring, rings) of a drum's sphere wall: touching neighbours around and along."""
    r_w = spec.wall_sphere_radius
    per_ring = int(math.ceil(2.0 * math.pi * (spec.radius + r_w) / (2.0 * r_w)))
    rings = int(math.ceil(spec.length / (2.0 * r_w))) + (0 if spec.ends == "periodic" else 1)
    return per_ring, rings


def placement_pitch(spec: DrumSpec) -> float:
    """The placement grid's pitch, m: the seed's (the largest diameter), a hair wider so that
    float64 rounding never overlaps."""
    return max(s.diameter for s in spec.species) * (1.0 + 1e-6)


def placement_cells(spec: DrumSpec) -> int:
    """Cells of the placement grid's square cross-section times its rows (what ``grid_cells``
    allocates before keeping the cells inside the drum)."""
    pitch = placement_pitch(spec)
    across = 2 * int(math.floor(spec.radius / pitch)) + 1
    return across * across * (int(spec.length / pitch) + 1)


def wall_sphere_rings(spec: DrumSpec, up: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, tuple, float]:
    """Centres (m) of the wall spheres, the two pitches (m) and the widest gap's passing radius (m)."""
    r_w = spec.wall_sphere_radius
    ring_radius = spec.radius + r_w
    per_ring, rings = wall_sphere_counts(spec)
    around = 2.0 * ring_radius * math.sin(math.pi / per_ring)  # chord between neighbours
    pitch = spec.length / (rings if spec.ends == "periodic" else rings - 1)
    along = -spec.length / 2.0 + pitch * np.arange(rings)
    angles = 2.0 * math.pi * np.arange(per_ring) / per_ring
    ring = ring_radius * (np.cos(angles)[:, None] * up + np.sin(angles)[:, None] * side)
    centers = (spec.center + ring[None, :, :] + along[:, None, None] * spec.axis).reshape(-1, 3)
    gap = math.hypot(around, pitch) / 2.0 - r_w
    return centers, (around, pitch), gap


def ring_wall(spec: DrumSpec, inner: float, along: float, up: np.ndarray, side: np.ndarray,
              r_w: float) -> np.ndarray:
    """Centres (m) of wall spheres of radius r_w filling the annulus from radius ``inner`` to the
    drum's wall in the cross-section at ``along`` (m from the centre along the axis): rings
    1.8 r_w apart, spheres 1.8 r_w apart around each (the gaps a grain of radius 0.27 r_w
    passes, smaller than any grain the drum wall lets through)."""
    pitch = 1.8 * r_w
    radii = np.arange(inner + r_w, spec.radius + 1e-12, pitch)
    if radii.size == 0 or radii[-1] < spec.radius - pitch:
        radii = np.append(radii, spec.radius)
    centres = []
    for rho in radii:
        count = max(6, int(math.ceil(2.0 * math.pi * rho / pitch)))
        angles = 2.0 * math.pi * np.arange(count) / count
        ring = rho * (np.cos(angles)[:, None] * up + np.sin(angles)[:, None] * side)
        centres.append(spec.center + along * spec.axis + ring)
    return np.concatenate(centres)


def _check_slope(builder, spec: DrumSpec) -> None:
    """Refuse a slope at or past the grains' friction angle (atan mu, the steepest a bed of them
    can rest on: past it the bed slides down the kiln instead of being turned over)."""
    if spec.inclination <= 0.0:
        return
    for k, species in enumerate(spec.species):
        friction = builder.materials[species.material].friction
        angle = math.degrees(math.atan(friction))
        if spec.inclination >= angle:
            raise SceneError(f"{spec.inclination:g} degrees is at or past the friction angle of species "
                             f"'{species.name}' (atan {friction:g} = {angle:.3g} degrees), about the angle of repose: "
                             "the bed would slide down the kiln rather than be turned over", key="drum.inclination")


def build_drum(builder, spec: DrumSpec, bed=None) -> DrumLayout:
    """Add the drum's walls and grains to ``builder`` (a ``SceneBuilder`` with the materials).
    With ``bed`` (the species index of each grain the builder already holds, e.g. from an earlier
    run's state: ``bed_species``) the drum builds its walls only, around those grains."""
    gravity = np.asarray(builder.gravity, dtype=np.float64)
    axis = spec.axis / np.linalg.norm(spec.axis)
    if spec.inclination > 0.0:
        slope = math.radians(spec.inclination)
        level_up, _ = drum_frame(axis, gravity)
        axis = math.cos(slope) * axis - math.sin(slope) * level_up  # (down along +axis: the feed end is higher)
        axis /= np.linalg.norm(axis)
    spec.axis = axis
    up, side = drum_frame(axis, gravity)
    _check_slope(builder, spec)
    builder._check_material(spec.material, key="drum.material")
    for k, species in enumerate(spec.species):
        builder._check_material(species.material, key=f"drum.species[{k}].material")
    if spec.angular_speed is None:
        spec.angular_speed = angular_speed(spec.rpm, spec.froude, spec.radius, gravity) \
            if spec.rpm is not None or spec.froude is not None else 0.0
    r_min = min(s.diameter for s in spec.species) / 2.0
    r_max = max(s.diameter for s in spec.species) / 2.0
    if spec.wall_sphere_radius is None:
        spec.wall_sphere_radius = r_min
    rotating = []
    pitch, gap = (0.0, 0.0), 0.0
    if spec.wall == "spheres":
        per_ring, rings = wall_sphere_counts(spec)
        builder.limits.check_wall_spheres(
            builder.wall_sphere_count + per_ring * rings, key="drum.wall_sphere_radius",
            asked=f"a drum wall of radius {spec.radius:g} m and length {spec.length:g} m lined with spheres of radius "
                  f"{spec.wall_sphere_radius:g} m is {rings:,} rings of {per_ring:,} spheres:")
        centers, pitch, gap = wall_sphere_rings(spec, up, side)
        if gap >= r_min:
            raise SceneError(
                f"wall spheres of radius {spec.wall_sphere_radius:g} m leave gaps a grain of radius {gap:.3g} m passes, "
                f"but the smallest grain has radius {r_min:g} m: use wall_sphere_radius < {r_min / (math.sqrt(2) - 1):.3g} m",
                key="drum.wall_sphere_radius")
        drum_wall = builder.add_wall_spheres(centers, spec.wall_sphere_radius, spec.material,
                                             rotation_center=spec.center, label="drum wall (spheres)")
    elif spec.wall == "mesh":
        drum_wall = _add_mesh_wall(builder, spec, axis, up, side, r_max)
    else:
        drum_wall = builder.add_cylinder(spec.center, axis, spec.radius, spec.material, rotation_center=spec.center,
                                         label="drum wall (cylinder)")
    rotating.append(drum_wall)
    if spec.lifters is not None:
        rotating.append(_add_lifters(builder, spec, axis, up, side, r_max))
    if spec.ends == "periodic":
        longest = r_max + max(r_max, spec.wall_sphere_radius if spec.wall == "spheres" else 0.0)
        if spec.length <= 2.0 * longest:  # (the model's periodic check, said in the drum's words)
            wall_part = (f" and the wall spheres' radius {spec.wall_sphere_radius:g} m (drum.wall_sphere_radius)"
                         if spec.wall == "spheres" and spec.wall_sphere_radius > r_max else "")
            raise SceneError(f"{spec.length:g} m is too short for periodic ends: must exceed {2 * longest:.4g} m, "
                             f"twice the largest contact distance (the largest grain's radius {r_max:g} m{wall_part}), "
                             "so that no grain touches another and its image", key="drum.length")
        builder.set_periodic(axis, spec.length, origin=spec.center - 0.5 * spec.length * axis)
    elif spec.ends == "open":
        r_w = spec.wall_sphere_radius
        if spec.feed_opening > 0.0:
            ring = ring_wall(spec, spec.feed_opening, -0.5 * spec.length - r_w, up, side, r_w)  # (its face at the end)
            rotating.append(builder.add_wall_spheres(ring, r_w, spec.material, rotation_center=spec.center,
                                                     label="drum feed end (ring)"))
        else:
            feed = builder.add_plane(spec.center - 0.5 * spec.length * axis, axis, spec.material,
                                     rotation_center=spec.center, label="drum feed end")
            if spec.end_caps_rotate:
                rotating.append(feed)
        outlet = 0.5 * spec.length
        if spec.dam_height > 0.0:
            if spec.dam_height < 2.0 * r_w:
                raise SceneError(f"{spec.dam_height:g} m is lower than one wall sphere ({2 * r_w:g} m): a dam is "
                                 "a ring of them", key="drum.dam_height")
            ring = ring_wall(spec, spec.radius - spec.dam_height, 0.5 * spec.length + r_w, up, side, r_w)
            rotating.append(builder.add_wall_spheres(ring, r_w, spec.material, rotation_center=spec.center,
                                                     label="discharge dam"))
            outlet += 2.0 * r_w + max(s.diameter for s in spec.species) / 2.0  # (past the dam)
        from warpdem.scene.flows import OutflowSpec

        builder.outflows.append(OutflowSpec("discharge", "plane", spec.center + outlet * axis, axis))
    else:
        for sign in (-1.0, 1.0):
            cap = builder.add_plane(spec.center + sign * 0.5 * spec.length * axis, -sign * axis, spec.material,
                                    rotation_center=spec.center,
                                    label=f"drum end cap ({'front' if sign < 0 else 'back'})")
            if spec.end_caps_rotate:
                rotating.append(cap)
    if bed is not None:
        bed = np.asarray(bed, dtype=np.int64)
        return DrumLayout(spec=spec, rotating_walls=rotating, drum_wall=drum_wall, first_particle=0,
                          species_index=bed, counts=[int((bed == k).sum()) for k in range(len(spec.species))],
                          wall_sphere_pitch=pitch, wall_gap_radius=gap)
    densities = [builder.materials[s.material].density for s in spec.species]
    counts = particle_counts(spec, densities)
    total = sum(counts)
    builder.limits.check_particles(
        builder.particle_count + total, key="drum",
        asked=f"the drum's fill (radius {spec.radius:g} m, length {spec.length:g} m, fill_fraction "
              f"{spec.fill_fraction:g}) is {total:,} grains:")
    grid = placement_cells(spec)
    builder.limits.check_particles(
        builder.particle_count + grid // 8, key="drum",
        asked=f"the drum's placement grid (radius {spec.radius:g} m, length {spec.length:g} m, pitch "
              f"{max(s.diameter for s in spec.species):g} m) is {grid:,} cells (8 cells count as a grain here):")
    cells = _clear_of_lifter_spheres(spec, _clear_of_meshes(builder, grid_cells(spec, gravity), r_max), r_max, up, side)
    if total > cells.shape[0]:
        raise SceneError(
            f"{total} grains do not fit the placement grid ({cells.shape[0]} cells of pitch "
            f"{max(s.diameter for s in spec.species):g} m inside the drum): lower fill_fraction or packing_fraction",
            key="drum.fill_fraction")
    rng = np.random.default_rng(spec.seed)
    labels = np.concatenate([np.full(c, k) for k, c in enumerate(counts)])
    rng.shuffle(labels)
    positions = cells[:total]
    directions = rng.normal(size=(total, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    velocities = spec.initial_speed * directions
    first = builder.particle_count
    for k, species in enumerate(spec.species):
        members = np.flatnonzero(labels == k)
        if members.size:
            builder.add_particles(species.material, species.diameter / 2.0, positions[members],
                                  velocities=velocities[members], label=f"drum species '{species.name}'")
    # Species blocks were added one after another: the species of each grain in particle order.
    species_index = np.concatenate([np.full(int((labels == k).sum()), k) for k in range(len(spec.species))])
    return DrumLayout(spec=spec, rotating_walls=rotating, drum_wall=drum_wall, first_particle=first,
                      species_index=species_index, counts=counts, wall_sphere_pitch=pitch, wall_gap_radius=gap)


def _add_mesh_wall(builder, spec: DrumSpec, axis, up, side, r_max: float) -> int:
    """The drum's wall as a mesh turning with it: the file given, or a polygonal tube
    (``warpdem.scene.meshes.drum_tube``; past a periodic slice's ends as the lifters)."""
    from warpdem.scene.meshes import drum_tube, read_mesh

    if spec.wall_file is not None:
        vertices, triangles = read_mesh(spec.wall_file, key="drum.wall_file")
        label = f"drum wall (mesh {Path(spec.wall_file).name})"
    else:
        overhang = 4.0 * r_max if spec.ends == "periodic" else 0.0
        vertices, triangles = drum_tube(spec.center, axis, up, side, spec.radius, -0.5 * spec.length - overhang,
                                        0.5 * spec.length + overhang, spec.wall_facets, spec.wall_segments)
        label = f"drum wall (mesh, {spec.wall_facets} facets x {spec.wall_segments} rings)"
    return builder.add_mesh(vertices, triangles, spec.material, rotation_center=spec.center, label=label,
                            turning_axis=axis)


def _lifter_lead(spec: DrumSpec) -> float:
    """+1 or -1: the sense the drum turns, which an L lifter's flange points to."""
    return 1.0 if (spec.angular_speed or 0.0) >= 0.0 else -1.0


def _add_lifters(builder, spec: DrumSpec, axis, up, side, r_max: float) -> int:
    """The lifters as one wall turning with the drum: a mesh (``warpdem.scene.meshes.lifter_meshes``)
    or wall spheres (``lifter_spheres``). Along a periodic slice the mesh runs 2 grain diameters
    past both ends, so that no grain meets its end faces (a mesh has no periodic images; wall
    spheres have theirs and fill the period); between end walls they end at the walls."""
    from warpdem.scene.meshes import lifter_meshes, lifter_spheres

    lifters = spec.lifters
    builder._check_material(lifters["material"], key="drum.lifters.material")
    profile = (lifters["count"], lifters["height"], lifters["thickness"], lifters["shape"], _lifter_lead(spec))
    if lifters["made_of"] == "spheres":
        centres, r_w, _, _ = lifter_spheres(spec.center, axis, up, side, spec.radius, -0.5 * spec.length,
                                            0.5 * spec.length, *profile, periodic=spec.ends == "periodic")
        return builder.add_wall_spheres(centres, r_w, lifters["material"], rotation_center=spec.center,
                                        label=f"drum lifters ({len(centres):,} wall spheres)")
    overhang = 4.0 * r_max if spec.ends == "periodic" else 0.0
    vertices, triangles, _, _ = lifter_meshes(spec.center, axis, up, side, spec.radius, -0.5 * spec.length - overhang,
                                              0.5 * spec.length + overhang, *profile, lifters["segments"])
    return builder.add_mesh(vertices, triangles, lifters["material"], rotation_center=spec.center,
                            label="drum lifters (mesh)", turning_axis=axis)


def _clear_of_lifter_spheres(spec: DrumSpec, cells: np.ndarray, r_max: float, up, side) -> np.ndarray:
    """The placement cells whose grain (of the largest radius, 1 % margin) is clear of lifters
    built of wall spheres (the profile's rectangles, which hold the spheres)."""
    from warpdem.scene.meshes import lifter_clearance, lifter_frames, lifter_profile

    lifters = spec.lifters
    if lifters is None or lifters["made_of"] != "spheres":
        return cells
    _, _, boxes, _ = lifter_profile(spec.radius, lifters["height"], lifters["thickness"], lifters["shape"],
                                    _lifter_lead(spec))
    frames = lifter_frames(spec.axis, up, side, lifters["count"])
    return cells[lifter_clearance(cells, spec.center, frames, boxes) > 1.01 * r_max]


def _clear_of_meshes(builder, cells: np.ndarray, r_max: float) -> np.ndarray:
    """The placement cells whose grain (of the largest radius, with a 1 % margin) overlaps no mesh
    wall of the scene (lifters, or a [[walls]] mesh inside the drum)."""
    from warpdem.engine.mesh_walls import mesh_depths

    keep = np.ones(len(cells), dtype=bool)
    for wall in builder.walls:
        if wall.kind == "mesh":
            keep &= mesh_depths(wall.mesh, cells, np.full(len(cells), 1.01 * r_max)) <= 0.0
    return cells[keep]


def bed_species(spec: DrumSpec, radius: np.ndarray, material: list, given=None, key: str = "simulation.initial_state"):
    """The species index of each grain of a bed read from a file: ``given`` (a drum run's state
    holds them) if it fits the drum's species, else the species of the grain's material whose
    diameter is 2 R (within 1e-6)."""
    if given is not None:
        given = np.asarray(given, dtype=np.int64)
        if len(given) == len(radius) and (len(given) == 0 or (given.min() >= 0 and given.max() < len(spec.species))):
            return given
    out = np.empty(len(radius), dtype=np.int64)
    for k, (r, name) in enumerate(zip(radius, material)):
        match = [s for s, species in enumerate(spec.species)
                 if species.material == name and abs(species.diameter - 2.0 * r) <= 1e-6 * species.diameter]
        if not match:
            raise SceneError(f"grain {k} (material '{name}', radius {r:g} m) matches no [[drum.species]] (diameter and "
                             "material)", key=key)
        out[k] = match[0]
    return out


def angular_speed(rpm: float | None, froude: float | None, radius: float, gravity: np.ndarray) -> float:
    """omega (rad/s) from rpm (2 pi rpm / 60) or a Froude number Fr = omega^2 R / g."""
    if rpm is not None:
        return 2.0 * math.pi * rpm / 60.0
    g = float(np.linalg.norm(gravity))
    if g == 0.0:
        raise SceneError("froude needs gravity (Fr = omega^2 R / g); give rpm instead", key="drum.froude")
    return math.sqrt(froude * g / radius)
