import time, numpy as np, warp as wp
wp.init()
@wp.kernel
def copy_plain(a: wp.array(dtype=wp.vec3), b: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    b[i] = a[i]
@wp.kernel
def copy_hint(a: wp.array(dtype=wp.vec3), b: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    if i < 0:
        return
    b[i] = a[i]
n = 100800
a = wp.zeros(n, dtype=wp.vec3, device="cpu"); b = wp.zeros(n, dtype=wp.vec3, device="cpu")
for k in (copy_plain, copy_hint, copy_plain, copy_hint):
    wp.launch(k, n, inputs=[a, b], device="cpu")
    with wp.ScopedCapture(device="cpu") as cap:
        for _ in range(100):
            wp.launch(k, n, inputs=[a, b], device="cpu")
    best = 1e9
    for _ in range(7):
        t = time.perf_counter(); wp.capture_launch(cap.graph); best = min(best, (time.perf_counter() - t) / 100)
    print(k.key, "%.2f ns/elem" % (best / n * 1e9))
