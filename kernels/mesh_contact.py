"""Triangle-mesh walls: sphere-triangle contact with one contact per smooth surface patch.

A mesh wall is a rigid triangle mesh (lifters, flights, a polygonal drum, any STL/OBJ) that
moves with its wall's rigid motion. Its vertices stay in the wall's t = 0 frame, relative to the
wall's rotation centre c0 (``MeshWalls.vertex``, float64); a grain's centre is carried into that
frame each evaluation (``geometry.world_to_wall``), so a turning mesh needs no refit of its BVH
and the distances keep float64 precision. ``wp.Mesh`` (float32 points, its BVH) only finds the
triangles near a grain (``mesh_query_aabb``); the closest points are computed here in float64.

Patches. The host (``warpdem.engine.mesh_walls``) splits each mesh into smooth patches: triangles
joined across edges whose dihedral angle is below the wall's ``feature_angle``. A flat floor made
of 200 triangles is one patch, a 200-facet polygonal drum is one patch, each face of a lifter is
its own patch. An edge between two different patches is *sharp*, so is a vertex whose triangles
belong to more than one patch.

The scheme (closest feature with topological filtering, as in Kremmer & Favier's and LIGGGHTS'
mesh contact handling, one contact per patch as DEM-Engine's patch merging gives):

1. Each patch near the grain gives its closest point to the grain's centre: the closest point
   over its triangles, whichever triangle and whichever of its regions (interior, edge, vertex)
   holds it. Within a patch the distance is continuous, so a grain rolling across the edges of a
   flat floor feels one contact whose force is continuous at every crossing (no double force on
   an edge, no bump).
2. If that point lies on a sharp edge or vertex, the contact belongs to that feature, not to the
   patch: it is dropped when a patch on the other side of the feature holds the grain over its
   own interior (the grain is above that face, the edge behind it), and two patches that find the
   same sharp feature give it once. A grain over a lifter's tip feels one contact at the tip; a
   grain on the lifter's top face near the tip feels the face alone; a grain in a concave corner
   (a lifter's foot on the drum) feels both faces, as it should.
3. The contact key (``MeshWalls`` key ranges: patches, then edges, then vertices, per mesh) names
   the history slot. The tangential spring stays with the contact while it slides across the
   triangles of one patch (same key); when the contact moves from one feature to the next (from a
   face over a sharp edge to the next face) the new contact takes the spring of the one that
   vanished on the same mesh in the same evaluation, so a grain sliding over a lifter's tip keeps
   its spring.

History slots. Each grain has ``MESH_SLOTS`` rows of mesh contact history (after the analytic
walls' rows of ``wall_displacement``, ``wall_rolling``, ``wall_touching``) and their keys
(``mesh_feature``, -1: free). A grain touching more than ``MESH_SLOTS`` mesh features at once
(never in a drum with lifters: a grain touches at most a corner's two or three faces) has its
extra contacts computed without a tangential spring; more than ``MESH_CANDIDATES`` patches within
reach of one grain are cut off (the nearest found first are kept).

Limitations: a patch folded so that one grain touches two distant parts of it (a tube barely
wider than the grain, made one patch) gives one contact; triangles must be wound consistently for
the dihedral angles to be right (``warpdem.engine.mesh_walls`` checks the mesh).
"""

import warp as wp

from .contact_law import ContactModels, PairTable
from .geometry import wall_contact_velocity, world_to_wall
from .diagnostics import TOTAL_ELASTIC, TOTAL_WALL_CONTACTS
from .indexing import nonnegative
from .mass import sphere_mass
from .status import beyond_count, run_halted

wp.set_module_options({"enable_backward": False})

WALL_MESH = wp.constant(3)
"""A rigid triangle mesh (``MeshWalls``), posed by its wall's rigid motion."""

MESH_SLOTS = 4
"""History slots per grain for mesh contacts (rows of ``wall_displacement`` after the analytic walls')."""
MESH_CANDIDATES = 8
"""Patches within reach of one grain that one evaluation considers."""
MESH_GRAINS_PER_CPU_THREAD = 64
"""Grains one CPU thread of the mesh kernels takes in a row (``mesh_wall_kernel``: a thread's
prologue there costs as much as a few grains near a mesh); on CUDA one a thread."""
MESH_THREADS_PER_SM = 512
"""CUDA threads of the mesh contact kernel per multiprocessor: about as many as are resident at
once (its 128 registers a thread leave room for 512 of an SM's 65,536), so the launch is one wave
whatever the bed's size."""

