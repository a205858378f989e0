"""`warpdem run` and `warpdem resume` over MPI ranks (warpdem.run.ranks), against one process.

The drum of scenes/rotating_drum.toml (630 grains) settles and turns a tenth of a revolution
(14,440 steps): on 2 ranks (`mpiexec -n 2 warpdem run --vtk`) and in one process (`warpdem run --vtk`),
then resumed from the 2-rank run's checkpoint at the end of its settle stage on 1 process and on
2 ranks (`--ranks 2`). On this CPU the sums keep one order, so the grains must end bitwise where
the one-process run leaves them.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_decomposition import mpi_launcher

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "stages.1.revolutions=0.1", "--device", "cpu", "--quiet"]


def warpdem(*args, launcher=None, ranks=None, timeout=600):
    command = [sys.executable, "-m", "warpdem", *map(str, args)]
    if launcher is not None:
        command = [launcher, "-n", str(ranks), *command]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)


def rank_states(folder: Path) -> dict:
    """The rank files of a run over ranks, merged in stable-id order."""
    parts = [dict(np.load(f)) for f in sorted((folder / "state").glob("rank-*-of-*.npz"))]
    merged = {key: np.concatenate([p[key] for p in parts]) for key in ("id", "position", "velocity")}
    order = np.argsort(merged["id"], kind="stable")
    return {key: value[order] for key, value in merged.items()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    launcher = mpi_launcher()
    if launcher is None:
        pytest.skip("mpi4py / mpiexec not installed (pip install mpi4py mpich)")
    out = tmp_path_factory.mktemp("ranks_run")
    scene = ROOT / "scenes" / "rotating_drum.toml"
    two = warpdem("run", scene, "--out", out / "two", "--vtk", *SHORT, launcher=launcher, ranks=2)
    assert two.returncode == 0, two.stdout[-3000:] + two.stderr[-3000:]
    one = warpdem("run", scene, "--out", out / "one", "--vtk", *SHORT, "--set", "simulation.usd=false")
    assert one.returncode == 0, one.stdout[-3000:] + one.stderr[-3000:]
    return out, launcher


def test_two_ranks_end_where_one_process_ends(runs):
    out, _ = runs
    one = np.load(out / "one" / "state.npz")
    two = rank_states(out / "two")
    # every grain in exactly one rank's file
    assert np.array_equal(two["id"], np.arange(len(one["id"])))
    for key in ("position", "velocity"):
        assert np.array_equal(two[key], one[key]), key
    summary = json.loads((out / "two" / "summary.json").read_text())
    assert summary["ranks"] == 2 and summary["complete"] and sum(summary["owned_per_rank"]) == len(one["id"])
    assert min(summary["halo_rebuilds_per_rank"]) >= 1  # the grains fell and drifted across the cut
    assert [s["name"] for s in summary["stages"]] == ["settle", "rotate"]


def test_the_paraview_series_of_two_ranks_is_the_one_process_series(runs):
    # Each rank writes its own grains' piece of every frame (no gather); merged by id, every
    # frame's centres and contact counts are bitwise the one-process series' at the same times.
    import re

    from warpdem.io.vtk import read_polydata

    out, _ = runs

    def frames(folder):
        found = {}
        for time, name in re.findall(r'timestep="([^"]+)" part="\d+" name="grains[^"]*" file="([^"]+)"',
                                     (folder / "trajectory.pvd").read_text()):
            found.setdefault(time, []).append(folder / name)
        return found

    one, two = frames(out / "one"), frames(out / "two")
    assert list(one) == list(two) and len(one) >= 5
    assert all(len(pieces) == 2 for pieces in two.values())
    for time in one:
        reference = read_polydata(one[time][0])
        parts = [read_polydata(piece) for piece in two[time]]
        ids = np.concatenate([part["id"] for part in parts])
        order = np.argsort(ids)
        assert np.array_equal(ids[order], np.sort(reference["id"])), time
        want = np.argsort(reference["id"])
        for key in ("points", "contacts", "velocity"):
            assert np.array_equal(np.concatenate([part[key] for part in parts])[order], reference[key][want]), (time, key)


def test_two_ranks_energy_rows_are_the_one_process_rows(runs):
    # Same steps; the kinetic energy summed in another order and precision (float64 on the host
    # over each rank's grains against the one-process device sums): 1e-6 relative. Contacts are
    # counted from the stored springs on ranks, from the force kernel in one process: a pair at
    # the very edge of touching may count in one and not the other (seen: 1 of ~1200, once).
    out, _ = runs
    one = {int(r["step"]): r for r in csv.DictReader((out / "one" / "energy.csv").open())}
    two = list(csv.DictReader((out / "two" / "energy.csv").open()))
    assert len(two) == len(one) and all(int(r["step"]) in one for r in two)
    for row in two:
        reference = one[int(row["step"])]
        assert float(row["kinetic_total"]) == pytest.approx(float(reference["kinetic_total"]), rel=1e-6, abs=1e-15)
        assert abs(int(row["contacts"]) - int(reference["contacts"])) <= 1
        assert row["stage"] == reference["stage"]


def test_a_checkpoint_of_two_ranks_resumes_on_one_process_and_on_two_ranks(runs):
    out, _ = runs
    checkpoint = out / "two" / "checkpoints" / "stage-0-settle"
    assert sorted(p.name for p in checkpoint.iterdir()) == ["rank-0-of-2.npz", "rank-1-of-2.npz", "run.json"]
    reference = rank_states(out / "two")
    for name, extra in (("resumed_on_one", []), ("resumed_on_two", ["--ranks", "2"])):
        result = warpdem("resume", checkpoint, "--out", out / name, "--quiet", *extra)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        resumed = rank_states(out / name)
        assert np.array_equal(resumed["position"], reference["position"]), name
        rows = list(csv.DictReader((out / name / "energy.csv").open()))
        assert [r["step"] for r in rows] == [r["step"] for r in csv.DictReader((out / "two" / "energy.csv").open())]
        # the ParaView series goes on where it was: the same frames at the same times
        assert (out / name / "trajectory.pvd").read_text().count("grains_rank0") == \
            (out / "two" / "trajectory.pvd").read_text().count("grains_rank0"), name


def test_more_ranks_than_slabs_stop_every_rank_with_one_line_and_exit_2(runs, tmp_path):
    # 3 ranks in slabs on the 0.02 m drum slice, whose slabs must be 8 mm thick: `--ranks 3`
    # starts the launcher itself; each rank prints one line and the run exits 2, none left
    # waiting. (By default the slice is cut across the drum instead: the two-rank runs above.)
    result = warpdem("run", ROOT / "scenes" / "rotating_drum.toml", "--out", tmp_path / "three", "--ranks", "3",
                     *SHORT, "--set", 'simulation.decomposition="slabs"', timeout=300)
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 3 and all("at most 2 ranks" in line for line in lines), lines
    assert sorted(line.split("(rank ")[1][0] for line in lines) == ["0", "1", "2"]


def test_a_scene_without_an_axis_to_cut_is_refused_on_every_rank(runs, tmp_path):
    _, launcher = runs
    scene = tmp_path / "box.toml"
    scene.write_text("""
