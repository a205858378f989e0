"""Scene files (TOML) onto the builder API.

A scene file has these tables (units SI; see README "Scene-file reference"):

    [simulation]        device, integrator, dt, min_steps_per_contact, gravity, duration,
                        output_interval, seed, neighbor_skin, neighbor_capacity,
                        max_neighbors, fps, checkpoint_interval, usd, track_orientation,
                        sort_interval, sort_curve, max_initial_overlap, initial_state
    [materials.NAME]    density, normal_stiffness | youngs_modulus, tangential_stiffness |
                        poisson_ratio, restitution | normal_damping, tangential_damping,
                        friction, clip_normal_force
    [[material_pairs]]  materials = ["a", "b"], then any pair property to override
    [[particles]]       material, radius, position, velocity, angular_velocity; or file
                        (a CSV of grains, ``warpdem.particle_files``) with material
    [[lattices]]        material, radius, origin, counts, spacing, velocity, random_speed
    [[walls]]           type = "plane" | "cylinder" | "spheres", material, velocity,
                        angular_velocity, rotation_center, label, and per type:
                        plane: point, normal; cylinder: axis_point, axis, radius, side;
                        spheres: radius and positions | file (CSV of x,y,z[,radius] rows)

Every problem is one :class:`~warpdem.errors.SceneError` naming the file, the key (e.g.
``particles[2].radius``) and what is allowed.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import schema
from .builder import CYLINDER_SIDES, WALL_TYPES, SceneBuilder
from .device import DEVICE_CHOICES
from .errors import SceneError
from .integrators import INTEGRATORS
from .materials import MATERIAL_KEYS, PAIR_KEYS
from .reorder import SORT_CURVES
from .model import DEFAULT_MAX_INITIAL_OVERLAP
from .particle_files import read_particle_csv, read_state
from .timestep import DEFAULT_STEPS_PER_CONTACT

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TOP_LEVEL_KEYS = ("simulation", "materials", "material_pairs", "particles", "lattices", "walls", "drum", "stages")
SIMULATION_KEYS = ("device", "integrator", "dt", "min_steps_per_contact", "gravity", "duration", "output_interval",
                   "seed", "neighbor_capacity", "max_neighbors", "neighbor_skin", "fps", "checkpoint_interval", "usd",
                   "track_orientation", "sort_interval", "sort_curve", "max_initial_overlap", "initial_state")
DRUM_KEYS = ("radius", "length", "center", "axis", "rpm", "froude", "material", "wall", "wall_sphere_radius", "ends",
             "end_caps_rotate", "fill_fraction", "packing_fraction", "fraction_basis", "initial_speed", "species")
SPECIES_KEYS = ("name", "diameter", "fraction", "material", "color")
STAGE_KEYS = {
    "settle": ("type", "name", "kinetic_energy_below", "relative_kinetic_energy_below", "max_duration",
               "min_duration"),
    "rotate": ("type", "name", "revolutions", "duration"),
}
PARTICLE_KEYS = ("material", "radius", "position", "velocity", "angular_velocity", "label", "file")
PARTICLE_FILE_KEYS = ("file", "material", "velocity", "angular_velocity", "label")
LATTICE_KEYS = ("material", "radius", "origin", "counts", "spacing", "velocity", "random_speed", "label")
WALL_COMMON_KEYS = ("type", "material", "velocity", "angular_velocity", "rotation_center", "label")
WALL_KEYS = {
    "plane": WALL_COMMON_KEYS + ("point", "normal"),
    "cylinder": WALL_COMMON_KEYS + ("axis_point", "axis", "radius", "side"),
    "spheres": WALL_COMMON_KEYS + ("positions", "file", "radius"),
}


@dataclass
class RunSettings:
    """The ``[simulation]`` table, checked (SI units)."""

    device: str = "auto"
    integrator: str = "gear5"
    dt: float | str = "auto"
    min_steps_per_contact: float = DEFAULT_STEPS_PER_CONTACT
    gravity: tuple = (0.0, 0.0, -9.81)
    duration: float = 0.0
    """Simulated time to run, s."""
    output_interval: float = 0.0
    """Simulated time between energy.csv rows, s (0: 100 rows over the duration)."""
    seed: int = 0
    neighbor_capacity: float | None = None
    """Neighbour-list entries per particle at the start (None: from the packing; grows when needed)."""
    max_neighbors: float = 256.0
    """Entries per particle past which the run stops instead of growing its lists."""
    neighbor_skin: float | str = "auto"
    """Verlet-list skin, m, or "auto" (0.2 x the smallest radius)."""
    fps: float = 0.0
    """Trajectory frames per simulated second (0: one per output_interval)."""
    checkpoint_interval: float = 600.0
    """Wall-clock seconds between checkpoints during a stage (stage ends always write one)."""
    usd: bool = True
    """Write trajectory.usdc for staged (drum) runs."""
    track_orientation: bool = True
    """Turn each sphere's orientation quaternion with its angular velocity (False: they stay as built)."""
    sort_interval: int | str = "auto"
    """Steps between reorders of the particles by grid cell (0: never; "auto": every 1000 steps
    from 4096 particles; ``Simulation(sort_interval=)``)."""
    sort_curve: str = "rows"
    """The order of the cells a reorder puts the particles in: "rows" or "morton"."""
    max_initial_overlap: float = DEFAULT_MAX_INITIAL_OVERLAP
    """Initial overlaps accepted, as a fraction of the smaller radius (deeper ones are refused)."""
    initial_state: str | None = None
    """A state.npz of an earlier run whose grains (and contact springs) the scene starts from."""


