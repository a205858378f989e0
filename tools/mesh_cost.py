"""What a lifter mesh costs a drum's step: the same drum with its lifters and without, in
alternating rounds of one invocation.

    python tools/mesh_cost.py [scenes/flighted_drum.toml] [--set KEY=VALUE ...] [--device cuda]
        [--compare lifters|wall] [--segments 1] [--facets 200] [--settle 3000] [--warm 2000]
        [--steps 2000] [--rounds 5] [--out DIR]

Both drums come from one scene file: as given (``[drum] lifters``, with ``--segments`` triangles
along the axis per lifter face, for a mesh of many triangles), and with the lifters removed.
Each settles ``--settle`` steps with the drum at rest, then turns ``--warm`` steps (a physical
run: the flighted drum lifts and showers its bed, the plain one rolls it), then each round times
``--steps`` steps of one, then of the other, after the device is synchronised. The ratio of the
step times (with / without) per round, and their median, go to mesh_cost.json with the device,
grains, triangles, list builds per step and mesh contacts per grain of each drum.

What the ratio holds: the mesh's own work (the near marks at each list build, the contact kernel
for the grains near a lifter) and the different flow a flighted drum has (showering grains move
faster: more list builds; fewer placement cells: a few grains fewer). Both drums are physical runs.
The mesh's own work is also timed alone (``mesh_kernels``: each kernel launched by itself on the
flighted drum's state after the rounds, the marks over the steps between list builds) and given as
a share of the flighted drum's step: what the mesh costs at the same flow.

``--compare wall`` measures the mesh at the same flow instead: both drums without lifters, one
with its wall a turning mesh (``drum.wall = "mesh"``: a tube of ``--facets`` facets in
``--segments`` rings along the axis), the other the analytic cylinder. Every grain touching the
wall is then near the mesh (many more than near lifters), and the flows differ only by the facets.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import timed_steps  # noqa: E402  (tools/timing.py)
from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.run.scene_runs import _simulation  # noqa: E402
from warpdem.scene.file import load_scene, scene_from_table  # noqa: E402

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "flighted_drum.toml"


def prepared(scene, device, settle: int, warm: int):
    """The scene's simulation settled with the drum at rest, then turning ``warm`` steps."""
    sim = _simulation(scene, device)
    sim.step(settle)
    for wall in scene.drum.rotating_walls:
        sim.set_wall_motion(wall, angular_velocity=scene.drum.spec.axis * scene.drum.spec.angular_speed)
    sim.step(warm)
    return sim


def kernel_ms(launch, device, count: int = 50) -> float:
    """ms per call of ``launch``, ``count`` calls captured in a graph and replayed (the way the
    steps run: no Python launch overhead), after one untimed replay."""
    launch()
    with wp.ScopedCapture(device=device) as capture:
        for _ in range(count):
            launch()
    wp.capture_launch(capture.graph)
    wp.synchronize_device(device)
    start = time.perf_counter()
    wp.capture_launch(capture.graph)
    wp.synchronize_device(device)
    return 1e3 * (time.perf_counter() - start) / count


def mesh_kernels(sim, drum: dict) -> dict:
    """The mesh's own kernels on the flighted drum's current state, each launched alone: the
    contact kernel (history left alone: ``store_history`` 0) and the near marks of a list build
    (over the steps between builds), and their share of the flighted drum's step."""
    forces, lists, evaluation, state = sim.forces, sim.neighbors, sim.evaluation, sim.state
    flags = [sim.dt, -1.0, 0, 0]
    contact = kernel_ms(lambda: forces.mesh_wall_contacts(evaluation, state, sim.status, flags, forces._no_totals),
                        sim.device)
    gate = wp.ones(1, dtype=wp.int32, device=sim.device)
    marks = kernel_ms(lambda: lists.mark_near_meshes(gate, evaluation.position, forces.wall_center,
                                                     forces.wall_rotation, sim.status), sim.device)
    per_step = contact + marks / drum["steps_per_list_build"]
    near = int((lists.mesh_near.numpy() != 0).sum())
    return dict(contact_ms=contact, marks_ms_per_build=marks, per_step_ms=per_step,
                share_of_step=per_step / drum["ms_per_step"], near_grains=near)


