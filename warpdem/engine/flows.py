"""Inflows and outflows: grains fed in through a region and removed at outlets, with the books kept.

Every ``interval`` steps (between graph replays: ``Simulation.step`` ends its runs there) the
``Flows`` pass

1. flags the grains whose centre crossed an outlet (a plane, a box, a level:
   ``warpdem.scene.flows.OutflowSpec``),
   records each (id, species, mass, time, position, velocity) and removes them
   (``Population.remove_marked``: their springs go with them);
2. checks that no grain left any other way: a grain farther from the drum axis than the wall
   allows (``escape_radius``) stops the run with its id;
3. feeds each ``Inflow``: the grains owed by its rate since the last pass (a number rate, or a
   mass rate over the mix's mean grain mass), species drawn by number fraction with its own
   seeded generator, at random positions in its region (a box, or a disc in a plane) clear of
   each other and of every grain inside (tested on the device: ``Population.blocked``); a grain
   whose positions were all taken waits for the next pass (``waiting``, reported: never dropped).

A grain's exit time is that of the pass that saw it beyond the outlet, so residence times are
resolved to ``interval`` steps (``interval_seconds`` in the summary).

Books: counts per grain class (material, radius) of the scene's grains at the start, the
inserted and the removed ones, and of the grains inside (read from the device at each row):
initial + inserted == inside + removed holds per class in integers, so in mass exactly
(``check_books``; a mismatch stops the run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.errors import SimulationError
from warpdem.kernels.population import OUTLET_BELOW, OUTLET_BOX, OUTLET_PLANE, OUTSIDE_CYLINDER
from warpdem.scene.flows import disc_axes

OUTLET_KINDS = {"plane": OUTLET_PLANE, "box": OUTLET_BOX, "below": OUTLET_BELOW}
DEFAULT_INTERVAL = 100
"""Steps between two passes of the flows (a pass per 100 steps: docs/performance.md)."""
PLACEMENT_TRIES = 8
"""Random positions tried per grain and pass (all in one launch) before it waits for the next pass."""
CLEARANCE = 0.02
"""Gap kept between an inserted grain and its neighbours, as a fraction of its radius."""


@dataclass
class GrainClass:
    """One kind of grain that may enter: material index, radius (m, a float32 value), number
    fraction of the feed, mass (kg, as the kernels form it: float32 (4/3) pi rho times R^3)."""

    material: int
    radius: float
    fraction: float
    mass: float
    name: str = ""


@dataclass
class Inflow:
    name: str
    shape: str
    """``"box"`` (``low``, ``high``) or ``"disc"`` (``center``, ``normal``, ``radius``)."""
    classes: list
    """GrainClass of each species fed."""
    mass_rate: float | None = None
    """kg/s (or ``number_rate``, grains/s)."""
    number_rate: float | None = None
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    start: float = 0.0
    stop: float = math.inf
    seed: int = 0
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    center: np.ndarray | None = None
    normal: np.ndarray | None = None
    radius: float = 0.0

    def __post_init__(self):
        weights = np.array([c.fraction for c in self.classes], dtype=np.float64)
        self.probabilities = weights / weights.sum()
        """Number fraction of each class in the feed (what a drawn grain's class follows)."""
        self.mean_mass = float(self.probabilities @ np.array([c.mass for c in self.classes]))
        """Mean mass of a fed grain, kg (a mass rate's grains per second)."""
        self.disc_axes = disc_axes(self.normal) if self.shape == "disc" else None
        """Two unit vectors spanning a disc's plane (None for a box)."""
        self.rng = np.random.default_rng(self.seed)
        self.owed = 0.0
        """Grains owed by the rate and not yet drawn (a fraction carried over)."""
        self.waiting: list[int] = []
        """Class of each drawn grain that found no room yet (inserted at a later pass)."""
        self.last_time = None
        self.fed = 0
        self.deferred = 0
        """Insertions that had to wait for a later pass (a grain waiting over two passes counts twice)."""

    def grains_per_second(self) -> float:
        if self.number_rate is not None:
            return self.number_rate
        return self.mass_rate / self.mean_mass

    def set_rate(self, mass_rate: float | None = None, number_rate: float | None = None) -> None:
        self.mass_rate, self.number_rate = mass_rate, number_rate

    def due(self, time: float) -> list[int]:
        """Classes of the grains to place now: those waiting, then the ones the rate owes since
        the last pass."""
        start = self.last_time if self.last_time is not None else self.start
        self.last_time = time
        begin, end = max(start, self.start), min(time, self.stop)
        if end > begin:
            self.owed += self.grains_per_second() * (end - begin)
        count = int(math.floor(self.owed + 1e-9))
        self.owed -= count
        if not count and not self.waiting:
            return []
        if len(self.classes) == 1:
            drawn = [0] * count
        else:
            drawn = self.rng.choice(len(self.classes), size=count, p=self.probabilities).tolist() if count else []
        due, self.waiting = self.waiting + drawn, []
        return due

    def room(self) -> int:
        """Grains the region holds side by side (its area, a box's largest face, over the largest
        grain's (2 R)^2): the most one pass tries to place."""
        d = 2.0 * max(c.radius for c in self.classes)
        if self.shape == "box":
            e = np.sort(self.high - self.low)
            area = e[1] * e[2]
        else:
            area = math.pi * self.radius**2
        return max(1, int(area / (d * d)))

    def sample(self, count: int, radius: np.ndarray) -> np.ndarray:
        """``count`` random centres in the region, each its radius inside its edge."""
        if self.shape == "box":
            low = self.low + radius[:, None]
            high = self.high - radius[:, None]
            return low + (high - low) * self.rng.random((count, 3))
        u, v = self.disc_axes
        reach = np.maximum(self.radius - radius, 0.0)
        r = reach * np.sqrt(self.rng.random(count))
        angle = 2.0 * math.pi * self.rng.random(count)
        return self.center + (r * np.cos(angle))[:, None] * u + (r * np.sin(angle))[:, None] * v

    def meta(self) -> dict:
        return dict(name=self.name, owed=self.owed, waiting=list(self.waiting), last_time=self.last_time,
                    fed=self.fed, deferred=self.deferred, mass_rate=self.mass_rate, number_rate=self.number_rate,
                    rng=self.rng.bit_generator.state)

    def restore(self, meta: dict) -> None:
        self.owed, self.waiting, self.last_time = float(meta["owed"]), [int(c) for c in meta["waiting"]], \
            meta["last_time"]
        self.fed, self.deferred = int(meta["fed"]), int(meta["deferred"])
        self.mass_rate, self.number_rate = meta["mass_rate"], meta["number_rate"]
        self.rng.bit_generator.state = meta["rng"]


EXIT_COLUMNS = ("id", "class", "mass", "entry_time", "exit_time", "outlet", "x", "y", "z", "vx", "vy", "vz")


class Flows:
    """The inflows and outflows of one Simulation, and their books (see the module docstring)."""

    def __init__(self, simulation, inflows: list, outflows: list, classes: list, interval: int = DEFAULT_INTERVAL,
                 escape: tuple | None = None, escape_planes: tuple = (), count_inside=None):
        self.interval = int(interval)
        self.count_inside = count_inside
        """None, or a function of the Flows giving the grains inside per class (int64) where the State of
        ``simulation`` holds only a part of them (a distributed run: summed over the ranks)."""
        self.inflows, self.outflows, self.classes = list(inflows), list(outflows), list(classes)
        self.outflow_removed = [0] * len(self.outflows)
        """Grains each outlet (``warpdem.scene.flows.OutflowSpec``) took so far."""
        """``classes``: every GrainClass of the scene (the initial grains' and the feed's)."""
        # ``escape``: (axis point, unit axis, radius m) beyond which a grain has escaped the drum, or
        # None; ``escape_planes``: (point, outward normal) of planes past which it has (closed ends)
        outlets = [(OUTLET_KINDS[o.kind], o.point, o.direction, o.high, False) for o in self.outflows]
        if escape is not None:
            point, axis, radius = escape
            outlets.append((OUTSIDE_CYLINDER, point, axis, (radius, 0.0, 0.0), True))
        outlets += [(OUTLET_PLANE, point, normal, (0.0, 0.0, 0.0), True) for point, normal in escape_planes]
        self.outlets = simulation.population.outlet_table(outlets)
        self.outlets_escape = np.array([row[4] for row in outlets], dtype=bool)
        """The device table every pass tests each grain against (outlets first: one launch)."""
        self.initial = self._inside_counts(simulation) if count_inside is None else count_inside(self)
        self.inserted = np.zeros(len(self.classes), dtype=np.int64)
        self.removed = np.zeros(len(self.classes), dtype=np.int64)
        self.entry_time = {}
        """Entry time (s) of each inserted grain inside now, by id."""
        self.exits: list[tuple] = []
        """One row (``EXIT_COLUMNS``) per grain removed."""

    # --- the pass --------------------------------------------------------------------------------
    def apply(self, sim) -> None:
        time = sim.time
        population = sim.population
        population.mark(self.outlets)
        leaving, escaped = population.marked()  # (every outlet and escape check: one launch, one read)
        if escaped:
            self.stop_if_escaped(population.marked_grains(), time)
        if leaving:
            self.record(population.remove_marked(rebuild=False, marked=(leaving, escaped)), time)
        for inflow in self.inflows:
            self.feed(inflow, time, population.blocked, population.insert)

    def stop_if_escaped(self, grains, time: float) -> None:
        """Stop the run where any of ``grains`` (``population.LeftGrains`` flagged by the outlet
        table) left by an escape entry (through a wall), naming the first."""
        away = np.flatnonzero(self.outlets_escape[grains.outlet])
        if away.size:
            g = int(grains.ids[away[0]])
            raise SimulationError(
                f"grain {g} left the drum through a wall at t = {time:.6g} s (at {grains.position[away[0]].tolist()} "
                f"m, {away.size} grain(s) in all): the time step is too large for the wall's stiffness or the wall "
                "spheres leave gaps; the books of the kiln would no longer add up")

    def feed(self, inflow: Inflow, time: float, blocked, insert) -> None:
        """Place the grains ``inflow`` owes at ``time``: ``blocked(centres, radii, clearance)`` says
        which positions a grain inside is too close to, ``insert(position, velocity, radius,
        material)`` adds the placed ones and gives their ids (``Population``'s, or a distributed
        run's)."""
        due = inflow.due(time)
        if not due:
            return
        # At most as many grains per pass as the region holds side by side; the rest wait.
        trying, waiting = due[:inflow.room()], due[inflow.room():]
        classes = [inflow.classes[c] for c in trying]
        radius = np.array([c.radius for c in classes], dtype=np.float64)
        k = len(trying)
        # Every grain's PLACEMENT_TRIES random positions, tested against the bed in one launch.
        trial = inflow.sample(k * PLACEMENT_TRIES, np.repeat(radius, PLACEMENT_TRIES)).reshape(k, PLACEMENT_TRIES, 3)
        gap = CLEARANCE * float(radius.min())
        clear = ~blocked(trial.reshape(-1, 3), np.repeat(radius, PLACEMENT_TRIES), gap)
        clear = clear.reshape(k, PLACEMENT_TRIES)
        placed = np.zeros(k, dtype=bool)
        position = np.zeros((k, 3))
        for index in np.flatnonzero(clear.any(axis=1)):  # the first clear try clear of those placed before
            options = trial[index, clear[index]]
            done = np.flatnonzero(placed)
            if done.size:
                gaps = np.linalg.norm(options[:, None, :] - position[done][None, :, :], axis=2) - radius[done][None, :]
                fits = np.all(gaps - radius[index] >= CLEARANCE * radius[index], axis=1)
                if not fits.any():
                    continue
                options = options[fits]
            position[index], placed[index] = options[0], True
        inflow.waiting = [trying[j] for j in np.flatnonzero(~placed)] + waiting
        inflow.deferred += len(inflow.waiting)
        chosen = np.flatnonzero(placed)
        if not chosen.size:
            return
        cls = [classes[j] for j in chosen]
        ids = insert(position[chosen], np.tile(inflow.velocity, (chosen.size, 1)),
                     np.array([c.radius for c in cls], dtype=np.float32), np.array([c.material for c in cls], dtype=np.int32))
        for g, c in zip(ids.tolist(), cls):
            self.entry_time[g] = time
            self.inserted[self.classes.index(c)] += 1
        inflow.fed += chosen.size

    def record(self, left, time: float) -> None:
        """Book the grains that left (``population.LeftGrains``, or None) at ``time``: the exits'
        rows, the counts removed per outlet and class."""
        if left is None:
            return
        index = self.class_of(left.material, left.radius)
        for k in range(len(left.ids)):
            g = int(left.ids[k])
            c = int(index[k])
            outlet = int(left.outlet[k])
            self.outflow_removed[outlet] += 1
            self.removed[c] += 1
            self.exits.append((g, c, self.classes[c].mass, self.entry_time.pop(g, math.nan), time, outlet,
                               *left.position[k].tolist(), *left.velocity[k].tolist()))

    def fed_grains(self, start: float = -math.inf, stop: float = math.inf) -> tuple:
        """(ids int64, entry times s, exit times s: NaN for a grain still inside) of the grains fed
        in [start, stop): those discharged, then those inside (what a residence time distribution
        that counts the grains still inside takes: ``warpdem.analysis.kiln.cohort_residence``)."""
        left = [e for e in self.exits if start <= e[3] < stop]  # (NaN entry: a grain of the initial bed)
        inside = [(g, t) for g, t in sorted(self.entry_time.items()) if start <= t < stop]
        ids = np.array([e[0] for e in left] + [g for g, _ in inside], dtype=np.int64)
        entry = np.array([e[3] for e in left] + [t for _, t in inside], dtype=np.float64)
        exit_time = np.array([e[4] for e in left] + [math.nan] * len(inside), dtype=np.float64)
        return ids, entry, exit_time

    # --- the books -------------------------------------------------------------------------------
    def class_of(self, material: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Class index of each grain, by (material, float32 radius) (vectorised: a key per grain)."""
        def key(m, r):
            return np.asarray(m, dtype=np.int64) << 32 | np.asarray(r, dtype=np.float32).view(np.uint32).astype(np.int64)

        known = key([c.material for c in self.classes], [c.radius for c in self.classes])
        order = np.argsort(known)
        keys = key(material, radius)
        at = np.clip(np.searchsorted(known[order], keys), 0, len(known) - 1)
        found = order[at]
        bad = np.flatnonzero(known[found] != keys)
        if bad.size:
            k = int(bad[0])
            raise SimulationError(f"a grain of material {int(np.asarray(material)[k])} and radius "
                                  f"{float(np.asarray(radius)[k]):g} m is of no class of the scene")
        return found.astype(np.int64)

    def _inside_counts(self, sim) -> np.ndarray:
        material = sim.state.material.numpy()
        radius = sim.state.radius.numpy()
        return np.bincount(self.class_of(material, radius), minlength=len(self.classes)).astype(np.int64)

    def books(self, sim) -> dict:
        """Counts and masses now (the mass.csv row): exact per class; raises if they disagree."""
        inside = self._inside_counts(sim) if self.count_inside is None else self.count_inside(self)
        if not np.array_equal(self.initial + self.inserted, inside + self.removed):
            c = int(np.flatnonzero(self.initial + self.inserted != inside + self.removed)[0])
            raise SimulationError(
                f"the books do not add up for grains of class {c} at t = {sim.time:.6g} s: {int(self.initial[c])} at "
                f"the start + {int(self.inserted[c])} fed != {int(inside[c])} inside + {int(self.removed[c])} "
                "discharged")
        mass = np.array([c.mass for c in self.classes], dtype=np.float64)
        return dict(initial=int(self.initial.sum()), inserted=int(self.inserted.sum()), removed=int(self.removed.sum()),
                    inside=int(inside.sum()), initial_kg=float(self.initial @ mass),
                    inserted_kg=float(self.inserted @ mass), removed_kg=float(self.removed @ mass),
                    inside_kg=float(inside @ mass), waiting=sum(len(f.waiting) for f in self.inflows))

    # --- checkpoints -----------------------------------------------------------------------------
    def meta(self) -> dict:
        return dict(inflows=[f.meta() for f in self.inflows], outflow_removed=list(self.outflow_removed),
                    initial=self.initial.tolist(), inserted=self.inserted.tolist(), removed=self.removed.tolist())

    def arrays(self) -> dict:
        entries = np.array(sorted(self.entry_time.items()), dtype=np.float64).reshape(-1, 2)
        return {"flows.entry_time": entries, "flows.exits": np.array(self.exits, dtype=np.float64).reshape(
            -1, len(EXIT_COLUMNS))}

    def restore(self, meta: dict, arrays: dict) -> None:
        for inflow, saved in zip(self.inflows, meta["inflows"]):
            inflow.restore(saved)
        self.outflow_removed = [int(removed) for removed in meta["outflow_removed"]]
        self.initial = np.array(meta["initial"], dtype=np.int64)
        self.inserted = np.array(meta["inserted"], dtype=np.int64)
        self.removed = np.array(meta["removed"], dtype=np.int64)
        entries = arrays.get("flows.entry_time", np.zeros((0, 2)))
        self.entry_time = {int(g): float(t) for g, t in entries}
        exits = arrays.get("flows.exits", np.zeros((0, len(EXIT_COLUMNS))))
        self.exits = [(int(r[0]), int(r[1]), *r[2:5].tolist(), int(r[5]), *r[6:].tolist()) for r in exits]


def flows_for(simulation, interval: int = DEFAULT_INTERVAL, grains: dict | None = None, count_inside=None) -> Flows:
    """The Flows of a model's inflows and outflows (``warpdem.scene.flows`` specs), with the
    grain classes of its drum's species and of its initial grains (``grains``: their
    ``material`` and ``radius`` where the model holds only a part of them, with ``count_inside``
    as ``Flows`` takes it: a distributed run)."""
    model = simulation.model
    material_mass = model.material_mass.numpy().astype(np.float64)  # (4/3) pi rho as the kernels hold it
    classes: list[GrainClass] = []

    def grain_class(material: int, radius: float, fraction: float = 0.0, name: str = "") -> GrainClass:
        r32 = float(np.float32(radius))
        for c in classes:
            if c.material == material and c.radius == r32:
                return c
        c = GrainClass(material, r32, fraction, float(material_mass[material] * np.float64(r32) ** 3), name)
        classes.append(c)
        return c

    drum = model.drum
    species_classes = []
    if drum is not None:
        spec = drum.spec
        w = np.array([s.fraction for s in spec.species], dtype=np.float64)
        d3 = np.array([s.diameter for s in spec.species]) ** 3
        rho = np.array([model.materials[model.material_names.index(s.material)].density for s in spec.species])
        number = dict(number=w, volume=w / d3, mass=w / (rho * d3))[spec.fraction_basis]
        for k, s in enumerate(spec.species):
            species_classes.append(grain_class(model.material_names.index(s.material), s.diameter / 2.0,
                                               float(number[k]), s.name))
    initial = model.initial if grains is None else grains
    for m, r in sorted(set(zip(initial["material"].tolist(), np.float32(initial["radius"]).tolist()))):
        grain_class(int(m), float(r))
    inflows = []
    for spec in model.inflows:
        fed = [species_classes[k] for k in spec.species]
        inflows.append(Inflow(name=spec.name, shape=spec.shape, classes=fed,  # (the books' own class objects)
                              mass_rate=spec.mass_rate, number_rate=spec.number_rate, velocity=spec.velocity,
                              start=spec.start, stop=spec.stop, seed=spec.seed, low=spec.low, high=spec.high,
                              center=spec.center, normal=spec.normal, radius=spec.radius))
    outflows = list(model.outflows)
    escape = None
    if drum is not None:
        spec = drum.spec
        r_max = max(s.diameter for s in spec.species) / 2.0
        wall = 2.0 * spec.wall_sphere_radius if spec.wall == "spheres" else 0.0
        escape = (spec.center, spec.axis, spec.radius + wall + 2.0 * r_max)
    escape_planes = []
    if drum is not None and drum.spec.ends != "periodic":  # (past either end but through an outlet)
        spec = drum.spec
        reach = 0.5 * spec.length + 2.0 * spec.wall_sphere_radius + 2.0 * r_max
        escape_planes = [(spec.center - reach * spec.axis, -spec.axis)]
        if spec.ends == "walls":
            escape_planes.append((spec.center + reach * spec.axis, spec.axis))
    flows = Flows(simulation, inflows, outflows, classes, interval, escape, escape_planes, count_inside)
    return flows
