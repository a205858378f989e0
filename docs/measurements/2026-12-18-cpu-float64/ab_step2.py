import sys, time, json
root = sys.argv[1]
sys.path.insert(0, root + "/tools")
import warp as wp
from warpdem.scene_file import load_scene
from warpdem.run import simulation_for
from warpdem.simulation import Simulation
from timing import timed_steps
length, wall, integ, dt = float(sys.argv[2]), sys.argv[3], sys.argv[4], float(sys.argv[5])
scene = load_scene(root + "/scenes/rotating_drum.toml", [f"drum.length={length}", f'drum.wall="{wall}"', 'simulation.device="cpu"'])
sim = Simulation(scene.builder.finalize("cpu"), integrator=integ, dt=dt)
for w in scene.drum.rotating_walls:
    sim.set_wall_motion(w, angular_velocity=scene.drum.spec.axis * scene.drum.spec.angular_speed)
sec = timed_steps(sim, 300, 1500)
print(json.dumps(dict(n=sim.model.particle_count, ms=1e3 * sec / 1500, integ=integ, wall=wall)))
