"""Triangle meshes for mesh walls: reading STL/OBJ files, placing them, and a drum's lifters.

Files are read with trimesh: it is maintained, reads binary and ASCII STL, OBJ (and PLY, OFF, GLB)
through one call, and welds an STL's per-triangle corners into shared vertices, which the patch
analysis needs (``warpdem.engine.mesh_walls``: edges shared by two triangles). numpy-stl reads
STL only and leaves the corners unwelded. Nothing is repaired silently: a mesh with degenerate
triangles, non-finite vertices, edges of three triangles or triangles wound against each other
is refused with the reason (``mesh_topology``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from warpdem.errors import SceneError
from warpdem.scene import validate as schema

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb")
LIFTER_SHAPES = ("straight", "L")
LIFTER_BUILDS = ("mesh", "spheres")


def read_mesh(path, key: str = "file") -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, triangles (T, 3) int64) of a mesh file, corners welded."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: no such mesh file", key=key)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise SceneError(f"{path.name}: not a mesh file (allowed: {', '.join(MESH_SUFFIXES)})", key=key)
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as error:  # (trimesh raises many kinds on a broken file)
        raise SceneError(f"{path.name} could not be read as a mesh: {error}", key=key) from None
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))))
    if faces.size == 0:
        raise SceneError(f"{path.name} holds no triangles (an empty or broken {path.suffix} file)", key=key)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(vertices)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))[0])
        raise SceneError(f"{path.name}: vertex {bad} is not finite ({vertices[bad].tolist()})", key=key)
    mesh.merge_vertices()
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def rotation_matrix(degrees) -> np.ndarray:
    """R = Rz Ry Rx for rotations about x, then y, then z by the given degrees."""
    ax, ay, az = (math.radians(float(d)) for d in degrees)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


def quaternion_rotate(q, v) -> np.ndarray:
    """Vectors v (..., 3) turned by the unit quaternion q = (x, y, z, w), Warp's order."""
    u, w = np.asarray(q[:3], np.float64), float(q[3])
    v = np.asarray(v, np.float64)
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def placed_vertices(vertices, scale=1.0, rotate=(0.0, 0.0, 0.0), translate=(0.0, 0.0, 0.0)) -> np.ndarray:
    """translate + R (scale * v) (m); a negative scale (a mirror) is refused: it turns the winding."""
    points = np.asarray(vertices, dtype=np.float64)
    factors = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)) if np.ndim(scale) <= 1 else None
    if factors is None or not np.all(np.isfinite(factors) & (factors > 0)):
        raise SceneError("must be one number > 0 or three (x, y, z), each > 0", key="scale")
    turn = rotation_matrix(schema.vec3(rotate, "rotate", "degrees"))
    return (points * factors) @ turn.T + schema.vec3(translate, "translate", "m")


def extruded_profile(profile: np.ndarray, caps: list, start: float, end: float, segments: int = 1):
    """A closed prism: the 2-D ``profile`` (P, 2), counter-clockwise, extruded along z from ``start``
    to ``end`` in ``segments`` pieces; ``caps`` the profile's triangles (index triples, counter-
    clockwise). Returns (vertices (V, 3), triangles (T, 3)), wound outwards."""
    count = len(profile)
    levels = np.linspace(start, end, segments + 1)
    vertices = np.concatenate([np.column_stack([profile, np.full(count, z)]) for z in levels])
    triangles = []
    for s in range(segments):
        low, high = s * count, (s + 1) * count
        for j in range(count):
            k = (j + 1) % count
            triangles += [(low + j, low + k, high + k), (low + j, high + k, high + j)]
    top = segments * count
    triangles += [(c, b, a) for a, b, c in caps]  # the start cap faces -z
    triangles += [(top + a, top + b, top + c) for a, b, c in caps]
    return vertices, np.array(triangles, dtype=np.int64)


