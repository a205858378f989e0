"""Every input file warpdem reads passes through here: bytes, then text, then TOML, CSV rows or
NumPy arrays, each failure one :class:`~warpdem.errors.SceneError` of one form.

    text = read_text(path, what="scene file")                      # decoding checked
    table = parse_toml(text, str(path))                            # syntax and nesting checked
    rows = read_csv_rows(path, what="wall-sphere file", key="walls[0].file")
    arrays = read_npz(path, what="state file", key="simulation.initial_state")

A file named by a key of a scene (a CSV, a state.npz) reports ``key`` and its own path; the scene
file itself reports its path as the error's file. The message says what the file is instead of
what was expected (a PNG image, UTF-16 text, a byte that is not UTF-8 at line L, column C), so
that the fix is plain: "save it as UTF-8", "this is not a scene file".
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

import numpy as np

from warpdem.errors import SceneError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

MAX_TEXT_BYTES = 256 * 2**20
"""The largest text file read whole (a scene file is a few kB; a CSV of 1e6 grains ~80 MB)."""
MAX_NESTING = 16
"""Deepest nesting of arrays and tables in a scene (the deepest real one: a table in an array
of tables in a table holding a list of points, 5)."""

_MAGIC = ((b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"), (b"GIF8", "a GIF image"),
          (b"%PDF", "a PDF document"), (b"PK\x03\x04", "a ZIP archive (a .npz is one)"),
          (b"\x1f\x8b", "a gzip archive"), (b"\x7fELF", "a program"), (b"PXR-USDC", "a USD file"),
          (b"\x93NUMPY", "a NumPy .npy array"))
_BOMS = ((b"\x00\x00\xfe\xff", "UTF-32"), (b"\xff\xfe\x00\x00", "UTF-32"), (b"\xfe\xff", "UTF-16"),
         (b"\xff\xfe", "UTF-16"))


def _error(message: str, path: Path, key: str | None) -> SceneError:
    """Bad content of ``path``: the file is the error's file, or with ``key`` the path leads the message."""
    if key is None:
        return SceneError(message, file=str(path))
    return SceneError(f"{path}: {message}", key=key)


def read_bytes(path, *, what: str, key: str | None = None, limit: int | None = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise _error(f"no such {what}", path, key) from None
    except OSError as error:
        raise _error(f"cannot read the {what}: {error.strerror}", path, key) from None
    if path.is_dir():
        raise _error(f"is a folder, not a {what}", path, key)
    if not path.is_file():
        raise _error(f"is not a regular file (a device or a pipe), not a {what}", path, key)
    if limit == 0:  # (checked, not read)
        return b""
    if limit is not None and info.st_size > limit:
        raise _error(f"holds {info.st_size:,} bytes, more than a {what} can ({limit:,}): is it the right file?",
                     path, key)
    try:
        return path.read_bytes()
    except OSError as error:
        raise _error(f"cannot read the {what}: {error.strerror}", path, key) from None


def decode_text(data: bytes, path, *, what: str, key: str | None = None) -> str:
    """UTF-8 text (a UTF-8 byte-order mark dropped); binary data and other encodings refused by name."""
    path = Path(path)
    for bom, name in _BOMS:
        if data.startswith(bom):
            raise _error(f"is {name} text (it starts with a byte-order mark): save it as UTF-8", path, key)
    for magic, name in _MAGIC:
        if data.startswith(magic):
            raise _error(f"is {name}, not a {what}", path, key)
    if b"\x00" in data[:65536]:
        raise _error(f"holds binary data (NUL bytes), not a {what} (UTF-8 text)", path, key)
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        before = data[: error.start]
        line = before.count(b"\n") + 1
        column = error.start - (before.rfind(b"\n") + 1) + 1
        raise _error(f"line {line}, column {column}: byte 0x{data[error.start]:02X} is not UTF-8: save the file as "
                     f"UTF-8 (or remove the character)", path, key) from None


def read_text(path, *, what: str, key: str | None = None) -> str:
    """A text file's text (``read_bytes`` then ``decode_text``)."""
    return decode_text(read_bytes(path, what=what, key=key), path, what=what, key=key)


def nesting_depth(value, limit: int = MAX_NESTING) -> tuple[int, list]:
    """(depth, path to the deepest point) of nested lists and dicts, stopping past ``limit``."""
    deepest, where = 0, []
    stack = [(value, 0, [])]
    while stack:
        node, depth, path = stack.pop()
        if depth > deepest:
            deepest, where = depth, path
        if depth > limit:
            break
        if isinstance(node, dict):
            stack.extend((v, depth + 1, path + [k]) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, depth + 1, path + [k]) for k, v in enumerate(node))
    return deepest, where


def check_nesting(value, key: str | None = None, file: str | None = None) -> None:
    """Refuse arrays or tables nested deeper than MAX_NESTING (no scene value is)."""
    depth, where = nesting_depth(value)
    if depth > MAX_NESTING:
        inner = ".".join(str(p) for p in where[:4]) + (".…" if len(where) > 4 else "")
        full = ".".join(part for part in (key, inner) if part)
        raise SceneError(f"arrays or tables nested more than {MAX_NESTING} deep; no scene value nests that far "
                         f"(a list of points is 2)", key=full or None, file=file)


def parse_toml(text: str, file: str | None = None, key: str | None = None) -> dict:
    """A TOML document; a syntax error (or nesting past what Python can parse) names the file."""
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"not valid TOML: {error}", key=key, file=file) from None
    except RecursionError:
        raise SceneError(f"not valid TOML here: arrays or tables nested too deep (more than {MAX_NESTING})",
                         key=key, file=file) from None
    check_nesting(table, key=key, file=file)
    return table


def read_toml(path, *, what: str = "scene file") -> tuple[dict, str]:
    """(table, text) of a TOML file."""
    text = read_text(path, what=what)
    return parse_toml(text, file=str(path)), text


def read_csv_rows(path, *, what: str, key: str) -> list[tuple[int, list[str]]]:
    """The (line number, cells) of each row of a CSV text file: blank lines and lines starting
    with '#' skipped, cells stripped."""
    rows = []
    for number, line in enumerate(read_text(path, what=what, key=key).splitlines(), start=1):
        text = line.strip()
        if text and not text.startswith("#"):
            rows.append((number, [cell.strip() for cell in text.split(",")]))
    return rows


def read_npz(path, *, what: str, key: str | None = None, hint: str = "") -> dict[str, np.ndarray]:
    """Every array of a NumPy .npz file, read now (a damaged member fails here, not later)."""
    path = Path(path)
    read_bytes(path, what=what, key=key, limit=0)  # (exists, is a file, readable)
    with open(path, "rb") as file:
        start = file.read(4)
    if not start.startswith(b"PK"):
        what_it_is = next((name for magic, name in _MAGIC if start.startswith(magic[:4])), None)
        raise _error(f"is not a {what}{hint}: {'it is ' + what_it_is if what_it_is else 'not a NumPy .npz archive'}",
                     path, key)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as error:
        detail = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise _error(f"is not a readable {what} (damaged or another kind of file: {detail}){hint}", path, key) from None
    except Exception as error:  # noqa: BLE001 - zlib errors and others of a damaged archive
        raise _error(f"is not a readable {what} (damaged: {type(error).__name__}){hint}", path, key) from None

