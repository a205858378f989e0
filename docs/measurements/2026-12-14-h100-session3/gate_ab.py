"""A/B on one settled bed per size: the rebuild gated (kernels every step) vs wp.capture_if."""
import json, sys, time
sys.path.insert(0, "tools")
import warp as wp
from scaling import settled_tile, load_tiled, timed_steps
from warpdem.run import simulation_for

scene_path = "scenes/rotating_drum.toml"
import os
DEV = os.environ.get("DEV", "cuda:0")
base = ["drum.radius=0.1", f"simulation.device=\"{DEV}\""]
tile = settled_tile(scene_path, base, 0.0508, DEV)
rows = []
for length in sys.argv[1:]:
    scene = load_tiled(scene_path, [*base, f"drum.length={length}"], tile)
    model = scene.builder.finalize(DEV, check_overlaps=False)
    sim_serial = DEV == "cpu"
    sim = simulation_for(scene, model)
    for wall in scene.drum.rotating_walls:
        sim.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
    sim.step(200)
    for rep in range(2):
        for gated in (True, False):
            sim.neighbors.gated_build = gated
            if sim_serial:
                sim.neighbors.serial_build = False
            sim._graphs = {}
            b0 = int(sim.neighbors.builds.numpy()[0])
            seconds = timed_steps(sim, 0, 400)
            b1 = int(sim.neighbors.builds.numpy()[0])
            row = dict(length=length, particles=model.particle_count, gated=gated, rep=rep,
                       ms_per_step=seconds / 400 * 1e3, builds=b1 - b0)
            rows.append(row)
            print(json.dumps(row), flush=True)
json.dump(rows, open(os.path.join(os.environ.get("OUT", "/tmp"), "gate.json"), "w"))