BOUND_AXES = wp.constant(4)
"""Axes per mesh whose cylinders bound its vertices (``MeshWalls.bound_axis``)."""
MESHES_MARKED = wp.constant(8)
"""Meshes (by index) whose nearness each grain records at a list build; later ones are tried always."""

REGION_FACE = wp.constant(0)
"""Closest point inside the triangle; 1, 2, 3: on edge v0-v1, v1-v2, v2-v0; 4, 5, 6: at vertex 0, 1, 2."""

_slots = wp.types.vector(length=MESH_SLOTS, dtype=wp.int32)
_ints = wp.types.vector(length=MESH_CANDIDATES, dtype=wp.int32)
_reals = wp.types.vector(length=MESH_CANDIDATES, dtype=wp.float64)


@wp.struct
class MeshWalls:
    """Every mesh wall of a scene on the device (``warpdem.engine.mesh_walls.mesh_walls``)."""

    mesh_id: wp.array[wp.uint64]
    """The ``wp.Mesh`` of each mesh (its BVH, float32 points relative to c0), (M,)."""
    key_first: wp.array[wp.int32]
    """First contact key of each mesh, (M + 1,): its patches, then its edges, then its vertices."""
    triangle_first: wp.array[wp.int32]
    """First global triangle of each mesh, (M,)."""
    vertex: wp.array[wp.vec3d]
    """Vertices relative to the wall's rotation centre c0, in its t = 0 frame, m, (V,)."""
    triangle: wp.array[wp.vec3i]
    """Global vertex indices of each triangle, (T,)."""
    triangle_key: wp.array[wp.int32]
    """Key of each triangle's patch, (T,)."""
    triangle_edge: wp.array[wp.vec3i]
    """Global edges of each triangle: v0-v1, v1-v2, v2-v0, (T,)."""
    edge_key: wp.array[wp.int32]
    """Key of each sharp edge; -1: a smooth edge (one patch on both sides, or a mesh border), (E,)."""
    edge_patch: wp.array[wp.vec2i]
    """Patch keys on the two sides of each edge (-1: none), (E,)."""
    vertex_key: wp.array[wp.int32]
    """Key of each sharp vertex (its triangles in more than one patch); -1: smooth, (V,)."""
    vertex_patch_first: wp.array[wp.int32]
    """Start of each vertex's patch keys in ``vertex_patch``, (V + 1,)."""
    vertex_patch: wp.array[wp.int32]
    """Patch keys of the triangles around each vertex (each once)."""
    reach: wp.array[wp.float64]
    """Farthest vertex of each mesh from its wall's rotation centre, m, (M,)."""
    bound_axis: wp.array[wp.vec3d]
    """``BOUND_AXES`` unit axes a mesh (through its rotation centre, t = 0 frame) per mesh, (M * BOUND_AXES,):
    its principal axes and the one it is set to turn about (``mesh_walls_moved``)."""
    bound_axial: wp.array[wp.float64]
    """Largest |r . a| of the mesh's vertices r along each bound axis a, m, (M * BOUND_AXES,)."""
    bound_radial: wp.array[wp.float64]
    """Largest |r x a|: the vertices' farthest distance from each bound axis, m, (M * BOUND_AXES,)."""


@wp.func
def closest_on_triangle(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d):
    """The point of triangle abc closest to p (float64) and its region (``REGION_FACE``...):
    Voronoi regions of the vertices, then edges, then the interior (Ericson, Real-Time Collision
    Detection, 5.1.5)."""
    zero = wp.float64(0.0)
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    if d1 <= zero and d2 <= zero:
        return a, 4
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    if d3 >= zero and d4 <= d3:
        return b, 5
    vc = d1 * d4 - d3 * d2
    if vc <= zero and d1 >= zero and d3 <= zero:
        return a + (d1 / (d1 - d3)) * ab, 1
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    if d6 >= zero and d5 <= d6:
        return c, 6
    vb = d5 * d2 - d1 * d6
    if vb <= zero and d2 >= zero and d6 <= zero:
        return a + (d2 / (d2 - d6)) * ac, 3
    va = d3 * d6 - d5 * d4
    if va <= zero and d4 - d3 >= zero and d5 - d6 >= zero:
        return b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b), 2
    scale = wp.float64(1.0) / (va + vb + vc)
    return a + ab * (vb * scale) + ac * (vc * scale), 0


