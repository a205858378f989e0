import sys, time, numpy as np, warp as wp
sys.path.insert(0, "/work/main")
from warpdem.scene_file import load_scene
from warpdem.run import simulation_for
from warpdem.kernels import float_mode
scene = load_scene("/work/main/scenes/rotating_drum.toml", ["drum.length=0.32", 'drum.wall="cylinder"', 'simulation.device="cpu"', "simulation.sort_interval=0"] + sys.argv[2:])
model = scene.builder.finalize("cpu")
sim = simulation_for(scene, model)
for wall in scene.drum.rotating_walls:
    sim.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
sim.step(300)
N = model.particle_count
st, ev, integ = sim.state, sim.evaluation, sim.integrator
mode = wp.zeros(1, dtype=wp.int32, device="cpu")
wp.launch(float_mode.enter_flush_to_zero, 1, outputs=[mode], device="cpu")
def graph_time(fn, label, reps=100):
    fn()
    with wp.ScopedCapture(device="cpu") as cap:
        for _ in range(reps):
            fn()
    best = 1e9
    for _ in range(7):
        t = time.perf_counter()
        wp.capture_launch(cap.graph)
        best = min(best, (time.perf_counter() - t) / reps)
    print(f"{label}: {best*1e3:.3f} ms, {best/N*1e9:.1f} ns/grain", flush=True)
    return best
t = time.perf_counter(); sim.step(500); print('sim.step: %.3f ms per step' % ((time.perf_counter() - t) / 0.5))
graph_time(lambda: sim._launch_step(first=False), "whole step")
graph_time(lambda: sim.forces.evaluate(ev.position, ev.velocity, ev.angular_velocity, st, 0.0, sim.dt, sim.status, transition_weight=sim.transition_weight), "force evaluation")
graph_time(lambda: integ.correct(model, st, ev, sim.forces.force, sim.forces.torque, sim.dt, sim.status), f"{integ.name} corrector")
m = sim.forces
