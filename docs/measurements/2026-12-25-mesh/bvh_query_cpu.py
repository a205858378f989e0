"""AABB queries of the 1M flighted drum's lifter mesh (12 L lifters, 150,144 triangles) on the CPU
by BVH constructor and leaf size: 40,000 points within a grain's reach (2.4 mm) of a face, the
triangles each query box holds and the time a query (docs/performance.md, issue 24).

    python docs/measurements/2026-12-25-mesh/bvh_query_cpu.py
"""
import sys, time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from warpdem.scene.meshes import lifter_meshes
wp.init()
axis=np.array([0.,1.,0.]); up=np.array([0.,0.,1.]); side=np.cross(axis,up)
V,T,frames,boxes = lifter_meshes(np.zeros(3), axis, up, side, 0.2, -1.1, 1.1, 12, 0.03, 0.006, "L", 1.0, segments=1042)
print(len(V), len(T))
reach = 0.002*1.2
rng = np.random.default_rng(1)
# points near the mesh: random triangle points pushed off along normal by up to reach
a,b,c = (V[T[:,j]] for j in range(3))
n = np.cross(b-a,c-a); n/= np.linalg.norm(n,axis=1)[:,None]
tri = rng.integers(0,len(T), 40000)
u=rng.random(40000); v=rng.random(40000); sw=u+v>1; u[sw]=1-u[sw]; v[sw]=1-v[sw]
P = a[tri]+u[:,None]*(b-a)[tri]+v[:,None]*(c-a)[tri] + n[tri]*rng.uniform(0.0,reach,40000)[:,None]
@wp.kernel
def count(mesh: wp.uint64, p: wp.array(dtype=wp.vec3), h: float, out: wp.array(dtype=int)):
    t = wp.tid()
    q = p[t]
    box = wp.vec3(h)
    query = wp.mesh_query_aabb(mesh, q-box, q+box)
    k = int(0); m = int(0)
    while wp.mesh_query_aabb_next(query, k):
        m += 1
    out[t] = m
pts = wp.array(P.astype(np.float32), dtype=wp.vec3)
out = wp.zeros(len(P), dtype=int)
for ctor, leaf in [("sah",1),("sah",2),("sah",4),("sah",8),("median",1),("median",4)]:
    mesh = wp.Mesh(points=wp.array(V.astype(np.float32),dtype=wp.vec3), indices=wp.array(T.reshape(-1).astype(np.int32),dtype=wp.int32), bvh_constructor=ctor, bvh_leaf_size=leaf)
    wp.launch(count, len(P), inputs=[mesh.id, pts, reach, out]); wp.synchronize()
    t0=time.perf_counter()
    for _ in range(3): wp.launch(count, len(P), inputs=[mesh.id, pts, reach, out])
    wp.synchronize(); dt=(time.perf_counter()-t0)/3
    o=out.numpy()
    print(ctor, leaf, f"{dt*1e3:.1f} ms for {len(P)} queries ({dt / len(P) * 1e6:.2f} us each)", "triangles a box: mean", o.mean(), "p99", np.percentile(o, 99), "max", o.max())
