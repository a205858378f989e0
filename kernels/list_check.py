"""The list check: whether anything moved far enough since the last build to need a rebuild.

While no particle and no wall sphere has moved more than skin / 2 from where it was at the
build (``kernels.evaluation`` keeps each grain's float32 displacement since the build), no pair
outside the list can touch. ``neighbors_moved``, ``wall_spheres_moved`` and
``analytic_walls_moved`` raise the rebuild flag the build's kernels take (``kernels.pair_list``).
"""

import warp as wp

from .status import beyond_count

from .geometry import WALL_CYLINDER, WALL_PLANE, wall_to_world
from .indexing import nonnegative
from .wall_sphere_cells import WallSpheres

wp.set_module_options({"enable_backward": False})


MAX_CHECKS_BETWEEN_BUILDS = wp.constant(4096)
"""A list build at least every this many checks (evaluations), whatever moved: the float32
displacements since the build (``kernels.evaluation``) then carry at most 2 x 4096 sums' rounding
(a corrector's, and a predictor's or ``load_state``'s, per evaluation; each at most 2 sqrt(3)
2^-24 of half the skin while below it, increment included): under 0.2 % of half the skin, which
``DISPLACEMENT_MARGIN`` covers. (A creeping grain's step, below float32's resolution of its sum,
could otherwise go unsummed for ever.) A bed at rest rebuilds once per 4096 steps for it."""


DISPLACEMENT_MARGIN = wp.constant(0.99)
"""The list rebuilds once a displacement since the build passes this fraction of half the skin."""


@wp.kernel
def neighbors_moved(
    # inputs
    displacement_since_build_in: wp.array[wp.vec3],
    status_in: wp.array[wp.int32],
    # scalars
    half_skin: float,
    # outputs
    checks_since_build_out: wp.array[wp.int32],
    rebuild_out: wp.array[wp.int32],
):
    """Raise ``rebuild_out[0]`` if a particle moved more than skin / 2 since the list was built
    (its evaluation position, ``kernels.evaluation``; a NaN displacement counts as moved), or
    after ``MAX_CHECKS_BETWEEN_BUILDS`` checks (counted in ``checks_since_build_out``)."""
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    if i == 0:
        checks = checks_since_build_out[0] + 1
        checks_since_build_out[0] = checks
        if checks >= MAX_CHECKS_BETWEEN_BUILDS:
            rebuild_out[0] = 1
    moved = displacement_since_build_in[i]
    limit = DISPLACEMENT_MARGIN * half_skin
    if not (wp.dot(moved, moved) <= limit * limit):
        rebuild_out[0] = 1


@wp.kernel
def wall_spheres_moved(
    # model
    wall_center_initial: wp.array[wp.vec3d],
    wall_spheres: WallSpheres,
    # inputs
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    reference_wall_center_in: wp.array[wp.vec3d],
    reference_wall_rotation_in: wp.array[wp.quatd],
    # scalars
    half_skin: float,
    # outputs
    rebuild_out: wp.array[wp.int32],
):
    """Raise ``rebuild_out[0]`` if wall sphere s moved more than skin / 2 since the build (its
    position under the current pose against the pose at the build: exact for any motion, where
    a bound from the wall's size would grow with a long drum's length)."""
    s = wp.tid()
    w = wall_spheres.wall[s]
    center0 = wall_center_initial[w]
    point = wall_spheres.position[s]
    moved = wall_to_world(center0, wall_center_in[w], wall_rotation_in[w], point) - wall_to_world(
        center0, reference_wall_center_in[w], reference_wall_rotation_in[w], point)
    if wp.dot(moved, moved) > wp.float64(half_skin * half_skin):
        rebuild_out[0] = 1


@wp.kernel
def analytic_walls_moved(
    # model
    wall_kind: wp.array[wp.int32],
    # inputs
    wall_point_in: wp.array[wp.vec3d],
    wall_direction_in: wp.array[wp.vec3d],
    reference_wall_point_in: wp.array[wp.vec3d],
    reference_wall_direction_in: wp.array[wp.vec3d],
    wall_reach_in: wp.array[float],
    # scalars
    skin: float,
    # outputs
    rebuild_out: wp.array[wp.int32],
):
    """Raise ``rebuild_out[0]`` if the surface of plane or cylinder wall w may have moved more than
    skin / 2, at any particle, since the build (``wall_near`` is valid until then). With d the
    point's shift, delta the direction's change and D the farthest particle from the point at
    the build (``wall_reach_in``, plus the skin it may move): a plane's gap changes by at most
    |d . n| + D |delta|, a cylinder's by |d across the axis| + 2 D |delta|. A drum turning about
    its own axis moves neither (round-off only)."""
    w = wp.tid()
    kind = wall_kind[w]
    if kind != WALL_PLANE and kind != WALL_CYLINDER:
        return
    direction = wall_direction_in[w]
    shift = wall_point_in[w] - reference_wall_point_in[w]
    tilt = wp.length(direction - reference_wall_direction_in[w])
    reach = wp.float64(wall_reach_in[w] + skin)
    bound = wp.float64(0.0)
    if kind == WALL_PLANE:
        bound = wp.abs(wp.dot(shift, direction)) + reach * tilt
    else:
        bound = wp.length(shift - wp.dot(shift, direction) * direction) + wp.float64(2.0) * reach * tilt
    if bound > wp.float64(0.5 * skin):
        rebuild_out[0] = 1