def lifter_profile(radius: float, height: float, thickness: float, shape: str, lead: float):
    """A lifter's cross-section in (radial, tangential) coordinates of its own frame: a radial web
    from ``radius - height`` to a thickness beyond the wall (sunk into it, so no grain meets its
    foot), and for ``shape = "L"`` a flange at its inner edge, ``height / 2`` long, towards
    ``lead`` (+1 or -1: the sense the drum turns). Returns (profile, cap triangles, rectangles
    [(radial low, radial high, tangential low, tangential high)], whether it runs clockwise)."""
    inner, outer, half = radius - height, radius + thickness, 0.5 * thickness
    if shape == "straight":
        profile = np.array([[outer, -half], [outer, half], [inner, half], [inner, -half]])
        caps = [(0, 1, 2), (0, 2, 3)]
        boxes = [(inner, outer, -half, half)]
    else:
        flange = 0.5 * height
        profile = np.array([[outer, -half], [outer, half], [inner + thickness, half], [inner + thickness, half + flange],
                            [inner, half + flange], [inner, -half]])
        caps = [(2, 3, 4), (2, 4, 5), (2, 5, 0), (2, 0, 1)]  # a fan from the inner corner (the L is star-shaped from it)
        boxes = [(inner, outer, -half, half), (inner, inner + thickness, half, half + flange)]
        if lead < 0:
            profile[:, 1] *= -1.0
            boxes = [(a, b, -d, -c) for a, b, c, d in boxes]
    # Mirrored (lead < 0) the profile runs clockwise: its prism is wound inwards, turned by the caller.
    area = 0.5 * np.sum(profile[:, 0] * np.roll(profile[:, 1], -1) - np.roll(profile[:, 0], -1) * profile[:, 1])
    return profile, caps, boxes, area < 0


def lifter_frames(axis, up, side, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(radial, tangential) unit vectors of each lifter's cross-section: lifter k at the angle
    2 pi k / count from ``up``, tangential = axis x radial."""
    frames = []
    for k in range(count):
        angle = 2.0 * math.pi * k / count
        radial = math.cos(angle) * up + math.sin(angle) * side
        frames.append((radial, np.cross(axis, radial)))
    return frames


def lifter_meshes(center, axis, up, side, radius: float, start: float, end: float, count: int, height: float,
                  thickness: float, shape: str, lead: float, segments: int = 1):
    """All lifters of a drum as one mesh (vertices (V, 3), triangles (T, 3)) and each lifter's
    rectangles for the bed's placement (``lifter_clearance``): lifter k at the angle 2 pi k / count
    from ``up``, radial webs along the axis from ``start`` to ``end`` (m, from the centre)."""
    profile, caps, boxes, flipped = lifter_profile(radius, height, thickness, shape, lead)
    vertices, triangles = [], []
    frames = lifter_frames(axis, up, side, count)
    for radial, tangential in frames:
        local, local_triangles = extruded_profile(profile, caps, start, end, segments)
        if flipped:
            local_triangles = local_triangles[:, [0, 2, 1]]
        points = center + np.outer(local[:, 0], radial) + np.outer(local[:, 1], tangential) + np.outer(local[:, 2], axis)
        triangles.append(local_triangles + sum(len(v) for v in vertices))
        vertices.append(points)
    vertices, triangles = np.concatenate(vertices), np.concatenate(triangles)
    # Wound outwards: a closed mesh's signed volume is positive.
    a, b, c = (vertices[triangles[:, j]] - center for j in range(3))
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        triangles = triangles[:, [0, 2, 1]]
    return vertices, triangles, frames, boxes


def lifter_spheres(center, axis, up, side, radius: float, start: float, end: float, count: int, height: float,
                   thickness: float, shape: str, lead: float, periodic: bool):
    """The same lifters as ``lifter_meshes`` built of wall spheres instead (a cross-check of the
    mesh contact, and the way a code without meshes builds them): spheres of radius thickness / 2
    with centres filling each of the profile's rectangles shrunk by that radius, no more than a
    radius apart across and along the axis (a flat face then has dimples at most 0.29 of the
    radius deep, 0.13 between two neighbours), along the axis from ``start`` to ``end`` (a periodic slice: evenly over its period, so its
    images join up). Returns (centres (S, 3), the spheres' radius, frames, boxes as lifter_meshes)."""
    profile, caps, boxes, flipped = lifter_profile(radius, height, thickness, shape, lead)
    r_w = 0.5 * thickness

    def row(low: float, high: float) -> np.ndarray:
        span = max(high - low - 2.0 * r_w, 0.0)
        steps = int(math.ceil(span / r_w - 1e-9))
        return low + r_w + span * (np.arange(steps + 1) / max(steps, 1))

    if periodic:
        steps = max(1, int(math.ceil((end - start) / r_w - 1e-9)))
        along = start + (end - start) * (np.arange(steps) + 0.5) / steps
    else:
        along = row(start, end)
    cross = np.unique(np.round(np.concatenate([
        np.stack(np.meshgrid(row(r0, r1), row(t0, t1), indexing="ij"), axis=-1).reshape(-1, 2)
        for r0, r1, t0, t1 in boxes]), 12), axis=0)  # (the L's corner once)
    frames = lifter_frames(axis, up, side, count)
    centres = [(center + cross[:, 0, None, None] * radial + cross[:, 1, None, None] * tangential
                + along[None, :, None] * axis).reshape(-1, 3) for radial, tangential in frames]
    return np.concatenate(centres), r_w, frames, boxes


def drum_tube(center, axis, up, side, radius: float, start: float, end: float, facets: int, segments: int = 1):
    """An open polygonal tube (a drum's wall): ``facets`` flat facets with their edges on
    ``radius``, along the axis from ``start`` to ``end`` (m from the centre) in ``segments``
    rings, one triangle pair a facet and ring, wound with the normals pointing in (at the grains).
    Returns (vertices, triangles)."""
    angles = 2.0 * math.pi * np.arange(facets) / facets
    ring = np.outer(np.cos(angles), up) + np.outer(np.sin(angles), side)
    levels = np.linspace(start, end, segments + 1)
    vertices = np.concatenate([center + radius * ring + level * axis for level in levels])
    k = np.arange(facets)
    following = (k + 1) % facets
    triangles = np.concatenate([
        np.concatenate([np.column_stack([low + k, high + following, low + following]),
                        np.column_stack([low + k, high + k, high + following])])
        for low, high in ((s * facets, (s + 1) * facets) for s in range(segments))])
    a, b, c = (vertices[triangles[:, j]] for j in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), center - a + ((a - center) @ axis)[:, None] * axis)
    if inward[0] < 0:
        triangles = triangles[:, [0, 2, 1]]
    return vertices, triangles


def square_floor(per_side: int, half: float, z: float = 0.0):
    """A flat square [-half, half]^2 at height z of per_side^2 x 2 triangles, normals up
    (vertices, triangles): a mesh plane for tests and validations."""
    xs = np.linspace(-half, half, per_side + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, float(z))])
    i, j = (a.ravel() for a in np.meshgrid(np.arange(per_side), np.arange(per_side), indexing="ij"))
    a, b = i * (per_side + 1) + j, (i + 1) * (per_side + 1) + j
    triangles = np.concatenate([np.column_stack([a, b, b + 1]), np.column_stack([a, b + 1, a + 1])])
    return vertices, triangles


