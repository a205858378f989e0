"""Where the mesh contact kernel's time goes on a GPU (issue 24): the flighted 1M-grain drum of
gpu_call.sh (12 L lifters, 150,144 triangles), settled and turning, then the contact kernel
launched alone (``tools/mesh_cost.kernel_ms``) in variants that change only how its threads are
laid out, and the triangles each near grain's query box holds (their spread: the slowest warp
sets a one-wave kernel's time).

    python3 docs/measurements/2026-12-25-mesh/mesh_kernel_probe.py OUT_DIR [--profile] [--small]

Variants: the near list as built (atomic appends), sorted by grain index (grains are in cell
order: neighbours in a warp), shuffled (no coherence); one thread per listed grain (dim = the
count) instead of one per grain; blocks of 64 and 128 threads. Then the launch's size (a thread for every grain of the bed, as before 2026-12-25's evening, or
256-2048 resident threads per multiprocessor) and the BVH's constructor and leaf size (Warp's CUDA
default "lbvh", leaves of 4, against "sah" and "median" with leaves of 1-8; lbvh is CUDA's only).
``--profile`` then brackets one
more launch by cuProfilerStart/Stop for ``ncu --profile-from-start off``."""

from __future__ import annotations

import copy
import ctypes
import json
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

root = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(root / "tools"))
sys.path.insert(0, str(root))

import mesh_cost  # noqa: E402
import warpdem.engine.mesh_walls as mesh_walls_module  # noqa: E402
from warpdem.kernels.geometry import world_to_wall  # noqa: E402
from warpdem.scene.file import load_scene, scene_from_table  # noqa: E402


@wp.kernel
def triangles_in_box(mesh: wp.uint64, near_list: wp.array[wp.int32], position: wp.array[wp.vec3d],
                     radius: wp.array[float], c0: wp.vec3d, center: wp.vec3d, rotation: wp.quatd, margin: float,
                     count_out: wp.array[wp.int32]):
    t = wp.tid()
    i = near_list[t]
    q = wp.vec3(world_to_wall(c0, center, rotation, position[i]) - c0)
    box = wp.vec3((radius[i] + margin) * 1.0001 + 1.0e-7)
    query = wp.mesh_query_aabb(mesh, q - box, q + box)
    k = int(0)
    n = int(0)
    while wp.mesh_query_aabb_next(query, k):
        n += 1
    count_out[t] = n