@wp.func
def mesh_of_key(meshes: MeshWalls, key: int):
    """The mesh whose key range holds ``key`` (-1: none)."""
    found = int(-1)
    for m in range(meshes.mesh_id.shape[0]):
        if key >= meshes.key_first[m] and key < meshes.key_first[m + 1]:
            found = m
    return found


@wp.kernel
def mark_near_meshes(
    # model
    particle_radius: wp.array[float],
    wall_mesh: wp.array[wp.int32],
    wall_center_initial: wp.array[wp.vec3d],
    meshes: MeshWalls,
    # inputs
    rebuild_in: wp.array[wp.int32],
    position_in: wp.array[wp.vec3d],
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    mesh_feature_in: wp.array2d[wp.int32],
    status_in: wp.array[wp.int32],
    # scalars
    grains_per_thread: int,
    skin: float,
    # outputs
    mesh_near_out: wp.array[wp.uint8],
    near_count_out: wp.array[wp.int32],
    near_list_out: wp.array[wp.int32],
):
    """Bit m of ``mesh_near_out[i]``: grain i's surface is within ``skin`` of mesh m (< 8) at the
    build, or it holds a mesh contact (all bits: its switch-off must be corrected). The contact
    stage queries only those meshes, for the grains listed near one: each appends its index to
    ``near_list_out`` (``near_count_out[0]`` zeroed by ``begin_mesh_marks``; on CUDA in any order).
    A thread takes ``grains_per_thread`` grains in a row (``mesh_wall_kernel`` says why)."""
    if rebuild_in[0] == 0:
        return
    first = nonnegative(wp.tid()) * grains_per_thread
    for j in range(grains_per_thread):
        i = first + j
        if beyond_count(i, status_in):
            return
        near = int(0)
        for s in range(mesh_feature_in.shape[0]):
            if mesh_feature_in[s, i] >= 0:
                near = 255
        x = position_in[i]
        reach = particle_radius[i] + skin
        for w in range(wall_mesh.shape[0]):
            m = wall_mesh[w]
            if m < 0 or m >= MESHES_MARKED:
                continue
            c0 = wall_center_initial[w]
            q = wp.vec3(world_to_wall(c0, wall_center_in[w], wall_rotation_in[w], x) - c0)
            face = int(0)
            u = float(0.0)
            v = float(0.0)
            # (float32 here: a margin of 1e-4 of the reach covers the points' rounding)
            if wp.mesh_query_point_no_sign(meshes.mesh_id[m], q, reach * 1.0001 + 1.0e-7, face, u, v):
                near = near | (1 << m)
        mesh_near_out[i] = wp.uint8(near)
        if near != 0:
            near_list_out[wp.atomic_add(near_count_out, 0, 1)] = i


@wp.kernel
def begin_mesh_marks(
    # inputs
    rebuild_in: wp.array[wp.int32],
    # outputs
    near_count_out: wp.array[wp.int32],
):
    """An empty list of grains near a mesh, before a build's ``mark_near_meshes``."""
    if rebuild_in[0] != 0:
        near_count_out[0] = 0


