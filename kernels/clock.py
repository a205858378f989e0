"""Simulated time and step counter, kept on the device so that a captured frame needs no host."""

import warp as wp

from .status import run_halted


@wp.kernel
def advance_clock(
    # scalars
    dt: wp.float64,
    # outputs
    time: wp.array(dtype=wp.float64),
    step: wp.array(dtype=wp.int64),
    status: wp.array(dtype=wp.int32),
):
    """t += dt (s), step += 1, unless the step halted (then the clock names the last good step)."""
    if run_halted(status):
        return
    time[0] = time[0] + dt
    step[0] = step[0] + wp.int64(1)
