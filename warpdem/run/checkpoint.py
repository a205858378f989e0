"""Checkpoints: everything a run needs to continue bit for bit, in one versioned .npz file.

Contents (format "warpdem-checkpoint", version CHECKPOINT_VERSION):

* ``meta`` (JSON): format, version, warpdem and Warp versions, the scene file's text, path,
  folder (for files it names) and --set overrides, the device asked for, the simulation's step
  count and list growths, the run's progress (stage index, stage start time and peak kinetic
  energy, the stages), each writer's progress (the energy rows so far, the frames written so
  far: a resume reopens the trajectory and drops frames past the checkpoint), the drum angle (rad);
* ``state.<name>``: every array of the :class:`~warpdem.engine.state.State` (positions, velocities,
  orientations, Gear rows, float64 time and step, the walls' motion segments);
* ``lists.<name>``: the neighbour lists with the contacts' tangential springs and touching flags
  (``NeighborList.arrays``; they restore onto any device);
* ``state.particle_order``: the stable id of the particle at each index of the arrays above
  (the order a reorder by cell left them in: ``warpdem.engine.reorder``), restored with them.

No trajectory frames: the writers append them to their files as the run goes.

Written atomically (``warpdem.io.write_atomic``). A checkpoint from another version is refused
with a message rather than misread.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import warp as wp

from warpdem.errors import SceneError, SimulationError
from warpdem.io.files import write_atomic
from warpdem.io.inputs import read_npz

CHECKPOINT_FORMAT = "warpdem-checkpoint"
CHECKPOINT_VERSION = 4
READABLE_VERSIONS = (4,)
"""Versions 2 and 3 (before the runner of stages and writers) held the trajectory's frames and no
writers' progress: refused with a message."""


META_KEYS = {"step_count": (int,), "stage_index": (int,), "stage_started": (bool,), "stage_start_time": (float, int),
             "stage_start_step": (int,), "stage_peak": (float, int), "stage_log": (list,), "stages": (list,),
             "writers": (list,), "out_dir": (str,), "wall_seconds": (float, int)}
"""The meta record's keys a resume reads, and their JSON kinds (a damaged record is refused)."""
REQUIRED_ARRAYS = ("state.particle_order", "state.position", "state.velocity", "state.time", "state.step")


def check_meta(meta: dict, path, keys=tuple(META_KEYS)) -> None:
    """Refuse a meta record whose ``keys`` (those a resume reads) are missing or of the wrong kind."""
    for key in keys:
        kinds = META_KEYS[key]
        if not isinstance(meta.get(key), kinds) or isinstance(meta.get(key), bool) and bool not in kinds:
            raise SceneError(f"damaged checkpoint: its meta record's {key!r} is missing or of the wrong kind",
                             file=str(path))


def save_checkpoint(path, simulation, meta: dict) -> None:
    from warpdem import __version__

    arrays = {f"state.{name}": array.numpy() for name, array in simulation.state.arrays().items()}
    for name in ("position", "velocity", "angular_velocity"):
        if not np.all(np.isfinite(arrays[f"state.{name}"])):
            raise SimulationError(f"the state's {name} is not finite at step {simulation.step_count}: no checkpoint "
                                  f"of it is written ({path} stays the last good one)")
    simulation._fresh_lists()  # (a removal between replays leaves the build to the next step)
    arrays.update({f"lists.{name}": array.numpy() for name, array in simulation.neighbors.arrays().items()})
    if simulation.flows is not None:
        arrays.update(simulation.flows.arrays())
    arrays["state.particle_order"] = simulation.state.particle_order.copy()
    header = dict(meta, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, warpdem_version=__version__,
                  warp_version=wp.config.version, step_count=simulation.step_count,
                  capacity_growths=[list(g) for g in simulation.capacity_growths],
                  reorders=simulation.sorter.reorders, population=simulation.population.meta(),
                  flows=simulation.flows.meta() if simulation.flows is not None else None)
    arrays["meta"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_atomic(path, buffer.getvalue())


def load_checkpoint(path) -> tuple[dict, dict]:
    """(meta, arrays) of a checkpoint file; a clear SceneError for anything else."""
    path = Path(path)
    arrays = read_npz(path, what="warpdem checkpoint")
    if "meta" not in arrays:
        raise SceneError("not a warpdem checkpoint (no meta record)", file=str(path))
    try:
        meta = json.loads(bytes(arrays.pop("meta")).decode())
    except (ValueError, TypeError):
        raise SceneError("damaged checkpoint: its meta record is not JSON", file=str(path)) from None
    if not isinstance(meta, dict):
        raise SceneError("damaged checkpoint: its meta record is not a JSON object", file=str(path))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise SceneError("not a warpdem checkpoint", file=str(path))
    if meta.get("version") in (2, 3):
        raise SceneError(f"checkpoint format version {meta['version']} was written by warpdem before its runner of "
                         f"stages and writers (frames inside the checkpoint): finish that run with the warpdem "
                         f"{meta.get('warpdem_version', '')} that wrote it, or start it again", file=str(path))
    if meta.get("version") not in READABLE_VERSIONS:
        raise SceneError(f"checkpoint format version {meta.get('version')} is not supported by this warpdem "
                         f"(reads versions {', '.join(map(str, READABLE_VERSIONS))})", file=str(path))
    check_meta(meta, path, ("step_count",))
    missing = [name for name in REQUIRED_ARRAYS if name not in arrays]
    if missing:
        raise SceneError(f"damaged checkpoint: it has no {missing[0]!r} array", file=str(path))
    return meta, arrays


def restore(simulation, meta: dict, arrays: dict) -> None:
    """Put a checkpoint's state (in its particle order) and contact history into a fresh
    simulation of the same scene."""
    model = simulation.model
    order = arrays["state.particle_order"]
    population = meta.get("population") or {}
    flows = meta.get("flows")
    if (flows is None) != (simulation.flows is None):
        raise SceneError("the checkpoint's scene and this one differ in their inflows and outflows: it belongs to "
                         "another scene", key="checkpoint")
    if flows is None:
        if order.shape != model.particle_id.shape or not np.array_equal(np.sort(order), model.particle_id):
            raise SceneError(f"the checkpoint's particle order holds {order.shape[0]} particles, the scene has "
                             f"{model.particle_count}: it belongs to another scene", key="checkpoint")
    else:
        next_id = population.get("next_id")
        if order.ndim != 1 or not isinstance(next_id, int) or len(np.unique(order)) != len(order) or \
                (len(order) and (order.min() < 0 or order.max() >= next_id)):
            raise SceneError("damaged checkpoint: its particle ids are not distinct ids below its next id",
                             key="checkpoint")
    simulation.population.restore(population, len(order))
    for name, array in simulation.state.arrays().items():
        saved = arrays[f"state.{name}"]
        if tuple(saved.shape[: array.ndim]) != tuple(array.shape):
            raise SceneError(f"the checkpoint's {name} has shape {saved.shape}, the scene's {array.shape}: "
                             "it belongs to another scene", key="checkpoint")
        array.assign(saved)
    simulation.state.particle_order = order.astype(np.int32)
    simulation.neighbors.restore({name: arrays[f"lists.{name}"] for name in simulation.neighbors.arrays()})
    simulation.step_count = int(meta["step_count"])
    simulation.capacity_growths = [tuple(g) for g in meta.get("capacity_growths", [])]
    simulation.sorter.reorders = int(meta.get("reorders", 0))
    if simulation.flows is not None:
        simulation.flows.restore(flows, arrays)
