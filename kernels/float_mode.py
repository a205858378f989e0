"""Flush-to-zero for the CPU's float arithmetic while steps run.

x86 CPUs take a slow path (tens to hundreds of cycles) for every operation with a subnormal
float32 operand or result (|x| < 1.2e-38). A free grain's higher Gear rows decay geometrically
through that range along every axis without a force (the corrector's own error propagation,
for thousands of steps); in a drum half the grains carried subnormal jerk rows and the Gear-5
corrector ran slower for it (docs/performance.md, "Measured design choices": subnormals). With the
MXCSR's flush-to-zero and denormals-are-zero bits set, such values count as zero, which is what
they are for the physics. GPUs handle subnormals
at full speed, and other CPUs keep their mode (the snippet does nothing there).

The mode belongs to the calling thread (Warp's CPU kernels run on it), so ``Simulation.step``
sets it for its steps and puts the caller's mode back afterwards: NumPy and everything else
the caller runs keep IEEE subnormals.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

FLUSH_TO_ZERO_BITS = wp.constant(0x8040)
"""The x86 MXCSR's flush-to-zero (bit 15) and denormals-are-zero (bit 6) bits."""

_EXCHANGE_SNIPPET = """
#if !defined(__CUDA_ARCH__) && (defined(__x86_64__) || defined(_M_X64) || defined(__i386__))
    unsigned int csr = __builtin_ia32_stmxcsr();
    __builtin_ia32_ldmxcsr((csr & ~0x8040u) | ((unsigned int)bits & 0x8040u));
    return (int)(csr & 0x8040u);
#else
    return 0;
#endif
"""


@wp.func_native(_EXCHANGE_SNIPPET)
def exchange_flush_to_zero(bits: int) -> int:
    """Set this thread's flush-to-zero and denormals-are-zero bits to those of ``bits`` (0, or
    some of ``FLUSH_TO_ZERO_BITS``); returns the two bits as they were. Elsewhere than x86 it
    changes nothing and returns 0."""
    ...


@wp.kernel
def enter_flush_to_zero(
    # outputs
    previous_mode_out: wp.array[wp.int32],
):
    """Flush subnormals to zero from now on in this thread; the two mode bits it had go to
    ``previous_mode_out[0]``. Launch with one thread."""
    previous_mode_out[0] = exchange_flush_to_zero(FLUSH_TO_ZERO_BITS)


@wp.kernel
def leave_flush_to_zero(
    # inputs
    previous_mode_in: wp.array[wp.int32],
):
    """Put back the mode bits ``enter_flush_to_zero`` found. Launch with one thread."""
    exchange_flush_to_zero(previous_mode_in[0])

