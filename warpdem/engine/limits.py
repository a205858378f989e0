"""What a run may ask of the machine, checked before anything is allocated.

A scene can ask for more than any machine holds (a lattice of 1e15 grains, a drum of 10 m
lined with mm wall spheres, a time step so small that the run never ends). Such a request is
refused when it is made, naming what was asked, what it needs and the key that changes it:

* grains: the builder refuses a lattice, a drum fill or a particle file past ``max_particles``
  (``"auto"``: what the host memory holds at HOST_BYTES_PER_PARTICLE, and never past the
  2^31 - 1 a Warp kernel indexes) before it makes their arrays;
* memory: a Simulation refuses a model whose arrays (the state, the lists at their starting
  capacity, the cell tables, DEVICE_BYTES_PER_PARTICLE and the entry sizes below) would pass
  ``max_memory`` (``"auto"``: 95 % of a GPU's memory; on the CPU 80 % of the host memory
  available, less the host's own copies);
* steps and frames: a Run refuses stages whose longest course passes ``max_steps`` steps, or
  writers whose frames or energy rows pass ``max_frames``, and a trajectory that would not fit
  on the disk of its output folder.

The limits are ``[simulation]`` settings (``max_particles``, ``max_memory``, ``max_steps``,
``max_frames``), so that a machine that can do more is told so in the scene file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from warpdem.errors import SceneError

INDEX_LIMIT = 2**31 - 1
"""Warp's kernels index with 32-bit integers: an array's length and each of its byte strides
must stay below this (a 2D array's row stride wraps beyond it, silently misaddressing rows
past the first)."""
HOST_BYTES_PER_PARTICLE = 600
"""Host memory a grain takes while a scene is built and run on a GPU (the builder's float64
arrays, the model's copy, the outputs' copies: ~116 B each, and the transients of a lattice or a
drum fill)."""
HOST_BYTES_PER_PARTICLE_CPU = 1600
"""The same on the CPU, where the device arrays are host memory too: the peak measured at 1e6
grains is 1.42 GiB (``tools/frame_memory.py``, docs/performance.md), 1,525 B per grain."""
DEVICE_BYTES_PER_PARTICLE = 284
"""Device memory of a grain besides its list entries and wall spheres: the state with Gear-5
rows (192 B), the force and evaluation arrays (84 B), the lists' per-row arrays (8 B)
(``Simulation.memory_report`` of a 19,688-grain drum: 282.6 B, plus 118 B of entries)."""
CUDA_MEMORY_FRACTION = 0.95
"""``max_memory = "auto"`` on a GPU: this fraction of its memory (the CUDA context takes ~0.5 GB
of an 80 GB card; the 2e8-grain drum of docs/performance.md held 79.7e9 B of arrays there, and
its estimate here, 80.4e9 B, fits the 81.2e9 B this leaves)."""
BYTES_PER_LIST_ENTRY = 17
"""A neighbour-list entry: partner key (4 B), tangential spring (12 B), touching flag (1 B)."""
BYTES_PER_STASH_ENTRY = 16
BYTES_PER_WALL_SPHERE = 48
"""A wall sphere: position (float64, 24 B), radius, its cell table share and motion."""
BYTES_PER_FRAME_GRAIN = 20
"""A trajectory frame's bytes per grain: float32 position (12 B) and half-float orientation (8 B)."""
DEFAULT_MAX_STEPS = 10**9
"""More steps than any run of this code has needed (a GPU runs ~1e4 steps/s at 1e6 grains)."""
DEFAULT_MAX_FRAMES = 100_000
"""Trajectory frames and energy rows: the USD's clip list and the rows stay small beside the run."""


def host_memory_available() -> int:
    """Bytes of host memory free for a new run (MemAvailable on Linux; else the physical memory)."""
    try:
        with open("/proc/meminfo") as file:
            for line in file:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 2**34