@wp.kernel
def mesh_walls_moved(
    # model
    wall_mesh: wp.array[wp.int32],
    meshes: MeshWalls,
    # inputs
    wall_center_in: wp.array[wp.vec3d],
    wall_rotation_in: wp.array[wp.quatd],
    reference_wall_center_in: wp.array[wp.vec3d],
    reference_wall_rotation_in: wp.array[wp.quatd],
    # scalars
    skin: float,
    # outputs
    rebuild_out: wp.array[wp.int32],
):
    """Raise ``rebuild_out[0]`` if a point of mesh wall w may have moved more than skin / 2 since
    the build: its centre's shift plus the chord of the rotation since then. A point r (from the
    centre, at the build) turned by theta about n moves 2 sin(theta / 2) |r x n|, and the vector
    part v of q q_ref^-1 is sin(theta / 2) n. |r x n| is bounded by the mesh's farthest vertex D and
    by each bound cylinder (axis a, vertices within rho of it and S along it: S |a x n| + rho), of
    which the smallest is taken: a drum's tube or lifters turning about their own axis move by
    their radius, not by their length (a bound by D alone rebuilt a 2.2 m kiln's lists 4x as often
    as its grains needed, docs/performance.md)."""
    w = wp.tid()
    m = wall_mesh[w]
    if m < 0:
        return
    reference = reference_wall_rotation_in[w]
    relative = wall_rotation_in[w] * wp.quat_inverse(reference)
    # the rotation's vector part in the mesh's t = 0 frame, where its vertices and bound axes are
    v = wp.quat_rotate_inv(reference, wp.vec3d(relative[0], relative[1], relative[2]))
    sine = wp.length(v)
    arm = meshes.reach[m] * sine
    for k in range(BOUND_AXES):
        a = meshes.bound_axis[m * BOUND_AXES + k]
        arm = wp.min(arm, meshes.bound_axial[m * BOUND_AXES + k] * wp.length(wp.cross(a, v))
                     + meshes.bound_radial[m * BOUND_AXES + k] * sine)
    bound = wp.length(wall_center_in[w] - reference_wall_center_in[w]) + wp.float64(2.0) * arm
    if bound > wp.float64(0.5 * skin):
        rebuild_out[0] = 1


