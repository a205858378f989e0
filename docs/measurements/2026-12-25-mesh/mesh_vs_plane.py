"""On the device given (default cuda:0): one grain's oblique impact on an analytic plane and on
a floor of 200 triangles, and a grain rolling down a 20 degree incline of 200 triangles; the mesh
runs must agree with the plane's (float32 round-off: atomics add in any order on CUDA) and the
incline with 5/7 g sin."""
import math
import sys

import numpy as np

from warpdem import SceneBuilder, Simulation

device = sys.argv[1] if len(sys.argv) > 1 else "cuda:0"
R, K, RHO = 0.005, 1e5, 2500.0


def square(n, half):
    xs = np.linspace(-half, half, n + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    v = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    t = [(i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1) for i in range(n) for j in range(n)]
    t += [(i * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1) for i in range(n) for j in range(n)]
    return v, np.array(t)


def run(kind, tilt=0.0, position=(0.0013, 0.0007, 0.0055), velocity=(1.0, 0.0, -0.5), gravity=(0, 0, 0), steps=4000,
        dt=2e-6, friction=0.1):
    b = SceneBuilder(gravity=gravity)
    b.add_material("glass", density=RHO, normal_stiffness=K, restitution=0.5, friction=friction)
    b.add_particle("glass", radius=R, position=position, velocity=velocity)
    turn = math.radians(tilt)
    if kind == "plane":
        b.add_plane((0, 0, 0), (math.sin(turn), 0, math.cos(turn)), "glass")
    else:
        v, t = square(10, 0.1)
        b.add_mesh(v, t, "glass", rotate=(0, tilt, 0))
    sim = Simulation(b.finalize(device), dt=dt)
    sim.step(steps)
    return sim.state.position.numpy()[0], sim.state.velocity.numpy()[0], sim.state.angular_velocity.numpy()[0]


plane, mesh = run("plane"), run("mesh")
print("impact plane", plane)
print("impact mesh ", mesh)
print("impact largest difference (m, m/s, rad/s):", [float(np.abs(a - b).max()) for a, b in zip(plane, mesh)])
turn = math.radians(20.0)
normal = np.array([math.sin(turn), 0, math.cos(turn)])
down = np.array([math.cos(turn), 0, -math.sin(turn)])
start = -0.07 * down + (R - RHO * 4 / 3 * math.pi * R**3 * 9.81 * math.cos(turn) / K) * normal
end = run("mesh", 20.0, start, (0, 0, 0), (0, 0, -9.81), 12000, 2e-5, 0.5)[0]
t = 12000 * 2e-5
print(f"incline: acceleration from the distance {2 * float((end - start) @ down) / t**2:.4f} m/s^2, "
      f"5/7 g sin {5 / 7 * 9.81 * math.sin(turn):.4f} (includes the start-up transient)")
