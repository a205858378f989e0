"""A/B/C on one settled bed per size: the rebuild under wp.capture_if, gated with one thread per
row, gated with striding threads (the default), in the order A B C C B A, twice."""
import json, os, sys
sys.path.insert(0, "tools")
import warp as wp
from scaling import settled_tile, load_tiled, timed_steps
from warpdem.run import simulation_for
from warpdem.model import INDEX_LIMIT

scene_path = "scenes/rotating_drum.toml"
DEV = os.environ.get("DEV", "cuda:0")
base = ["drum.radius=0.1", f"simulation.device=\"{DEV}\""]
tile = settled_tile(scene_path, base, 0.0508, DEV)
rows = []
out = os.path.join(os.environ.get("OUT", "/tmp"), "gate3.json")
for length in sys.argv[1:]:
    scene = load_tiled(scene_path, [*base, f"drum.length={length}"], tile)
    model = scene.builder.finalize(DEV, check_overlaps=False)
    sim = simulation_for(scene, model)
    for wall in scene.drum.rotating_walls:
        sim.set_wall_motion(wall, (0.0, 0.0, 0.0), scene.drum.spec.axis * scene.drum.spec.angular_speed)
    strided_threads = sim.neighbors.build_threads
    modes = {"conditional": (False, strided_threads), "gated_per_row": (True, INDEX_LIMIT),
             "gated_strided": (True, strided_threads)}
    if DEV == "cpu":
        sim.neighbors.serial_build = False
    sim.step(200)
    order = ["conditional", "gated_per_row", "gated_strided"]
    for rep in range(2):
        for mode in order + order[::-1]:
            sim.neighbors.gated_build, sim.neighbors.build_threads = modes[mode]
            sim._graphs = {}
            b0 = int(sim.neighbors.builds.numpy()[0])
            seconds = timed_steps(sim, 0, 400)
            b1 = int(sim.neighbors.builds.numpy()[0])
            row = dict(length=length, particles=model.particle_count, mode=mode, rep=rep,
                       build_threads=sim.neighbors.build_threads, ms_per_step=seconds / 400 * 1e3, builds=b1 - b0)
            rows.append(row)
            print(json.dumps(row), flush=True)
    json.dump(rows, open(out, "w"))
