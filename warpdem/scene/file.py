"""Scene files (TOML) onto the builder API.

A scene file has these tables (units SI; see README "Scene-file reference"):

    [simulation]        device, integrator, dt, min_steps_per_contact, gravity, duration,
                        output_interval, seed, neighbor_skin, neighbor_capacity,
                        max_neighbors, fps, checkpoint_interval, usd, track_orientation,
                        sort_interval, sort_curve, max_initial_overlap, initial_state,
                        max_impact_speed, rayleigh_fraction
    [materials.NAME]    density, normal_stiffness | youngs_modulus, tangential_stiffness |
                        poisson_ratio, restitution | normal_damping, tangential_damping,
                        friction, clip_normal_force, normal_model, tangential_model,
                        tangential_convention, rolling_model, rolling_friction,
                        rolling_damping, cohesion_model, cohesion_energy_density,
                        surface_energy (``warpdem.scene.materials``)
    [[material_pairs]]  materials = ["a", "b"], then any pair property to override
    [[particles]]       material, radius, position, velocity, angular_velocity; or file
                        (a CSV of grains, ``warpdem.scene.particle_files``) with material
    [[lattices]]        material, radius, origin, counts, spacing, velocity, random_speed
    [[walls]]           type = "plane" | "cylinder" | "spheres", material, velocity,
                        angular_velocity, rotation_center, label, and per type:
                        plane: point, normal; cylinder: axis_point, axis, radius, side;
                        spheres: radius and positions | file (CSV of x,y,z[,radius] rows)

Every problem is one :class:`~warpdem.errors.SceneError` naming the file, the key (e.g.
``particles[2].radius``) and what is allowed.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from warpdem.engine.limits import Limits
from warpdem.io.inputs import check_nesting, read_csv_rows, read_toml
from warpdem.scene import validate as schema
from warpdem.scene.builder import WALL_TYPES, SceneBuilder
from warpdem.errors import SceneError
from warpdem.scene.materials import MATERIAL_KEYS, PAIR_KEYS
from warpdem.scene.settings import BY_NAME, RunSettings
from warpdem.scene.particle_files import read_particle_csv, read_state

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TOP_LEVEL_KEYS = ("simulation", "materials", "material_pairs", "particles", "lattices", "walls", "drum", "stages",
                  "inflows", "outflows")
SIMULATION_KEYS = tuple(BY_NAME)
DRUM_KEYS = ("radius", "length", "center", "axis", "rpm", "froude", "material", "wall", "wall_sphere_radius", "ends",
             "end_caps_rotate", "fill_fraction", "packing_fraction", "fraction_basis", "initial_speed", "species",
             "inclination", "dam_height", "feed_opening", "lifters", "wall_file", "wall_facets",
             "wall_segments")
SPECIES_KEYS = ("name", "diameter", "fraction", "material", "color")
PARTICLE_KEYS = ("material", "radius", "position", "velocity", "angular_velocity", "label", "file")
PARTICLE_FILE_KEYS = ("file", "material", "velocity", "angular_velocity", "label")
LATTICE_KEYS = ("material", "radius", "origin", "counts", "spacing", "velocity", "random_speed", "label")
WALL_COMMON_KEYS = ("type", "material", "velocity", "angular_velocity", "rotation_center", "label")
WALL_KEYS = {
    "plane": WALL_COMMON_KEYS + ("point", "normal"),
    "cylinder": WALL_COMMON_KEYS + ("axis_point", "axis", "radius", "side"),
    "spheres": WALL_COMMON_KEYS + ("positions", "file", "radius"),
    "mesh": WALL_COMMON_KEYS + ("file", "scale", "translate", "rotate", "follows_drum", "feature_angle"),
}


@dataclass
class Scene:
    """A parsed scene: the builder plus the run settings and the raw tables."""

    builder: SceneBuilder
    settings: RunSettings
    path: Path | None = None
    table: dict = field(default_factory=dict)
    drum: object = None
    """``warpdem.scene.drum.DrumLayout`` when the scene has a [drum]."""
    stages: list = field(default_factory=list)
    """``warpdem.run.stages`` stages: the [[stages]], or one ``RunFor`` of a plain scene's duration."""
    text: str = ""
    """The scene file's text (kept in checkpoints so that a resume rebuilds the same scene)."""
    overrides: tuple = ()


