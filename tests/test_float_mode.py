"""Subnormal floats are flushed to zero while a CPU simulation steps, and only then.

x86 CPUs take a slow path for arithmetic on subnormal float32 values (|x| < 1.2e-38), and a
free grain's higher Gear rows decay through that range (see ``warpdem.kernels.float_mode``)."""

import platform

import numpy as np
import pytest
import warp as wp

from helpers import free_cloud
from warpdem import Simulation
from warpdem.kernels import float_mode

X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")
SMALLEST_NORMAL = np.finfo(np.float32).tiny


@wp.kernel
def product_in_current_mode(a: float, b: float, product_out: wp.array(dtype=float)):
    product_out[0] = a * b


def product(a: float, b: float) -> float:
    """a * b computed by a CPU kernel in the calling thread's current float mode."""
    out = wp.zeros(1, dtype=float, device="cpu")
    wp.launch(product_in_current_mode, 1, inputs=[a, b], outputs=[out], device="cpu")
    return float(out.numpy()[0])


@wp.kernel
def exchange_mode_bits(bits: int, previous_out: wp.array(dtype=wp.int32)):
    previous_out[0] = float_mode.exchange_flush_to_zero(bits)


def set_mode_bits(bits: int) -> int:
    """Set the calling thread's FTZ/DAZ bits; returns those it had."""
    out = wp.zeros(1, dtype=wp.int32, device="cpu")
    wp.launch(exchange_mode_bits, 1, inputs=[bits], outputs=[out], device="cpu")
    return int(out.numpy()[0])


def subnormal_count(sim: Simulation) -> int:
    rows = np.concatenate([sim.state.translational_derivatives.numpy().ravel(),
                           sim.state.rotational_derivatives.numpy().ravel()])
    return int(np.count_nonzero((rows != 0.0) & (np.abs(rows) < SMALLEST_NORMAL)))


def test_flush_to_zero_is_entered_and_left():
    # 1e-20 * 1e-20 = 1e-40 is subnormal in float32: kept by IEEE arithmetic, zero when flushed.
    assert product(1e-20, 1e-20) > 0.0
    previous = wp.zeros(1, dtype=wp.int32, device="cpu")
    wp.launch(float_mode.enter_flush_to_zero, 1, outputs=[previous], device="cpu")
    try:
        flushed = product(1e-20, 1e-20)
    finally:
        wp.launch(float_mode.leave_flush_to_zero, 1, inputs=[previous], device="cpu")
    assert int(previous.numpy()[0]) == 0  # the caller's (IEEE) mode: neither bit set
    if X86:
        assert flushed == 0.0
    else:  # other CPUs keep their mode: nothing changes
        assert flushed > 0.0
    assert product(1e-20, 1e-20) > 0.0
    assert np.float32(1e-20) * np.float32(1e-20) > 0.0  # and NumPy in this thread keeps IEEE


def test_cpu_steps_flush_subnormal_gear_rows_and_leave_the_callers_mode():
    # No gravity: after their collisions the grains fly free and their Gear rows decay
    # towards zero on every axis. Without flushing they reach the subnormal range (so the
    # test sees the case it is about); with it none is stored.
    model = free_cloud(restitution=0.5, friction=0.5, speed=0.5)
    runs = {}
    for flush in (False, True):
        sim = Simulation(model, integrator="gear5")
        sim.flush_subnormals = flush
        sim.step(1500)
        runs[flush] = sim
        assert product(1e-20, 1e-20) > 0.0  # the caller's IEEE mode is back after step()
    assert subnormal_count(runs[False]) > 0
    if X86:
        assert subnormal_count(runs[True]) == 0
    # A subnormal value (below 1.2e-38 in SI units) is far below the rounding unit of every
    # state value it is added to, so flushing it changes no bit of the trajectory.
    for name in ("position", "velocity", "angular_velocity", "orientation"):
        a = getattr(runs[False].state, name).numpy()
        b = getattr(runs[True].state, name).numpy()
        assert np.array_equal(a, b), name


def test_a_callers_own_mode_bits_come_back_as_they_were():
    # A caller that set denormals-are-zero alone (bit 6) gets exactly that back after steps.
    if not X86:
        pytest.skip("the MXCSR bits are x86's")
    model = free_cloud(count_per_axis=2)
    sim = Simulation(model, integrator="gear5")
    assert set_mode_bits(0x0040) == 0
    try:
        sim.step(20)
        assert set_mode_bits(0x0040) == 0x0040
    finally:
        set_mode_bits(0)
    assert product(1e-20, 1e-20) > 0.0