def builds(sim) -> int:
    return int(sim.neighbors.builds.numpy()[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(DEFAULT_SCENE))
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--compare", choices=("lifters", "wall"), default="lifters",
                        help="lifters: with and without the lifter mesh; wall: a mesh tube against the cylinder")
    parser.add_argument("--segments", type=int, default=1,
                        help="triangles along the axis per lifter face (--compare wall: rings of the tube)")
    parser.add_argument("--facets", type=int, default=200, help="--compare wall: facets of the tube")
    parser.add_argument("--settle", type=int, default=3000)
    parser.add_argument("--warm", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default="mesh_cost")
    args = parser.parse_args(argv)
    scene = load_scene(args.scene, overrides=list(args.overrides))
    if scene.drum is None or (args.compare == "lifters" and scene.drum.spec.lifters is None):
        print(f"{args.scene}: the scene needs a [drum]{' with lifters' if args.compare == 'lifters' else ''}",
              file=sys.stderr)
        return 2
    base_dir, path = Path(args.scene).resolve().parent, Path(args.scene)
    plain_table = copy.deepcopy(scene.table)
    plain_table["drum"].pop("lifters", None)
    if args.compare == "lifters":
        meshed_table = copy.deepcopy(scene.table)
        meshed_table["drum"]["lifters"] = dict(meshed_table["drum"]["lifters"], segments=args.segments)
    else:
        plain_table["drum"]["wall"] = "cylinder"
        meshed_table = copy.deepcopy(plain_table)
        meshed_table["drum"].update(wall="mesh", wall_facets=args.facets, wall_segments=args.segments)
    flighted = scene_from_table(meshed_table, base_dir=base_dir, path=path)
    plain = scene_from_table(plain_table, base_dir=base_dir, path=path)
    meshed, unmeshed = ("lifters", "none") if args.compare == "lifters" else ("mesh_wall", "cylinder")
    sims = {}
    for name, scene in ((meshed, flighted), (unmeshed, plain)):
        started = time.perf_counter()
        sims[name] = prepared(scene, args.device, args.settle, args.warm)
        print(f"{name}: {sims[name].particle_count} grains ready in {time.perf_counter() - started:.1f} s",
              file=sys.stderr, flush=True)
    rows = []
    counted = {name: builds(sim) for name, sim in sims.items()}
    for k in range(args.rounds):
        row = {name: timed_steps(sim, 0, args.steps) for name, sim in sims.items()}
        row["ratio"] = row[meshed] / row[unmeshed]
        rows.append(row)
        print(f"round {k + 1}: {1e3 * row[meshed] / args.steps:.4g} ms/step {meshed}, "
              f"{1e3 * row[unmeshed] / args.steps:.4g} {unmeshed}, ratio {row['ratio']:.4f}", file=sys.stderr, flush=True)
    steps = args.steps * args.rounds
    drums = {}
    for name, sim in sims.items():
        seconds = statistics.median(r[name] for r in rows) / args.steps
        lists = sim.neighbors
        mesh_contacts = int((lists.mesh_feature.numpy() >= 0).sum()) if lists.mesh_feature.shape[0] else 0
        drums[name] = dict(grains=sim.particle_count, ms_per_step=1e3 * seconds,
                           particle_steps_per_second=sim.particle_count / seconds,
                           steps_per_list_build=steps / max(1, builds(sim) - counted[name]),
                           mesh_contacts_per_grain=mesh_contacts / sim.particle_count,
                           triangles=sim.model.meshes.triangle_count)
    mesh_own = mesh_kernels(sims[meshed], drums[meshed])
    per_particle = [(r[meshed] / drums[meshed]["grains"]) / (r[unmeshed] / drums[unmeshed]["grains"]) for r in rows]
    report = dict(scene=args.scene, overrides=args.overrides, device=describe_device(sims[unmeshed].device),
                  compare=args.compare, segments=args.segments, facets=args.facets if args.compare == "wall" else None, steps_per_round=args.steps, settle=args.settle, warm=args.warm,
                  drums=drums, mesh_kernels=mesh_own, median_ratio=statistics.median(r["ratio"] for r in rows),
                  median_ratio_per_particle_step=statistics.median(per_particle), rounds=rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mesh_cost.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(dict(device=report["device"], median_ratio=report["median_ratio"],
                          per_particle_step=report["median_ratio_per_particle_step"],
                          triangles=drums[meshed]["triangles"], grains=drums[meshed]["grains"],
                          mesh_share_of_step=mesh_own["share_of_step"],
                          **{f"{n}_ms": round(d["ms_per_step"], 4) for n, d in drums.items()})))
    return 0


if __name__ == "__main__":
    sys.exit(main())