def default_max_particles(bytes_per_particle: int = HOST_BYTES_PER_PARTICLE) -> int:
    """``max_particles = "auto"``: the grains whose host arrays fit in the memory available."""
    return int(min(INDEX_LIMIT, host_memory_available() // bytes_per_particle))


def device_memory_budget(device) -> tuple[int, str]:
    """``max_memory = "auto"`` on ``device``: (bytes, where they come from)."""
    if getattr(device, "is_cuda", False):
        return (int(CUDA_MEMORY_FRACTION * device.total_memory),
                f"{CUDA_MEMORY_FRACTION:.0%} of {device.alias}'s {device.total_memory / 2**30:.1f} GiB")
    available = host_memory_available()
    return int(0.8 * available), f"80 % of the host memory available ({available / 2**30:.1f} GiB)"


def check_device_memory(device, parts: dict[str, float], max_memory=None, host_bytes: float = 0.0,
                        key: str = "simulation.max_memory") -> None:
    """Refuse a simulation whose device arrays (``parts``: bytes by what they hold) pass
    ``max_memory`` (bytes; None or "auto": ``device_memory_budget``). On the CPU the device
    arrays live in the host memory beside the host's own copies (``host_bytes``), so those count
    too; a GPU's budget holds its arrays alone."""
    total = sum(parts.values()) + (host_bytes if device.is_cpu else 0.0)
    if max_memory in (None, "auto"):
        budget, origin = device_memory_budget(device)
    else:
        budget, origin = int(max_memory), "given"
    if total <= budget:
        return
    listed = ", ".join(f"{name} {human_bytes(size)}" for name, size in sorted(parts.items(), key=lambda p: -p[1])
                       if size > 0)
    if device.is_cpu and host_bytes:
        listed += f", the host's own copies {human_bytes(host_bytes)}"
    raise SceneError(f"the simulation's arrays would take {human_bytes(total)} ({listed}), more than "
                     f"simulation.max_memory = {human_bytes(budget)} ({origin}): fewer grains or list entries, or "
                     "a device with more memory", key=key)


def human_bytes(count: float) -> str:
    for unit, size in (("PiB", 2**50), ("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if count >= size:
            return f"{count / size:.3g} {unit}"
    return f"{count:.0f} B"


@dataclass
class Limits:
    """The resolved limits of one run (module docstring)."""

    max_particles: int | None = None
    """None: ``default_max_particles()``, read once when the limits are made (the memory
    available changes as a scene is built: the limit must not)."""
    max_steps: int = DEFAULT_MAX_STEPS
    max_frames: int = DEFAULT_MAX_FRAMES
    host_bytes_per_particle: int = HOST_BYTES_PER_PARTICLE
    """HOST_BYTES_PER_PARTICLE, or HOST_BYTES_PER_PARTICLE_CPU for a run on the CPU."""
    auto_particles: bool = field(init=False, default=False)
    """Whether ``max_particles`` came from the memory available (for messages)."""

    @classmethod
    def from_settings(cls, settings, device=None) -> "Limits":
        """The ``[simulation]`` limits for a run on ``device`` (default: the settings' own)."""
        from warpdem.engine.device import resolve_device

        def given(value):
            return None if value in (None, "auto") else int(value)

        on_cpu = resolve_device(device or settings.device).is_cpu
        return cls(max_particles=given(settings.max_particles), max_steps=int(settings.max_steps),
                   max_frames=int(settings.max_frames),
                   host_bytes_per_particle=HOST_BYTES_PER_PARTICLE_CPU if on_cpu else HOST_BYTES_PER_PARTICLE)

    def __post_init__(self):
        if self.max_particles is None:
            self.auto_particles = True
            self.max_particles = default_max_particles(self.host_bytes_per_particle)

    def check_particles(self, total: int, key: str, asked: str = "") -> None:
        """Refuse ``total`` grains (the scene's count once this request is added) past the limit."""
        limit = self.max_particles
        if total <= limit:
            return
        need = human_bytes(total * self.host_bytes_per_particle)
        origin = ("given" if not self.auto_particles
                  else f"auto: the host memory available, {human_bytes(host_memory_available())}, at "
                       f"{self.host_bytes_per_particle} B per grain")
        if total > INDEX_LIMIT:
            origin = f"and Warp kernels index at most {INDEX_LIMIT:,} items"
        raise SceneError(f"{asked + ' ' if asked else ''}the scene would hold {total:.4g} grains, which need "
                         f"{need} of host memory (and ~{human_bytes(total * DEVICE_BYTES_PER_PARTICLE)} on the "
                         f"device): more than simulation.max_particles = {limit:,} ({origin}); make it smaller, or "
                         "raise simulation.max_particles on a larger machine", key=key)

    def check_wall_spheres(self, total: int, key: str, asked: str = "") -> None:
        """Refuse ``total`` wall spheres past the limit (a wall sphere takes about a quarter of a grain's bytes)."""
        limit = min(INDEX_LIMIT, 4 * self.max_particles)
        if total <= limit:
            return
        raise SceneError(f"{asked + ' ' if asked else ''}the scene would hold {total:.4g} wall spheres, which need "
                         f"{human_bytes(total * BYTES_PER_WALL_SPHERE)} of memory: more than the {limit:,} this "
                         "machine takes (4 x simulation.max_particles); use larger wall spheres, a cylinder wall "
                         "(drum.wall = \"cylinder\"), or raise simulation.max_particles", key=key)

    def check_count(self, name: str, count: float, limit: float, key: str, detail: str) -> None:
        if count > limit:
            raise SceneError(f"{detail}: {count:.4g} {name}, more than {key} = {limit:.4g}; {_remedy(key)}", key=key)


def _remedy(key: str) -> str:
    if key.endswith("max_steps"):
        return ("use a larger dt (dt = \"auto\" with a smaller min_steps_per_contact, or softer contacts) or shorter "
                "stages, or raise simulation.max_steps if the run is meant to be that long")
    if key.endswith("max_frames"):
        return "use a longer output_interval or a lower fps, or raise simulation.max_frames"
    return f"raise {key}"
