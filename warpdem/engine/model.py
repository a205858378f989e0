"""The static part of a simulation on the device: the material-pair table, walls, wall spheres.

A Model is never changed once finalized (a reorder by cell permutes the State's arrays, which
hold the per-particle radii and materials too), so any number of Simulations may share one."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.engine.device import resolve_device
from warpdem.engine.limits import INDEX_LIMIT
from warpdem.errors import SceneError
from warpdem.kernels.contact_law import ContactModels, PairParameters, PairTable
from warpdem.kernels.geometry import WALL_CYLINDER, WALL_PLANE, WALL_SPHERES
from warpdem.kernels.validation import largest_initial_overlap
from warpdem.kernels.periodic import PeriodicBox
from warpdem.kernels.wall_sphere_cells import WallSphereCells, WallSpheres
from warpdem.kernels.mesh_contact import WALL_MESH
from warpdem.engine.mesh_walls import DeviceMeshes, mesh_depths
from warpdem.scene.materials import MODEL_CHOICES, PairProperties, pair_table

DEFAULT_MAX_INITIAL_OVERLAP = 0.05
"""Initial overlaps up to this fraction of the smaller radius are accepted by default
(``simulation.max_initial_overlap``): touching placements, a settled bed taken from an earlier
run's state (its grains overlap by their weight)."""
INITIAL_OVERLAP_ROUNDING = 2.0**-21
"""Initial overlaps up to this fraction of the smaller radius (4.8e-7) are a touching placement,
not counted and always accepted: radii are rounded to float32 (2^-24 of each, up or down), the
positions were given in float64."""

_WALL_KIND_CODES = {"plane": WALL_PLANE, "cylinder": WALL_CYLINDER, "spheres": WALL_SPHERES, "mesh": WALL_MESH}


MAX_GRID_CELLS_PER_POINT = 6
"""Cap on hash-table cells per point (each cell costs 8 bytes: its start and end). A drum's box is
about 3.7 cells per grain (the bed fills a third of the cross-section); below that cells share
buckets and queries slow down."""
WALL_GRID_CELLS_PER_SPHERE = 4
"""Cap on a sphere wall's cell-table buckets per wall sphere (4 bytes each). A drum's wall
spheres line the surface of their box, so most of its cells stay empty; fewer buckets alias
cells far apart into one (more candidates for the list build's one query per grain)."""
MAX_GRID_CELLS = INDEX_LIMIT
"""Warp's hash grid indexes its table with a 32-bit integer."""


FLOAT32_SAFE = (1e-30, 1e30)
"""Range that a particle's float32 mass, moment of inertia and their inverses must stay in."""
MAX_COORDINATE_RADII = 1e8
"""Centres at most this many smallest radii from the origin: float64 coordinates then resolve
2e-8 of a radius, so a contact's overlap and a slow grain's step do not depend on where the scene
sits (``kernels.precision``)."""


def _check_representable(model, builder, materials, material_mass: np.ndarray, host) -> None:
    """Refuse grains whose float32 mass or inertia (the kernels form them from R and (4/3) pi rho)
    fall outside FLOAT32_SAFE, and scenes placed so far from the origin that float64 centres
    would not resolve their contacts."""
    radius = host["radius"]
    mass32 = material_mass.astype(np.float64)[host["material"]] * radius**3
    inertia = 0.4 * mass32 * radius**2
    low, high = FLOAT32_SAFE
    for name, values in (("mass", mass32), ("moment of inertia", inertia)):
        bad = np.flatnonzero(~((values >= low) & (values <= high)))
        if bad.size:
            i = int(bad[0])
            name_of = model.material_names[int(host["material"][i])]
            raise SceneError(f"{builder.particle_label(i)} (radius {radius[i]:g} m, material '{name_of}', density "
                             f"{materials[int(host['material'][i])].density:g} kg/m^3) has a {name} of "
                             f"{values[i]:.3g} (SI), outside the {low:g} ... {high:g} the float32 kernels compute "
                             "with: its density or radius is too small or too large",
                             key=f"materials.{name_of}.density")
    reach = MAX_COORDINATE_RADII * model.min_particle_radius
    far = np.flatnonzero(np.abs(host["position"]).max(axis=1) > reach)
    if far.size:
        i = int(far[0])
        raise SceneError(f"{builder.particle_label(i)} sits at {host['position'][i].tolist()} m, more than "
                         f"{MAX_COORDINATE_RADII:g} x the smallest radius ({reach:g} m) from the origin, where float64 "
                         "centres no longer resolve a contact's overlap: move the scene nearer the origin",
                         key="particles")


