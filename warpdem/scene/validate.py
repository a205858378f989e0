"""Checks of user values, each failing with a SceneError that names the key and what is allowed."""

from __future__ import annotations

import difflib
import math
from typing import Iterable

import numpy as np

from warpdem.errors import SceneError


def suggestion(word: str, choices: Iterable[str]) -> str:
    """" (did you mean 'x'?)" for the nearest choice, or ""."""
    near = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{near[0]}'?)" if near else ""


def unknown_key_message(key: str, allowed: Iterable[str]) -> str:
    allowed = list(allowed)
    return f"unknown key '{key}'{suggestion(key, allowed)}; allowed: {', '.join(allowed)}"


def check_keys(table: dict, allowed: Iterable[str], required: Iterable[str] = (), where: str | None = None) -> None:
    """Refuse unknown keys (suggesting the nearest allowed one) and report the first missing one."""
    if not isinstance(table, dict):
        raise SceneError(f"must be a table, got {type(table).__name__}", key=where)
    allowed = list(allowed)
    for key in table:
        if key not in allowed:
            raise SceneError(unknown_key_message(key, allowed), key=_join(where, key))
    for key in required:
        if key not in table:
            raise SceneError("missing (required)", key=_join(where, key))


def _join(where: str | None, key: str) -> str:
    return f"{where}.{key}" if where else key


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


MAX_MAGNITUDE = 1e30
"""Largest magnitude of a scene's numbers (SI): the kernels compute in float32 (to 3.4e38), and
products of two values (a stiffness times an overlap, a mass times a speed squared) must stay finite."""
MIN_MAGNITUDE = 1e-30
"""Smallest non-zero magnitude: below it float32 loses precision (subnormals below 1.2e-38) and
quotients (k / m, 1 / m) overflow."""


def _short(value) -> str:
    """A value for a message: numbers as written, other things by their repr, cut short."""
    text = f"{value:g}" if _is_number(value) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def number(value, key: str, *, low=None, high=None, low_open=False, high_open=False, allowed="a number") -> float:
    if not _is_number(value):
        raise SceneError(f"must be {allowed}, got {_short(value)}", key=key)
    if isinstance(value, (int, np.integer)) and abs(int(value)) > 10**300:
        raise SceneError(f"must be {allowed}, got an integer of {len(str(abs(int(value))))} digits", key=key)
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(f"must be {allowed}, got {value!r}", key=key)
    if value != 0.0 and not MIN_MAGNITUDE <= abs(value) <= MAX_MAGNITUDE:
        raise SceneError(f"{value:g} is beyond the range warpdem computes in: a non-zero value must lie between "
                         f"{MIN_MAGNITUDE:g} and {MAX_MAGNITUDE:g} in magnitude (SI units; must be {allowed})", key=key)
    if low is not None and (value <= low if low_open else value < low):
        raise SceneError(f"{value:g} is not allowed: must be {allowed}", key=key)
    if high is not None and (value >= high if high_open else value > high):
        raise SceneError(f"{value:g} is not allowed: must be {allowed}", key=key)
    return value


def positive(value, key: str, unit: str = "") -> float:
    return number(value, key, low=0.0, low_open=True, allowed=f"a number > 0{(' ' + unit) if unit else ''}")


def non_negative(value, key: str, unit: str = "") -> float:
    return number(value, key, low=0.0, allowed=f"a number >= 0{(' ' + unit) if unit else ''}")


def integer(value, key: str, *, low=None, allowed="an integer") -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise SceneError(f"must be {allowed}, got {_short(value)}", key=key)
    if low is not None and value < low:
        raise SceneError(f"{value} is not allowed: must be {allowed}", key=key)
    return int(value)


def boolean(value, key: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise SceneError(f"must be true or false, got {_short(value)}", key=key)
    return bool(value)


def string(value, key: str, choices: Iterable[str] | None = None) -> str:
    if not isinstance(value, str):
        raise SceneError(f"must be a string, got {_short(value)}", key=key)
    if choices is not None:
        choices = list(choices)
        if value not in choices:
            raise SceneError(f"'{value}' is not allowed{suggestion(value, choices)}; allowed: {', '.join(choices)}", key=key)
    return value


def vec3(value, key: str, unit: str = "") -> np.ndarray:
    """Three finite numbers, as float64."""
    what = f"a list of 3 numbers{(' (' + unit + ')') if unit else ''}"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != 3 or not all(_is_number(v) for v in value):
        raise SceneError(f"must be {what}, got {_short(value)}", key=key)
    try:
        out = np.asarray(value, dtype=np.float64)
    except OverflowError:
        raise SceneError(f"must be {what}, got an integer too large for a float", key=key) from None
    if not np.all(np.isfinite(out)):
        raise SceneError(f"must be {what} (finite), got {_short(value)}", key=key)
    if np.any(np.abs(out) > MAX_MAGNITUDE):
        raise SceneError(f"{_short(value)} is beyond the range warpdem computes in: components of at most "
                         f"{MAX_MAGNITUDE:g} in magnitude (SI units)", key=key)
    return out


def unit_vector(value, key: str) -> np.ndarray:
    v = vec3(value, key)
    length = float(np.linalg.norm(v))
    if length == 0.0:
        raise SceneError("must be a non-zero direction [x, y, z]", key=key)
    return v / length


def points(value, key: str, unit: str = "m") -> np.ndarray:
    """An (N, 3) array of finite coordinates."""
    try:
        array = np.asarray(value, dtype=object)
        out = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise SceneError(f"must be a list of [x, y, z] points ({unit})", key=key) from None
    if out.ndim == 1 and out.size == 3:
        out = out.reshape(1, 3)
    if out.ndim != 2 or out.shape[1] != 3 or array.dtype == bool:
        raise SceneError(f"must be a list of [x, y, z] points ({unit}), got shape {out.shape}", key=key)
    bad = np.flatnonzero(~np.all(np.isfinite(out), axis=1))
    if bad.size:
        raise SceneError(f"point {int(bad[0])} is not finite: {out[bad[0]].tolist()}", key=key)
    bad = np.flatnonzero(np.any(np.abs(out) > MAX_MAGNITUDE, axis=1))
    if bad.size:
        raise SceneError(f"point {int(bad[0])} is beyond the range warpdem computes in (components of at most "
                         f"{MAX_MAGNITUDE:g} m): {out[bad[0]].tolist()}", key=key)
    return out