def parse_override(text: str) -> tuple[list, object]:
    """``section.key=value`` (value in TOML syntax; bare words are strings) -> (path, value).

    A path component that is an integer indexes an array of tables: ``particles.0.velocity``.
    """
    if "=" not in text:
        raise SceneError(f"--set needs section.key=value, got {text!r}", key="--set")
    path_text, value_text = text.split("=", 1)
    path = [int(p) if p.isdigit() else p for p in path_text.strip().split(".")]
    if len(path) < 2 or any(p == "" for p in path):
        raise SceneError(f"--set needs section.key=value, got {text!r}", key="--set")
    try:
        value = tomllib.loads(f"v = {value_text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    except RecursionError:
        raise SceneError(f"--set {path_text.strip()}=...: arrays or tables nested too deep", key="--set") from None
    check_nesting(value, key=path_text.strip())
    return path, value


def apply_overrides(table: dict, overrides) -> dict:
    for text in overrides or ():
        path, value = parse_override(text)
        node = table
        for depth, part in enumerate(path[:-1]):
            where = ".".join(str(p) for p in path[: depth + 1])
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise SceneError(f"--set {text}: there is no entry {part} here", key=where)
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise SceneError(f"--set {text}: '{where}' is not a table", key=where)
                if part not in node and depth == 0 and part not in TOP_LEVEL_KEYS:
                    raise SceneError(schema.unknown_key_message(part, TOP_LEVEL_KEYS), key=where)
                node = node.setdefault(part, {})
        last = path[-1]
        if isinstance(last, int) or not isinstance(node, dict):
            raise SceneError(f"--set {text}: can only set a key of a table", key=".".join(map(str, path)))
        node[last] = value
    return table


def read_scene_table(path, overrides=()) -> tuple[dict, str]:
    """A scene file's table with the ``--set`` overrides applied, and the file's text (nothing
    built yet); errors name the file."""
    path = Path(path)
    file = str(path)
    table, text = read_toml(path, what="scene file")
    try:
        apply_overrides(table, overrides)
    except SceneError as error:
        raise error.located(file=file) from None
    return table, text


def load_scene(path, overrides=(), device=None) -> Scene:
    """Read a scene file (plus ``--set`` overrides) into a :class:`Scene`; ``device`` (the run's,
    when it overrides ``simulation.device``) sets the memory the scene may fill."""
    path = Path(path)
    table, text = read_scene_table(path, overrides)
    try:
        scene = scene_from_table(table, base_dir=path.parent.resolve(), path=path, device=device)
    except SceneError as error:
        raise error.located(file=str(path)) from None
    scene.text, scene.overrides = text, tuple(overrides or ())
    return scene


def scene_from_table(table: dict, base_dir: Path | None = None, path: Path | None = None, device=None) -> Scene:
    """Build a :class:`Scene` from a parsed TOML document (a dict) for a run on ``device``
    (default: ``simulation.device``)."""
    base_dir = Path(base_dir or ".")
    schema.check_keys(table, TOP_LEVEL_KEYS, required=("materials",))
    staged = "stages" in table or "drum" in table
    settings = _settings(table.get("simulation", {}), staged)
    builder = SceneBuilder(gravity=settings.gravity, limits=Limits.from_settings(settings, device))
    materials = table["materials"]
    if not isinstance(materials, dict) or not materials:
        raise SceneError("must hold at least one [materials.NAME] table", key="materials")
    for name, props in materials.items():
        schema.check_keys(props, MATERIAL_KEYS, where=f"materials.{name}")
        builder.add_material(name, **props)
    for index, pair in enumerate(_array_of_tables(table, "material_pairs")):
        where = f"material_pairs[{index}]"
        schema.check_keys(pair, ("materials",) + PAIR_KEYS, required=("materials",), where=where)
        names = pair["materials"]
        if not (isinstance(names, list) and len(names) == 2 and all(isinstance(n, str) for n in names)):
            raise SceneError(f"must be two material names, e.g. [\"glass\", \"steel\"], got {names!r}",
                             key=f"{where}.materials")
        for name in names:
            builder._check_material(name, key=f"{where}.materials")
        props = {k: v for k, v in pair.items() if k != "materials"}
        try:
            builder.set_material_pair(names[0], names[1], **props)
        except SceneError as error:
            raise error.located(key=where) from None
    rng = np.random.default_rng(settings.seed)
    bed = None
    if settings.initial_state is not None:
        given = [k for k in ("particles", "lattices") if table.get(k)]
        if given:
            raise SceneError(f"a scene with simulation.initial_state takes its grains from that file: remove "
                             f"[[{given[0]}]]", key=given[0])
        bed = _add_initial_state(builder, base_dir / settings.initial_state)
    for index, entry in enumerate(_array_of_tables(table, "particles")):
        _add_particle(builder, entry, f"particles[{index}]", base_dir)
    for index, entry in enumerate(_array_of_tables(table, "lattices")):
        _add_lattice(builder, entry, f"lattices[{index}]", rng)
    followers = []
    for index, entry in enumerate(_array_of_tables(table, "walls")):
        if _add_wall(builder, entry, f"walls[{index}]", base_dir):
            followers.append((index, len(builder.walls) - 1))
    drum = _add_drum(builder, table["drum"], settings, bed, base_dir) if "drum" in table else None
    for index, w in followers:
        if drum is None:
            raise SceneError("follows_drum = true needs a [drum] to follow", key=f"walls[{index}].follows_drum")
        wall = builder.walls[w]
        if wall.motion.rotation_center is None:
            wall.motion.rotation_center = np.array(drum.spec.center, dtype=np.float64)
        axis = np.asarray(drum.spec.axis, dtype=np.float64)
        wall.direction = axis / np.linalg.norm(axis)  # (the axis it turns about: mesh_walls_moved's bound)
        drum.rotating_walls.append(w)
    _add_flows(builder, table, settings)
    flows = (builder.inflows, builder.outflows)
    stages = [_stage(entry, f"stages[{k}]", drum, flows) for k, entry in enumerate(_array_of_tables(table, "stages"))]
    if "drum" in table and not stages:
        raise SceneError("a [drum] scene needs [[stages]] (e.g. a settle stage, then a rotate stage)", key="stages")
    if builder.particle_count == 0:
        raise SceneError("the scene has no particles: add [[particles]], [[lattices]] or a [drum]", key="particles")
    if not stages:
        from warpdem.run.stages import RunFor

        stages = [RunFor(duration=settings.duration)]
    return Scene(builder=builder, settings=settings, path=path, table=table, drum=drum, stages=stages)


def _add_drum(builder: SceneBuilder, table: dict, settings: RunSettings, bed=None, base_dir: Path = Path(".")):
    """The [drum] (checked by ``DrumSpec`` and ``Species`` themselves); with ``bed`` (grains from
    simulation.initial_state: their species from the file, else from their material and
    diameter) its walls around those grains."""
    from warpdem.scene.drum import DEFAULT_COLORS, DrumSpec, Species, bed_species, build_drum

    schema.check_keys(table, DRUM_KEYS, required=("radius", "length", "material", "fill_fraction", "species"),
                      where="drum")
    species_tables = table["species"]
    if not isinstance(species_tables, list) or not species_tables:
        raise SceneError("must hold at least one [[drum.species]] table", key="drum.species")
    species = []
    for k, entry in enumerate(species_tables):
        at = f"drum.species[{k}]"
        schema.check_keys(entry, SPECIES_KEYS, required=("diameter", "material"), where=at)
        options = dict(dict(name=f"species {k}", color=DEFAULT_COLORS[k % len(DEFAULT_COLORS)]), **entry)
        species.append(_located(at, lambda: Species(**options)))
        builder._check_material(species[-1].material, key=f"{at}.material")
    options = {k: v for k, v in table.items() if k != "species"}
    if "wall_file" in options:  # (relative to the scene file)
        options["wall_file"] = base_dir / schema.string(options["wall_file"], "drum.wall_file")
    spec = _located("drum", lambda: DrumSpec(species=species, seed=settings.seed, **options))
    if bed is not None:
        layout = build_drum(builder, spec, bed=bed_species(spec, bed.radius, bed.material, bed.species))
    else:
        layout = build_drum(builder, spec)
    builder.drum = layout
    return layout


def _add_flows(builder: SceneBuilder, table: dict, settings: RunSettings) -> None:
    """[[inflows]] and [[outflows]] (``warpdem.scene.flows``)."""
    from warpdem.scene.flows import check_flows, parse_inflow, parse_outflow

    inflows, outflows = _array_of_tables(table, "inflows"), _array_of_tables(table, "outflows")
    if inflows and builder.drum is None:
        raise SceneError("an inflow feeds the species of a [drum], and this scene has none", key="inflows")
    for k, entry in enumerate(outflows):
        builder.outflows.append(parse_outflow(entry, f"outflows[{k}]", np.asarray(settings.gravity)))
    names = [s.name for s in builder.drum.spec.species] if builder.drum is not None else []
    for k, entry in enumerate(inflows):
        builder.inflows.append(parse_inflow(entry, f"inflows[{k}]", names, settings.seed + 1 + k))
    check_flows(builder, [f"inflows[{k}]" for k in range(len(inflows))], [])


def _stage(entry: dict, where: str, drum, flows=((), ())):
    """A [[stages]] table as a ``warpdem.run.stages`` stage (which checks its own values)."""
    from warpdem.run.stages import STAGE_TYPES

    if not isinstance(entry, dict) or "type" not in entry:
        raise SceneError(f"missing (required): one of {', '.join(STAGE_TYPES)}", key=f"{where}.type")
    kind = schema.string(entry["type"], f"{where}.type", STAGE_TYPES)
    # A stage's keys are its class's fields (declared once, there).
    keys = ("type", "name") + tuple(f.name for f in fields(STAGE_TYPES[kind]) if f.name != "name")
    schema.check_keys(entry, keys, where=where)
    options = {k: v for k, v in entry.items() if k != "type"}
    stage = _located(where, lambda: STAGE_TYPES[kind](**options))
    if kind != "run" and drum is None:
        raise SceneError(f"a {kind} stage turns or stops a [drum], and this scene has none (use type = \"run\")",
                         key=f"{where}.type")
    inflows, outflows = flows
    if kind == "steady" and not (inflows or outflows):
        raise SceneError("a steady stage waits for a steady hold-up, and this scene feeds and discharges no grains "
                         "(add [[inflows]] and an outlet)", key=f"{where}.type")
    names = [f.name for f in inflows]
    for name in (getattr(stage, "feed_rate", None) or {}):
        if name not in names:
            raise SceneError(f"{name!r} is no inflow of this scene (it has {', '.join(map(repr, names)) or 'none'})",
                             key=f"{where}.feed_rate")
    if kind == "rotate" and stage.revolutions is not None and drum.spec.angular_speed == 0.0:
        raise SceneError("revolutions need a turning [drum] (rpm or froude != 0); give duration instead",
                         key=f"{where}.revolutions")
    return stage


def _array_of_tables(table: dict, key: str) -> list:
    entries = table.get(key, [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise SceneError(f"must be an array of tables ([[{key}]])", key=key)
    return entries


def _settings(sim: dict, staged: bool = False) -> RunSettings:
    schema.check_keys(sim, SIMULATION_KEYS, where="simulation")
    return RunSettings.from_table(sim, staged)


def _located(where: str, call):
    try:
        return call()
    except SceneError as error:
        raise error.located(key=where) from None


def _add_particle(builder: SceneBuilder, entry: dict, where: str, base_dir: Path) -> None:
    if isinstance(entry, dict) and "file" in entry:
        schema.check_keys(entry, PARTICLE_FILE_KEYS, where=where)
        name = schema.string(entry["file"], f"{where}.file")
        grains = read_particle_csv(base_dir / name, f"{where}.file")
        default = entry.get("material")
        if default is not None:
            builder._check_material(default, key=f"{where}.material")
        for k, material in enumerate(grains.material):
            if material is None and default is None:
                raise SceneError(f"{name} has no material column: give material", key=f"{where}.material")
            if material is not None:
                builder._check_material(material, key=f"{where}.file (line {grains.extra['lines'][k]})")
        materials = [m if m is not None else default for m in grains.material]
        columns = grains.extra["columns"]
        if "vx" not in columns:  # the entry's velocity for every grain of a file without one
            grains.velocity[:] = schema.vec3(entry.get("velocity", (0.0, 0.0, 0.0)), f"{where}.velocity", "m/s")
        if "wx" not in columns:
            grains.angular_velocity[:] = schema.vec3(entry.get("angular_velocity", (0.0, 0.0, 0.0)),
                                                     f"{where}.angular_velocity", "rad/s")
        _add_grains(builder, grains, materials, entry.get("label", f"{where} ({name})"), where)
        return
    schema.check_keys(entry, PARTICLE_KEYS, required=("material", "radius", "position"), where=where)
    _located(where, lambda: builder.add_particle(
        entry["material"], entry["radius"], entry["position"], velocity=entry.get("velocity", (0.0, 0.0, 0.0)),
        angular_velocity=entry.get("angular_velocity", (0.0, 0.0, 0.0)), label=entry.get("label", where)))


def _add_grains(builder: SceneBuilder, grains, materials: list[str], label: str, where: str) -> None:
    """Grains read from a file, in the file's order (runs of one material become one block each)."""
    start = 0
    while start < grains.count:
        end = start + 1
        while end < grains.count and materials[end] == materials[start]:
            end += 1
        part = slice(start, end)
        _located(where, lambda: builder.add_particles(
            materials[start], grains.radius[part], grains.position[part], velocities=grains.velocity[part],
            angular_velocities=grains.angular_velocity[part], label=label,
            orientations=None if grains.orientation is None else grains.orientation[part]))
        start = end


def _add_initial_state(builder: SceneBuilder, path: Path):
    """The grains of an earlier run's state.npz (and their contact springs): returns them (for a drum's species)."""
    key = "simulation.initial_state"
    grains = read_state(path, key, list(builder.materials))
    _add_grains(builder, grains, grains.material, f"grain of {path.name}", key)
    if grains.contact_pairs is not None and len(grains.contact_pairs):
        builder.set_initial_contacts(grains.contact_pairs, grains.contact_springs)
    return grains


def _add_lattice(builder: SceneBuilder, entry: dict, where: str, rng: np.random.Generator) -> None:
    """A box of spheres on a simple cubic lattice (``SceneBuilder.add_lattice``)."""
    schema.check_keys(entry, LATTICE_KEYS, required=("material", "radius", "origin", "counts"), where=where)
    options = {k: v for k, v in entry.items() if k != "label"}
    _located(where, lambda: builder.add_lattice(**options, seed=rng, label=entry.get("label", where)))


def _read_sphere_csv(file: Path, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Rows ``x,y,z`` or ``x,y,z,radius`` (m); lines starting with '#' and a header row are skipped."""
    rows, header_skipped = [], False
    for number, cells in read_csv_rows(file, what="wall-sphere file (CSV text)", key=f"{where}.file"):
        text = ", ".join(cells)
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and not header_skipped:
                header_skipped = True
                continue  # a header row
            raise SceneError(f"{file.name} line {number}: expected numbers x,y,z[,radius], got {text!r}",
                             key=f"{where}.file") from None
        if len(values) not in (3, 4) or (rows and len(values) != len(rows[0])):
            raise SceneError(f"{file.name} line {number}: expected 3 (x,y,z) or 4 (x,y,z,radius) columns in every row",
                             key=f"{where}.file")
        rows.append(values)
    if not rows:
        raise SceneError(f"{file.name} holds no wall spheres", key=f"{where}.file")
    data = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(data)):
        raise SceneError(f"{file.name}: every value must be finite", key=f"{where}.file")
    return data[:, :3], (data[:, 3] if data.shape[1] == 4 else None)


def _add_wall(builder: SceneBuilder, entry: dict, where: str, base_dir: Path) -> bool:
    """Adds the wall; whether it turns with the [drum] (a mesh's ``follows_drum``)."""
    if not isinstance(entry, dict) or "type" not in entry:
        raise SceneError(f"missing (required): one of {', '.join(WALL_TYPES)}", key=f"{where}.type")
    kind = schema.string(entry["type"], f"{where}.type", WALL_TYPES)
    required = {"plane": ("material", "point", "normal"), "cylinder": ("material", "axis_point", "axis", "radius"),
                "spheres": ("material",), "mesh": ("material", "file")}[kind]
    schema.check_keys(entry, WALL_KEYS[kind], required=required, where=where)
    motion = dict(velocity=entry.get("velocity", (0.0, 0.0, 0.0)),
                  angular_velocity=entry.get("angular_velocity", (0.0, 0.0, 0.0)),
                  rotation_center=entry.get("rotation_center"), label=entry.get("label"))
    if kind == "mesh":
        from warpdem.scene.meshes import read_mesh

        name = schema.string(entry["file"], f"{where}.file")
        vertices, triangles = read_mesh(base_dir / name, key=f"{where}.file")
        placement = {k: entry[k] for k in ("scale", "translate", "rotate", "feature_angle") if k in entry}
        motion["label"] = motion["label"] or f"{where} (mesh {name})"
        _located(where, lambda: builder.add_mesh(vertices, triangles, entry["material"], **placement, **motion))
        return schema.boolean(entry.get("follows_drum", False), f"{where}.follows_drum")
    if kind == "plane":
        _located(where, lambda: builder.add_plane(entry["point"], entry["normal"], entry["material"], **motion))
    elif kind == "cylinder":
        _located(where, lambda: builder.add_cylinder(entry["axis_point"], entry["axis"], entry["radius"],
                                                     entry["material"], side=entry.get("side", "inside"), **motion))
    else:
        if ("positions" in entry) == ("file" in entry):
            raise SceneError("give either positions = [[x, y, z], ...] or file = \"spheres.csv\"",
                             key=f"{where}.positions | file")
        radius = entry.get("radius")
        if "file" in entry:
            name = schema.string(entry["file"], f"{where}.file")
            positions, radii = _read_sphere_csv(base_dir / name, where)
            if radii is None and radius is None:
                raise SceneError("missing: the CSV has no radius column, so give radius", key=f"{where}.radius")
            radius = radii if radii is not None and radius is None else radius
        else:
            positions = entry["positions"]
            if radius is None:
                raise SceneError("missing (required): wall-sphere radius, m", key=f"{where}.radius")
        _located(where, lambda: builder.add_wall_spheres(positions, radius, entry["material"], **motion))


__all__ = ["Scene", "RunSettings", "load_scene", "scene_from_table", "apply_overrides", "parse_override"]