[simulation]
duration = 0.001
device = "cpu"

[materials.glass]
density = 2500.0
normal_stiffness = 1e5
restitution = 0.5
friction = 0.4

[[walls]]
type = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
material = "glass"

[[particles]]
material = "glass"
radius = 0.002
position = [0.0, 0.0, 0.003]

[[particles]]
material = "glass"
radius = 0.002
position = [0.01, 0.0, 0.003]
""")
    result = warpdem("run", scene, "--out", tmp_path / "out", "--quiet", launcher=launcher, ranks=2)
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 2 and all("box.toml" in line and "drum's axis or a periodic axis" in line
                                   for line in lines), lines


def test_the_statistics_tool_sees_the_same_drum_in_both_runs(runs, tmp_path):
    # tools/ranks_statistics.py over the rotate stage of both runs: the angle of repose from the
    # merged frames equal (the centres are bitwise), the kinetic energy to its summation order,
    # the contacts per grain to the one pair at the edge of touching (1 of 630 grains).
    out, _ = runs
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "ranks_statistics.py"), str(out / "one"),
                             str(out / "two"), "--out", str(tmp_path)], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    one, two = json.loads((tmp_path / "ranks_statistics.json").read_text())["runs"]
    assert (one["ranks"], two["ranks"]) == (1, 2) and one["angle_frames"] == two["angle_frames"] >= 2
    assert one["angle_mean"] == two["angle_mean"] and 0.0 < one["angle_mean"] < 90.0
    assert two["kinetic_mean"] == pytest.approx(one["kinetic_mean"], rel=1e-6)
    assert abs(two["contacts_per_grain_mean"] - one["contacts_per_grain_mean"]) <= 1.0 / 630
    assert (tmp_path / "ranks_statistics.png").stat().st_size > 0


KILN_SHORT = ["--set", "inflows.0.start=0.0", "--set", "stages.0.duration=0.08", "--set", "stages.1.min_duration=0.08",
              "--set", "stages.1.window=0.08", "--set", "stages.1.tolerance=1.0", "--set", "stages.2.duration=0.04",
              "--set", "simulation.output_interval=0.01", "--set", "simulation.sort_interval=0", "--device", "cpu",
              "--quiet"]
"""scenes/rotary_kiln.toml fed from the start for 0.2 s (8,600 steps: 86 flows passes): settle,
a steady stage that ends at its minimum (any spread passes), a rotate stage; no reorder in the
one-process run either, so that both add their sums alike (its removals still move rows)."""


def mass_rows(folder: Path) -> list[dict]:
    with open(folder / "mass.csv") as handle:
        return list(csv.DictReader(handle))


def test_a_kiln_on_two_ranks_keeps_the_books_of_one_process(runs, tmp_path):
    # The kiln over ranks (`--ranks 2`): grains fed at the raised end and discharged over the
    # open end; the steady stage reads the books every rank keeps alike. Every mass row must add
    # up exactly (fed = inside + discharged, in counts; in kg to the float64 sum's round-off),
    # the rows come at the one-process run's steps, and the counts of grains fed, inside and
    # discharged are the one-process counts (the same feed draws; a grain crossing the outlet a
    # pass later in one run, its sums in another order, may shift a row by a grain).
    _, launcher = runs
    scene = ROOT / "scenes" / "rotary_kiln.toml"
    two = warpdem("run", scene, "--out", tmp_path / "two", *KILN_SHORT, "--ranks", "2", timeout=600)
    assert two.returncode == 0, two.stdout[-3000:] + two.stderr[-3000:]
    one = warpdem("run", scene, "--out", tmp_path / "one", *KILN_SHORT, "--set", "simulation.usd=false", timeout=600)
    assert one.returncode == 0, one.stdout[-3000:] + one.stderr[-3000:]
    rows_two, rows_one = mass_rows(tmp_path / "two"), mass_rows(tmp_path / "one")
    assert len(rows_two) == len(rows_one) >= 20
    for row in rows_two:
        initial, inserted, removed, inside = (int(row[k]) for k in ("initial", "inserted", "removed", "inside"))
        assert initial + inserted == inside + removed, row
        assert float(row["initial_kg"]) + float(row["inserted_kg"]) == pytest.approx(
            float(row["inside_kg"]) + float(row["removed_kg"]), rel=1e-12), row
    assert int(rows_two[-1]["inserted"]) > 50 and int(rows_two[-1]["removed"]) > 0
    for a, b in zip(rows_two, rows_one):
        assert a["step"] == b["step"] and a["stage"] == b["stage"]
        for key in ("inserted", "removed", "inside"):
            assert abs(int(a[key]) - int(b[key])) <= 2, (key, a, b)
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["ranks"] == 2 and summary["flows"]["inside"] == int(rows_two[-1]["inside"])
    assert summary["flow_passes"] == summary["steps"] // 100
    exits = list(csv.DictReader(open(tmp_path / "two" / "exits.csv")))
    assert len(exits) == int(rows_two[-1]["removed"]) and len({e["id"] for e in exits}) == len(exits)
    for name in ("rtd.json", "inside.csv", "mass.png"):
        assert (tmp_path / "two" / name).stat().st_size > 0, name
