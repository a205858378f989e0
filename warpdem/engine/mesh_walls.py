"""Mesh walls on the device: each mesh's smooth patches, sharp edges and vertices, and their keys.

``mesh_topology`` splits a triangle mesh into patches (``kernels.mesh_contact`` says why and how
the contact stage uses them) and checks it: no triangle without area, no edge of more than two
triangles, triangles wound alike across every edge (the dihedral angles need it).
``mesh_walls`` puts every mesh wall of a scene into one ``MeshWalls`` struct, each mesh with its
own range of contact keys. A mesh contact's key in the host's contact lists (``Simulation.contacts``,
checkpoints, the distributed runs' migration) follows the wall spheres':
``-(1 + wall_count + wall_sphere_count + key)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.errors import SceneError
from warpdem.kernels.mesh_contact import MeshWalls

DEFAULT_FEATURE_ANGLE = 20.0
"""Degrees: triangles meeting at a smaller dihedral angle belong to one smooth patch. A 200-facet
drum (1.8 deg between facets) or a 24-facet one (15 deg) is one patch; a lifter's faces (90 deg)
are patches of their own."""
MESH_BVH = ("sah", 4)
"""Constructor and leaf size of each mesh's BVH (``wp.Mesh``). A mesh is built once, in its wall's
t = 0 frame, so a slower build that gives a better tree pays at every step; Warp's own default on
CUDA is "lbvh", a Morton-code build (docs/performance.md, issue 24, compares them)."""


@dataclass
class MeshTopology:
    """A mesh's patches and features (host arrays; indices local to the mesh)."""

    vertices: np.ndarray
    """(V, 3) float64, m."""
    faces: np.ndarray
    """(T, 3) int32 vertex indices."""
    face_patch: np.ndarray
    """(T,) int32 patch of each triangle, patches numbered 0.. P - 1 by their first triangle."""
    patch_count: int
    face_edges: np.ndarray
    """(T, 3) int32 edge of each triangle side: v0-v1, v1-v2, v2-v0."""
    edge_patches: np.ndarray
    """(E, 2) int32 patches on either side of each edge (-1: a border)."""
    edge_sharp: np.ndarray
    """(E,) bool: between two different patches."""
    vertex_patch_first: np.ndarray
    """(V + 1,) int32 CSR start of each vertex's patches in ``vertex_patches``."""
    vertex_patches: np.ndarray
    vertex_sharp: np.ndarray
    """(V,) bool: its triangles lie in more than one patch."""

    @property
    def key_count(self) -> int:
        return self.patch_count + len(self.edge_patches) + len(self.vertices)


def mesh_topology(vertices, faces, feature_angle: float = DEFAULT_FEATURE_ANGLE, where: str = "mesh",
                  name: str = "") -> MeshTopology:
    """Patches and features of a triangle mesh; a bad mesh raises ``SceneError`` at key ``where``,
    its message starting with ``name`` (the mesh's file or label)."""
    try:
        return _topology(vertices, faces, feature_angle, where)
    except SceneError as error:
        if not name:
            raise
        raise SceneError(f"{name}: {error.message}", key=error.key) from None


