"""Simulated time and step counter, kept on the device so that a captured frame needs no host."""

import warp as wp

from .status import run_halted

wp.set_module_options({"enable_backward": False})


@wp.kernel
def advance_clock(
    # scalars
    dt: wp.float64,
    # outputs
    time_out: wp.array[wp.float64],
    step_out: wp.array[wp.int64],
    status: wp.array[wp.int32],
):
    """t += dt (s), step += 1, unless the step halted (then the clock names the last good step)."""
    if run_halted(status):
        return
    time_out[0] = time_out[0] + dt
    step_out[0] = step_out[0] + wp.int64(1)