def mesh_wall_kernel(models: ContactModels) -> wp.Kernel:
    """The mesh walls' contact kernel (``mesh_wall_contact_forces``) for the laws in ``models``."""
    from .contact_forces import contact_functions

    listed_contact = contact_functions(models).listed_contact

    @wp.func
    def grain_mesh_contacts(
        i: int,
        near: int,
        particle_radius: wp.array[float],
        particle_material: wp.array[wp.int32],
        pairs: PairTable,
        wall_mesh: wp.array[wp.int32],
        wall_material: wp.array[wp.int32],
        wall_center_initial: wp.array[wp.vec3d],
        meshes: MeshWalls,
        first_slot_row: int,
        position_in: wp.array[wp.vec3d],
        velocity_in: wp.array[wp.vec3],
        angular_velocity_in: wp.array[wp.vec3],
        wall_center_in: wp.array[wp.vec3d],
        wall_rotation_in: wp.array[wp.quatd],
        wall_velocity_in: wp.array[wp.vec3],
        wall_angular_velocity_in: wp.array[wp.vec3],
        margin: float,
        history_dt: float,
        transition_weight: float,
        store_history: int,
        compute_totals: int,
        wall_displacement_out: wp.array2d[wp.vec3],
        wall_rolling_out: wp.array2d[wp.vec3],
        wall_touching_out: wp.array2d[wp.uint8],
        mesh_feature_out: wp.array2d[wp.int32],
    ):
        """Grain i's mesh contacts (the module docstring's scheme): (force N, torque N m, elastic
        energy J, contacts); updates its slots; called for the grains near a mesh only."""
        x_i = position_in[i]
        radius_i = particle_radius[i]
        reach = wp.float64(radius_i + margin)
        reach_squared = reach * reach
        huge = wp.float64(1.0e300)

        # 1. Each patch's closest point (over its triangles) within reach.
        patch = _ints(-1)
        triangle = _ints(-1)
        region = _ints(0)
        wall = _ints(-1)
        distance_squared = _reals(huge)
        point_x = _reals(wp.float64(0.0))
        point_y = _reals(wp.float64(0.0))
        point_z = _reals(wp.float64(0.0))
        found = int(0)
        for w in range(wall_mesh.shape[0]):
            m = wall_mesh[w]
            if m < 0:
                continue
            if m < MESHES_MARKED and (near >> m) & 1 == 0:
                continue
            c0 = wall_center_initial[w]
            q = world_to_wall(c0, wall_center_in[w], wall_rotation_in[w], x_i) - c0
            qf = wp.vec3(q)
            box = wp.vec3(float(reach) * 1.0001 + 1.0e-7)
            query = wp.mesh_query_aabb(meshes.mesh_id[m], qf - box, qf + box)
            local_triangle = int(0)
            first_triangle = meshes.triangle_first[m]
            while wp.mesh_query_aabb_next(query, local_triangle):
                g = first_triangle + local_triangle
                corners = meshes.triangle[g]
                c, where = closest_on_triangle(q, meshes.vertex[corners[0]], meshes.vertex[corners[1]],
                                               meshes.vertex[corners[2]])
                d = q - c
                d2 = wp.dot(d, d)
                if d2 >= reach_squared:
                    continue
                key = meshes.triangle_key[g]
                k = int(-1)
                for j in range(found):
                    if patch[j] == key:
                        k = j
                if k < 0:
                    if found >= MESH_CANDIDATES:
                        continue
                    k = found
                    found += 1
                    patch[k] = key
                if d2 < distance_squared[k] or (d2 == distance_squared[k] and g < triangle[k]):
                    distance_squared[k] = d2
                    triangle[k] = g
                    region[k] = where
                    wall[k] = w
                    point_x[k] = c[0]
                    point_y[k] = c[1]
                    point_z[k] = c[2]
        previous = _slots(-1)
        for s in range(MESH_SLOTS):
            previous[s] = mesh_feature_out[s, i]
        if found == 0:
            if store_history != 0:
                for s in range(MESH_SLOTS):
                    if previous[s] >= 0:
                        mesh_feature_out[s, i] = -1
                        wall_touching_out[first_slot_row + s, i] = wp.uint8(0)
            return wp.vec3(0.0), wp.vec3(0.0), float(0.0), int(0)

        # 2. The feature each closest point lies on: its patch, or a sharp edge or vertex.
        contact_key = _ints(-1)
        boundary = _ints(0)  # 0: the patch's own (interior or smooth feature); 1: sharp edge; 2: sharp vertex
        feature = _ints(-1)
        for k in range(found):
            g = triangle[k]
            contact_key[k] = patch[k]
            where = region[k]
            if where >= 1 and where <= 3:
                edge = meshes.triangle_edge[g][where - 1]
                if meshes.edge_key[edge] >= 0:
                    contact_key[k] = meshes.edge_key[edge]
                    boundary[k] = 1
                    feature[k] = edge
            elif where >= 4:
                v = meshes.triangle[g][where - 4]
                if meshes.vertex_key[v] >= 0:
                    contact_key[k] = meshes.vertex_key[v]
                    boundary[k] = 2
                    feature[k] = v
        keep = _ints(1)
        for k in range(found):
            if boundary[k] == 1:  # dropped if a patch beside the edge holds the grain over its interior
                sides = meshes.edge_patch[feature[k]]
                for j in range(found):
                    if boundary[j] == 0 and (patch[j] == sides[0] or patch[j] == sides[1]):
                        keep[k] = 0
            elif boundary[k] == 2:
                v = feature[k]
                for a in range(meshes.vertex_patch_first[v], meshes.vertex_patch_first[v + 1]):
                    around = meshes.vertex_patch[a]
                    for j in range(found):
                        if boundary[j] == 0 and patch[j] == around:
                            keep[k] = 0
        coincide = wp.float64(1.0e-4 * radius_i) * wp.float64(1.0e-4 * radius_i)
        for k in range(found):
            if keep[k] == 0 or boundary[k] == 0:
                continue
            for j in range(k):  # the same sharp feature found by two patches: once
                if keep[j] != 0 and boundary[j] != 0:
                    dx = point_x[k] - point_x[j]
                    dy = point_y[k] - point_y[j]
                    dz = point_z[k] - point_z[j]
                    if contact_key[j] == contact_key[k] or dx * dx + dy * dy + dz * dz < coincide:
                        keep[k] = 0

        # 3. History slots: the same key, else the spring of a vanished contact of the same mesh.
        used = _slots(0)
        slot = _ints(-1)
        for k in range(found):
            if keep[k] != 0:
                for s in range(MESH_SLOTS):
                    if previous[s] == contact_key[k] and used[s] == 0:
                        slot[k] = s
                        used[s] = 1
        for k in range(found):
            if keep[k] != 0 and slot[k] < 0 and distance_squared[k] < wp.float64(radius_i) * wp.float64(radius_i):
                m = mesh_of_key(meshes, contact_key[k])
                for s in range(MESH_SLOTS):
                    if slot[k] < 0 and used[s] == 0 and previous[s] >= 0 and mesh_of_key(meshes, previous[s]) == m:
                        slot[k] = s
                        used[s] = 1
        for k in range(found):
            if keep[k] != 0 and slot[k] < 0 and distance_squared[k] < wp.float64(radius_i) * wp.float64(radius_i):
                for s in range(MESH_SLOTS):
                    if slot[k] < 0 and used[s] == 0 and previous[s] < 0:
                        slot[k] = s
                        used[s] = 1

        # 4. The contacts.
        v_i = velocity_in[i]
        w_i = angular_velocity_in[i]
        material_i = particle_material[i]
        mass_i = sphere_mass(radius_i, pairs.material_mass[material_i])
        force = wp.vec3(0.0)
        torque = wp.vec3(0.0)
        energy = float(0.0)
        wall_contacts = int(0)
        stored = _slots(-1)
        for k in range(found):
            if keep[k] == 0:
                continue
            s = slot[k]
            touched = int(0)
            xi_in = wp.vec3(0.0)
            rolling_in = wp.vec3(0.0)
            if s >= 0 and previous[s] >= 0:
                touched = int(wall_touching_out[first_slot_row + s, i])
                if touched != 0:
                    xi_in = wall_displacement_out[first_slot_row + s, i]
                    if wp.static(models.rolling_epsd):
                        if wall_rolling_out.shape[0] > 0:
                            rolling_in = wall_rolling_out[first_slot_row + s, i]
            distance = wp.sqrt(distance_squared[k])
            overlap = wp.float32(wp.float64(radius_i) - distance)
            if overlap <= 0.0 and touched == 0:
                continue
            w = wall[k]
            c0 = wall_center_initial[w]
            rotation = wall_rotation_in[w]
            q = world_to_wall(c0, wall_center_in[w], rotation, x_i) - c0
            away = q - wp.vec3d(point_x[k], point_y[k], point_z[k])
            if distance > wp.float64(0.0):
                away = away / distance
            else:  # the centre on the surface: the triangle's normal
                corners = meshes.triangle[triangle[k]]
                origin = meshes.vertex[corners[0]]
                away = wp.normalize(wp.cross(meshes.vertex[corners[1]] - origin, meshes.vertex[corners[2]] - origin))
            normal = wp.vec3(wp.quat_rotate(rotation, away))
            relative_velocity = wall_contact_velocity(normal, overlap, radius_i, wp.vec3(x_i - wall_center_in[w]), v_i,
                                                      w_i, wall_velocity_in[w], wall_angular_velocity_in[w])
            params = pairs.parameters[material_i * pairs.material_count + wall_material[w]]
            f, t, t_j, xi, rolling, touching, elastic = listed_contact(
                params, normal, overlap, radius_i, 0.0, radius_i, mass_i, relative_velocity, touched, xi_in, rolling_in,
                w_i - wall_angular_velocity_in[w], mass_i, 0.0, history_dt, transition_weight, compute_totals)
            force = force + f
            torque = torque + t
            energy = energy + elastic
            wall_contacts = wall_contacts + touching
            if store_history != 0 and s >= 0:
                wall_displacement_out[first_slot_row + s, i] = xi
                if wp.static(models.rolling_epsd):
                    if wall_rolling_out.shape[0] > 0:
                        wall_rolling_out[first_slot_row + s, i] = rolling
                wall_touching_out[first_slot_row + s, i] = wp.uint8(touching)
                if touching != 0:
                    stored[s] = contact_key[k]
        if store_history != 0:
            for s in range(MESH_SLOTS):
                if stored[s] != previous[s]:
                    mesh_feature_out[s, i] = stored[s]
                if stored[s] < 0:
                    wall_touching_out[first_slot_row + s, i] = wp.uint8(0)

        return force, torque, energy, wall_contacts

    @wp.kernel(module="unique")
    def mesh_wall_contact_forces(
        # model
        particle_radius: wp.array[float],
        particle_material: wp.array[wp.int32],
        pairs: PairTable,
        wall_mesh: wp.array[wp.int32],
        wall_material: wp.array[wp.int32],
        wall_center_initial: wp.array[wp.vec3d],
        meshes: MeshWalls,
        first_slot_row: int,
        # inputs
        mesh_near_in: wp.array[wp.uint8],
        near_count_in: wp.array[wp.int32],
        near_list_in: wp.array[wp.int32],
        position_in: wp.array[wp.vec3d],
        velocity_in: wp.array[wp.vec3],
        angular_velocity_in: wp.array[wp.vec3],
        wall_center_in: wp.array[wp.vec3d],
        wall_rotation_in: wp.array[wp.quatd],
        wall_velocity_in: wp.array[wp.vec3],
        wall_angular_velocity_in: wp.array[wp.vec3],
        status_in: wp.array[wp.int32],
        # scalars
        grains_per_thread: int,
        threads: int,
        margin: float,
        history_dt: float,
        transition_weight: float,
        store_history: int,
        compute_totals: int,
        # outputs (the history arrays are read and updated in place)
        wall_displacement_out: wp.array2d[wp.vec3],
        wall_rolling_out: wp.array2d[wp.vec3],
        wall_touching_out: wp.array2d[wp.uint8],
        mesh_feature_out: wp.array2d[wp.int32],
        force_out: wp.array[wp.vec3],
        torque_out: wp.array[wp.vec3],
        totals_out: wp.array[wp.float64],
    ):
        """Adds the contact forces (N) and torques (N m) of the mesh walls at the given state into
        ``force_out`` and ``torque_out`` (after the pairs' and the analytic walls'); the module
        docstring says which contacts a grain feels. ``margin`` (m, the lists' skin): features up
        to this far beyond touching are found too, so that a contact that breaks gets its
        switch-off corrected and its slot freed. The kernel runs ``threads`` threads over the grains
        listed near a mesh at the build (``mark_near_meshes``): thread t takes ``grains_per_thread``
        of them from t times that, then the same again one round (``threads`` times as many) on,
        until the list ends. On CUDA one grain a thread, and as many threads as the GPU holds at
        once (``warpdem.engine.forces.mesh_contact_threads``): a warp of grains taken in their order of memory held one or
        two near a lifter and ran its slow path for all, and a thread for every grain of the bed
        left most blocks to start only to find nothing to do (docs/performance.md has both). On the
        CPU many grains a thread, since every thread of a kernel that queries a BVH pays a
        prologue (Warp reserves a 256 KB traversal stack in its frame) whether it queries or not."""
        first = nonnegative(wp.tid()) * grains_per_thread
        listed = near_count_in[0]
        if run_halted(status_in):
            return
        span = threads * grains_per_thread  # list entries all threads take in one round
        for n in range(((listed + span - 1) // span) * grains_per_thread):
            k = (n // grains_per_thread) * span + first + n % grains_per_thread
            if k >= listed:
                return
            i = nonnegative(near_list_in[k])
            near = int(mesh_near_in[i])
            force, torque, energy, wall_contacts = grain_mesh_contacts(
                i, near, particle_radius, particle_material, pairs, wall_mesh, wall_material, wall_center_initial,
                meshes, first_slot_row, position_in, velocity_in, angular_velocity_in, wall_center_in,
                wall_rotation_in, wall_velocity_in, wall_angular_velocity_in, margin, history_dt, transition_weight,
                store_history, compute_totals, wall_displacement_out, wall_rolling_out, wall_touching_out,
                mesh_feature_out)
            wp.atomic_add(force_out, i, force)
            wp.atomic_add(torque_out, i, torque)
            if compute_totals != 0:
                wp.atomic_add(totals_out, TOTAL_ELASTIC, wp.float64(energy))
                wp.atomic_add(totals_out, TOTAL_WALL_CONTACTS, wp.float64(wall_contacts))

    return mesh_wall_contact_forces


@wp.kernel
def initial_mesh_overlap(
    # model
    mesh: wp.uint64,
    closed: int,
    # inputs
    position_in: wp.array[wp.vec3],
    radius_in: wp.array[float],
    # outputs
    overlap_out: wp.array[float],
):
    """How deep (m) each sphere at t = 0 overlaps a mesh (positions relative to the wall's c0);
    a centre inside a closed mesh counts as its radius plus its depth. Float32 (a check of the
    placement, not a contact)."""
    i = wp.tid()
    x = position_in[i]
    r = radius_in[i]
    face = int(0)
    u = float(0.0)
    v = float(0.0)
    sign = float(1.0)
    overlap = float(-1.0e30)
    if closed != 0:
        if wp.mesh_query_point_sign_winding_number(mesh, x, 1.0e30, sign, face, u, v):
            p = wp.mesh_eval_position(mesh, face, u, v)
            overlap = r - sign * wp.length(x - p)
    elif wp.mesh_query_point_no_sign(mesh, x, r * 1.001, face, u, v):
        p = wp.mesh_eval_position(mesh, face, u, v)
        overlap = r - wp.length(x - p)
    overlap_out[i] = overlap