def box_mesh(lower, upper):
    """A closed box between two corners, wound outwards (vertices, triangles)."""
    (x0, y0, z0), (x1, y1, z1) = lower, upper
    vertices = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)
    triangles = np.array([(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7), (0, 1, 5), (0, 5, 4), (1, 2, 6), (1, 6, 5),
                          (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7)])
    return vertices, triangles


def lifter_clearance(points: np.ndarray, center, frames, boxes) -> np.ndarray:
    """Distance (m) from each point to the nearest lifter in the cross-section (0 inside one)."""
    offset = np.asarray(points, dtype=np.float64) - center
    nearest = np.full(len(offset), np.inf)
    for radial, tangential in frames:
        rho, tau = offset @ radial, offset @ tangential
        for r0, r1, t0, t1 in boxes:
            dr = np.maximum(np.maximum(r0 - rho, 0.0), rho - r1)
            dt = np.maximum(np.maximum(t0 - tau, 0.0), tau - t1)
            nearest = np.minimum(nearest, np.hypot(dr, dt))
    return nearest


__all__ = ["read_mesh", "placed_vertices", "rotation_matrix", "quaternion_rotate", "extruded_profile", "lifter_frames", "lifter_meshes", "lifter_spheres",
           "lifter_clearance",
           "drum_tube", "square_floor", "box_mesh",
           "LIFTER_SHAPES", "LIFTER_BUILDS", "MESH_SUFFIXES"]
