"""ParaView output at scale: write time and size of one frame of N grains with each library.

    python tools/vtk_benchmark.py --particles 1000000 --repeat 3 --out docs/measurements/vtk

Candidates (all write what ParaView reads in one go; same arrays as ``warpdem.io.vtk``: float64
points, radius, velocity, angular_velocity, orientation, species, material, id, contacts):

* ``vtk-lz4``: the vtk package's vtkXMLPolyDataWriter, .vtp, raw binary appended, LZ4 (what
  warpdem uses: ``warpdem.io.vtk.VtkSeriesFile``, timed through it, atomic rename included);
* ``vtk-zlib``: the same with zlib (level 5, vtk's default);
* ``meshio``: meshio's VTU writer (PolyData it does not write), binary, zlib;
* ``pyevtk``: pyevtk's ``pointsToVTK`` (.vtu), raw binary, uncompressed (it has no compression).

The grains are a random bed (positions in a 1 m box, float64 state-like arrays): compression
ratios depend on the data, so this is a bed's worst case (no order in the positions). The
median of ``--repeat`` writes per library is reported with the file size, in JSON and as a
table; times are wall-clock on this machine, one core.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def grains(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return dict(position=rng.random((n, 3)), velocity=rng.normal(size=(n, 3)) * 0.1,
                angular_velocity=rng.normal(size=(n, 3)) * 10.0, orientation=(q / np.linalg.norm(q, axis=1)[:, None]
                                                                              ).astype(np.float32),
                radius=np.full(n, 0.002, np.float32), material=rng.integers(0, 2, n).astype(np.int32),
                id=np.arange(n, dtype=np.int32), species=rng.integers(0, 2, n).astype(np.int32),
                contacts=rng.integers(0, 12, n).astype(np.int32))


class _Model:
    """The few Model attributes ``VtkSeriesFile`` reads."""

    def __init__(self, state):
        self.initial = dict(position=state["position"])
        self.max_particle_radius, self.particle_count = 0.002, len(state["id"])
        self.drum, self.walls = None, []


def write_vtk(folder: Path, state: dict, compressor: str = "lz4") -> Path:
    from warpdem.io.vtk import VtkSeriesFile

    series = VtkSeriesFile(folder / "t.pvd", _Model(state), compressor=compressor)
    series.append(0.0, state, state["contacts"], (np.zeros((0, 3)), np.zeros((0, 4))), None)
    return folder / "vtk" / "grains_000000.vtp"


def write_vtk_zlib(folder: Path, state: dict) -> Path:
    return write_vtk(folder, state, compressor="zlib")


def write_meshio(folder: Path, state: dict) -> Path:
    import meshio

    n = len(state["id"])
    data = {k: state[k] for k in ("radius", "velocity", "angular_velocity", "orientation", "species", "material", "id",
                                  "contacts")}
    mesh = meshio.Mesh(state["position"], [("vertex", np.arange(n).reshape(-1, 1))], point_data=data)
    path = folder / "grains.vtu"
    meshio.write(path, mesh, binary=True, compression="zlib")
    return path


def write_pyevtk(folder: Path, state: dict) -> Path:
    from pyevtk.hl import pointsToVTK

    x = np.ascontiguousarray(state["position"])
    data = {k: np.ascontiguousarray(state[k]) for k in ("radius", "species", "material", "id", "contacts")}
    for k in ("velocity", "angular_velocity"):
        data[k] = tuple(np.ascontiguousarray(state[k][:, c]) for c in range(3))
    base = folder / "grains"
    pointsToVTK(str(base), np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(x[:, 1]),
                np.ascontiguousarray(x[:, 2]), data=data)
    return base.with_suffix(".vtu")


WRITERS = {"vtk-lz4": write_vtk, "vtk-zlib": write_vtk_zlib, "meshio": write_meshio, "pyevtk": write_pyevtk}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    state = grains(args.particles)
    results = {}
    for write in WRITERS.values():  # (imports and first calls outside the clock)
        with tempfile.TemporaryDirectory() as folder:
            write(Path(folder), grains(1000))
    for name, write in WRITERS.items():
        times = []
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as folder:
                start = time.perf_counter()
                path = write(Path(folder), state)
                times.append(time.perf_counter() - start)
                size = path.stat().st_size
        results[name] = dict(seconds=statistics.median(times), all_seconds=times, bytes=size,
                             bytes_per_grain=size / args.particles)
        print(f"{name:7s} {statistics.median(times):7.3f} s  {size / 2**20:8.1f} MiB  "
              f"({size / args.particles:.1f} B/grain)", flush=True)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "vtk_benchmark.json").write_text(json.dumps(dict(particles=args.particles, results=results),
                                                                indent=2) + "\n")


if __name__ == "__main__":
    main()