@dataclass
class Stage:
    """One stage of a staged run (``[[stages]]``)."""

    kind: str
    """"settle" or "rotate"."""
    name: str
    kinetic_energy_below: float | None = None
    """settle: absolute kinetic-energy threshold, J."""
    relative_kinetic_energy_below: float | None = None
    """settle: threshold as a fraction of the stage's peak kinetic energy."""
    max_duration: float = 0.0
    """settle: simulated-time limit, s; reaching it ends the run with a message."""
    min_duration: float = 0.0
    """settle: do not stop before this, s (the bed must first fall)."""
    revolutions: float | None = None
    duration: float | None = None
    """rotate: simulated time, s (or from revolutions)."""

    def kinetic_energy_threshold(self, peak: float) -> float:
        """settle: the kinetic energy (J) below which the bed counts as settled, given the
        stage's peak so far (J)."""
        if self.kinetic_energy_below is not None:
            return self.kinetic_energy_below
        return self.relative_kinetic_energy_below * peak


@dataclass
class Scene:
    """A parsed scene: the builder plus the run settings and the raw tables."""

    builder: SceneBuilder
    settings: RunSettings
    path: Path | None = None
    table: dict = field(default_factory=dict)
    drum: object = None
    """``warpdem.drum.DrumLayout`` when the scene has a [drum]."""
    stages: list = field(default_factory=list)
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
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError("no such scene file", file=file) from None
    except OSError as error:
        raise SceneError(f"cannot read the scene file: {error.strerror}", file=file) from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"not valid TOML: {error}", file=file) from None
    try:
        apply_overrides(table, overrides)
    except SceneError as error:
        raise error.located(file=file) from None
    return table, text


def load_scene(path, overrides=()) -> Scene:
    """Read a scene file (plus ``--set`` overrides) into a :class:`Scene`."""
    path = Path(path)
    table, text = read_scene_table(path, overrides)
    try:
        scene = scene_from_table(table, base_dir=path.parent.resolve(), path=path)
    except SceneError as error:
        raise error.located(file=str(path)) from None
    scene.text, scene.overrides = text, tuple(overrides or ())
    return scene


def scene_from_table(table: dict, base_dir: Path | None = None, path: Path | None = None) -> Scene:
    """Build a :class:`Scene` from a parsed TOML document (a dict)."""
    base_dir = Path(base_dir or ".")
    schema.check_keys(table, TOP_LEVEL_KEYS, required=("materials",))
    staged = "stages" in table or "drum" in table
    settings = _settings(table.get("simulation", {}), staged)
    builder = SceneBuilder(gravity=settings.gravity)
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
    for index, entry in enumerate(_array_of_tables(table, "walls")):
        _add_wall(builder, entry, f"walls[{index}]", base_dir)
    drum = _add_drum(builder, table["drum"], settings, bed) if "drum" in table else None
    stages = [_stage(entry, f"stages[{k}]", drum) for k, entry in enumerate(_array_of_tables(table, "stages"))]
    if "drum" in table and not stages:
        raise SceneError("a [drum] scene needs [[stages]] (e.g. a settle stage, then a rotate stage)", key="stages")
    if builder.particle_count == 0:
        raise SceneError("the scene has no particles: add [[particles]], [[lattices]] or a [drum]", key="particles")
    return Scene(builder=builder, settings=settings, path=path, table=table, drum=drum, stages=stages)


