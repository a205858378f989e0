"""Mixed precision: float64 positions and velocities, float32 for what is not summed over a run.

Why. A contact's force follows its overlap h, and a settled grain's overlap is tiny: about 1e-6
m for 4 mm glass with k_n = 1000 N/m, 1e-8 m for a 5 mm ball with k_n = 1e6 N/m, 5e-10 m for
1 mm glass beads with a real modulus (E = 63 GPa, the Hertz law). float32 world coordinates
resolve 1e-6 m at 10 m and 6e-5 m at 1 km (a kiln is 30-100 m long, a benchmark drum of 2e8
grains 1 km), and even a distance of 4 mm only to 2.4e-10 m: overlaps computed from them were
noise away from the origin and under float32's resolution near it (issue 18). So:

* every centre (grains, wall spheres, walls' points and poses, the periodic box) is float64:
  1.8e-12 m resolution at 1e4 m, finer nearer the origin;
* a contact's separation is the difference of two float64 centres, its distance, the sum of
  the two radii and the overlap are taken in float64 (``overlap_and_normal``); only then are
  the overlap (a small number, now with its full relative precision) and the unit normal
  rounded to float32;
* the state's velocities and angular velocities are float64 too: they are sums of a step's
  increment a dt over the whole run, and float32 rounds each increment relative to the velocity
  (a ball in free fall from 1 m/s: 0.07 % off in speed after 0.05 s at dt = 2.4e-6 s, 0.57 % at
  2.4e-7 s; a ball sliding down an incline with k_n = 1e6 N/m accelerated 0.27 % too slowly, a
  bias, not noise). The centre's step v dt is formed from them and added in float64;
* forces, torques, the tangential springs, the Gear rows above velocity (a dt^2 / 2 ... : each
  corrected every step, not summed over the run), the predicted velocities the contact law
  reads (``EvaluationState``) and the list's displacement since its build (``kernels/
  evaluation.py``: a sum of moves that the list rebuilds at least every 4096 checks) stay
  float32: the tests that would see their rounding (tests/test_anywhere.py: rest overlaps,
  restitution, rebound spin within 0.1 % at 1e4 m; the stiff incline within 0.5 %) pass.

How it was chosen (``tools/position_representation.py``, numbers in docs/performance.md,
"Positions"): float64 world coordinates against int64 fixed point (2^-40 m units) and float32
offsets from an int32 cell re-based at each list build, for the overlap they resolve at up to
1e4 m from the origin and for the cost of the contact stage's partner reads and of the
integrator's update. Fixed point resolves as finely (1.2e-12 m everywhere) for the same 24
bytes and costs more per read (integer differences, conversions); cell offsets cost as many
bytes (20 packed) and resolve only 1e-10 m (a float32 offset within a 4 mm cell). float64 costs
12 bytes more per vector: the state's position, velocity and angular velocity and the predicted
position, 48 bytes per grain, of which the list's float32 displacement (in place of its float64
reference positions), the build scratch lent from the force arrays and masses derived from the
radius give back 34 (``Simulation.memory_report``: 398 -> 413 bytes per grain on the reference
drum).

Radii stay float32 (the builder rounds them, so the host's float64 view is the same number),
but their sum is formed in float64: two float32 radii of different sizes sum with an error of
up to 6e-11 m at 1 mm.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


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

