"""One way to time warpdem steps for every benchmark script in tools/."""

from __future__ import annotations

import time

import warp as wp


def timed_steps(sim, warmup: int, steps: int) -> float:
    """Wall seconds of ``steps`` steps after ``warmup`` untimed ones (compilation, graph
    capture, start-up transients), with the device synchronised before and after the clock."""
    if warmup:
        sim.step(warmup)
    sim.prepare(steps)  # a graph of another length than the warm-up's is captured here, untimed
    wp.synchronize_device(sim.device)
    start = time.perf_counter()
    sim.step(steps)
    wp.synchronize_device(sim.device)
    return time.perf_counter() - start