def main() -> int:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    small = "--small" in sys.argv  # a CPU smoke test of this script: the flighted scene as it is
    device = "cpu" if small else "cuda:0"
    scene_path = root / "scenes" / "flighted_drum.toml"
    scene = load_scene(scene_path, overrides=[] if small else [
        "drum.radius=0.2", "drum.length=2.2", "drum.lifters.count=12", "drum.lifters.height=0.03",
        "drum.lifters.thickness=0.006"])
    table = copy.deepcopy(scene.table)
    table["drum"]["lifters"] = dict(table["drum"]["lifters"], segments=1 if small else 1042)
    scene = scene_from_table(table, base_dir=scene_path.parent, path=scene_path)
    started = time.perf_counter()
    sim = mesh_cost.prepared(scene, device, *((2000, 500) if small else (20000, 2000)))
    print(f"ready in {time.perf_counter() - started:.1f} s", flush=True)
    forces, lists, evaluation, state = sim.forces, sim.neighbors, sim.evaluation, sim.state
    flags = [sim.dt, -1.0, 0, 0]

    def launch():
        forces.mesh_wall_contacts(evaluation, state, sim.status, flags, forces._no_totals)

    count = int(lists.mesh_near_count.numpy()[0])
    built = lists.mesh_near_list.numpy().copy()
    report = dict(grains=sim.particle_count, near=count, triangles=sim.model.meshes.triangle_count)
    report["as_built_ms"] = mesh_cost.kernel_ms(launch, device)
    order = np.arange(count)
    report["as_built_order_sorted_fraction"] = float(np.mean(np.diff(built[:count]) > 0))
    for name, rows in (("sorted", np.sort(built[:count])), ("shuffled", np.random.default_rng(1).permutation(built[:count]))):
        changed = built.copy()
        changed[:count] = rows
        lists.mesh_near_list.assign(changed)
        report[f"{name}_ms"] = mesh_cost.kernel_ms(launch, device)
    lists.mesh_near_list.assign(built)
    real_launch = wp.launch

    def layout(dim=None, block_dim=256):
        def patched(kernel, grid, *args, **kwargs):
            if kernel is forces.mesh_wall_kernel:
                return real_launch(kernel, dim or grid, *args, block_dim=block_dim, **kwargs)
            return real_launch(kernel, grid, *args, **kwargs)
        return patched

    for name, dim, block in (("dim_near_count", count, 256), ("block64", None, 64), ("block128", None, 128),
                             ("dim_near_count_block64", count, 64)):
        wp.launch = layout(dim, block)
        try:
            report[f"{name}_ms"] = mesh_cost.kernel_ms(launch, device)
        finally:
            wp.launch = real_launch
    del order
    # launch sizes: the old one (a thread for every grain of the bed) and resident threads per SM
    import warpdem.engine.forces as forces_module
    chosen = forces_module.mesh_contact_threads
    sm_count = wp.get_device(device).sm_count
    for name, threads in [("threads_every_grain", sim.particle_count)] + [
            (f"threads_{per_sm}_per_sm", per_sm * sm_count) for per_sm in (256, 512, 1024, 2048)]:
        forces_module.mesh_contact_threads = lambda dev, grains, t=threads: (1, min(grains, t)) if not dev.is_cpu \
            else chosen(dev, grains)
        try:
            report[f"{name}_ms"] = mesh_cost.kernel_ms(launch, device)
        finally:
            forces_module.mesh_contact_threads = chosen
    # BVH constructors and leaf sizes (the engine builds warpdem.engine.mesh_walls.MESH_BVH)
    device_meshes = sim.model.meshes
    kept_ids = device_meshes.walls.mesh_id.numpy().copy()
    report["bvh_as_built"] = list(mesh_walls_module.MESH_BVH)
    for constructor, leaf in (("lbvh", 4), ("lbvh", 1), ("sah", 1), ("sah", 2), ("sah", 4), ("sah", 8), ("median", 4)):
        if device == "cpu" and constructor == "lbvh":
            continue
        rebuilt = [wp.Mesh(points=mesh.points, indices=mesh.indices, bvh_constructor=constructor, bvh_leaf_size=leaf)
                   for mesh in device_meshes._meshes]
        device_meshes.walls.mesh_id.assign(np.array([mesh.id for mesh in rebuilt], dtype=np.uint64))
        try:
            report[f"bvh_{constructor}_{leaf}_ms"] = mesh_cost.kernel_ms(launch, device)
        finally:
            device_meshes.walls.mesh_id.assign(kept_ids)
        del rebuilt
    # triangles in each near grain's query box (the first mesh wall; the lifters are one mesh)
    meshes = sim.model.meshes
    wall = int(np.flatnonzero(meshes.wall_mesh.numpy() >= 0)[0])
    mesh_index = int(meshes.wall_mesh.numpy()[wall])
    counts = wp.zeros(max(count, 1), dtype=wp.int32, device=device)
    wp.launch(triangles_in_box, count, inputs=[meshes.walls.mesh_id.numpy()[mesh_index].item(), lists.mesh_near_list,
                                               evaluation.position, state.radius,
                                               wp.vec3d(*sim.model.wall_center_initial.numpy()[wall]),
                                               wp.vec3d(*forces.wall_center.numpy()[wall]),
                                               wp.quatd(*forces.wall_rotation.numpy()[wall]), float(lists.skin)],
              outputs=[counts], device=device)
    c = counts.numpy()[:count]
    report["triangles_per_box"] = dict(mean=float(c.mean()), p50=float(np.percentile(c, 50)),
                                       p99=float(np.percentile(c, 99)), max=int(c.max()))
    warps = c[: count // 32 * 32].reshape(-1, 32)
    report["per_warp_max_over_mean"] = float(warps.max(axis=1).mean() / max(c.mean(), 1e-9))
    (out / "probe.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report), flush=True)
    if "--profile" in sys.argv:
        wp.synchronize_device(device)
        cuda = ctypes.CDLL("libcuda.so.1")
        cuda.cuProfilerStart()
        launch()
        wp.synchronize_device(device)
        cuda.cuProfilerStop()
        print("profiled one launch", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