def _topology(vertices, faces, feature_angle: float, where: str) -> MeshTopology:
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise SceneError("a mesh needs vertices (V, 3) and triangles (T, 3)", key=where)
    if len(faces) == 0 or len(vertices) < 3:
        raise SceneError("the mesh is empty (no triangles)", key=where)
    if not np.all(np.isfinite(vertices)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))[0])
        raise SceneError(f"vertex {bad} is not finite ({vertices[bad].tolist()})", key=where)
    if not np.issubdtype(faces.dtype, np.integer) or faces.min() < 0 or faces.max() >= len(vertices):
        raise SceneError(f"triangles must index the {len(vertices)} vertices", key=where)
    faces = faces.astype(np.int64)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    doubled_area = np.linalg.norm(cross, axis=1)
    scale = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    degenerate = np.flatnonzero(doubled_area <= 1e-12 * max(scale, 1e-30) ** 2)
    if degenerate.size:
        t = int(degenerate[0])
        raise SceneError(f"{degenerate.size} degenerate triangle(s) (no area), the first: triangle {t} with vertices "
                         f"{faces[t].tolist()}; remove them (e.g. trimesh's remove_degenerate_faces)", key=where)
    normals = cross / doubled_area[:, None]
    sides = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1).reshape(-1, 2)
    edges, side_edge, per_edge = np.unique(np.sort(sides, axis=1), axis=0, return_inverse=True, return_counts=True)
    side_edge = side_edge.reshape(-1)
    if per_edge.max() > 2:
        e = int(np.argmax(per_edge))
        raise SceneError(f"the mesh is not manifold: edge {edges[e].tolist()} is shared by {per_edge[e]} triangles "
                         "(at most 2)", key=where)
    face_of_side = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(side_edge, kind="stable")
    first_side = np.full(len(edges), -1)
    second_side = np.full(len(edges), -1)
    sorted_edges = side_edge[order]
    starts = np.flatnonzero(np.r_[True, sorted_edges[1:] != sorted_edges[:-1]])
    first_side[sorted_edges[starts]] = order[starts]
    pairs = per_edge[sorted_edges[starts]] == 2
    second_side[sorted_edges[starts[pairs]]] = order[starts[pairs] + 1]
    shared = np.flatnonzero(second_side >= 0)
    same_direction = np.all(sides[first_side[shared]] == sides[second_side[shared]], axis=1)
    if same_direction.any():
        e = int(shared[np.flatnonzero(same_direction)[0]])
        raise SceneError(f"triangles {face_of_side[first_side[e]]} and {face_of_side[second_side[e]]} are wound "
                         f"against each other across edge {edges[e].tolist()} (orient the mesh consistently, e.g. "
                         "trimesh's fix_winding)", key=where)
    fa, fb = face_of_side[first_side[shared]], face_of_side[second_side[shared]]
    smooth = np.einsum("ij,ij->i", normals[fa], normals[fb]) >= math.cos(math.radians(feature_angle))
    parent = np.arange(len(faces))

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for p, q in zip(fa[smooth], fb[smooth]):
        rp, rq = root(int(p)), root(int(q))
        if rp != rq:
            parent[max(rp, rq)] = min(rp, rq)
    roots = np.array([root(t) for t in range(len(faces))])
    _, face_patch = np.unique(roots, return_inverse=True)  # (roots are each patch's first triangle: in order)
    face_patch = face_patch.astype(np.int32)
    edge_patches = np.full((len(edges), 2), -1, dtype=np.int32)
    edge_patches[:, 0] = face_patch[face_of_side[first_side]]
    edge_patches[shared, 1] = face_patch[face_of_side[second_side[shared]]]
    edge_sharp = (edge_patches[:, 1] >= 0) & (edge_patches[:, 0] != edge_patches[:, 1])
    corner_patch = np.stack([faces.reshape(-1), np.repeat(face_patch, 3)], axis=1)
    corner_patch = np.unique(corner_patch, axis=0)  # (vertex, patch) once each, sorted by vertex
    counts = np.bincount(corner_patch[:, 0], minlength=len(vertices))
    vertex_patch_first = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    return MeshTopology(vertices=vertices, faces=faces.astype(np.int32), face_patch=face_patch,
                        patch_count=int(face_patch.max()) + 1, face_edges=side_edge.reshape(-1, 3).astype(np.int32),
                        edge_patches=edge_patches, edge_sharp=edge_sharp, vertex_patch_first=vertex_patch_first,
                        vertex_patches=corner_patch[:, 1].astype(np.int32), vertex_sharp=counts > 1)


