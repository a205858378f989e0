"""What grains entering and leaving cost a kiln's step: the same simulation stepped with its
inflows and outflows (a pass every ``flows.interval`` steps) and without, in paired rounds.

    python tools/flow_cost.py [scenes/rotary_kiln.toml] [--set KEY=VALUE ...] [--device cuda]
        [--warm 2000] [--steps 2000] [--rounds 5] [--out DIR]

The scene's grains settle and the kiln turns for ``--warm`` steps with its feed on (the first
inflow starts at once: ``inflows.0.start`` is set to 0), so the bed is mixed and grains go in
and out, then ``--steps`` without (capturing the graphs those spans replay). Then each round times ``--steps`` steps with the flows, then ``--steps`` without them
(``sim.flows = None``: a closed kiln for that span), after the device is synchronised. Every
round's ratio (with / without) and their median go to flow_cost.json with the device, grains
and the passes' own time, also as a share of the ``interval`` steps it comes once in
(``pass_over_interval_steps``: a pass's time over ``interval`` times the median time of a step
without flows, the issue's measure).

This is a physical run (the kiln keeps turning), but the spans without flows feed and discharge
nothing: the hold-up is not that of a continuous kiln while they run. The graphs of both kinds
of span are the same: a pass happens between replays, and only the count on the device changes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import warp as wp

from warpdem.engine.device import describe_device
from warpdem.run.scene_runs import _simulation
from warpdem.scene.file import load_scene

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "rotary_kiln.toml"


def timed(sim, steps: int) -> float:
    wp.synchronize_device(sim.device)
    start = time.perf_counter()
    sim.step(steps)
    wp.synchronize_device(sim.device)
    return time.perf_counter() - start


PARTS = (("Population", "mark"), ("Population", "marked"), ("Population", "remove_marked"),
         ("ParticleSorter", "fill_holes"), ("Population", "blocked"), ("Population", "insert"),
         ("Population", "resize"), ("Inflow", "due"), ("Inflow", "sample"))
"""The parts of a pass ``--parts`` times (class, method), nested ones counted in their callers too."""


def _time_parts(sim) -> dict:
    """Wrap the parts of a pass (``PARTS``) of this simulation's objects so that each is timed
    between two synchronisations; (calls, seconds) by name, counted from the timed rounds on."""
    times: dict = {}
    owners = dict(Population=[sim.population], ParticleSorter=[sim.sorter], Inflow=list(sim.flows.inflows))
    for cls, name in PARTS:
        for owner in owners[cls]:
            setattr(owner, name, synchronised(getattr(owner, name), sim.device, times, f"{cls}.{name}"))
    return times


def synchronised(method, device, times: dict, key: str):
    """``method`` timed between two synchronisations of the device: (calls, seconds) in
    ``times[key]``."""
    def timed(*args, **kwargs):
        wp.synchronize_device(device)
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            wp.synchronize_device(device)
            calls, seconds = times.get(key, (0, 0.0))
            times[key] = (calls + 1, seconds + time.perf_counter() - start)

    return timed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(DEFAULT_SCENE))
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--warm", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default="flow_cost")
    parser.add_argument("--profile", action="store_true", help="cProfile the passes of the timed rounds (profile.txt)")
    parser.add_argument("--parts", action="store_true",
                        help="time the parts of a pass, each between two synchronisations (parts in the JSON; the "
                             "added waits make the passes slower: time them without it)")
    args = parser.parse_args(argv)
    scene = load_scene(args.scene, overrides=["inflows.0.start=0.0", *args.overrides])
    started = time.perf_counter()
    sim = _simulation(scene, args.device)
    built = time.perf_counter() - started
    if scene.drum is not None:
        for wall in scene.drum.rotating_walls:
            sim.set_wall_motion(wall, angular_velocity=scene.drum.spec.axis * scene.drum.spec.angular_speed)
    flows = sim.flows
    pass_times: dict = {}
    # (each pass timed between two synchronisations: the benchmark's only)
    timed_apply = flows.apply = synchronised(flows.apply, sim.device, pass_times, "pass")
    parts = _time_parts(sim) if args.parts else {}
    profiler = None
    if args.profile:
        import cProfile

        profiler = cProfile.Profile()

        def profiled_apply(simulation):
            profiler.enable()
            try:
                timed_apply(simulation)
            finally:
                profiler.disable()

        flows.apply = profiled_apply
    sim.step(args.warm)
    sim.flows = None
    sim.step(args.steps)  # (the spans without flows replay graphs of their own length: captured here)
    sim.flows = flows
    pass_times.clear()
    parts.clear()
    passes_before = sim.population.inserted + sim.population.removed
    rows = []
    for k in range(args.rounds):
        sim.flows = flows
        before = sim.population.inserted + sim.population.removed
        with_flows = timed(sim, args.steps)
        moved = sim.population.inserted + sim.population.removed - before
        sim.flows = None
        without = timed(sim, args.steps)
        rows.append(dict(with_flows=with_flows, without=without, ratio=with_flows / without,
                         grains=sim.particle_count, moved=moved))
        print(f"round {k + 1}: {1e3 * with_flows / args.steps:.4g} ms/step with flows, "
              f"{1e3 * without / args.steps:.4g} without, ratio {with_flows / without:.4f} "
              f"({sim.particle_count} grains)", file=sys.stderr, flush=True)
    sim.flows = flows
    passes = dict(zip(("count", "seconds"), pass_times.get("pass", (0, 0.0))))
    report = dict(scene=args.scene, overrides=args.overrides, device=describe_device(sim.device),
                  grains=sim.particle_count, capacity=sim.state.capacity, steps_per_round=args.steps,
                  pass_interval=flows.interval, graphs=sim.use_graph, layout_changes=sim.population.layout,
                  grains_moved=sim.population.inserted + sim.population.removed - passes_before,
                  median_ratio=statistics.median(r["ratio"] for r in rows), rounds=rows, build_seconds=built,
                  passes=passes["count"], seconds_per_pass=passes["seconds"] / max(1, passes["count"]),
                  pass_share_of_flow_steps=passes["seconds"] / sum(r["with_flows"] for r in rows),
                  pass_over_interval_steps=passes["seconds"] / max(1, passes["count"]) / (
                      flows.interval * statistics.median(r["without"] for r in rows) / args.steps),
                  books=flows.books(sim),
                  parts={name: dict(calls=calls, ms_per_call=1e3 * seconds / max(1, calls),
                                    ms_per_pass=1e3 * seconds / max(1, passes["count"]))
                         for name, (calls, seconds) in parts.items()})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flow_cost.json").write_text(json.dumps(report, indent=2) + "\n")
    if profiler is not None:
        import io
        import pstats

        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(40)
        (out / "profile.txt").write_text(text.getvalue())
    print(json.dumps({k: report[k] for k in ("device", "grains", "median_ratio", "grains_moved", "seconds_per_pass",
                                             "pass_over_interval_steps")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
