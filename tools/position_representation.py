"""How to store grain positions: the overlap each representation resolves far from the origin,
its bytes, and the cost of the contact stage's partner reads and of the integrator's update.

    python tools/position_representation.py [--device cpu|cuda:0] [--grains 1000000] [--repeats 20] [--out DIR]

The four candidates (issue 18), each storing a grain's centre:

    float32   world coordinates in float32 (warpdem until 2026-12-18)            12 B
    float64   world coordinates in float64                                       24 B
    fixed64   int64 world coordinates in units of 2^-40 m (9.1e-13 m, +-8.4e6 m)  24 B
    cell32    a float32 offset from the corner of an int32 cell 2 R + skin wide
              (the neighbour list's), re-based at each list build                24 B (20 packed)

**Resolution** (NumPy, no device): pairs of touching spheres with a known overlap h0 are placed
at a distance D from the origin (random directions, 4,000 pairs per D), built in extended
precision (x86 long double, 64-bit mantissa), stored in each representation, and their overlap
taken as the contact stage takes it: the difference of the two stored centres, then the
distance and ``h = R_i + R_j - distance`` in float64 (float32 throughout for float32, as warpdem
did). Reported: the largest |h - h0| at each D, for h0 = 5e-10 m (1 mm glass beads with E = 63
GPa resting on each other), 1e-8 m (a 5 mm ball, k_n = 1e6 N/m) and 8.2e-7 m (4 mm glass,
k_n = 1000 N/m).

**Speed** (Warp kernels on ``--device``): N grains of 2 mm radius on a cubic lattice of pitch
2 R (1 - 1e-4) (each touches six), each listing its three partners of higher index (a half
list, as warpdem's), in lattice order. ``pair``: one thread per grain reads its partners'
centres and velocities, computes the overlap as above and a spring-dashpot normal force, adds
it to itself and subtracts it from the partner with an atomic (the contact stage's memory
pattern, without the tangential history); ``update``: x += v dt in the representation (cell32:
the offset only; its re-basing at list builds is not timed). Each kernel is timed over
``--repeats`` launches after one untimed one, the device synchronised around the clock; times
per grain and as a ratio to float32 in the same invocation.

Writes position_representation.json (and prints it).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp


from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.io.files import write_json  # noqa: E402

REPRESENTATIONS = ("float32", "float64", "fixed64", "cell32")
FIXED_UNIT = 2.0 ** -40
"""fixed64's unit, m."""
BYTES = dict(float32=12, float64=24, fixed64=24, cell32=24)
DISTANCES = (0.0, 1.0, 10.0, 100.0, 1000.0, 10000.0)
OVERLAPS = {"1 mm glass, E = 63 GPa": (0.0005, 5e-10), "5 mm ball, k_n = 1e6 N/m": (0.005, 1e-8),
            "4 mm glass, k_n = 1000 N/m": (0.002, 8.2e-7)}
CELL_SKIN = 0.2
"""The list's skin as a fraction of the radius (cell32's cells are 2 R + skin wide)."""


