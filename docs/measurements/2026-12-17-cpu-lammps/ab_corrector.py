import sys, time, numpy as np, warp as wp
sys.path.insert(0, "/work/main"); sys.path.insert(0, "/tmp/mb")
from warpdem.scene_file import load_scene
from warpdem.run import simulation_for
from warpdem.kernels import float_mode
import ab_gear
scene = load_scene("/work/main/scenes/rotating_drum.toml", ["drum.length=0.32", 'drum.wall="cylinder"', 'simulation.device="cpu"', "simulation.sort_interval=0"])
model = scene.builder.finalize("cpu")
sim = simulation_for(scene, model)
for wall in scene.drum.rotating_walls:
    sim.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
sim.step(200)
N = model.particle_count
st, ev, integ = sim.state, sim.evaluation, sim.integrator
mode = wp.zeros(1, dtype=wp.int32, device="cpu")
wp.launch(float_mode.enter_flush_to_zero, 1, outputs=[mode], device="cpu")
graphs = {}
for name, k in (("plain", ab_gear.gear5_correct_plain), ("hint", ab_gear.gear5_correct_hint)):
    integ.correct_kernel = k
    integ.correct(model, st, ev, sim.forces.force, sim.forces.torque, sim.dt, sim.status)
    with wp.ScopedCapture(device="cpu") as cap:
        for _ in range(20):
            integ.correct(model, st, ev, sim.forces.force, sim.forces.torque, sim.dt, sim.status)
    graphs[name] = cap.graph
times = {k: [] for k in graphs}
for r in range(40):
    for name in (("plain", "hint") if r % 2 == 0 else ("hint", "plain")):
        t = time.perf_counter(); wp.capture_launch(graphs[name]); times[name].append((time.perf_counter() - t) / 20 / N * 1e9)
for k, v in times.items():
    v = np.array(v); print(f"{k}: median {np.median(v):.1f} ns/grain, min {v.min():.1f}, quartiles {np.percentile(v, 25):.1f}-{np.percentile(v, 75):.1f}")
r = np.array(times["hint"]) / np.array(times["plain"]); print(f"hint/plain per pair: median {np.median(r):.3f}")
