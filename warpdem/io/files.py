"""Output files, each written atomically (a temporary file in the same folder, then renamed), so a
run killed at any moment leaves either the previous complete file or the new one, never half.

    energy.csv     one row per output interval (ENERGY_COLUMNS; SI units)
    state.npz      time, the particle arrays and the contacts' springs (STATE_ARRAYS; SI units)
    summary.json   what ran, where and how fast
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import tempfile
from pathlib import Path

import numpy as np

ENERGY_COLUMNS = (
    "time",                   # s
    "step",                   # completed steps
    "kinetic_translational",  # J, sum 1/2 m v^2
    "kinetic_rotational",     # J, sum 1/2 I omega^2
    "kinetic_total",          # J
    "potential_gravity",      # J, -sum m g . x
    "elastic",                # J, energy in the normal and tangential springs
    "energy_total",           # J, kinetic + potential + elastic
    "contacts",               # particle-particle + particle-wall contacts
    "particle_contacts",
    "wall_contacts",
)
"""Columns of energy.csv; staged runs add ``stage`` (the stage's name) last."""
STATE_ARRAYS = ("time", "position", "velocity", "angular_velocity", "orientation", "radius", "id", "material",
                "material_names", "species", "contact_pairs", "contact_springs")
"""state.npz's arrays (the last four: the scene's material names, which ``material`` indexes; a
drum run's species index per grain; the touching contacts (K, 2: a stable id and its partner's
or a wall's key) and their tangential springs (K, 3, m); ``simulation.initial_state`` reads them
all back)."""


PARTIAL_MARK = ".partial"
"""Temporary files of ``replace_atomically`` are named ``.NAME.XXXXXXXX.partial.EXT``: a run
killed while writing leaves one behind, which the next run or resume in that folder removes
(``prepare_output_folder``)."""
_PARTIAL = re.compile(r"^\..+\.[a-z0-9_]{8}(\.partial\.[A-Za-z0-9]+|\.tmp)$")
_OUTPUT_SUBFOLDERS = ("checkpoints", "vtk", "frames")
"""Folders of a run's outputs (besides ``*.frames``) searched for partial files."""

_UMASK = os.umask(0)
os.umask(_UMASK)


def replace_atomically(path, write, suffix: str = ".tmp") -> None:
    """Make ``path`` with ``write(temporary)``, which creates the file at ``temporary`` (a free
    name beside ``path``, ending in ``suffix``: writers that pick the format by the name, as USD,
    get it), then rename it onto ``path``: readers only ever see a complete file, and a failed
    write leaves no temporary behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=PARTIAL_MARK + suffix)
    os.close(handle)
    os.unlink(temporary)  # (the writer creates the file itself)
    try:
        write(temporary)
        os.chmod(temporary, 0o666 & ~_UMASK)  # outputs get the usual mode
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def write_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers only ever see a complete file."""
    def write(temporary):
        with open(temporary, "xb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())

    replace_atomically(path, write)


def write_csv(path, columns, rows: list[dict], exact_floats: bool = False) -> None:
    """Rows (dicts) as a CSV with the given columns (other keys ignored); with ``exact_floats``
    every float is written with repr, so that it reads back bit for bit."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in row.items()}
                        if exact_floats else row)
    write_atomic(path, text.getvalue().encode())


def write_energy_csv(path, rows: list[dict]) -> None:
    columns = ENERGY_COLUMNS + (("stage",) if rows and "stage" in rows[0] else ())
    write_csv(path, columns, rows, exact_floats=True)


def write_state_npz(path, arrays: dict[str, np.ndarray]) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **{k: arrays[k] for k in STATE_ARRAYS if k in arrays})
    write_atomic(path, buffer.getvalue())


def write_json(path, document) -> None:
    """A JSON document (dict or list), written atomically (its folder made if needed)."""
    write_atomic(path, (json.dumps(document, indent=2, sort_keys=False) + "\n").encode())


def remove_partial_files(folder) -> list[Path]:
    """Delete the temporary files that runs killed while writing left in an output folder (and
    its checkpoints/, vtk/, frames/ and *.frames/ folders); returns them."""
    folder = Path(folder)
    places = [folder] + [p for p in folder.iterdir() if p.is_dir() and (p.name in _OUTPUT_SUBFOLDERS
                                                                         or p.name.endswith(".frames"))]
    removed = []
    for place in places:
        for candidate in place.iterdir():
            if _PARTIAL.match(candidate.name) and candidate.is_file():
                try:
                    candidate.unlink()
                    removed.append(candidate)
                except OSError:
                    pass
    return removed


def prepare_output_folder(path, key: str = "--out") -> Path:
    """The output folder made (with its parents) and checked writable before a run starts, with
    the partial files of killed runs removed; a SceneError naming ``key`` otherwise."""
    from warpdem.errors import SceneError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise SceneError(f"{path} is a file, not a folder: give a new or existing folder for the outputs", key=key)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise SceneError(f"cannot make the output folder {path}: a part of that path is a file", key=key) from None
    except OSError as error:
        raise SceneError(f"cannot make the output folder {path}: {error.strerror}", key=key) from None
    try:
        handle, probe = tempfile.mkstemp(dir=path, prefix=".warpdem-write-test.", suffix=PARTIAL_MARK + ".tmp")
        os.close(handle)
        os.unlink(probe)
    except OSError as error:
        raise SceneError(f"cannot write in the output folder {path}: {error.strerror}", key=key) from None
    remove_partial_files(path)
    return path


def free_bytes(folder) -> int | None:
    """Free disk space where ``folder`` is (or would be made), bytes; None when unknown."""
    folder = Path(folder).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        usage = os.statvfs(folder)
    except (OSError, AttributeError):
        return None
    return usage.f_bavail * usage.f_frsize