# --- resolution (NumPy) ----------------------------------------------------------------------------
def stored_overlap(kind: str, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """The overlap (m) of spheres of ``radius`` centred at a and b (long double, (P, 3)) from their
    stored centres, as the contact stage computes it."""
    if kind == "float32":
        d = a.astype(np.float32) - b.astype(np.float32)
        return np.float32(2.0 * radius) - np.sqrt(np.sum(d * d, axis=1, dtype=np.float32))
    if kind == "float64":
        d = a.astype(np.float64) - b.astype(np.float64)
    elif kind == "fixed64":
        d = (np.rint(a / FIXED_UNIT).astype(np.int64) - np.rint(b / FIXED_UNIT).astype(np.int64)) * FIXED_UNIT
    else:
        width = radius * (2.0 + CELL_SKIN)
        cell_a, cell_b = np.floor(a / width), np.floor(b / width)
        offset_a = (a - cell_a * width).astype(np.float32).astype(np.float64)
        offset_b = (b - cell_b * width).astype(np.float32).astype(np.float64)
        d = (cell_a - cell_b).astype(np.float64) * width + (offset_a - offset_b)
    return 2.0 * radius - np.sqrt(np.sum(d * d, axis=1))


def resolution(pairs: int = 4000, seed: int = 1) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for name, (radius, overlap) in OVERLAPS.items():
        for distance in DISTANCES:
            direction = rng.normal(size=(pairs, 3))
            where = rng.normal(size=(pairs, 3))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            where /= np.linalg.norm(where, axis=1, keepdims=True)
            a = where.astype(np.longdouble) * np.longdouble(distance) + rng.uniform(-0.01, 0.01, (pairs, 3))
            b = a + direction.astype(np.longdouble) * (np.longdouble(2.0 * radius) - np.longdouble(overlap))
            row = dict(case=name, radius=radius, overlap=overlap, distance=distance)
            for kind in REPRESENTATIONS:
                error = np.abs(stored_overlap(kind, a, b, radius).astype(np.float64) - overlap)
                row[kind] = float(error.max())
            rows.append(row)
    return rows


# --- speed (Warp) -----------------------------------------------------------------------------------
vec3l = wp.types.vector(length=3, dtype=wp.int64)


@wp.func
def normal_force(separation: wp.vec3d, reach: float, v: wp.vec3, k: float, c: float):
    distance = wp.length(separation)
    overlap = wp.float32(wp.float64(reach) - distance)
    if overlap <= 0.0:
        return wp.vec3(0.0)
    normal = wp.vec3(separation / distance)
    return (k * overlap - c * wp.dot(v, normal)) * normal


@wp.kernel
def pair_float32(first: wp.array(dtype=wp.int32), partner: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3),
                 v: wp.array(dtype=wp.vec3), reach: float, k: float, c: float, force: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x_i = x[i]
    v_i = v[i]
    total = wp.vec3(0.0)
    for e in range(first[i], first[i + 1]):
        j = partner[e]
        separation = x_i - x[j]
        distance = wp.length(separation)
        overlap = reach - distance
        if overlap > 0.0:
            normal = separation / distance
            f = (k * overlap - c * wp.dot(v_i - v[j], normal)) * normal
            total = total + f
            wp.atomic_sub(force, j, f)
    wp.atomic_add(force, i, total)


@wp.kernel
def pair_float64(first: wp.array(dtype=wp.int32), partner: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3d),
                 v: wp.array(dtype=wp.vec3), reach: float, k: float, c: float, force: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x_i = x[i]
    v_i = v[i]
    total = wp.vec3(0.0)
    for e in range(first[i], first[i + 1]):
        j = partner[e]
        f = normal_force(x_i - x[j], reach, v_i - v[j], k, c)
        total = total + f
        wp.atomic_sub(force, j, f)
    wp.atomic_add(force, i, total)


@wp.kernel
def pair_fixed64(first: wp.array(dtype=wp.int32), partner: wp.array(dtype=wp.int32), x: wp.array(dtype=vec3l),
                 v: wp.array(dtype=wp.vec3), unit: wp.float64, reach: float, k: float, c: float,
                 force: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x_i = x[i]
    v_i = v[i]
    total = wp.vec3(0.0)
    for e in range(first[i], first[i + 1]):
        j = partner[e]
        d = x_i - x[j]
        separation = wp.vec3d(wp.float64(d[0]), wp.float64(d[1]), wp.float64(d[2])) * unit
        f = normal_force(separation, reach, v_i - v[j], k, c)
        total = total + f
        wp.atomic_sub(force, j, f)
    wp.atomic_add(force, i, total)


@wp.kernel
def pair_cell32(first: wp.array(dtype=wp.int32), partner: wp.array(dtype=wp.int32), cell: wp.array(dtype=wp.vec3i),
                offset: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), width: wp.float64, reach: float, k: float,
                c: float, force: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    c_i = cell[i]
    o_i = offset[i]
    v_i = v[i]
    total = wp.vec3(0.0)
    for e in range(first[i], first[i + 1]):
        j = partner[e]
        dc = c_i - cell[j]
        separation = wp.vec3d(wp.float64(dc[0]), wp.float64(dc[1]), wp.float64(dc[2])) * width + wp.vec3d(o_i - offset[j])
        f = normal_force(separation, reach, v_i - v[j], k, c)
        total = total + f
        wp.atomic_sub(force, j, f)
    wp.atomic_add(force, i, total)


@wp.kernel
def update_float32(v: wp.array(dtype=wp.vec3), dt: float, x: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x[i] = x[i] + dt * v[i]


@wp.kernel
def update_float64(v: wp.array(dtype=wp.vec3), dt: float, x: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    x[i] = x[i] + wp.vec3d(dt * v[i])


@wp.kernel
def update_fixed64(v: wp.array(dtype=wp.vec3), dt: float, inverse_unit: wp.float64, x: wp.array(dtype=vec3l)):
    i = wp.tid()
    step = wp.vec3d(dt * v[i]) * inverse_unit
    x[i] = x[i] + vec3l(wp.int64(wp.round(step[0])), wp.int64(wp.round(step[1])), wp.int64(wp.round(step[2])))


@wp.kernel
def update_cell32(v: wp.array(dtype=wp.vec3), dt: float, offset: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    offset[i] = offset[i] + dt * v[i]


def lattice(count: int, radius: float, origin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres (N, 3) float64 around ``origin`` on each axis, row starts (N + 1,), partners) of a
    cubic lattice of about ``count`` grains with pitch 2 R (1 - 1e-4): each grain lists its +x, +y
    and +z neighbours."""
    side = max(2, round(count ** (1.0 / 3.0)))
    pitch = 2.0 * radius * (1.0 - 1e-4)
    ijk = np.stack(np.meshgrid(*(np.arange(side),) * 3, indexing="ij"), -1).reshape(-1, 3)
    centres = origin + pitch * ijk.astype(np.float64)
    index = lambda p: (p[:, 0] * side + p[:, 1]) * side + p[:, 2]  # noqa: E731
    partners = []
    for axis in range(3):
        step = np.zeros(3, dtype=np.int64)
        step[axis] = 1
        inside = ijk[:, axis] + 1 < side
        partners.append(np.where(inside, index(ijk + step), -1))
    partners = np.stack(partners, 1)
    counts = (partners >= 0).sum(axis=1)
    first = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    return centres, first, partners[partners >= 0].astype(np.int32)


def timed(device, repeats: int, launch) -> float:
    launch()
    wp.synchronize_device(device)
    start = time.perf_counter()
    for _ in range(repeats):
        launch()
    wp.synchronize_device(device)
    return (time.perf_counter() - start) / repeats


def speed(device, count: int, repeats: int, origin: float) -> dict:
    radius, k, c, dt = 0.002, 1000.0, 0.02, 1e-5
    centres, first, partner = lattice(count, radius, origin)
    n = centres.shape[0]
    rng = np.random.default_rng(2)
    velocity = wp.array(rng.normal(scale=0.1, size=(n, 3)), dtype=wp.vec3, device=device)
    first_d = wp.array(first, dtype=wp.int32, device=device)
    partner_d = wp.array(partner, dtype=wp.int32, device=device)
    force = wp.zeros(n, dtype=wp.vec3, device=device)
    reach = 2.0 * radius
    width = radius * (2.0 + CELL_SKIN)
    cells = np.floor(centres / width)
    stores = dict(float32=[wp.array(centres, dtype=wp.vec3, device=device)],
                  float64=[wp.array(centres, dtype=wp.vec3d, device=device)],
                  fixed64=[wp.array(np.rint(centres / FIXED_UNIT).astype(np.int64), dtype=vec3l, device=device)],
                  cell32=[wp.array(cells.astype(np.int32), dtype=wp.vec3i, device=device),
                          wp.array(centres - cells * width, dtype=wp.vec3, device=device)])
    pair = dict(float32=lambda s: (pair_float32, [*s, velocity, reach, k, c]),
                float64=lambda s: (pair_float64, [*s, velocity, reach, k, c]),
                fixed64=lambda s: (pair_fixed64, [*s, velocity, wp.float64(FIXED_UNIT), reach, k, c]),
                cell32=lambda s: (pair_cell32, [*s, velocity, wp.float64(width), reach, k, c]))
    update = dict(float32=lambda s: (update_float32, [velocity, dt, s[0]]),
                  float64=lambda s: (update_float64, [velocity, dt, s[0]]),
                  fixed64=lambda s: (update_fixed64, [velocity, dt, wp.float64(1.0 / FIXED_UNIT), s[0]]),
                  cell32=lambda s: (update_cell32, [velocity, dt, s[1]]))
    rows = {}
    for kind in REPRESENTATIONS:
        kernel, args = pair[kind](stores[kind])
        pair_s = timed(device, repeats, lambda: wp.launch(kernel, n, inputs=[first_d, partner_d, *args],
                                                           outputs=[force], device=device))
        kernel, args = update[kind](stores[kind])
        update_s = timed(device, repeats, lambda: wp.launch(kernel, n, inputs=args, device=device))
        rows[kind] = dict(pair_ns_per_grain=1e9 * pair_s / n, update_ns_per_grain=1e9 * update_s / n,
                          bytes_per_position=BYTES[kind])
    for kind in REPRESENTATIONS:
        rows[kind]["pair_ratio"] = rows[kind]["pair_ns_per_grain"] / rows["float32"]["pair_ns_per_grain"]
        rows[kind]["update_ratio"] = rows[kind]["update_ns_per_grain"] / rows["float32"]["update_ns_per_grain"]
    return dict(grains=n, entries_per_grain=len(partner) / n, origin=origin, representations=rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    parser.add_argument("--grains", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3, help="speed measurements, alternating (the median is kept)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    wp.init()
    device = wp.get_device(args.device or wp.get_preferred_device())
    result = dict(device=describe_device(device), warp=wp.config.version, resolution=resolution(),
                  speed=[speed(device, args.grains, args.repeats, origin=0.0) for _ in range(args.rounds)])
    print(json.dumps(result, indent=1))
    if args.out:
        write_json(Path(args.out) / "position_representation.json", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
