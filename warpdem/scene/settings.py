"""The ``[simulation]`` settings, declared once.

Each :class:`Setting` has its name, default, unit, check and help text. From this one table come
the scene file's ``[simulation]`` reader (``warpdem.scene.file``), the keyword-only arguments of
:class:`~warpdem.engine.simulation.Simulation` (its defaults and the checks of its values, with
the same messages), ``summary.json``'s ``settings`` and the README's table
(``python -m warpdem.scene.settings`` prints it; a test compares the two).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable

from warpdem.engine.limits import DEFAULT_MAX_FRAMES, DEFAULT_MAX_STEPS
from warpdem.errors import SceneError
from warpdem.scene import validate

REQUIRED = object()
"""Default of a setting that must be given (``duration`` of a plain scene)."""


@dataclass(frozen=True)
class Setting:
    name: str
    default: object
    default_text: str
    """The default as the README's table shows it."""
    help: str
    check: Callable
    """(value, key) -> the checked value; raises SceneError naming ``key``."""
    simulation: bool = False
    """A keyword argument of ``Simulation`` (the others belong to the run or the scene)."""


def _auto_or(check):
    return lambda value, key: "auto" if value == "auto" else check(value, key)


def _device(value, key):
    from warpdem.engine.device import DEVICE_CHOICES

    value = validate.string(value, key)
    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", value):
        raise SceneError(f"'{value}' is not allowed; allowed: {', '.join(DEVICE_CHOICES)}", key=key)
    return value


def _integrator(value, key):
    from warpdem.engine.integrators import INTEGRATORS

    return validate.string(value, key, INTEGRATORS)


def _sort_curve(value, key):
    from warpdem.engine.reorder import SORT_CURVES

    return validate.string(value, key, SORT_CURVES)


MAX_GRAVITY = 1e6
"""m/s^2 (1e5 g, beyond any centrifuge): a stronger field drives float32 forces and energies past
their range within a few steps."""


def check_gravity(vector, key):
    magnitude = float((vector**2).sum() ** 0.5)
    if magnitude > MAX_GRAVITY:
        raise SceneError(f"|g| = {magnitude:g} m/s^2 is not allowed: at most {MAX_GRAVITY:g} m/s^2 (1e5 g)", key=key)
    return tuple(float(c) for c in vector)


