"""Choosing the Warp device: "auto" (first CUDA device, else the CPU), "cpu", "cuda", "cuda:N"."""

from __future__ import annotations

import os
import re
import sys
import tempfile

import warp as wp

from warpdem.errors import SceneError

DEVICE_CHOICES = ('"auto"', '"cpu"', '"cuda"', '"cuda:N"')


def quiet_warp() -> None:
    """Silence Warp's start-up banner and per-module load lines (Warp < 1.19: quiet; >= 1.19: log_level)."""
    wp.config.quiet = True
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING


NO_DRIVER_WARNING = b"Could not find or load the NVIDIA CUDA driver"
"""Warp's native start-up line on a machine without a GPU driver (its wording since Warp 1.0)."""


_WARP_STARTED = False


def start_warp() -> None:
    """Initialise Warp once, quietly: on a machine without a CUDA driver Warp's native code
    prints a warning line on stderr, which would come before every message of a CPU run (bad
    input included, which is to be one line); it is left out, and every other line passes. A
    run that asks for CUDA where there is none says so itself (``resolve_device``)."""
    global _WARP_STARTED
    if _WARP_STARTED:
        return
    _WARP_STARTED = True
    quiet_warp()
    try:
        saved = os.dup(2)
    except OSError:  # (no stderr descriptor: nothing to filter)
        wp.init()
        return
    with tempfile.TemporaryFile() as captured:
        sys.stderr.flush()
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        lines = [line for line in captured.read().splitlines(keepends=True) if NO_DRIVER_WARNING not in line]
    if lines:
        sys.stderr.buffer.write(b"".join(lines)) if hasattr(sys.stderr, "buffer") else sys.stderr.write(
            b"".join(lines).decode(errors="replace"))
        sys.stderr.flush()


def resolve_device(device=None):
    """A Warp device from a user choice; None means "auto"."""
    start_warp()
    if device is None or device == "auto":
        return wp.get_device("cuda:0") if wp.get_cuda_device_count() > 0 else wp.get_device("cpu")
    if hasattr(device, "is_cuda") and hasattr(device, "alias"):  # already a warp Device
        return device
    if not isinstance(device, str) or not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise SceneError(f"{device!r} is not allowed; allowed: {', '.join(DEVICE_CHOICES)}", key="simulation.device")
    if device.startswith("cuda"):
        count = wp.get_cuda_device_count()
        wanted = int(device.split(":")[1]) if ":" in device else 0
        if wanted >= count:
            have = f"{count} CUDA device(s)" if count else "no CUDA device (no GPU or no driver)"
            raise SceneError(f"{device!r} was asked for but this machine has {have}; use \"cpu\" or \"auto\"",
                             key="simulation.device")
        device = f"cuda:{wanted}"
    return wp.get_device(device)


def describe_device(device) -> str:
    """E.g. 'cuda:0 (NVIDIA H100 80GB HBM3)' or 'cpu'."""
    device = wp.get_device(device)
    if device.is_cuda:
        return f"{device.alias} ({device.name})"
    return "cpu"


def device_choice_note(chosen, device) -> str:
    """" (auto: ...)" saying what "auto" found, or "" for an explicit choice."""
    if chosen not in (None, "auto"):
        return ""
    return " (auto: first CUDA device)" if wp.get_device(device).is_cuda else " (auto: no CUDA device found)"


_GRAPH_SUPPORT: dict[str, bool] = {}


def graphs_supported(device) -> bool:
    """Whether Warp can capture launches on ``device`` as a graph and replay it, conditional
    branches (``wp.capture_if``) included: always on CUDA; on the CPU with Warp's CPU capture
    (Warp 1.19 has it; older ones raise), tried once per device."""
    device = wp.get_device(device)
    if device.is_cuda:
        return True
    if device.alias not in _GRAPH_SUPPORT:
        try:
            flag = wp.ones(1, dtype=wp.int32, device=device)
            with wp.ScopedCapture(device=device) as capture:
                wp.capture_if(flag, on_true=lambda: flag.zero_())
            wp.capture_launch(capture.graph)
            _GRAPH_SUPPORT[device.alias] = int(flag.numpy()[0]) == 0
        except Exception:  # noqa: BLE001 - any failure means: launch one by one
            _GRAPH_SUPPORT[device.alias] = False
    return _GRAPH_SUPPORT[device.alias]


def word_view(array: wp.array, dtype, count: int, offset: int = 0) -> wp.array:
    """``count`` items of ``dtype`` over the memory of ``array``, from item ``offset`` on (no copy;
    ``array`` must stay alive while the view is used)."""
    item = wp.types.type_size_in_bytes(dtype)
    if item * (offset + count) > array.capacity:
        raise ValueError(f"a view of {count} {dtype} from item {offset} needs {item * (offset + count)} bytes, the "
                         f"array holds {array.capacity}")
    return wp.array(ptr=array.ptr + item * offset, dtype=dtype, shape=(count,), device=array.device)


def first_columns(storage: wp.array, count: int) -> wp.array:
    """A view of the first ``count`` items of each row of a (rows, capacity) array (an empty
    array of shape (0, count) where it has no rows: Warp cannot slice an axis of length 0)."""
    if storage.shape[0] == 0:
        return wp.zeros((0, count), dtype=storage.dtype, device=storage.device)
    return storage[:, :count]


def first_items(storage: wp.array, count: int) -> wp.array:
    """A view of the first ``count`` items of a 1-D array (itself where it is empty)."""
    return storage[:count] if storage.shape[0] else storage


def copy_first_rows(target: dict, source: dict, count: int) -> None:
    """The first ``count`` items of each array of ``source`` (1-D, or (rows, capacity)) into the
    array of the same name in ``target`` (storage that grew)."""
    for name, array in source.items():
        if array.ndim == 2:
            for r in range(array.shape[0]):
                wp.copy(target[name][r], array[r], count=count)
        elif array.shape[0] and count:
            wp.copy(target[name], array, count=count)