def mesh_depths(topology: MeshTopology, points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """How deep (m) spheres (centres (N, 3), radii (N,), m) overlap a mesh at its t = 0 place
    (< 0: apart; a centre inside a closed mesh: its radius plus its depth), on the CPU in float32
    (for placing grains and checking a scene, not for contacts)."""
    from warpdem.kernels.mesh_contact import initial_mesh_overlap

    if len(points) == 0:
        return np.zeros(0)
    origin = topology.vertices.mean(axis=0)
    with wp.ScopedDevice("cpu"):
        mesh = wp.Mesh(points=wp.array((topology.vertices - origin).astype(np.float32), dtype=wp.vec3),
                       indices=wp.array(topology.faces.reshape(-1), dtype=wp.int32))
        closed = int(np.all(topology.edge_patches[:, 1] >= 0))
        depth = wp.zeros(len(points), dtype=float)
        wp.launch(initial_mesh_overlap, len(points),
                  inputs=[mesh.id, closed, wp.array((np.asarray(points) - origin).astype(np.float32), dtype=wp.vec3),
                          wp.array(np.broadcast_to(radii, (len(points),)).astype(np.float32), dtype=float)],
                  outputs=[depth])
        return depth.numpy().astype(np.float64)


def bounding_cylinders(local: np.ndarray, turning_axis=None):
    """``BOUND_AXES`` cylinders about axes through the rotation centre holding every vertex
    (``local``: (V, 3) m from the centre): the vertices' three principal axes (of their second
    moment about the centre) and ``turning_axis`` (the one the wall is set to turn about; else the
    first principal axis again). Returns (axes (4, 3), largest |r . a| (4,), largest |r x a| (4,)),
    rounded up by 1e-12 relative, for ``kernels.mesh_contact.mesh_walls_moved``'s bound."""
    local = np.asarray(local, dtype=np.float64)
    _, vectors = np.linalg.eigh(local.T @ local)
    axes = [vectors[:, k] for k in (2, 1, 0)]
    turning = None if turning_axis is None else np.asarray(turning_axis, dtype=np.float64)
    axes.append(turning / np.linalg.norm(turning) if turning is not None and np.linalg.norm(turning) > 0 else axes[0])
    axes = np.array(axes)
    along = local @ axes.T
    across = np.stack([np.linalg.norm(np.cross(local, a), axis=1) for a in axes], axis=1)
    up = 1.0 + 1.0e-12
    return axes, np.abs(along).max(axis=0) * up, across.max(axis=0) * up


class DeviceMeshes:
    """Every mesh wall of a model on its device: ``walls`` (the ``MeshWalls`` struct), ``wall_mesh``
    (int32 (W,), each wall's mesh, -1: not a mesh), ``key_count`` (contact keys of all meshes)."""

    def __init__(self, walls, device):
        mesh_walls = [w for w, wall in enumerate(walls) if wall.kind == "mesh"]
        wall_mesh = np.full(len(walls), -1, dtype=np.int32)
        wall_mesh[mesh_walls] = np.arange(len(mesh_walls), dtype=np.int32)
        self.count = len(mesh_walls)
        self.topologies = [walls[w].mesh for w in mesh_walls]
        key_first, triangle_first, vertex_first, edge_first = [0], [0], [0], [0]
        parts = dict(vertex=[], triangle=[], triangle_key=[], triangle_edge=[], edge_key=[], edge_patch=[],
                     vertex_key=[], vertex_patch=[], vertex_patch_first=[], reach=[], bound_axis=[],
                     bound_axial=[], bound_radial=[])
        for w, topology in zip(mesh_walls, self.topologies):
            k0, v0, e0 = key_first[-1], vertex_first[-1], edge_first[-1]
            p, e_count, v_count = topology.patch_count, len(topology.edge_patches), len(topology.vertices)
            local = topology.vertices - walls[w].rotation_center
            parts["vertex"].append(local)
            parts["reach"].append(float(np.linalg.norm(local, axis=1).max()))
            axes, axial, radial = bounding_cylinders(local, walls[w].direction)
            parts["bound_axis"].append(axes)
            parts["bound_axial"].append(axial)
            parts["bound_radial"].append(radial)
            parts["triangle"].append(topology.faces + v0)
            parts["triangle_key"].append(topology.face_patch + k0)
            parts["triangle_edge"].append(topology.face_edges + e0)
            parts["edge_key"].append(np.where(topology.edge_sharp, k0 + p + np.arange(e_count), -1))
            parts["edge_patch"].append(np.where(topology.edge_patches >= 0, topology.edge_patches + k0, -1))
            parts["vertex_key"].append(np.where(topology.vertex_sharp, k0 + p + e_count + np.arange(v_count), -1))
            offset = sum(len(x) for x in parts["vertex_patch"])
            parts["vertex_patch_first"].append(topology.vertex_patch_first[:-1] + offset)
            parts["vertex_patch"].append(topology.vertex_patches + k0)
            key_first.append(k0 + topology.key_count)
            triangle_first.append(triangle_first[-1] + len(topology.faces))
            vertex_first.append(v0 + v_count)
            edge_first.append(e0 + e_count)
        self.key_first = np.array(key_first, dtype=np.int64)
        self.key_count = int(key_first[-1])

        def cat(name, shape, dtype):
            return np.concatenate(parts[name]).astype(dtype) if parts[name] else np.zeros(shape, dtype)

        patch_first = np.concatenate([cat("vertex_patch_first", (0,), np.int32),
                                      [sum(len(x) for x in parts["vertex_patch"])]]).astype(np.int32)
        with wp.ScopedDevice(device):
            self.wall_mesh = wp.array(wall_mesh, dtype=wp.int32)
            vertex_array = cat("vertex", (0, 3), np.float64)
            self._meshes = []
            for m, topology in enumerate(self.topologies):
                points = wp.array(vertex_array[vertex_first[m]:vertex_first[m + 1]].astype(np.float32), dtype=wp.vec3)
                self._meshes.append(wp.Mesh(points=points, indices=wp.array(topology.faces.reshape(-1), dtype=wp.int32),
                                            bvh_constructor=MESH_BVH[0], bvh_leaf_size=MESH_BVH[1]))
            s = MeshWalls()
            s.mesh_id = wp.array(np.array([mesh.id for mesh in self._meshes], dtype=np.uint64), dtype=wp.uint64)
            s.key_first = wp.array(self.key_first.astype(np.int32), dtype=wp.int32)
            s.triangle_first = wp.array(np.array(triangle_first[:-1], dtype=np.int32), dtype=wp.int32)
            s.vertex = wp.array(vertex_array, dtype=wp.vec3d)
            s.triangle = wp.array(cat("triangle", (0, 3), np.int32), dtype=wp.vec3i)
            s.triangle_key = wp.array(cat("triangle_key", (0,), np.int32), dtype=wp.int32)
            s.triangle_edge = wp.array(cat("triangle_edge", (0, 3), np.int32), dtype=wp.vec3i)
            s.edge_key = wp.array(cat("edge_key", (0,), np.int32), dtype=wp.int32)
            s.edge_patch = wp.array(cat("edge_patch", (0, 2), np.int32), dtype=wp.vec2i)
            s.vertex_key = wp.array(cat("vertex_key", (0,), np.int32), dtype=wp.int32)
            s.vertex_patch_first = wp.array(patch_first, dtype=wp.int32)
            s.vertex_patch = wp.array(cat("vertex_patch", (0,), np.int32), dtype=wp.int32)
            s.reach = wp.array(np.array(parts["reach"], dtype=np.float64), dtype=wp.float64)
            s.bound_axis = wp.array(cat("bound_axis", (0, 3), np.float64), dtype=wp.vec3d)
            s.bound_axial = wp.array(cat("bound_axial", (0,), np.float64), dtype=wp.float64)
            s.bound_radial = wp.array(cat("bound_radial", (0,), np.float64), dtype=wp.float64)
        self.walls = s
        self.triangle_count = int(triangle_first[-1])

    def nbytes(self) -> int:
        s = self.walls
        arrays = [s.mesh_id, s.key_first, s.triangle_first, s.vertex, s.triangle, s.triangle_key, s.triangle_edge,
                  s.edge_key, s.edge_patch, s.vertex_key, s.vertex_patch_first, s.vertex_patch, s.reach,
                  s.bound_axis, s.bound_axial, s.bound_radial]
        # (each wp.Mesh's BVH: about 64 bytes a triangle, and its float32 points)
        return sum(a.capacity for a in arrays) + 76 * self.triangle_count


__all__ = ["DEFAULT_FEATURE_ANGLE", "MeshTopology", "mesh_topology", "mesh_depths", "DeviceMeshes"]