def _whole(value):
    """1e6 (a TOML float with no fraction) as the integer it is; other values unchanged."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**63:
        return int(value)
    return value


def _decomposition(value, key):
    if isinstance(value, str) and value in ("auto", "slabs"):
        return value
    if isinstance(value, (list, tuple)) and len(value) == 2 and all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in value):
        return [int(n) for n in value]
    raise SceneError(f"{value!r} is not allowed; allowed: \"auto\", \"slabs\", or [boxes along the axis, boxes "
                     "across it] (two whole numbers >= 1)", key=key)


def _optional(check):
    return lambda value, key: None if value is None else check(value, key)


SETTINGS: tuple[Setting, ...] = (
    Setting("duration", REQUIRED, "required", "simulated time to run, s (a plain scene: one `run` stage)",
            lambda v, k: validate.positive(v, k, "s")),
    Setting("device", "auto", '`"auto"`', '`"auto"`, `"cpu"`, `"cuda"`, `"cuda:N"`', _device),
    Setting("integrator", "gear5", '`"gear5"`', '`"gear5"`, `"verlet"`, `"euler"`', _integrator, simulation=True),
    Setting("dt", "auto", '`"auto"`', 'time step in s, or `"auto"` (below)',
            _auto_or(lambda v, k: validate.number(v, k, low=0.0, low_open=True, allowed='"auto" or a time step > 0 s')),
            simulation=True),
    Setting("min_steps_per_contact", 20.0, "20", 'steps per shortest contact for `dt = "auto"`; at least 10',
            lambda v, k: validate.number(v, k, low=10.0,
                                         allowed="a number >= 10 (steps that resolve the shortest contact)"),
            simulation=True),
    Setting("max_impact_speed", "auto", '`"auto"`',
            'the fastest impact, m/s, at which a Hertz contact\'s duration sets `dt = "auto"`; `"auto"`: from the '
            "scene's speeds and its height under gravity (`warpdem.engine.timestep.impact_speed_estimate`)",
            _auto_or(lambda v, k: validate.positive(v, k, "m/s")), simulation=True),
    Setting("rayleigh_fraction", 0.2, "0.2",
            'the largest `dt = "auto"` of a Hertz scene as a fraction of its grains\' Rayleigh time',
            lambda v, k: validate.number(v, k, low=0.0, high=1.0, low_open=True, allowed="a number in (0, 1]"),
            simulation=True),
    Setting("gravity", (0.0, 0.0, -9.81), "`[0, 0, -9.81]`", "m/s²",
            lambda v, k: check_gravity(validate.vec3(v, k, "m/s^2"), k)),
    Setting("output_interval", None, "duration/100",
            "simulated time between `energy.csv` rows and between the run's checks (stage ends, progress), s; "
            "required with `[[stages]]`", _optional(lambda v, k: validate.positive(v, k, "s"))),
    Setting("seed", 0, "0", "seeds the random velocities of `[[lattices]]` and of a `[drum]`'s fill",
            lambda v, k: validate.integer(v, k, low=0, allowed="an integer >= 0")),
    Setting("neighbor_capacity", None, '`"auto"`',
            "neighbour-list entries per particle at the start (each pair once, with its contact history); "
            '`"auto"`: from a close-packed bed and the size spread; the list grows when needed',
            lambda v, k: None if v in (None, "auto") else validate.positive(v, k, "list entries per particle"),
            simulation=True),
    Setting("max_neighbors", 256.0, "256", "entries per particle past which the run stops instead of growing its lists",
            lambda v, k: validate.positive(v, k, "list entries per particle"), simulation=True),
    Setting("neighbor_skin", "auto", '`"auto"`',
            "Verlet-list skin, m: the lists hold every sphere within contact distance + skin and are rebuilt on the "
            'device once something moved half of it; `"auto"`: 0.2 x the smallest radius (0 rebuilds every step)',
            _auto_or(lambda v, k: validate.number(v, k, low=0.0, allowed='"auto" or a distance >= 0 m')),
            simulation=True),
    Setting("fps", 0.0, "one per row", "trajectory frames (USD, ParaView) per simulated second",
            lambda v, k: 0.0 if v == 0 else validate.positive(v, k, "frames per simulated second")),
    Setting("checkpoint_interval", 600.0, "600", "wall-clock seconds between checkpoints (and one at each stage's end)",
            lambda v, k: validate.positive(v, k, "s of wall time")),
    Setting("usd", True, "`true`", "write `trajectory.usdc`", validate.boolean),
    Setting("vtk", False, "`false`", "write a ParaView series (`trajectory.pvd`, `vtk/*.vtp`; also `--vtk`)",
            validate.boolean),
    Setting("track_orientation", True, "`true`",
            "turn each sphere's orientation with its angular velocity; `false` leaves the orientations as built "
            "(they feed nothing back into a sphere's motion, and LAMMPS's `nve/sphere` does not track them either); "
            "a third of the Gear-5 corrector's time on the CPU", validate.boolean, simulation=True),
    Setting("sort_interval", "auto", '`"auto"`',
            "steps between reorders of the particles in memory by grid cell, so that grains that touch sit close in "
            "memory after the bed has mixed (the contact history is carried over exactly; outputs stay in "
            "particle-id order; only the order in which forces are summed changes, by float32 round-off); `0`: "
            'never; `"auto"`: every 1000 steps in scenes of 4096 particles or more',
            _auto_or(lambda v, k: validate.integer(v, k, low=0,
                                                   allowed='"auto" or a whole number of steps >= 0 (0: never)')),
            simulation=True),
    Setting("sort_curve", "rows", '`"rows"`',
            'the order of the cells a reorder follows: `"rows"` (along z, then y, then x: measured fastest on the '
            'CPU, as fast as Morton on an H100) or `"morton"` (Z-order)', _sort_curve, simulation=True),
    Setting("max_initial_overlap", 0.05, "0.05",
            "the largest overlap allowed at the start (grain–grain and grain–wall), as a fraction of the smaller "
            "radius: touching placements, float round-off against a wall and a settled bed start; the count and the "
            "largest are in the run's first lines and in `summary.json` (`initial_overlaps`); a larger one is "
            "refused, naming the pair (exit 2)",
            lambda v, k: validate.number(v, k, low=0.0, high=1.0, high_open=True,
                                         allowed="a fraction of the smaller radius in [0, 1)")),
    Setting("max_particles", "auto", '`"auto"`',
            "the most grains the scene may hold: a lattice, a drum fill or a file past it is refused before its arrays "
            'are made; `"auto"`: what the host memory available holds (600 B per grain while built)',
            _auto_or(lambda v, k: validate.integer(_whole(v), k, low=1, allowed='"auto" or a whole number >= 1'))),
    Setting("max_memory", "auto", '`"auto"`',
            "bytes of device memory the run's arrays may take (checked before they are made, from the counts); "
            '`"auto"`: 95 % of a GPU\'s memory, 80 % of the host memory available on the CPU',
            _auto_or(lambda v, k: validate.number(v, k, low=0.0, low_open=True,
                                                  allowed='"auto" or a number of bytes > 0')),
            simulation=True),
    Setting("flow_interval", 100, "100",
            "steps between two passes of the `[[inflows]]` and `[[outflows]]` (grains fed, discharged, the books "
            "checked): an exit time is known to this many steps; a pass costs about the time of 5 steps of a "
            "1e6-grain kiln on a GPU (docs/performance.md)",
            lambda v, k: validate.integer(_whole(v), k, low=1, allowed="a whole number of steps >= 1"), simulation=True),
    Setting("max_steps", float(DEFAULT_MAX_STEPS), f"{DEFAULT_MAX_STEPS:.0e}".replace("+0", ""),
            "the most time steps the stages may take (their longest course: settle to max_duration); a run past it "
            "is refused before it starts, naming the steps it would take",
            lambda v, k: validate.number(v, k, low=1.0, allowed="a number of steps >= 1")),
    Setting("max_frames", DEFAULT_MAX_FRAMES, str(DEFAULT_MAX_FRAMES),
            "the most trajectory frames, and energy rows, a run may write (refused before it starts)",
            lambda v, k: validate.integer(_whole(v), k, low=1, allowed="a whole number >= 1")),
    Setting("decomposition", "auto", '`"auto"`',
            'how a run over ranks (`--ranks N`, `mpiexec`) cuts the scene: `"auto"` (slabs along the drum\'s or the '
            "periodic axis while their halos copy at most 10 % of their grains, else the grid of boxes, cut across "
            'the axis too at right angles to it and to gravity, that copies the fewest), `"slabs"` (along the axis only), or `[n_along, '
            "n_across]` boxes (their product the ranks)", _decomposition),
    Setting("initial_state", None, "none",
            "an earlier run's `state.npz` (path relative to the scene file): its grains (positions, velocities, "
            "spins, orientations, radii, materials by name, ids) and the tangential springs of their contacts, so "
            "that a settled bed continues where it was; takes the place of `[[particles]]`, `[[lattices]]` and a "
            "`[drum]`'s fill (the drum's species come from the file)", _optional(validate.string)),
)
BY_NAME = {s.name: s for s in SETTINGS}
SIMULATION_SETTINGS = tuple(s for s in SETTINGS if s.simulation)
"""The settings that are ``Simulation``'s keyword arguments."""


