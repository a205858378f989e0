"""Mixed precision: float64 positions, float32 for everything above them.

Why. A contact's force follows its overlap h, and a settled grain's overlap is tiny: about 1e-6
m for 4 mm glass with k_n = 1000 N/m, 1e-8 m for a 5 mm ball with k_n = 1e6 N/m, 5e-10 m for
1 mm glass beads with a real modulus (E = 63 GPa, the Hertz law). float32 world coordinates
resolve 1e-6 m at 10 m and 6e-5 m at 1 km (a kiln is 30-100 m long, a benchmark drum of 2e8
grains 1 km), and even a distance of 4 mm only to 2.4e-10 m: overlaps computed from them were
noise away from the origin and under float32's resolution near it (issue 18). So:

* every centre (grains, wall spheres, walls' points and poses, the list's reference positions,
  the periodic box) is float64: 1.8e-12 m resolution at 1e4 m, finer nearer the origin;
* a contact's separation is the difference of two float64 centres, its distance, the sum of
  the two radii and the overlap are taken in float64 (``overlap_and_normal``); only then are
  the overlap (a small number, now with its full relative precision) and the unit normal
  rounded to float32;
* velocities, angular velocities, forces, torques, the tangential springs and the Gear rows stay
  float32: they are relative quantities (a step's displacement v dt is added to the float64
  centre, ``advanced``, so its own rounding is relative to the step, not to the coordinate).

How it was chosen (``tools/position_representation.py``, numbers in docs/performance.md,
"Positions"): float64 world coordinates against int64 fixed point (2^-40 m units) and float32
offsets from an int32 cell re-based at each list build, for the overlap they resolve at up to
1e4 m from the origin and for the cost of the contact stage's partner reads and of the
integrator's update. Fixed point resolves as finely (1.2e-12 m everywhere) for the same 24
bytes and costs more per read (integer differences, conversions); cell offsets cost as many
bytes (20 packed) and resolve only 1e-10 m (a float32 offset within a 4 mm cell). float64 costs
12 bytes per centre more than float32 (the state's position, the evaluation's predicted
position and the list's reference: ``Simulation.memory_report``).

Radii stay float32 (the builder rounds them, so the host's float64 view is the same number),
but their sum is formed in float64: two float32 radii of different sizes sum with an error of
up to 6e-11 m at 1 mm.
"""

import warp as wp


@wp.func
def advanced(x: wp.vec3d, increment: wp.vec3):
    """A float64 centre moved by a float32 displacement (m)."""
    return x + wp.vec3d(increment)


@wp.func
def contact_reach(radius_i: float, radius_j: float):
    """R_i + R_j (m), exact: float32 radii summed in float64."""
    return wp.float64(radius_i) + wp.float64(radius_j)


@wp.func
def overlap_and_normal(separation: wp.vec3d, distance: wp.float64, reach: wp.float64):
    """Overlap ``reach - distance`` (m) and unit normal along ``separation`` (from the partner into
    i), rounded to float32 once formed in float64 (the normal needs no more than float32)."""
    return wp.float32(reach - distance), wp.vec3(separation) * (1.0 / wp.float32(distance))