def _add_drum(builder: SceneBuilder, table: dict, settings: RunSettings, bed=None):
    """The [drum]; with ``bed`` (grains from simulation.initial_state: their species from the
    file, else from their material and diameter) its walls around those grains."""
    from .drum import END_KINDS, FRACTION_BASES, WALL_KINDS, DEFAULT_COLORS, DrumSpec, Species, angular_speed, \
        bed_species, build_drum, parse_color

    where = "drum"
    schema.check_keys(table, DRUM_KEYS, required=("radius", "length", "material", "fill_fraction", "species"),
                      where=where)
    if ("rpm" in table) == ("froude" in table):
        raise SceneError("give the rotation as either rpm or froude (= omega^2 R / g)", key="drum.rpm | froude")
    radius = schema.positive(table["radius"], "drum.radius", "m")
    rpm = schema.number(table["rpm"], "drum.rpm", allowed="a number (rev/min; sign = sense about the axis)") \
        if "rpm" in table else None
    froude = schema.number(table["froude"], "drum.froude", low=0.0, allowed="a number >= 0") \
        if "froude" in table else None
    species_tables = table["species"]
    if not isinstance(species_tables, list) or not species_tables:
        raise SceneError("must hold at least one [[drum.species]] table", key="drum.species")
    species = []
    for k, entry in enumerate(species_tables):
        at = f"drum.species[{k}]"
        schema.check_keys(entry, SPECIES_KEYS, required=("diameter", "material"), where=at)
        material = builder._check_material(entry["material"], key=f"{at}.material")
        species.append(Species(
            name=schema.string(entry.get("name", f"species {k}"), f"{at}.name"),
            diameter=schema.positive(entry["diameter"], f"{at}.diameter", "m"),
            fraction=schema.number(entry.get("fraction", 1.0), f"{at}.fraction", low=0.0, low_open=True,
                                   allowed="a number > 0"),
            material=material,
            color=parse_color(entry.get("color", DEFAULT_COLORS[k % len(DEFAULT_COLORS)]), f"{at}.color")))
    spec = DrumSpec(
        radius=radius,
        length=schema.positive(table["length"], "drum.length", "m"),
        species=species,
        material=builder._check_material(table["material"], key="drum.material"),
        fill_fraction=schema.number(table["fill_fraction"], "drum.fill_fraction", low=0.0, high=1.0, low_open=True,
                                    high_open=True, allowed="a number in (0, 1)"),
        center=schema.vec3(table.get("center", (0.0, 0.0, 0.0)), "drum.center", "m"),
        axis=schema.unit_vector(table.get("axis", (0.0, 1.0, 0.0)), "drum.axis"),
        angular_speed=angular_speed(rpm, froude, radius, np.asarray(builder.gravity)),
        wall=schema.string(table.get("wall", "spheres"), "drum.wall", WALL_KINDS),
        wall_sphere_radius=schema.positive(table["wall_sphere_radius"], "drum.wall_sphere_radius", "m")
        if "wall_sphere_radius" in table else None,
        ends=schema.string(table.get("ends", "periodic"), "drum.ends", END_KINDS),
        end_caps_rotate=schema.boolean(table.get("end_caps_rotate", False), "drum.end_caps_rotate"),
        packing_fraction=schema.number(table.get("packing_fraction", 0.6), "drum.packing_fraction", low=0.0,
                                       high=0.74, low_open=True, allowed="a number in (0, 0.74]"),
        fraction_basis=schema.string(table.get("fraction_basis", "number"), "drum.fraction_basis", FRACTION_BASES),
        initial_speed=schema.non_negative(table.get("initial_speed", 0.05), "drum.initial_speed", "m/s"),
        seed=settings.seed,
    )
    species = None
    if bed is not None:
        species = bed_species(spec, bed.radius, bed.material, bed.species)
    return build_drum(builder, spec, bed=species)


