"""The halo exchange's rows: gathered into a float64 send buffer, scattered from a received one.

A distributed run (``warpdem/engine/distributed.py``) sends its neighbours the rows of the
grains they hold as ghosts and overwrites its own ghosts' rows with what arrives. Buffers are
(k, C) float64: three columns per vec3 or vec3d field, from ``column``; a float32 field goes
through float64 exactly, so a ghost's row equals its owner's bitwise.
"""

import warp as wp

from .periodic import PeriodicBox

wp.set_module_options({"enable_backward": False})


@wp.kernel
def gather_vec3d(rows_in: wp.array[wp.int32], field_in: wp.array[wp.vec3d], column: int,
                 buffer_out: wp.array2d[wp.float64]):
    k = wp.tid()
    value = field_in[rows_in[k]]
    for c in range(3):
        buffer_out[k, column + c] = value[c]


@wp.kernel
def gather_vec3(rows_in: wp.array[wp.int32], field_in: wp.array[wp.vec3], column: int,
                buffer_out: wp.array2d[wp.float64]):
    k = wp.tid()
    value = field_in[rows_in[k]]
    for c in range(3):
        buffer_out[k, column + c] = wp.float64(value[c])


@wp.kernel
def scatter_vec3d(rows_in: wp.array[wp.int32], buffer_in: wp.array2d[wp.float64], column: int,
                  field_out: wp.array[wp.vec3d]):
    k = wp.tid()
    field_out[rows_in[k]] = wp.vec3d(buffer_in[k, column], buffer_in[k, column + 1], buffer_in[k, column + 2])


@wp.kernel
def scatter_vec3(rows_in: wp.array[wp.int32], buffer_in: wp.array2d[wp.float64], column: int,
                 field_out: wp.array[wp.vec3]):
    k = wp.tid()
    field_out[rows_in[k]] = wp.vec3(wp.float32(buffer_in[k, column]), wp.float32(buffer_in[k, column + 1]),
                                    wp.float32(buffer_in[k, column + 2]))


@wp.kernel
def gather_ghost_state(rows_in: wp.array[wp.int32], predicted_position_in: wp.array[wp.vec3d],
                       predicted_velocity_in: wp.array[wp.vec3], predicted_spin_in: wp.array[wp.vec3],
                       position_in: wp.array[wp.vec3d], velocity_in: wp.array[wp.vec3d],
                       spin_in: wp.array[wp.vec3d], buffer_out: wp.array2d[wp.float64]):
    """One step's ghost rows in one launch: the evaluation state (what the contact law reads)
    in columns 0-8, the state's centre, velocity and spin in 9-17."""
    k = wp.tid()
    row = rows_in[k]
    for c in range(3):
        buffer_out[k, c] = predicted_position_in[row][c]
        buffer_out[k, 3 + c] = wp.float64(predicted_velocity_in[row][c])
        buffer_out[k, 6 + c] = wp.float64(predicted_spin_in[row][c])
        buffer_out[k, 9 + c] = position_in[row][c]
        buffer_out[k, 12 + c] = velocity_in[row][c]
        buffer_out[k, 15 + c] = spin_in[row][c]


@wp.kernel
def scatter_ghost_state(rows_in: wp.array[wp.int32], buffer_in: wp.array2d[wp.float64],
                        predicted_position_out: wp.array[wp.vec3d], predicted_velocity_out: wp.array[wp.vec3],
                        predicted_spin_out: wp.array[wp.vec3], displacement_out: wp.array[wp.vec3],
                        position_out: wp.array[wp.vec3d], velocity_out: wp.array[wp.vec3d],
                        spin_out: wp.array[wp.vec3d]):
    """``gather_ghost_state``'s rows written into the ghosts, the predicted centre's move added
    to the displacement since the list build, so that the lists of the rank holding the ghost
    rebuild when they should."""
    k = wp.tid()
    row = rows_in[k]
    arrived = wp.vec3d(buffer_in[k, 0], buffer_in[k, 1], buffer_in[k, 2])
    move = arrived - predicted_position_out[row]
    displacement_out[row] = displacement_out[row] + wp.vec3(wp.float32(move[0]), wp.float32(move[1]),
                                                            wp.float32(move[2]))
    predicted_position_out[row] = arrived
    predicted_velocity_out[row] = wp.vec3(wp.float32(buffer_in[k, 3]), wp.float32(buffer_in[k, 4]),
                                          wp.float32(buffer_in[k, 5]))
    predicted_spin_out[row] = wp.vec3(wp.float32(buffer_in[k, 6]), wp.float32(buffer_in[k, 7]),
                                      wp.float32(buffer_in[k, 8]))
    position_out[row] = wp.vec3d(buffer_in[k, 9], buffer_in[k, 10], buffer_in[k, 11])
    velocity_out[row] = wp.vec3d(buffer_in[k, 12], buffer_in[k, 13], buffer_in[k, 14])
    spin_out[row] = wp.vec3d(buffer_in[k, 15], buffer_in[k, 16], buffer_in[k, 17])


@wp.kernel
def motion_extremes(rows_in: wp.array[wp.int32], position_in: wp.array[wp.vec3d],
                    start_in: wp.array[wp.vec3d], velocity_in: wp.array[wp.vec3d], periodic: PeriodicBox,
                    axis: wp.vec3d, slot: int, extremes_out: wp.array[wp.float32]):
    """The largest move along the cut ``axis`` (unit) of the rank's own grains since the halos
    were built (the nearest periodic image's) into ``extremes_out[slot]`` and their largest
    speed along it into ``extremes_out[slot + 1]`` (m, m/s; zeroed by the caller): what the
    ranks agree on to plan the next rebuild, without copying every centre to the host. Only the
    component along the axis matters: the ghosts are the grains within a distance of the faces
    measured along it (in a drum cut along its axis, the fast turning motion is across it; one
    launch per cut direction)."""
    k = wp.tid()
    row = rows_in[k]
    move = position_in[row] - start_in[k]
    if periodic.length > wp.float64(0.0):
        along = wp.dot(move, periodic.axis)
        move = move - wp.round(along / periodic.length) * periodic.length * periodic.axis
    wp.atomic_max(extremes_out, slot, wp.float32(wp.abs(wp.dot(move, axis))))
    wp.atomic_max(extremes_out, slot + 1, wp.float32(wp.abs(wp.dot(velocity_in[row], axis))))
