"""The CPU kiln on one process against MPI ranks: ms per step with its flows passes, alternating rounds.

    python tools/ranks_kiln.py [--steps 3000] [--warmup 1000] [--rounds 3] [--out runs/ranks_kiln]

scenes/rotary_kiln.toml (its own time step), fed from the start and turning from the start: the
fill falls onto the lining while the chute feeds and the open end discharges, every 100 steps
a flows pass (``warpdem.engine.flows``). Each code runs in a process (or two ranks) of its own,
alternating over the rounds, ``--warmup`` steps untimed, then ``--steps`` timed:
``plain`` (one Simulation as ``warpdem run`` makes it, the reorder off), ``1 rank`` and
``2 ranks`` (``DistributedSimulation``, ``mpiexec -n 2``), each of those two with the flows
passes in place (``flows_in_place``: grains removed and inserted in each rank's Simulation) and
with a rebuild of every rank's Simulation at each pass (``rebuild``). Reported: the median ms
per step of each code, the time its passes took, the halo rebuilds, the exchange's share, and
the ratios against ``plain``; the grains' final state of 1 and 2 ranks compared (bitwise on
the CPU with the cuts fixed). The timed steps are a physical run (the bed forming under a
turning drum, not its steady state). Needs mpi4py and mpiexec (``.[mpi]``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CODES = ("plain", "1 rank", "1 rank, rebuild", "2 ranks", "2 ranks, rebuild")


def kiln():
    from warpdem.scene.file import load_scene

    return load_scene(ROOT / "scenes" / "rotary_kiln.toml", overrides=["inflows.0.start=0.0",
                                                                         'simulation.device="cpu"'])


def worker(args) -> int:
    """One code's timing (``--code``), its numbers into ``--result`` (rank 0)."""
    from warpdem.run.ranks import _auto_dt
    from warpdem.run.runner import turn_drum

    scene = kiln()
    options = {k: v for k, v in scene.settings.simulation_options().items() if k not in ("dt", "sort_interval")}
    options["dt"] = _auto_dt(scene, options)
    timers = {"passes": 0.0, "exchange": 0.0}
    if args.code == "plain":
        from warpdem.engine.simulation import Simulation
        from warpdem.run.scene_runs import model_for

        sim = Simulation(model_for(scene, "cpu"), sort_interval=0, **options)
        rank = 0
        apply = sim.flows.apply

        def timed_apply(s):
            start = time.perf_counter()
            apply(s)
            timers["passes"] += time.perf_counter() - start

        sim.flows.apply = timed_apply
    else:
        from mpi4py import MPI

        from warpdem.engine.distributed import DistributedSimulation

        comm = MPI.COMM_WORLD
        rank = comm.Get_rank()
        DistributedSimulation.flows_in_place = "rebuild" not in args.code
        sim = DistributedSimulation(scene.builder, comm, axis=scene.drum.spec.axis, device="cpu",
                                    balance_threshold=None, **options)
        for name in ("_flows_pass", "_exchange"):
            method = getattr(sim, name)

            def timed(*a, _method=method, _key="passes" if name == "_flows_pass" else "exchange"):
                start = time.perf_counter()
                result = _method(*a)
                timers[_key] += time.perf_counter() - start
                return result

            setattr(sim, name, timed)
    turn_drum(sim, scene.drum, True)
    sim.step(args.warmup)
    timers.update(passes=0.0, exchange=0.0)
    refreshes = getattr(sim, "refreshes", 0)
    start = time.perf_counter()
    sim.step(args.steps)
    seconds = time.perf_counter() - start
    state = sim.gather_state() if args.code != "plain" else None
    if rank == 0:
        result = dict(code=args.code, ms_per_step=1e3 * seconds / args.steps, pass_ms_per_step=1e3 * timers["passes"] / args.steps,
                      exchange_ms_per_step=1e3 * timers["exchange"] / args.steps,
                      halo_rebuilds=getattr(sim, "refreshes", 0) - refreshes,
                      grains=int(sim.global_count if args.code != "plain" else sim.state.particle_count))
        Path(args.result).write_text(json.dumps(result))
        if state is not None:
            np.savez(Path(args.result).with_suffix(".npz"), **state)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default="runs/ranks_kiln")
    parser.add_argument("--code", choices=CODES, help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.code is not None:
        return worker(args)
    from warpdem.engine.halo import find_mpiexec

    launcher = find_mpiexec()
    if launcher is None:
        raise SystemExit("ranks_kiln: needs mpi4py and an mpiexec (pip install -e '.[mpi]')")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, list] = {code: [] for code in CODES}
    with tempfile.TemporaryDirectory() as scratch:
        for round_ in range(args.rounds):
            for code in CODES:
                result = Path(scratch) / f"{code.replace(' ', '_').replace(',', '')}_{round_}.json"
                command = [sys.executable, __file__, "--code", code, "--result", str(result), "--steps",
                           str(args.steps), "--warmup", str(args.warmup)]
                if code.startswith("2 ranks"):
                    command = [launcher, "-n", "2", *command]
                elif code != "plain":
                    command = [launcher, "-n", "1", *command]
                done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
                if done.returncode != 0:
                    raise SystemExit(f"ranks_kiln: {code} failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}")
                results[code].append(json.loads(result.read_text()))
                print(f"round {round_ + 1}/{args.rounds} {code}: {results[code][-1]['ms_per_step']:.3f} ms/step",
                      flush=True)
        states = {code: dict(np.load(Path(scratch) / f"{code.replace(' ', '_').replace(',', '')}_0.npz"))
                  for code in CODES if code != "plain"}
    same = {f"{a} == {b}": all(np.array_equal(states[a][k], states[b][k]) for k in ("ids", "position", "velocity"))
            for a, b in (("1 rank", "2 ranks"), ("1 rank, rebuild", "2 ranks, rebuild"))}
    table = {}
    for code, rows in results.items():
        table[code] = {key: statistics.median(r[key] for r in rows)
                       for key in ("ms_per_step", "pass_ms_per_step", "exchange_ms_per_step", "halo_rebuilds")}
        table[code]["grains_at_end"] = rows[0]["grains"]
    plain = table["plain"]["ms_per_step"]
    for code in CODES:
        table[code]["speed_over_plain"] = plain / table[code]["ms_per_step"]
    report = dict(scene="scenes/rotary_kiln.toml (fed and turning from t = 0)", steps=args.steps, warmup=args.warmup,
                  rounds=args.rounds, device="cpu", medians=table, rounds_ms=
                  {code: [r["ms_per_step"] for r in rows] for code, rows in results.items()}, bitwise=same)
    from warpdem.io.files import write_json

    write_json(out / "ranks_kiln.json", report)
    for code, row in table.items():
        print(f"{code:>17}: {row['ms_per_step']:.3f} ms/step ({row['speed_over_plain']:.2f}x plain), passes "
              f"{row['pass_ms_per_step']:.3f} ms/step, exchange {row['exchange_ms_per_step']:.3f} ms/step, "
              f"{row['halo_rebuilds']:g} halo rebuilds, {row['grains_at_end']} grains")
    print("bitwise:", same)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
