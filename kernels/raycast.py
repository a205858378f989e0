"""Ray casting of spheres for off-screen pictures (``warpdem.io.render``): one thread per pixel.

A BVH over the spheres' bounding boxes (``wp.Bvh``) gives each ray only the spheres whose boxes
it crosses; the nearest exact ray-sphere hit is shaded with Lambert's law from a light near the
camera, plus ambient light, and darkened when a shadow ray towards the light hits another sphere.
Mesh walls (lifters, any STL) are one ``wp.Mesh`` of triangles: a ray takes the nearer of its
sphere hit and its triangle hit (``wp.mesh_query_ray``), and shadows fall from both.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def ray_sphere(origin: wp.vec3, direction: wp.vec3, center: wp.vec3, radius: float):
    """Distance along the unit ``direction`` to the first hit of the sphere, or -1 (a miss)."""
    oc = origin - center
    b = wp.dot(oc, direction)
    c = wp.dot(oc, oc) - radius * radius
    disc = b * b - c
    if disc < 0.0:
        return float(-1.0)
    root = wp.sqrt(disc)
    t = -b - root
    if t > 0.0:
        return t
    t = -b + root
    if t > 0.0:
        return t
    return float(-1.0)


@wp.func
def nearest_hit(bvh: wp.uint64, origin: wp.vec3, direction: wp.vec3, center: wp.array[wp.vec3],
                radius: wp.array[float], skip: int):
    """(sphere index or -1, distance) of the nearest sphere the ray hits."""
    query = wp.bvh_query_ray(bvh, origin, direction)
    k = int(0)
    best = int(-1)
    best_t = float(1.0e30)
    while wp.bvh_query_next(query, k):
        if k == skip:
            continue
        t = ray_sphere(origin, direction, center[k], radius[k])
        if t > 0.0 and t < best_t:
            best_t = t
            best = k
    return best, best_t


MESH_HIT = wp.constant(-2)
"""``sphere_out`` of a pixel that shows a mesh wall."""


@wp.func
def mesh_hit(mesh: wp.uint64, has_mesh: int, origin: wp.vec3, direction: wp.vec3, max_t: float):
    """(hit, distance, unit normal facing the ray) of the nearest triangle before ``max_t``."""
    if has_mesh == 0:
        return False, float(0.0), wp.vec3(0.0)
    query = wp.mesh_query_ray(mesh, origin, direction, max_t)
    if not query.result:
        return False, float(0.0), wp.vec3(0.0)
    normal = wp.normalize(query.normal)
    if wp.dot(normal, direction) > 0.0:
        normal = -normal
    return True, query.t, normal


@wp.kernel
def render_spheres(
    # scene
    bvh: wp.uint64,
    center: wp.array[wp.vec3],
    radius: wp.array[float],
    color: wp.array[wp.vec3],
    mesh: wp.uint64,
    has_mesh: int,
    mesh_color: wp.vec3,
    # scalars
    eye: wp.vec3,
    forward: wp.vec3,
    right: wp.vec3,
    up: wp.vec3,
    half_width: float,
    half_height: float,
    orthographic: int,
    light: wp.vec3,
    background: wp.vec3,
    ambient: float,
    shadows: int,
    width: int,
    height: int,
    # outputs
    image_out: wp.array[wp.vec3],
    sphere_out: wp.array[wp.int32],
):
    """Pixel (row 0 at the top) colour in 0..1, and which sphere it shows (-1: background).

    Perspective: rays from ``eye`` through the image plane at distance 1 spanning
    [-half_width, half_width] x [-half_height, half_height]; orthographic: parallel rays along
    ``forward`` from that plane (half sizes in m). ``light`` is the unit direction to the light.
    """
    p = wp.tid()
    row = p / width
    column = p - row * width
    u = (2.0 * (float(column) + 0.5) / float(width) - 1.0) * half_width
    v = (1.0 - 2.0 * (float(row) + 0.5) / float(height)) * half_height
    origin = eye
    direction = forward
    if orthographic != 0:
        origin = eye + u * right + v * up
    else:
        direction = wp.normalize(forward + u * right + v * up)
    hit, t = nearest_hit(bvh, origin, direction, center, radius, -1)
    on_mesh, mesh_t, mesh_normal = mesh_hit(mesh, has_mesh, origin, direction, wp.where(hit >= 0, t, 1.0e30))
    if hit < 0 and not on_mesh:
        image_out[p] = background
        sphere_out[p] = -1
        return
    point = origin + t * direction
    normal = wp.vec3(0.0)
    albedo = mesh_color
    offset = float(0.0)
    skip = int(-1)
    if on_mesh:
        point = origin + mesh_t * direction
        normal = mesh_normal
        offset = 1.0e-4 * mesh_t
        hit = MESH_HIT
    else:
        normal = wp.normalize(point - center[hit])
        albedo = color[hit]
        offset = 1.0e-4 * radius[hit]
        skip = hit
    lambert = wp.max(wp.dot(normal, light), 0.0)
    if shadows != 0 and lambert > 0.0:
        start = point + offset * normal
        blocker, blocker_t = nearest_hit(bvh, start, light, center, radius, skip)
        shadowed, shadow_t, shadow_normal = mesh_hit(mesh, has_mesh, start, light, 1.0e30)
        if blocker >= 0 or shadowed:
            lambert = 0.25 * lambert
    shade = ambient + (1.0 - ambient) * lambert
    image_out[p] = shade * albedo
    sphere_out[p] = hit
