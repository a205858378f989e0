"""Array indices the CPU compiler knows are not negative.

Warp's arrays take Python-style negative indices: every access ``a[i]`` checks ``i < 0`` and
adds the length. On the CPU that costs a load of the array's shape and three instructions per
access, repeated for every thread (the kernel's stores may alias the array descriptors, so they
are reloaded). An index with its sign bit cleared is provably not negative, and the compiler
drops that code: a kernel copying one vec3 array ran 2.50-2.67 -> 2.00-2.12 ns per element, the
Gear-5 corrector 82-100 -> 66-79 ns per grain on one CPU core (2026-12-17). Thread ids, particle
keys and list entries are never negative, so clearing the bit changes no value. On CUDA the
index passes through unchanged (the GPU code stays as measured there).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

_SNIPPET = """
#if defined(__CUDA_ARCH__)
    return index;
#else
    return index & 0x7fffffff;
#endif
"""


@wp.func_native(_SNIPPET)
def nonnegative(index: int) -> int:
    """``index`` (>= 0 already), on the CPU with its sign bit cleared so that array accesses
    with it skip the negative-index wrap; unchanged on CUDA."""
    ...
