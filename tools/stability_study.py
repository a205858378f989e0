"""Stability study: how much faster than a single contact a settled bed's modes are, measured.

    python tools/stability_study.py [--beds box,bidisperse,drum] [--quick] [--out runs/stability_study]

Beds (settled with velocity Verlet at 40 steps per contact, then linearised with every touching
contact sticking: ``warpdem.analysis.bed_stability``): ``box``, about 300 grains of 4 mm in a box of five
planes; ``bidisperse``, about 500 grains of 2 and 4 mm in equal numbers in a wider box;
``drum``, the drum issue 18 set up as LAMMPS users do (R = 0.1 m, 4 mm glass, k_n = 1000 N/m, a
smooth cylinder, a periodic slice of about 4,300 grains, settled for 1.2 s); ``fcc``, a perfect
face-centred cubic crystal of 108 grains with periodic faces, every neighbour touching
(coordination 12: the densest packing, not a granular bed).

For each bed, integrator and contact law (restitution e, k_t/k_n, gamma_t/gamma_n; the bed's
geometry kept) the largest dt at which the bed's linear step map does not grow (power
iteration, 9 geometric bisections: 0.5 % apart) and ``c``, the mass divisor at which
``warpdem.engine.stability``'s equivalent contact (one contact of mass m_eff / c) gives that same dt:
what ``PACKING_FACTOR`` must cover. Writes stability_study.csv and .json, and stability_study.png
(c per case and bed). ``--quick-beds drum,fcc`` runs only the 4 quick cases on those beds (the
drum's take 5-15 minutes each); ``--include CSV`` reports an earlier run's rows with this one's.
Progress goes to stderr. About 25 minutes for the box and bidisperse beds
over the full grid on one CPU core; --quick: 4 cases on the box bed (about 3 minutes).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np


from warpdem import SceneBuilder, Simulation  # noqa: E402
from warpdem.engine import stability  # noqa: E402
from warpdem.analysis.bed_stability import BedNetwork  # noqa: E402
from warpdem.io.files import write_csv, write_json  # noqa: E402
from warpdem.scene.materials import damping_ratio_from_restitution  # noqa: E402

COLUMNS = ("bed", "grains", "contacts", "coordination", "integrator", "restitution", "k_t_ratio", "damping_ratio",
           "bed_dt", "contact_dt", "c", "seconds")
GRID = dict(restitution=(0.3, 0.5, 0.9), k_t_ratio=(2.0 / 7.0, 1.0), damping_ratio=(0.0, 0.5, 1.0))
QUICK = [(0.5, 2.0 / 7.0, 0.0), (0.5, 2.0 / 7.0, 0.5), (0.3, 1.0, 1.0), (0.9, 2.0 / 7.0, 0.5)]
G = 9.81
RADIUS, DENSITY, STIFFNESS = 0.002, 2500.0, 1000.0


@dataclass(frozen=True)
class Kind:
    """A contact kind for ``warpdem.engine.stability`` (the fields ``timestep.ContactTime`` has)."""

    stiffness: float
    effective_mass: float
    normal_damping: float
    tangential_stiffness: float
    tangential_damping: float


def add_box(builder, half: float) -> None:
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "glass")
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            point, normal = np.zeros(3), np.zeros(3)
            point[axis], normal[axis] = -sign * half, sign
            builder.add_plane(point, normal, "glass")


def box_bed(side: int, layers: int, bidisperse: bool, seed: int = 1) -> Simulation:
    rng = np.random.default_rng(seed)
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("glass", density=DENSITY, normal_stiffness=STIFFNESS, restitution=0.5, friction=0.5)
    pitch = 2.2 * RADIUS
    grid = np.stack(np.meshgrid(*(np.arange(side),) * 2, np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    points = (grid - [side / 2 - 0.5, side / 2 - 0.5, 0.0]) * pitch + [0.0, 0.0, 1.2 * RADIUS]
    points += rng.uniform(-0.05, 0.05, points.shape) * RADIUS
    velocities = rng.normal(scale=0.05, size=points.shape)
    small = rng.random(len(points)) < 0.5 if bidisperse else np.zeros(len(points), dtype=bool)
    if small.any():
        b.add_particles("glass", 0.5 * RADIUS, points[small], velocities=velocities[small])
    b.add_particles("glass", RADIUS, points[~small], velocities=velocities[~small])
    add_box(b, 0.5 * side * pitch + 0.5 * RADIUS)
    sim = Simulation(b.finalize("cpu"), integrator="verlet", min_steps_per_contact=40)
    sim.step(int(1.0 / sim.dt))
    return sim


def drum_bed() -> Simulation:
    from warpdem.run.scene_runs import model_for, simulation_for
    from warpdem.scene.file import load_scene

    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "lammps_drum.toml",
                       ['simulation.integrator="verlet"', "simulation.dt=2e-5", 'simulation.device="cpu"'])
    sim = simulation_for(scene, model_for(scene, "cpu"))
    sim.step(int(1.2 / sim.dt))
    return sim


def fcc_network(cells: int = 3) -> BedNetwork:
    """A periodic FCC crystal of 4 cells^3 grains, every nearest neighbour touching."""
    a = 2.0 * RADIUS * math.sqrt(2.0)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    sites = np.array([(np.array(c) + b) * a for c in itertools.product(range(cells), repeat=3) for b in basis])
    period = cells * a
    i, j, normal = [], [], []
    for p in range(len(sites)):
        d = sites[p] - sites
        d -= np.round(d / period) * period
        distance = np.linalg.norm(d, axis=1)
        for q in np.flatnonzero((distance > 0) & (distance < 2.0 * RADIUS * 1.01)):
            if q > p:
                i.append(p), j.append(q), normal.append(d[q] / distance[q])
    count, mass = len(i), DENSITY * 4.0 / 3.0 * math.pi * RADIUS**3
    full = np.full(count, 1.0)
    return BedNetwork(i=np.array(i), j=np.array(j), normal=np.array(normal), arm_i=RADIUS * full,
                      arm_j=RADIUS * full, k_n=STIFFNESS * full, k_t=STIFFNESS * full, c_n=full, c_t=full,
                      mass=np.full(len(sites), mass), inertia=np.full(len(sites), 0.4 * mass * RADIUS**2))


def effective_masses(network: BedNetwork) -> np.ndarray:
    """m_eff of each contact, kg (a wall's partner has infinite mass: m_eff = m_i)."""
    m_i = network.mass[network.i]
    m_j = np.where(network.j >= 0, network.mass[np.maximum(network.j, 0)], np.inf)
    return m_i / (1.0 + m_i / m_j)


def with_law(network: BedNetwork, restitution: float, k_t_ratio: float, damping_ratio: float) -> BedNetwork:
    """The bed's geometry with another contact law: c_n from the restitution and each contact's
    m_eff, k_t = ratio k_n, c_t = ratio c_n."""
    m_eff = effective_masses(network)
    c_n = 2.0 * damping_ratio_from_restitution(restitution) * np.sqrt(network.k_n * m_eff)
    return replace(network, k_t=k_t_ratio * network.k_n, c_n=c_n, c_t=damping_ratio * c_n)


def contact_kinds(network: BedNetwork) -> list[Kind]:
    m_eff = effective_masses(network)
    rows = np.stack([network.k_n, m_eff, network.c_n / m_eff, network.k_t, network.c_t / m_eff], axis=1)
    return [Kind(*row) for row in np.unique(np.round(rows, 12), axis=0)]


def equivalent_c(integrator: str, kinds: list[Kind], bed_dt: float) -> float:
    """The mass divisor c at which the scene's contact kinds, as warpdem.engine.stability's equivalent
    contact, are first unstable at the bed's own limit."""
    def limit(c):
        return min(stability.largest_stable_dt(integrator, kind, 1.0, packing=c) for kind in kinds)
    low, high = 1.0, 16.0
    for _ in range(40):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if limit(middle) > bed_dt else (low, middle)
    return 0.5 * (low + high)


def study(name: str, network: BedNetwork, cases, integrators, log) -> list[dict]:
    rows = []
    grains, contacts = network.count, len(network.i)
    coordination = (2.0 * int((network.j >= 0).sum()) + int((network.j < 0).sum())) / grains
    for integrator in integrators:
        for restitution, k_t_ratio, damping_ratio in cases:
            start = time.perf_counter()
            law = with_law(network, restitution, k_t_ratio, damping_ratio)
            kinds = contact_kinds(law)
            contact_dt = min(stability.largest_stable_dt(integrator, kind, 1.0) for kind in kinds)
            bed_dt = law.largest_stable_dt(integrator, contact_dt, lower=contact_dt / 16.0)
            row = dict(bed=name, grains=grains, contacts=contacts, coordination=coordination, integrator=integrator,
                       restitution=restitution, k_t_ratio=k_t_ratio, damping_ratio=damping_ratio, bed_dt=bed_dt,
                       contact_dt=contact_dt, c=equivalent_c(integrator, kinds, bed_dt),
                       seconds=time.perf_counter() - start)
            rows.append(row)
            log(f"{name} {integrator} e={restitution} k_t/k_n={k_t_ratio:.3f} gamma_t/gamma_n={damping_ratio}: "
                f"c = {row['c']:.2f} ({row['seconds']:.0f} s)")
    return rows


def plot(rows: list[dict], path: Path) -> None:
    from warpdem.io.plots import pyplot, save_figure

    plt = pyplot()
    figure, axes = plt.subplots(figsize=(9, 4.5))
    beds = sorted({r["bed"] for r in rows})
    labels = sorted({(r["integrator"], r["restitution"], r["k_t_ratio"], r["damping_ratio"]) for r in rows})
    for k, bed in enumerate(beds):
        xs = [labels.index((r["integrator"], r["restitution"], r["k_t_ratio"], r["damping_ratio"])) for r in rows
              if r["bed"] == bed]
        axes.plot(xs, [r["c"] for r in rows if r["bed"] == bed], "o", label=bed)
    axes.axhline(stability.PACKING_FACTOR, color="0.3", linestyle="--", label=f"PACKING_FACTOR = {stability.PACKING_FACTOR:g}")
    axes.set_xticks(range(len(labels)))
    axes.set_xticklabels([f"{i[0]} e{e:g} kt{k:.2f} gt{g:g}" for i, e, k, g in labels], rotation=80, fontsize=7)
    axes.set_ylabel("c: the bed behaves as one contact of mass m_eff / c")
    axes.legend(fontsize=8)
    figure.tight_layout()
    save_figure(figure, path)


def read_rows(path) -> list[dict]:
    """Rows of an earlier run's stability_study.csv (numbers as floats, except the names)."""
    import csv

    with open(path, newline="") as handle:
        return [{k: (v if k in ("bed", "integrator") else float(v)) for k, v in row.items()}
                for row in csv.DictReader(handle)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--beds", default="box,bidisperse", help="comma-separated: box, bidisperse, drum, fcc")
    parser.add_argument("--integrators", default="gear5")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--quick-beds", default="", help="comma-separated beds that run only the 4 quick cases")
    parser.add_argument("--include", default=None, metavar="CSV", help="an earlier run's rows, reported with these")
    parser.add_argument("--out", default="runs/stability_study")
    args = parser.parse_args(argv)
    out = Path(args.out)

    def log(text):
        print(text, file=sys.stderr, flush=True)

    builders = dict(box=lambda: BedNetwork.of(box_bed(7, 6, False)),
                    bidisperse=lambda: BedNetwork.of(box_bed(9, 6, True)), drum=lambda: BedNetwork.of(drum_bed()),
                    fcc=fcc_network)
    full = list(itertools.product(*GRID.values()))
    quick_beds = set(filter(None, args.quick_beds.split(",")))
    rows = read_rows(args.include) if args.include else []
    for name in (["box"] if args.quick else args.beds.split(",")):
        if name not in builders:
            parser.error(f"unknown bed {name!r}: use {', '.join(builders)}")
        log(f"settling and linearising the {name} bed ...")
        cases = QUICK if args.quick or name in quick_beds else full
        rows += study(name, builders[name](), cases, args.integrators.split(","), log)
        write_csv(out / "stability_study.csv", COLUMNS, rows)
    write_json(out / "stability_study.json", dict(packing_factor=stability.PACKING_FACTOR,
                                                   stability_margin=stability.STABILITY_MARGIN, rows=rows,
                                                   largest_c=max(r["c"] for r in rows)))
    plot(rows, out / "stability_study.png")
    log(f"largest c {max(r['c'] for r in rows):.2f} (PACKING_FACTOR {stability.PACKING_FACTOR:g}); outputs in {out}")
    print(json.dumps(dict(largest_c=max(r["c"] for r in rows), cases=len(rows))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
