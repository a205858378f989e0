"""Python builder API: describe a scene on the host, then ``finalize`` it onto a device.

    builder = SceneBuilder(gravity=(0, 0, -9.81))
    builder.add_material("glass", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.5)
    builder.add_particle("glass", radius=0.005, position=(0, 0, 0.1))
    builder.add_plane(point=(0, 0, 0), normal=(0, 0, 1), material="glass")
    model = builder.finalize("cpu")

Scene files (``warpdem.scene.file``) and the tests both build through this class. Every method
checks its arguments and raises :class:`~warpdem.errors.SceneError` naming the argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.engine.limits import Limits
from warpdem.errors import SceneError
from warpdem.scene import validate as schema
from warpdem.scene.settings import check_gravity
from warpdem.scene.materials import Material, make_material, validate_pair_overrides

WALL_TYPES = ("plane", "cylinder", "spheres", "mesh")


FLOAT32_NORMAL_RANGE = (1.1754944e-38, 3.4028235e38)


def float32_values(radii: np.ndarray, key: str = "radius") -> np.ndarray:
    """Radii as the float32 numbers the device stores (in float64): the host's checks, masses and
    outputs then use the same values as the kernels (a relative change of at most 6e-8)."""
    radii = np.asarray(radii, dtype=np.float64)
    low, high = FLOAT32_NORMAL_RANGE
    bad = np.flatnonzero(~((radii >= low) & (radii <= high)))
    if bad.size:
        raise SceneError(f"{radii[bad[0]]:g} m is not allowed: radii are stored in float32, so they must lie "
                         f"between {low:.3g} and {high:.3g} m", key=key)
    return radii.astype(np.float32).astype(np.float64)
CYLINDER_SIDES = ("inside", "outside")


@dataclass
class RigidMotion:
    """Prescribed rigid motion of a wall: x(t) = c0 + v t + R(omega t) (x0 - c0)."""

    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Translation velocity v, m/s."""
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Angular velocity omega, rad/s (direction: axis, right-handed)."""
    rotation_center: np.ndarray | None = None
    """A point c0 on the rotation axis at t = 0, m (default: the wall's own reference point)."""


@dataclass
class WallSpec:
    """One wall as described on the host (``Model`` holds the device copy)."""

    kind: str
    material: str
    point: np.ndarray
    """Plane: a point on it; cylinder: a point on the axis; spheres: their centroid (m)."""
    direction: np.ndarray
    """Plane: unit normal towards the particles; cylinder: unit axis; mesh: the axis it is set to
    turn about (``add_mesh``'s turning_axis); spheres: unused."""
    motion: RigidMotion
    radius: float = 0.0
    """Cylinder radius, m."""
    side: str = "inside"
    sphere_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Wall-sphere centres at t = 0, m, shape (M, 3)."""
    sphere_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Wall-sphere radii, m, shape (M,)."""
    label: str = ""
    mesh: object = None
    """A mesh wall's ``warpdem.engine.mesh_walls.MeshTopology`` (vertices at t = 0, m), else None."""

    @property
    def rotation_center(self) -> np.ndarray:
        c = self.motion.rotation_center
        return self.point if c is None else c

    def posed_vertices(self, center, rotation) -> np.ndarray:
        """A mesh wall's vertices (m, (V, 3)) with its rotation centre at ``center`` and turned by
        ``rotation`` (a unit quaternion x, y, z, w) from its t = 0 place: a wall pose of
        ``Simulation.wall_poses``."""
        from warpdem.scene.meshes import quaternion_rotate

        return np.asarray(center, np.float64) + quaternion_rotate(rotation, self.mesh.vertices - self.rotation_center)


@dataclass
class PeriodicSpec:
    """A periodic boundary along one direction: space repeats every ``length`` along ``axis``."""

    axis: np.ndarray
    """Unit direction of the period."""
    length: float
    """Period L, m."""
    origin: np.ndarray
    """Where the periodic cell begins: positions are kept with 0 <= (x - origin) . axis < L (m)."""


@dataclass
class ParticleBlock:
    """Particles added by one call (a scene-file entry), kept for error messages."""

    label: str
    first: int
    count: int


class SceneBuilder:
    """Collects materials, material-pair overrides, particles, walls and gravity."""

    def __init__(self, gravity=(0.0, 0.0, -9.81), limits: Limits | None = None):
        self.limits = limits or Limits()
        """What the scene may hold (``warpdem.engine.limits``): checked as grains and wall spheres are added."""
        self.materials: dict[str, Material] = {}
        self.pair_overrides: dict[frozenset, dict] = {}
        self.walls: list[WallSpec] = []
        self.blocks: list[ParticleBlock] = []
        self.gravity = np.asarray(check_gravity(schema.vec3(gravity, "gravity", "m/s^2"), "gravity"))
        self.periodic: PeriodicSpec | None = None
        self._radius: list[np.ndarray] = []
        self._material: list[np.ndarray] = []
        self._position: list[np.ndarray] = []
        self._velocity: list[np.ndarray] = []
        self._angular_velocity: list[np.ndarray] = []
        self._orientation: list[np.ndarray] = []
        self.initial_contacts: tuple[np.ndarray, np.ndarray] | None = None
        """Tangential springs the first contacts start with (``set_initial_contacts``), or None."""
        self.drum = None
        self.inflows: list = []
        """``warpdem.scene.flows.InflowSpec`` of each inflow (grains fed in)."""
        self.outflows: list = []
        """``warpdem.scene.flows.OutflowSpec`` of each outlet (grains removed)."""
        """The drum ``add_drum`` built (``warpdem.scene.drum.DrumLayout``), or None."""
        self._count = 0

    # --- materials ---------------------------------------------------------------------------
    def add_material(self, name: str, **properties) -> Material:
        """Define a material; keys and units in :mod:`warpdem.scene.materials`."""
        if name in self.materials:
            raise SceneError(f"material '{name}' is defined twice", key=f"materials.{name}")
        try:
            material = make_material(name, **properties)
        except SceneError as error:
            raise error.located(key=f"materials.{name}") from None
        self.materials[name] = material
        return material

    def set_material_pair(self, material_a: str, material_b: str, **properties) -> None:
        """Override pair properties of (a, b) (see :data:`warpdem.scene.materials.PAIR_KEYS`)."""
        for name in (material_a, material_b):
            self._check_material(name, "materials")
        key = frozenset((material_a, material_b))
        if key in self.pair_overrides:
            raise SceneError(f"the pair ('{material_a}', '{material_b}') is given twice", key="materials")
        self.pair_overrides[key] = validate_pair_overrides(properties)

    def _check_material(self, name, key: str = "material") -> str:
        if not isinstance(name, str):
            raise SceneError(f"must be a material name (string), got {name!r}", key=key)
        if name not in self.materials:
            known = ", ".join(self.materials) or "none defined yet"
            raise SceneError(f"unknown material '{name}'{schema.suggestion(name, self.materials)}; defined: {known}", key=key)
        return name

    # --- particles ---------------------------------------------------------------------------
    @property
    def particle_count(self) -> int:
        return self._count

    @property
    def wall_sphere_count(self) -> int:
        return sum(len(w.sphere_positions) for w in self.walls if w.kind == "spheres")

    def add_particle(self, material: str, radius: float, position, velocity=(0.0, 0.0, 0.0),
                     angular_velocity=(0.0, 0.0, 0.0), label: str | None = None) -> int:
        """Add one sphere; returns its stable id."""
        first = self.add_particles(material, radius, [schema.vec3(position, "position", "m")],
                                   velocities=[schema.vec3(velocity, "velocity", "m/s")],
                                   angular_velocities=[schema.vec3(angular_velocity, "angular_velocity", "rad/s")],
                                   label=label)
        return int(first[0])

    def add_particles(self, material: str, radius, positions, velocities=None, angular_velocities=None,
                      label: str | None = None, orientations=None) -> np.ndarray:
        """Add spheres of one material; ``radius`` is one value or one per sphere, ``orientations``
        None (identity) or one unit quaternion (x, y, z, w) per sphere. Returns their ids."""
        self._check_material(material)
        position = schema.points(positions, "position")
        count = position.shape[0]
        self.limits.check_particles(self._count + count, key="position")
        if np.ndim(radius) == 0:
            radii = np.full(count, schema.positive(radius, "radius", "m"))
        else:
            radii = np.asarray(radius, dtype=np.float64)
            if radii.shape != (count,):
                raise SceneError(f"must be one radius or one per particle ({count}), got shape {radii.shape}", key="radius")
            bad = np.flatnonzero(~(np.isfinite(radii) & (radii > 0)))
            if bad.size:
                raise SceneError(f"{radii[bad[0]]!r} is not allowed: must be a number > 0 m", key="radius")
        radii = float32_values(radii)
        velocity = self._per_particle(velocities, count, "velocity")
        angular_velocity = self._per_particle(angular_velocities, count, "angular_velocity")
        material_index = list(self.materials).index(material)
        self._radius.append(radii)
        self._material.append(np.full(count, material_index, dtype=np.int32))
        self._position.append(position)
        self._velocity.append(velocity)
        self._angular_velocity.append(angular_velocity)
        self._orientation.append(_orientations(orientations, count))
        ids = np.arange(self._count, self._count + count)
        self.blocks.append(ParticleBlock(label or f"particles added as block {len(self.blocks)}", self._count, count))
        self._count += count
        return ids

    def clear_particles(self) -> None:
        """Remove all particles added so far (walls, materials and periodicity stay)."""
        for parts in (self._radius, self._material, self._position, self._velocity, self._angular_velocity,
                      self._orientation):
            parts.clear()
        self.blocks.clear()
        self._count = 0

    @staticmethod
    def _per_particle(values, count: int, key: str) -> np.ndarray:
        if values is None:
            return np.zeros((count, 3))
        array = schema.points(values, key, "SI")
        if array.shape[0] == 1 and count != 1:
            array = np.repeat(array, count, axis=0)
        if array.shape[0] != count:
            raise SceneError(f"must be one vector or one per particle ({count}), got {array.shape[0]}", key=key)
        return array

    def particle_label(self, index: int) -> str:
        """Which scene entry particle ``index`` came from (for error messages)."""
        for block in self.blocks:
            if block.first <= index < block.first + block.count:
                if block.count == 1:
                    return block.label
                return f"{block.label}, particle {index - block.first}"
        return f"particle {index}"

    def particle_arrays(self) -> dict[str, np.ndarray]:
        """Host arrays of all particles so far (float64, SI units)."""
        def cat(parts, shape, dtype):
            return np.concatenate(parts).astype(dtype) if parts else np.zeros(shape, dtype=dtype)
        return dict(
            radius=cat(self._radius, (0,), np.float64),
            material=cat(self._material, (0,), np.int32),
            position=cat(self._position, (0, 3), np.float64),
            velocity=cat(self._velocity, (0, 3), np.float64),
            angular_velocity=cat(self._angular_velocity, (0, 3), np.float64),
            orientation=cat(self._orientation, (0, 4), np.float64),
        )

    def set_initial_contacts(self, pairs, springs) -> None:
        """Tangential springs the simulation starts with (a settled bed restarted with its friction
        loaded): ``pairs`` (K, 2) of a particle's id and its partner's (a particle id >= 0, or a
        wall's contact key < 0: ``warpdem.kernels.contact_forces``), ``springs`` (K, 3) xi in m seen
        from the first. Pairs that do not touch at the start are dropped by the first step."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        springs = np.asarray(springs, dtype=np.float64).reshape(-1, 3)
        if len(pairs) != len(springs) or not np.all(np.isfinite(springs)):
            raise SceneError("initial contacts need one finite spring per pair", key="initial_contacts")
        self.initial_contacts = (pairs, springs)

    # --- walls -------------------------------------------------------------------------------
    def _motion(self, velocity, angular_velocity, rotation_center) -> RigidMotion:
        return RigidMotion(
            velocity=schema.vec3(velocity, "velocity", "m/s"),
            angular_velocity=schema.vec3(angular_velocity, "angular_velocity", "rad/s"),
            rotation_center=None if rotation_center is None else schema.vec3(rotation_center, "rotation_center", "m"),
        )

    def add_plane(self, point, normal, material: str, velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0),
                  rotation_center=None, label: str | None = None) -> int:
        """Infinite plane; ``normal`` points to the particles' side (behind it is solid)."""
        wall = WallSpec("plane", self._check_material(material), schema.vec3(point, "point", "m"),
                        schema.unit_vector(normal, "normal"), self._motion(velocity, angular_velocity, rotation_center),
                        label=label or f"wall {len(self.walls)} (plane)")
        self.walls.append(wall)
        return len(self.walls) - 1

    def add_cylinder(self, axis_point, axis, radius: float, material: str, side: str = "inside",
                     velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0), rotation_center=None,
                     label: str | None = None) -> int:
        """Infinite circular cylinder; ``side="inside"``: particles inside (a drum)."""
        wall = WallSpec("cylinder", self._check_material(material), schema.vec3(axis_point, "axis_point", "m"),
                        schema.unit_vector(axis, "axis"), self._motion(velocity, angular_velocity, rotation_center),
                        radius=schema.positive(radius, "radius", "m"), side=schema.string(side, "side", CYLINDER_SIDES),
                        label=label or f"wall {len(self.walls)} (cylinder)")
        self.walls.append(wall)
        return len(self.walls) - 1

    def add_wall_spheres(self, positions, radius, material: str, velocity=(0.0, 0.0, 0.0),
                         angular_velocity=(0.0, 0.0, 0.0), rotation_center=None, label: str | None = None) -> int:
        """A rigid set of kinematic wall spheres (infinite mass) moving together."""
        centers = schema.points(positions, "positions")
        if centers.shape[0] == 0:
            raise SceneError("must hold at least one wall sphere", key="positions")
        self.limits.check_wall_spheres(self.wall_sphere_count + centers.shape[0], key="positions")
        if np.ndim(radius) == 0:
            radii = np.full(centers.shape[0], schema.positive(radius, "radius", "m"))
        else:
            radii = np.asarray(radius, dtype=np.float64)
            if radii.shape != (centers.shape[0],) or not np.all(np.isfinite(radii) & (radii > 0)):
                raise SceneError("must be one radius > 0 or one per wall sphere", key="radius")
        radii = float32_values(radii)
        wall = WallSpec("spheres", self._check_material(material), centers.mean(axis=0), np.array([0.0, 0.0, 1.0]),
                        self._motion(velocity, angular_velocity, rotation_center),
                        sphere_positions=centers, sphere_radii=radii,
                        label=label or f"wall {len(self.walls)} (spheres)")
        self.walls.append(wall)
        return len(self.walls) - 1

    def add_mesh(self, vertices, triangles, material: str, scale=1.0, rotate=(0.0, 0.0, 0.0),
                 translate=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0),
                 rotation_center=None, feature_angle: float | None = None, label: str | None = None,
                 turning_axis=None) -> int:
        """A rigid triangle mesh wall (``kernels.mesh_contact``): ``vertices`` (V, 3) in m before
        the placement, ``triangles`` (T, 3) vertex indices wound alike. Placed as x = translate +
        R (scale * v), R rotating about x, then y, then z by ``rotate`` (degrees); ``scale`` one
        number or one per axis. Triangles meeting at less than ``feature_angle`` degrees (default
        ``DEFAULT_FEATURE_ANGLE``) form one smooth patch: one contact per patch. Moves rigidly
        (``velocity``, ``angular_velocity`` about ``rotation_center``, default the vertices' centroid)."""
        from warpdem.engine.mesh_walls import DEFAULT_FEATURE_ANGLE, mesh_topology
        from warpdem.scene.meshes import placed_vertices

        where = label or f"wall {len(self.walls)} (mesh)"
        points = placed_vertices(vertices, scale, rotate, translate)
        angle = DEFAULT_FEATURE_ANGLE if feature_angle is None else schema.number(
            feature_angle, "feature_angle", low=0.0, high=180.0, allowed="degrees in [0, 180]")
        topology = mesh_topology(points, np.asarray(triangles), angle, where="triangles", name=where)
        motion = self._motion(velocity, angular_velocity, rotation_center)
        turning = np.asarray(motion.angular_velocity if turning_axis is None else turning_axis, dtype=np.float64)
        length = float(np.linalg.norm(turning))
        if not (length > 0.0 and np.isfinite(length)):
            turning, length = np.array([0.0, 0.0, 1.0]), 1.0
        wall = WallSpec("mesh", self._check_material(material), points.mean(axis=0), turning / length, motion,
                        mesh=topology, label=where)
        self.walls.append(wall)
        return len(self.walls) - 1

    def add_mesh_file(self, path, material: str, **placement) -> int:
        """``add_mesh`` from a file: STL (binary or ASCII) or OBJ, read with trimesh
        (``warpdem.scene.meshes.read_mesh``)."""
        from warpdem.scene.meshes import read_mesh

        vertices, triangles = read_mesh(path, key="file")
        placement.setdefault("label", f"wall {len(self.walls)} (mesh {getattr(path, 'name', path)})")
        return self.add_mesh(vertices, triangles, material, **placement)

    def add_drum(self, spec):
        """A rotating drum with its bed (``warpdem.scene.drum.DrumSpec``): walls, grains, periodic axis or
        end caps. Returns the ``DrumLayout`` (which walls turn, each grain's species)."""
        from warpdem.scene.drum import DrumSpec, build_drum

        if not isinstance(spec, DrumSpec):
            raise SceneError(f"add_drum takes a DrumSpec, got {type(spec).__name__}", key="drum")
        if self.drum is not None:
            raise SceneError("the scene has a drum already (one per scene)", key="drum")
        self.drum = build_drum(self, spec)
        return self.drum

    def add_lattice(self, material: str, radius: float, origin, counts, spacing: float | None = None,
                    velocity=(0.0, 0.0, 0.0), random_speed: float = 0.0, seed: int | np.random.Generator = 0,
                    label: str | None = None) -> np.ndarray:
        """A box of ``counts`` = (nx, ny, nz) spheres of ``radius`` (m) on a simple cubic lattice
        ``spacing`` apart (m; default 2.1 R) from ``origin`` (m), each with ``velocity`` (m/s) plus a
        random direction at ``random_speed`` (m/s) drawn from ``seed`` (an int or a numpy
        Generator, which a scene file shares between its lattices). Returns the new stable ids."""
        radius = schema.positive(radius, "radius", "m")
        origin = schema.vec3(origin, "origin", "m")
        if not (isinstance(counts, (list, tuple, np.ndarray)) and len(counts) == 3 and all(
                isinstance(c, (int, np.integer)) and not isinstance(c, bool) and c >= 1 for c in counts)):
            raise SceneError(f"must be three integers >= 1 [nx, ny, nz], got {counts!r}", key="counts")
        spacing = schema.number(2.0 * radius * 1.05 if spacing is None else spacing, "spacing", low=2.0 * radius,
                                allowed=f"a number >= 2 radius = {2 * radius:g} m (no overlaps)")
        count = math.prod(int(c) for c in counts)
        self.limits.check_particles(self._count + count, key="counts",
                                    asked=f"counts {[int(c) for c in counts]} are {count:,} grains:")
        axes = [origin[a] + spacing * np.arange(int(counts[a])) for a in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        velocities = np.repeat(schema.vec3(velocity, "velocity", "m/s")[None], grid.shape[0], axis=0)
        speed = schema.non_negative(random_speed, "random_speed", "m/s")
        if speed > 0.0:
            rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(
                schema.integer(seed, "seed", low=0, allowed="an integer >= 0"))
            directions = rng.normal(size=grid.shape)
            directions /= np.linalg.norm(directions, axis=1, keepdims=True)
            velocities = velocities + speed * directions
        return self.add_particles(material, radius, grid, velocities=velocities, label=label or "lattice")

    def set_periodic(self, axis, length: float, origin=(0.0, 0.0, 0.0)) -> None:
        """Make space periodic along ``axis`` with period ``length`` (m), the cell starting at
        ``origin``: neighbour search, contacts and their springs act across the boundary and
        particles that leave through one end come back through the other. Walls must not cut the
        axis (a drum's cylinder or wall-sphere rings along it are fine)."""
        self.periodic = PeriodicSpec(axis=schema.unit_vector(axis, "periodic.axis"),
                                     length=schema.positive(length, "periodic.length", "m"),
                                     origin=schema.vec3(origin, "periodic.origin", "m"))

    # --- finalize ----------------------------------------------------------------------------
    def add_inflow(self, **options):
        """An inflow (the keys of a scene file's [[inflows]]: ``warpdem.scene.flows``); needs the [drum]."""
        from warpdem.scene.flows import check_flows, parse_inflow

        if self.drum is None:
            raise SceneError("an inflow feeds the species of a [drum]: add the drum first", key="inflows")
        names = [s.name for s in self.drum.spec.species]
        where = f"inflows[{len(self.inflows)}]"
        self.inflows.append(parse_inflow(options, where, names, self.drum.spec.seed + 1 + len(self.inflows)))
        try:
            check_flows(self, [where] * len(self.inflows), [])
        except SceneError:
            self.inflows.pop()
            raise
        return self.inflows[-1]

    def add_outflow(self, **options):
        """An outlet (the keys of a scene file's [[outflows]]: ``warpdem.scene.flows``)."""
        from warpdem.scene.flows import parse_outflow

        self.outflows.append(parse_outflow(options, f"outflows[{len(self.outflows)}]", np.asarray(self.gravity)))
        return self.outflows[-1]

    def finalize(self, device=None, check_overlaps: bool = True, max_initial_overlap: float | None = None):
        """Copy the scene onto ``device`` as a static :class:`~warpdem.engine.model.Model`. Initial overlaps
        deeper than ``max_initial_overlap`` of the smaller radius are refused (default
        ``warpdem.engine.model.DEFAULT_MAX_INITIAL_OVERLAP``; ``check_overlaps=False`` skips the check)."""
        from warpdem.engine.model import DEFAULT_MAX_INITIAL_OVERLAP, Model

        if self._count == 0:
            raise SceneError("the scene has no particles", key="particles")
        limit = DEFAULT_MAX_INITIAL_OVERLAP if max_initial_overlap is None else max_initial_overlap
        return Model.from_builder(self, device, check_overlaps=check_overlaps, max_initial_overlap=limit)


def _orientations(orientations, count: int) -> np.ndarray:
    """(count, 4) unit quaternions (x, y, z, w): identity for None."""
    if orientations is None:
        return np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
    q = np.asarray(orientations, dtype=np.float64)
    if q.shape != (count, 4) or not np.all(np.isfinite(q)):
        raise SceneError(f"must be one quaternion (x, y, z, w) per particle, shape ({count}, 4)", key="orientation")
    length = np.linalg.norm(q, axis=1)
    if np.any(np.abs(length - 1.0) > 1e-3):
        raise SceneError("orientations must be unit quaternions (x, y, z, w)", key="orientation")
    return q / length[:, None]