def hash_grid_shape(points: np.ndarray, cell: float, cells_per_point: float = MAX_GRID_CELLS_PER_POINT) -> tuple[int, int, int]:
    """Cells per axis of a hash grid (``wp.HashGrid`` maps cell (i, j, k) to (i mod dx, j mod dy,
    k mod dz)): as many as the points' box spans, plus a margin, so that cells far apart do not
    share a bucket (a long drum with a cubic table would put ~3 cells in each bucket and every
    query would visit 3x the candidates); at most ``cells_per_point`` cells per point."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    count = max(1, points.shape[0])
    if points.shape[0] == 0:
        return 4, 4, 4
    extent = points.max(axis=0) - points.min(axis=0)
    dims = np.ceil(1.25 * extent / cell) + 2.0
    limit = min(MAX_GRID_CELLS, max(64.0, cells_per_point * count))
    total = float(np.prod(dims))
    if total > limit:
        dims = np.maximum(1.0, np.floor(dims * (limit / total) ** (1.0 / 3.0)))
    if float(np.prod(dims)) > limit:
        # (a scene far longer along one axis than across, e.g. grains 1e6 cells apart): each axis
        # in turn, shortest first, keeps its cells or its share of what the limit leaves
        left = limit
        for k, axis in enumerate(np.argsort(dims)):
            share = max(1.0, math.floor(left ** (1.0 / (3 - k)) * (1.0 + 1e-12)))
            dims[axis] = min(dims[axis], share)
            left = max(1.0, left / dims[axis])
    return tuple(int(d) for d in dims)


def wall_sphere_cells(walls, sphere_first: list[int], widths: list[float], device) -> tuple[WallSphereCells, int]:
    """Each sphere wall's spheres binned into cells ``widths[w]`` wide in its t = 0 frame (at most
    ``WALL_GRID_CELLS_PER_SPHERE`` buckets per sphere: ``hash_grid_shape``), and the tables'
    bytes on the device."""
    origin, inverse_width, dims, first_bucket, bucket_start, spheres = [], [], [], [], [], []
    buckets_so_far = 0
    for w, wall in enumerate(walls):
        points = np.asarray(wall.sphere_positions, dtype=np.float64).reshape(-1, 3)
        first_bucket.append(buckets_so_far)
        if wall.kind != "spheres" or len(points) == 0:  # (never queried)
            origin.append(np.zeros(3))
            inverse_width.append(1.0)
            dims.append((1, 1, 1))
            continue
        shape = hash_grid_shape(points, widths[w], WALL_GRID_CELLS_PER_SPHERE)
        corner = points.min(axis=0) - widths[w]
        cell = np.floor((points - corner) / widths[w]).astype(np.int64) % np.asarray(shape)
        bucket = (cell[:, 0] * shape[1] + cell[:, 1]) * shape[2] + cell[:, 2]
        counts = np.bincount(bucket, minlength=int(np.prod(shape)))
        origin.append(corner)
        inverse_width.append(1.0 / widths[w])
        dims.append(shape)
        bucket_start.append(sphere_first[w] + np.concatenate([[0], np.cumsum(counts)]))
        spheres.append(sphere_first[w] + np.argsort(bucket, kind="stable"))
        buckets_so_far += len(counts) + 1
    cells = WallSphereCells()
    with wp.ScopedDevice(device):
        cells.origin = wp.array(np.reshape(origin, (-1, 3)), dtype=wp.vec3d)
        cells.inverse_width = wp.array(inverse_width, dtype=wp.float64)
        cells.dims = wp.array(np.reshape(dims, (-1, 3)).astype(np.int32), dtype=wp.vec3i)
        cells.first_bucket = wp.array(first_bucket, dtype=wp.int32)
        cat = lambda parts: np.concatenate(parts).astype(np.int32) if parts else np.zeros(1, np.int32)  # noqa: E731
        cells.bucket_start = wp.array(cat(bucket_start), dtype=wp.int32)
        cells.spheres = wp.array(cat(spheres), dtype=wp.int32)
    arrays = (cells.origin, cells.inverse_width, cells.dims, cells.first_bucket, cells.bucket_start, cells.spheres)
    return cells, int(sum(a.capacity for a in arrays))


class Model:
    """Static device arrays of a scene; made by :meth:`warpdem.scene.builder.SceneBuilder.finalize`.

    Per-particle values live on the host only (``initial``, build order = stable-id order; the
    device copies are the State's); wall arrays have shape (W,), W = ``wall_count``; wall-sphere
    arrays shape (S,), S = ``wall_sphere_count``.
    """

    device: "wp.Device"
    particle_count: int
    material_mass: wp.array
    """(4/3) pi rho of each material, kg/m^3, float32 (M,): a sphere's mass is this times R^3 and
    its moment of inertia 2/5 m R^2, formed in the kernels (``kernels.mass``; host copies:
    ``particle_mass_host``, ``particle_inertia_host``)."""
    particle_id: np.ndarray
    """Stable id of each particle in build order (0 ... N-1, the order of ``initial`` and of the
    scene's particle entries), int32 (N,), on the host."""
    max_particle_radius: float
    """Largest particle radius, m."""
    min_particle_radius: float
    """Smallest particle radius, m."""
    material_names: list[str]
    pair_parameters: wp.array
    """Material-pair table, ``PairParameters`` (M*M,), entry a*M + b."""
    pair_table: list[PairProperties]
    """Host copy of the pair table."""
    wall_count: int
    wall_kind: wp.array
    """WALL_PLANE, WALL_CYLINDER or WALL_SPHERES, int32 (W,)."""
    wall_material: wp.array
    """Material index, int32 (W,)."""
    wall_point: wp.array
    """Plane point / cylinder axis point at t = 0, m, vec3d (W,)."""
    wall_direction: wp.array
    """Plane unit normal (towards the particles) / cylinder unit axis at t = 0, vec3d (W,)."""
    wall_radius: wp.array
    """Cylinder radius, m, float64 (W,)."""
    wall_side: wp.array
    """+1: particles inside the cylinder, -1: outside, float32 (W,)."""
    wall_center_initial: wp.array
    """Rotation centre c0 at t = 0, m, vec3d (W,)."""
    wall_velocity: wp.array
    """Translation velocity the scene gives (the initial motion; the current one is in
    ``State.wall_velocity``), m/s, vec3 (W,)."""
    wall_angular_velocity: wp.array
    """Angular velocity about the axis through c(t) the scene gives (initial motion), rad/s, vec3 (W,)."""
    wall_sphere_cells: WallSphereCells
    """Each sphere wall's spheres binned once into cells in the wall's t = 0 frame
    (``kernels.wall_sphere_cells``)."""
    wall_sphere_max_radius: wp.array
    """Largest sphere radius of each sphere wall, m, float32 (W,)."""
    wall_sphere_count: int
    wall_sphere_position: wp.array
    """Wall-sphere centres at t = 0, m, vec3d (S,)."""
    wall_sphere_radius: wp.array
    """Wall-sphere radii, m, float32 (S,) (rounded as the particles' radii)."""
    wall_sphere_wall: wp.array
    """Wall index of each wall sphere, int32 (S,)."""
    meshes: DeviceMeshes
    """The mesh walls (``warpdem.engine.mesh_walls``): ``meshes.walls`` as the kernels take them,
    ``meshes.wall_mesh`` each wall's mesh (int32 (W,), -1: not a mesh), ``meshes.count``."""
    gravity: np.ndarray
    """Gravitational acceleration, m/s^2, (3,) float64 on the host."""
    periodic_length: float
    """Period L along ``periodic_axis``, m; 0: no periodic boundary."""
    periodic_axis: np.ndarray
    """Unit direction of the period, (3,) on the host (passed to kernels as a scalar)."""
    periodic_origin: np.ndarray
    """Start of the periodic cell, m, (3,) on the host."""

    @classmethod
    def from_builder(cls, builder, device=None, check_overlaps: bool = True,
                     max_initial_overlap: float = DEFAULT_MAX_INITIAL_OVERLAP) -> "Model":
        self = cls()
        self.device = resolve_device(device)
        self.material_names = list(builder.materials)
        materials = list(builder.materials.values())
        self.materials = copy.deepcopy(materials)
        """The materials (``warpdem.scene.materials.Material``, host), in ``material_names`` order."""
        self.particle_blocks = tuple((block.first, block.count, block.label) for block in builder.blocks)
        """(first particle, count, label) of each scene entry the particles came from (messages)."""
        self.drum = copy.deepcopy(builder.drum)
        self.inflows = copy.deepcopy(getattr(builder, "inflows", []))
        """Inflows (``warpdem.scene.flows.InflowSpec``): a Simulation of this model feeds them."""
        self.outflows = copy.deepcopy(getattr(builder, "outflows", []))
        """Outlets (``warpdem.scene.flows.OutflowSpec``)."""
        """The drum (``warpdem.scene.drum.DrumLayout``: its walls that turn, speed, species) or None."""
        self.pair_table = pair_table(materials, builder.pair_overrides)
        self.gravity = np.asarray(builder.gravity, dtype=np.float64)
        host = builder.particle_arrays()
        n = host["radius"].shape[0]
        self.particle_count = n
        self._set_periodic(builder.periodic, host, builder.walls)
        self.periodic = self._periodic_struct()
        """The periodic boundary as the kernels take it (``kernels.periodic.PeriodicBox``)."""
        self.initial = host
        density = np.array([materials[k].density for k in host["material"]], dtype=np.float64)
        mass = density * (4.0 / 3.0) * math.pi * host["radius"] ** 3
        self.particle_mass_host = mass
        self.particle_inertia_host = 0.4 * mass * host["radius"] ** 2
        self.max_particle_radius = float(host["radius"].max())
        self.min_particle_radius = float(host["radius"].min())
        # (4/3) pi rho of each material as the kernels hold it (float32): checked, then copied over
        material_mass = np.array([(4.0 / 3.0) * math.pi * m.density for m in materials], dtype=np.float32)
        _check_representable(self, builder, materials, material_mass, host)
        self.particle_id = np.arange(n, dtype=np.int32)
        with wp.ScopedDevice(self.device):
            self.material_mass = wp.array(material_mass, dtype=float)
            self.pair_parameters = wp.array([_device_pair(p) for p in self.pair_table], dtype=PairParameters)
            self._build_walls(builder.walls)
        self.pairs = PairTable()
        """The pair table and the materials' (4/3) pi rho as the kernels take them."""
        self.pairs.material_mass, self.pairs.parameters = self.material_mass, self.pair_parameters
        self.pairs.material_count = self.material_count
        self.initial_contacts = self._checked_contacts(builder.initial_contacts)
        """Tangential springs the first contacts start with (``SceneBuilder.set_initial_contacts``:
        pairs by stable id or wall key, springs), or None."""
        self.initial_overlaps = self.check_initial_overlaps(max_initial_overlap) if check_overlaps else None
        """The overlaps the scene starts with (``InitialOverlaps``; None where the check was skipped)."""
        return self

    def _checked_contacts(self, contacts):
        if contacts is None:
            return None
        pairs, springs = contacts
        n, keys = self.particle_count, self.wall_count + self.wall_sphere_count + self.meshes.key_count
        bad = (pairs[:, 0] < 0) | (pairs[:, 0] >= n) | (pairs[:, 1] >= n) | (pairs[:, 1] < -keys) | (
            pairs[:, 0] == pairs[:, 1])
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise SceneError(f"initial contact {pairs[k].tolist()} names no particle or wall of this scene ({n} "
                             f"particles, {keys} wall keys)", key="initial_contacts")
        return pairs, springs

    def _set_periodic(self, periodic, host, walls) -> None:
        self.periodic_length = 0.0
        self.periodic_axis = np.array([1.0, 0.0, 0.0])
        self.periodic_origin = np.zeros(3)
        if periodic is None:
            return
        radius = host["radius"]
        sphere_max = max([float(w.sphere_radii.max()) for w in walls if w.kind == "spheres"], default=0.0)
        # A particle must never reach a partner and that partner's image: L > 2 x the longest query.
        longest = float(radius.max()) + max(float(radius.max()), sphere_max)
        if periodic.length <= 2.0 * longest:
            raise SceneError(f"{periodic.length:g} m is too short: must exceed {2 * longest:.4g} m (twice the largest "
                             "contact distance), so that no sphere touches another and its image", key="periodic.length")
        for wall in walls:
            if wall.kind == "plane" and abs(float(wall.direction @ periodic.axis)) > 1e-9:
                raise SceneError(f"{wall.label} cuts the periodic axis: a periodic boundary needs walls parallel "
                                 "to it (use ends = \"walls\" instead)", key="walls")
            if wall.kind == "cylinder" and abs(abs(float(wall.direction @ periodic.axis)) - 1.0) > 1e-9:
                raise SceneError(f"{wall.label}'s axis is not the periodic axis", key="walls")
        self.periodic_length = float(periodic.length)
        self.periodic_axis = periodic.axis
        self.periodic_origin = periodic.origin
        # Particles start inside the periodic cell (the wrap keeps them there).
        along = (host["position"] - periodic.origin) @ periodic.axis
        host["position"] = host["position"] - np.outer(np.floor(along / periodic.length) * periodic.length,
                                                       periodic.axis)

    @property
    def has_flows(self) -> bool:
        """Whether grains enter or leave (inflows or outflows)."""
        return bool(self.inflows or self.outflows)

    @property
    def is_periodic(self) -> bool:
        return self.periodic_length > 0.0

    def _periodic_struct(self) -> PeriodicBox:
        """The kernels' periodic boundary (float64): the cell's start (m), unit axis, period (m; 0: none)."""
        box = PeriodicBox()
        box.origin, box.axis = wp.vec3d(*self.periodic_origin), wp.vec3d(*self.periodic_axis)
        box.length = wp.float64(self.periodic_length)
        return box

    @property
    def material_count(self) -> int:
        return len(self.material_names)

    @property
    def contact_models(self) -> ContactModels:
        """The contact laws the pair table uses, for which the contact kernels carry code."""
        def used(key: str, value: str) -> bool:
            return any(getattr(pair, key) == value for pair in self.pair_table)

        return ContactModels(hertz=used("normal_model", "hertz"), rolling_constant=used("rolling_model", "constant"),
                             rolling_epsd=used("rolling_model", "epsd"), sjkr=used("cohesion_model", "sjkr"),
                             jkr=used("cohesion_model", "jkr"),
                             projected_spring=used("tangential_convention", "liggghts"))

    @property
    def has_rolling_springs(self) -> bool:
        """Whether a material pair has EPSD rolling resistance, whose spring each contact keeps."""
        return any(p.rolling_model == "epsd" for p in self.pair_table)

    def pair(self, material_a: str, material_b: str) -> PairProperties:
        """The pair-table entry of two materials, by name."""
        a, b = self.material_names.index(material_a), self.material_names.index(material_b)
        return self.pair_table[a * self.material_count + b]

    def _build_walls(self, walls) -> None:
        self.walls = walls
        self.wall_count = len(walls)
        index = {name: k for k, name in enumerate(self.material_names)}
        sphere_first, sphere_max, sphere_positions, sphere_radii, sphere_wall = [], [], [], [], []
        first = 0
        for w, wall in enumerate(walls):
            sphere_first.append(first)
            count = wall.sphere_positions.shape[0]
            sphere_max.append(float(wall.sphere_radii.max()) if count else 0.0)
            sphere_positions.append(wall.sphere_positions)
            sphere_radii.append(wall.sphere_radii)
            sphere_wall.append(np.full(count, w, dtype=np.int32))
            first += count
        self.wall_sphere_count = first
        vec = lambda rows, dtype=wp.vec3: wp.array(np.asarray(rows, dtype=np.float64).reshape(-1, 3), dtype=dtype)  # noqa: E731
        self.wall_kind = wp.array([_WALL_KIND_CODES[w.kind] for w in walls], dtype=wp.int32)
        self.wall_material = wp.array([index[w.material] for w in walls], dtype=wp.int32)
        self.wall_point = vec([w.point for w in walls], wp.vec3d)
        self.wall_direction = vec([w.direction for w in walls], wp.vec3d)
        self.wall_radius = wp.array([w.radius for w in walls], dtype=wp.float64)
        self.wall_side = wp.array([1.0 if w.side == "inside" else -1.0 for w in walls], dtype=float)
        self.wall_center_initial = vec([w.rotation_center for w in walls], wp.vec3d)
        self.wall_velocity = vec([w.motion.velocity for w in walls])
        self.wall_angular_velocity = vec([w.motion.angular_velocity for w in walls])
        self.wall_sphere_max_radius = wp.array(sphere_max, dtype=float)
        cat = lambda parts, shape: np.concatenate(parts) if parts else np.zeros(shape)  # noqa: E731
        self.wall_sphere_position_host = cat(sphere_positions, (0, 3))
        self.wall_sphere_radius_host = cat(sphere_radii, (0,))
        self.wall_sphere_position = vec(self.wall_sphere_position_host, wp.vec3d)
        self.wall_sphere_radius = wp.array(self.wall_sphere_radius_host, dtype=float)
        self.wall_sphere_wall = wp.array(cat(sphere_wall, (0,)).astype(np.int32), dtype=wp.int32)
        # Each sphere wall gets a cell table of its spheres in its own t = 0 frame, built once.
        self.wall_sphere_cells, self.wall_sphere_cell_bytes = wall_sphere_cells(
            walls, sphere_first, [self.max_particle_radius + r for r in sphere_max], self.device)
        """The sphere walls' cell tables (``kernels.wall_sphere_cells``) and their bytes."""
        self.wall_spheres = WallSpheres()
        """The wall spheres as the kernels take them (``kernels.wall_sphere_cells.WallSpheres``)."""
        self.wall_spheres.position, self.wall_spheres.radius = self.wall_sphere_position, self.wall_sphere_radius
        self.wall_spheres.wall, self.wall_spheres.max_radius = self.wall_sphere_wall, self.wall_sphere_max_radius
        self.wall_spheres.cells = self.wall_sphere_cells
        self.meshes = DeviceMeshes(walls, self.device)

    def particle_label(self, index: int) -> str:
        """Which scene entry the particle of stable id ``index`` came from (for error messages)."""
        for first, count, label in self.particle_blocks:
            if first <= index < first + count:
                return label if count == 1 else f"{label}, particle {index - first}"
        if index >= self.particle_count:
            return f"grain {index} (fed in)"
        return f"particle {index}"

    # --- checks ------------------------------------------------------------------------------
    def check_initial_overlaps(self, max_fraction: float = DEFAULT_MAX_INITIAL_OVERLAP) -> "InitialOverlaps":
        """The overlaps the scene starts with, between spheres and against walls and wall spheres;
        an overlap deeper than ``max_fraction`` of the smaller radius is refused (SceneError)."""
        host = self.initial
        position, radius = host["position"], host["radius"]
        n = self.particle_count
        label = self.particle_label
        found = _OverlapTally(float(max_fraction))
        with wp.ScopedDevice(self.device):
            exact = wp.array(position, dtype=wp.vec3d)
            exact_radius = wp.array(radius, dtype=wp.float64)
            rounded = wp.array(position, dtype=wp.vec3)
            reach = 2.0 * self.max_particle_radius * (1.0 + 1e-5)
            search = _float32_grid_radius(reach, position)
            grid = wp.HashGrid(*hash_grid_shape(position, reach))
            grid.build(rounded, reach)

            def largest(grid_id, others, other_radii, points, points_exact, radii, query_radius, same_set):
                outputs = [wp.zeros(len(radii), dtype=dtype) for dtype in (wp.int32, wp.float64, wp.int32)]
                wp.launch(largest_initial_overlap, len(radii),
                          inputs=[grid_id, others, other_radii, points, points_exact, radii, query_radius, same_set,
                                  wp.float64(INITIAL_OVERLAP_ROUNDING)],
                          outputs=outputs)
                return [a.numpy() for a in outputs]

            partner, overlap, count = largest(grid.id, exact, exact_radius, rounded, exact, exact_radius, search, 1)
            found.add(np.arange(n), partner, overlap, count, radius, radius, label, label, pairs_counted_twice=True)
            if self.is_periodic:
                # Across the boundary: the particles near the upper end, moved down one period,
                # against all particles (each pair across the boundary is seen once this way).
                along = (position - self.periodic_origin) @ self.periodic_axis
                near = np.flatnonzero(along > self.periodic_length - reach)
                if near.size:
                    shifted = position[near] - self.periodic_length * self.periodic_axis
                    partner, overlap, count = largest(grid.id, exact, exact_radius, wp.array(shifted, dtype=wp.vec3),
                                                      wp.array(shifted, dtype=wp.vec3d),
                                                      wp.array(radius[near], dtype=wp.float64), search, 0)
                    found.add(near, partner, overlap, count, radius, radius, label,
                              lambda j: f"{label(j)} across the periodic boundary")
            for w, wall in enumerate(self.walls):
                if wall.kind == "spheres":
                    sphere_reach = (self.max_particle_radius + float(wall.sphere_radii.max())) * (1.0 + 1e-5)
                    wall_grid = wp.HashGrid(*hash_grid_shape(wall.sphere_positions, sphere_reach))
                    wall_grid.build(wp.array(wall.sphere_positions, dtype=wp.vec3), sphere_reach)
                    partner, overlap, count = largest(
                        wall_grid.id, wp.array(wall.sphere_positions, dtype=wp.vec3d),
                        wp.array(wall.sphere_radii, dtype=wp.float64), rounded, exact, exact_radius,
                        _float32_grid_radius(sphere_reach, wall.sphere_positions), 0)
                    found.add(np.arange(n), partner, overlap, count, radius, wall.sphere_radii, label,
                              lambda j, wall=wall: f"{wall.label}, sphere {j}")
                else:
                    if wall.kind == "mesh":  # (float32 distances: a touching placement within 1e-5 R)
                        depth, rounding = mesh_depths(wall.mesh, position, radius), 1e-5
                    else:
                        depth, rounding = _analytic_wall_overlap(wall, position, radius), INITIAL_OVERLAP_ROUNDING
                    touching = depth > rounding * radius
                    found.add(np.arange(n), np.where(touching, 0, -1), np.where(touching, depth, 0.0),
                              touching.astype(np.int32), radius, np.full(1, np.inf), label,
                              lambda j, wall=wall: wall.label)
        return found.report()

def _float32_grid_radius(reach: float, points: np.ndarray) -> float:
    """A float32 hash grid's query radius that finds every point within ``reach`` (m) of a query
    whatever the float32 rounding of the points and the query (``kernels.precision``)."""
    largest = float(np.abs(np.asarray(points)).max(initial=0.0)) + reach
    return (reach + 4.0 * 2.0**-24 * largest) * (1.0 + 1e-6)


@dataclass(frozen=True)
class InitialOverlaps:
    """The overlaps a scene starts with (``Model.initial_overlaps``)."""

    contacts: int
    """Particle pairs and particle-wall contacts that overlap."""
    largest: float
    """The deepest overlap relative to the smaller radius, m."""
    largest_fraction: float
    """That overlap as a fraction of the smaller radius."""
    between: str
    """Where it is (the two partners)."""
    limit: float
    """The fraction of the smaller radius allowed (``simulation.max_initial_overlap``)."""

    def summary(self) -> dict:
        return dict(contacts=self.contacts, largest=self.largest, largest_fraction=self.largest_fraction,
                    between=self.between, limit=self.limit)

    def line(self) -> str:
        if self.contacts == 0:
            return "no initial overlaps"
        return (f"{self.contacts} initial contacts overlap, the deepest {self.largest:.3g} m "
                f"({100 * self.largest_fraction:.3g} % of the smaller radius: {self.between}; "
                f"max_initial_overlap = {self.limit:g})")


class _OverlapTally:
    """Collects the overlaps found per particle by ``largest_initial_overlap`` (and the walls')."""

    def __init__(self, limit: float):
        self.limit = limit
        self.contacts = 0
        self.worst = None  # (fraction, overlap, particle, partner, radii)
        self.too_deep = 0

    def add(self, index, partner, overlap, count, radius, other_radius, label, other_label,
            pairs_counted_twice: bool = False) -> None:
        """Per particle ``index[k]``: its worst ``partner[k]`` (-1: none), ``overlap[k]`` (m) and the
        number of partners it overlaps; radii of the particles and of the partners."""
        self.contacts += int(count.sum()) // (2 if pairs_counted_twice else 1)
        has = np.flatnonzero(partner >= 0)
        if has.size == 0:
            return
        own = radius[index[has]]
        other = other_radius[np.minimum(partner[has], len(other_radius) - 1)]
        fraction = overlap[has] / np.minimum(own, other)
        self.too_deep += int(np.count_nonzero(fraction > self.limit))
        k = int(np.argmax(fraction))
        if self.worst is None or fraction[k] > self.worst[0]:
            i, j = int(index[has[k]]), int(partner[has[k]])
            radii = f"radii {own[k]:g} and {other[k]:g} m" if np.isfinite(other[k]) else f"radius {own[k]:g} m"
            self.worst = (float(fraction[k]), float(overlap[has[k]]), label(i), other_label(j), radii)

    def report(self) -> InitialOverlaps:
        if self.worst is None:
            return InitialOverlaps(0, 0.0, 0.0, "", self.limit)
        fraction, overlap, first, second, radii = self.worst
        if fraction > self.limit:
            raise SceneError(
                f"{first} overlaps {second} by {overlap:.3g} m ({radii}; {100 * fraction:.3g} % of the smaller "
                f"radius): initial positions may overlap by at most simulation.max_initial_overlap = {self.limit:g} "
                f"of the smaller radius ({self.too_deep} overlap more)", key="particles")
        return InitialOverlaps(self.contacts, overlap, fraction, f"{first} and {second}", self.limit)


def _analytic_wall_overlap(wall, position: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Overlap (m) of each sphere with a plane or cylinder at t = 0, float64."""
    if wall.kind == "plane":
        return radius - (position - wall.point) @ wall.direction
    offset = position - wall.point
    radial = offset - np.outer(offset @ wall.direction, wall.direction)
    rho = np.linalg.norm(radial, axis=1)
    side = 1.0 if wall.side == "inside" else -1.0
    return radius - side * (wall.radius - rho)


def _device_pair(p: PairProperties) -> PairParameters:
    d = PairParameters()
    d.normal_stiffness = p.normal_stiffness
    d.normal_stiffness_per_radius = p.normal_stiffness_per_radius
    d.tangential_stiffness = p.tangential_stiffness
    d.tangential_stiffness_ratio = p.tangential_stiffness_ratio
    d.normal_damping = p.normal_damping
    d.normal_damping_ratio = p.normal_damping_ratio
    d.tangential_damping = p.tangential_damping
    d.tangential_damping_ratio = p.tangential_damping_ratio
    d.friction = p.friction
    d.clip_normal_force = 1 if p.clip_normal_force else 0
    d.normal_model = MODEL_CHOICES["normal_model"].index(p.normal_model)
    d.rolling_model = MODEL_CHOICES["rolling_model"].index(p.rolling_model)
    d.rolling_friction = p.rolling_friction
    d.rolling_damping = p.rolling_damping
    d.cohesion_model = MODEL_CHOICES["cohesion_model"].index(p.cohesion_model)
    d.cohesion_energy_density = p.cohesion_energy_density
    d.surface_energy = p.surface_energy
    d.tangential_convention = MODEL_CHOICES["tangential_convention"].index(p.tangential_convention)
    return d
