"""The plan on paper for runs of 1e9-1e10 grains over many GPUs (docs/scaling-out.md).

    python tools/scaling_plan.py [--out docs/scaling-out-plan.md]

From single-GPU measurements (docs/performance.md) and the slab decomposition's geometry
(``warpdem.engine.decomposition``): for a rotary kiln of 4 m bore at 12 % fill, the grains per
metre of kiln for a grain size, the kiln length N grains take, and on G GPUs the grains and
memory per GPU, the slab thickness T, the halo fraction 2h/T (h the list reach 2 R + skin),
the ghost traffic per step and its time host-staged over PCIe and MPI or over NVLink, against
the step's own time: the weak-scaling efficiency step / (step + exchange) with no overlap of
the exchange and the interior contacts (the bound to beat). Estimates, not measurements.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpdem.io.files import write_atomic  # noqa: E402

BYTES_PER_GRAIN = 413.0
"""Device memory per grain with its history, lists, grid and Gear rows (docs/performance.md:
412.7 B since the float64 centres and velocities)."""
SECONDS_PER_GRAIN_STEP = 118.8e-3 / 200_020_000
"""The 2e8-grain drum on one H100, 118.8 ms per step (docs/performance.md; time per step ~N^0.96
from 1M up, so this is the large-N rate)."""
GPU_BYTES = 80e9 - 2.0e9
"""An H100 80GB's usable memory: 85.5e9 B less the CUDA context and pool slack seen at 2e8 grains."""
GHOST_BYTES = 24 + 24 + 24
"""A ghost's exchanged state per step: centre, velocity, spin (float64 vec3 each, the contact
law's inputs; the orientation is not read by the contact law)."""
LINKS = {  # bytes/s one way, s latency of one exchange (four copies and the messages)
    "PCIe + MPI (host-staged)": (20e9, 100e-6),
    "NVLink (NCCL)": (200e9, 30e-6),
}
FILL, PACKING, BORE, SKIN_FRACTION = 0.12, 0.60, 4.0, 0.2


def grains_per_metre(diameter: float) -> float:
    bed = FILL * math.pi * BORE**2 / 4.0 * PACKING
    return bed / (math.pi / 6.0 * diameter**3)


def plan_rows(cases, gpus) -> list[dict]:
    rows = []
    for case in cases:
        grains, diameter = case[:2]
        per_metre = case[2] if len(case) > 2 else grains_per_metre(diameter)
        length = grains / per_metre
        reach = (2.0 + SKIN_FRACTION) * diameter / 2.0
        for g in gpus:
            thickness = length / g
            halo = 2.0 * reach / thickness
            per_gpu = grains / g
            memory = per_gpu * (1.0 + halo) * BYTES_PER_GRAIN
            step = per_gpu * SECONDS_PER_GRAIN_STEP
            traffic = per_gpu * halo * GHOST_BYTES  # received per step (as much sent)
            exchange = {name: latency + 2.0 * traffic / bandwidth for name, (bandwidth, latency) in LINKS.items()}
            rows.append(dict(grains=grains, diameter=diameter, length=length, gpus=g, per_gpu=per_gpu,
                             memory=memory, fits=memory <= GPU_BYTES, thickness=thickness, halo=halo, step=step,
                             traffic=traffic, exchange=exchange,
                             efficiency={k: step / (step + t) for k, t in exchange.items()}))
    return rows


def table(rows) -> str:
    names = list(LINKS)
    head = ("| grains | grain | kiln length | GPUs | grains per GPU | memory per GPU | fits 80 GB | slab T | 2h/T | "
            "ghost MB per step | step (est.) | " + " | ".join(f"exchange, {n}" for n in names) + " | "
            + " | ".join(f"efficiency, {n}" for n in names) + " |")
    lines = [head, "|" + "---|" * (11 + 2 * len(names))]
    for r in rows:
        lines.append(
            f"| {r['grains']:.0e} | {1e3 * r['diameter']:g} mm | {r['length']:.3g} m | {r['gpus']} | "
            f"{r['per_gpu']:.3g} | {r['memory'] / 1e9:.1f} GB | {'yes' if r['fits'] else 'no'} | "
            f"{r['thickness']:.2f} m | {100 * r['halo']:.2f} % | {r['traffic'] / 1e6:.2f} | {1e3 * r['step']:.1f} ms | "
            + " | ".join(f"{1e3 * r['exchange'][n]:.2f} ms" for n in names) + " | "
            + " | ".join(f"{100 * r['efficiency'][n]:.1f} %" for n in names) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/scaling_plan.md")
    args = parser.parse_args(argv)
    rows = plan_rows([(1e9, 0.005), (1e10, 0.0025)], (8, 16, 32, 64))
    # the weak-scaling point: one interior slab of 1e7 grains of 4 mm, both faces exchanged, in
    # the kiln and in the reference drum of docs/performance.md (radius 0.1 m: 1,000,100 grains
    # in 5.08 m)
    weak = [dict(r, gpus="1 of many") for r in plan_rows([(1e7, 0.004), (1e7, 0.004, 1_000_100 / 5.08)], (1,))]
    text = ("Kiln of 4 m bore, 12 % fill, 60 % packing; constants in tools/scaling_plan.py.\n\n" + table(rows)
            + "\nOne interior slab of 1e7 grains of 4 mm (the weak-scaling point), in that kiln and in the "
              "reference drum (radius 0.1 m, second row):\n\n" + table(weak))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, text.encode())
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