def _stage(entry: dict, where: str, drum) -> Stage:
    if not isinstance(entry, dict) or "type" not in entry:
        raise SceneError(f"missing (required): one of {', '.join(STAGE_KEYS)}", key=f"{where}.type")
    kind = schema.string(entry["type"], f"{where}.type", STAGE_KEYS)
    schema.check_keys(entry, STAGE_KEYS[kind], where=where)
    stage = Stage(kind=kind, name=schema.string(entry.get("name", kind), f"{where}.name"))
    if kind == "settle":
        given = [k for k in ("kinetic_energy_below", "relative_kinetic_energy_below") if k in entry]
        if len(given) != 1:
            raise SceneError("give one threshold: kinetic_energy_below (J) or relative_kinetic_energy_below "
                             "(fraction of the stage's peak)", key=f"{where}.kinetic_energy_below")
        if "kinetic_energy_below" in entry:
            stage.kinetic_energy_below = schema.positive(entry["kinetic_energy_below"], f"{where}.kinetic_energy_below",
                                                         "J")
        else:
            stage.relative_kinetic_energy_below = schema.number(
                entry["relative_kinetic_energy_below"], f"{where}.relative_kinetic_energy_below", low=0.0, high=1.0,
                low_open=True, high_open=True, allowed="a fraction in (0, 1)")
        if "max_duration" not in entry:
            raise SceneError("missing (required): the simulated-time limit of settling, s", key=f"{where}.max_duration")
        stage.max_duration = schema.positive(entry["max_duration"], f"{where}.max_duration", "s")
        stage.min_duration = schema.non_negative(entry.get("min_duration", 0.0), f"{where}.min_duration", "s")
    else:
        if ("revolutions" in entry) == ("duration" in entry):
            raise SceneError("give either revolutions or duration (s)", key=f"{where}.revolutions | duration")
        if "revolutions" in entry:
            if drum is None or drum.spec.angular_speed == 0.0:
                raise SceneError("revolutions need a turning [drum] (rpm or froude != 0); give duration instead",
                                 key=f"{where}.revolutions")
            stage.revolutions = schema.positive(entry["revolutions"], f"{where}.revolutions")
            stage.duration = stage.revolutions * 2.0 * np.pi / abs(drum.spec.angular_speed)
        else:
            stage.duration = schema.positive(entry["duration"], f"{where}.duration", "s")
    return stage