def default(name: str):
    """The declared default of a setting (``Simulation``'s signature takes its defaults from here)."""
    return BY_NAME[name].default


def check_simulation_options(options: dict, prefix: str = "") -> dict:
    """``Simulation``'s keyword arguments checked as the scene file checks them (same messages)."""
    return {name: BY_NAME[name].check(value, prefix + name) for name, value in options.items()}


class RunSettings:
    """The ``[simulation]`` table, checked (SI units): one attribute per :data:`SETTINGS` entry."""

    def __init__(self, **values):
        for setting in SETTINGS:
            value = values.get(setting.name, setting.default)
            setattr(self, setting.name, None if value is REQUIRED else value)

    @classmethod
    def from_table(cls, table: dict, staged: bool) -> "RunSettings":
        """A scene's ``[simulation]`` table (keys already checked against SETTINGS)."""
        values = {name: BY_NAME[name].check(value, f"simulation.{name}") for name, value in table.items()}
        key = "simulation."
        if staged:
            if "duration" in table:
                raise SceneError("a staged scene takes its durations from [[stages]]; remove simulation.duration",
                                 key=key + "duration")
            if "output_interval" not in table:
                raise SceneError("missing (required for staged scenes): simulated time between energy rows, s",
                                 key=key + "output_interval")
        elif "duration" not in table:
            raise SceneError("missing (required): simulated time to run, s", key=key + "duration")
        elif values.get("output_interval") is None:
            values["output_interval"] = values["duration"] / 100.0
        return cls(**values)

    def simulation_options(self) -> dict:
        """The keyword arguments of ``Simulation`` these settings give."""
        return {s.name: getattr(self, s.name) for s in SIMULATION_SETTINGS}

    def as_dict(self) -> dict:
        """Every setting's value (summary.json)."""
        return {s.name: getattr(self, s.name) for s in SETTINGS}


def readme_table() -> str:
    """The README's ``[simulation]`` table."""
    lines = ["| key | default | meaning |", "| --- | --- | --- |"]
    lines += [f"| `{s.name}` | {s.default_text} | {s.help} |" for s in SETTINGS]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(readme_table(), end="")