def _array_of_tables(table: dict, key: str) -> list:
    entries = table.get(key, [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise SceneError(f"must be an array of tables ([[{key}]])", key=key)
    return entries


def _settings(sim: dict, staged: bool = False) -> RunSettings:
    schema.check_keys(sim, SIMULATION_KEYS, where="simulation")
    s = RunSettings()
    key = "simulation."
    if "device" in sim:
        s.device = schema.string(sim["device"], key + "device")
        if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", s.device):
            raise SceneError(f"'{s.device}' is not allowed; allowed: {', '.join(DEVICE_CHOICES)}", key=key + "device")
    if "integrator" in sim:
        s.integrator = schema.string(sim["integrator"], key + "integrator", INTEGRATORS)
    if "dt" in sim:
        dt = sim["dt"]
        s.dt = "auto" if dt == "auto" else schema.number(dt, key + "dt", low=0.0, low_open=True,
                                                         allowed='"auto" or a time step > 0 s')
    if "min_steps_per_contact" in sim:
        s.min_steps_per_contact = schema.number(sim["min_steps_per_contact"], key + "min_steps_per_contact", low=10.0,
                                                allowed="a number >= 10 (steps that resolve the shortest contact)")
    if "gravity" in sim:
        s.gravity = tuple(schema.vec3(sim["gravity"], key + "gravity", "m/s^2"))
    if staged:
        if "duration" in sim:
            raise SceneError("a staged scene takes its durations from [[stages]]; remove simulation.duration",
                             key=key + "duration")
        if "output_interval" not in sim:
            raise SceneError("missing (required for staged scenes): simulated time between energy rows, s",
                             key=key + "output_interval")
    elif "duration" not in sim:
        raise SceneError("missing (required): simulated time to run, s", key=key + "duration")
    else:
        s.duration = schema.positive(sim["duration"], key + "duration", "s")
        s.output_interval = s.duration / 100.0
    if "output_interval" in sim:
        s.output_interval = schema.positive(sim["output_interval"], key + "output_interval", "s")
    if "seed" in sim:
        s.seed = schema.integer(sim["seed"], key + "seed", low=0, allowed="an integer >= 0")
    if "neighbor_capacity" in sim and sim["neighbor_capacity"] != "auto":
        s.neighbor_capacity = schema.positive(sim["neighbor_capacity"], key + "neighbor_capacity",
                                              "list entries per particle")
    if "fps" in sim:
        s.fps = schema.positive(sim["fps"], key + "fps", "frames per simulated second")
    if "checkpoint_interval" in sim:
        s.checkpoint_interval = schema.positive(sim["checkpoint_interval"], key + "checkpoint_interval",
                                                "s of wall time")
    if "usd" in sim:
        s.usd = schema.boolean(sim["usd"], key + "usd")
    if "track_orientation" in sim:
        s.track_orientation = schema.boolean(sim["track_orientation"], key + "track_orientation")
    if "sort_interval" in sim and sim["sort_interval"] != "auto":
        s.sort_interval = schema.integer(sim["sort_interval"], key + "sort_interval", low=0,
                                         allowed='"auto" or a whole number of steps >= 0 (0: never)')
    if "sort_curve" in sim:
        s.sort_curve = schema.string(sim["sort_curve"], key + "sort_curve", SORT_CURVES)
    if "max_neighbors" in sim:
        s.max_neighbors = schema.positive(sim["max_neighbors"], key + "max_neighbors", "list entries per particle")
    if "max_initial_overlap" in sim:
        s.max_initial_overlap = schema.number(sim["max_initial_overlap"], key + "max_initial_overlap", low=0.0,
                                              high=1.0, high_open=True,
                                              allowed="a fraction of the smaller radius in [0, 1)")
    if "initial_state" in sim:
        s.initial_state = schema.string(sim["initial_state"], key + "initial_state")
    if "neighbor_skin" in sim and sim["neighbor_skin"] != "auto":
        s.neighbor_skin = schema.number(sim["neighbor_skin"], key + "neighbor_skin", low=0.0,
                                        allowed='"auto" or a distance >= 0 m')
    return s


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
    """A box of spheres on a simple cubic lattice, with an optional random velocity of fixed speed."""
    schema.check_keys(entry, LATTICE_KEYS, required=("material", "radius", "origin", "counts"), where=where)
    radius = schema.positive(entry["radius"], f"{where}.radius", "m")
    origin = schema.vec3(entry["origin"], f"{where}.origin", "m")
    counts = entry["counts"]
    if not (isinstance(counts, list) and len(counts) == 3 and all(isinstance(c, int) and not isinstance(c, bool)
                                                                  and c >= 1 for c in counts)):
        raise SceneError(f"must be three integers >= 1 [nx, ny, nz], got {counts!r}", key=f"{where}.counts")
    spacing = schema.number(entry.get("spacing", 2.0 * radius * 1.05), f"{where}.spacing", low=2.0 * radius,
                            allowed=f"a number >= 2 radius = {2 * radius:g} m (no overlaps)")
    axes = [origin[a] + spacing * np.arange(counts[a]) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    velocity = np.repeat(schema.vec3(entry.get("velocity", (0.0, 0.0, 0.0)), f"{where}.velocity", "m/s")[None],
                         grid.shape[0], axis=0)
    speed = schema.non_negative(entry.get("random_speed", 0.0), f"{where}.random_speed", "m/s")
    if speed > 0.0:
        directions = rng.normal(size=grid.shape)
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        velocity = velocity + speed * directions
    _located(where, lambda: builder.add_particles(entry["material"], radius, grid, velocities=velocity,
                                                  label=entry.get("label", where)))


def _read_sphere_csv(file: Path, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Rows ``x,y,z`` or ``x,y,z,radius`` (m); lines starting with '#' and a header row are skipped."""
    try:
        lines = file.read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise SceneError(f"cannot read wall-sphere file {str(file)!r}: {error.strerror}", key=f"{where}.file") from None
    rows = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        cells = [c.strip() for c in text.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and number == 1:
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


def _add_wall(builder: SceneBuilder, entry: dict, where: str, base_dir: Path) -> None:
    if not isinstance(entry, dict) or "type" not in entry:
        raise SceneError(f"missing (required): one of {', '.join(WALL_TYPES)}", key=f"{where}.type")
    kind = schema.string(entry["type"], f"{where}.type", WALL_TYPES)
    required = {"plane": ("material", "point", "normal"), "cylinder": ("material", "axis_point", "axis", "radius"),
                "spheres": ("material",)}[kind]
    schema.check_keys(entry, WALL_KEYS[kind], required=required, where=where)
    motion = dict(velocity=entry.get("velocity", (0.0, 0.0, 0.0)),
                  angular_velocity=entry.get("angular_velocity", (0.0, 0.0, 0.0)),
                  rotation_center=entry.get("rotation_center"), label=entry.get("label"))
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


def describe_keys() -> dict:
    """The allowed keys of each table (for documentation and error messages)."""
    return dict(top=TOP_LEVEL_KEYS, simulation=SIMULATION_KEYS, materials=MATERIAL_KEYS, material_pairs=PAIR_KEYS,
                particles=PARTICLE_KEYS, lattices=LATTICE_KEYS, walls=WALL_KEYS, cylinder_sides=CYLINDER_SIDES)


__all__ = ["Scene", "RunSettings", "Stage", "load_scene", "scene_from_table", "apply_overrides", "parse_override"]
