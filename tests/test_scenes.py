"""Every shipped scene runs through the command line and writes the promised outputs; the
impact scenes reproduce their analytic results."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from helpers import linear_contact, sphere_mass
from warpdem.cli import main
from warpdem.io.files import ENERGY_COLUMNS

SCENES = sorted((Path(__file__).resolve().parents[1] / "scenes").glob("*.toml"))
# Shortened where the full scene takes longer than a CI test should (it still runs every stage).
QUICK_STAGES = ["--set", "stages.0.relative_kinetic_energy_below=0.5", "--set", "stages.0.min_duration=0.02",
                "--set", "stages.1.revolutions=0.02"]
QUICK_STEADY = ["--set", "stages.1.window=0.15", "--set", "stages.1.min_duration=0.15", "--set",
                "stages.1.tolerance=0.9", "--set", "stages.1.max_duration=0.4"]
SHORTER = {"box_fill": ["--set", "simulation.duration=0.05"], "rotating_drum": QUICK_STAGES,
           "bidisperse_drum": QUICK_STAGES, "cohesive_drum": QUICK_STAGES, "flighted_drum": QUICK_STAGES,
           # glass's modulus: 4.3e-7 s steps; a small drum (66 grains) settled to half its peak, 0.002 revolutions
           "hertz_drum": ["--set", "drum.radius=0.02", "--set", "drum.length=0.0084", "--set",
                          "stages.0.relative_kinetic_energy_below=0.5", "--set", "stages.0.min_duration=0.03",
                          "--set", "stages.0.max_duration=0.1", "--set", "stages.1.revolutions=0.002"],
           "angle_of_repose": ["--set", "simulation.duration=0.02"],
           # a slice two grains long (1,796 grains) at 68 steps per contact, settled past the first impact (0.1 s)
           "lammps_drum": ["--set", "drum.length=0.0084", "--set", "stages.0.relative_kinetic_energy_below=0.5",
                           "--set", "stages.0.min_duration=0.1", "--set", "stages.0.max_duration=0.15",
                           "--set", "stages.1.revolutions=0.002"],
           # the fill settles for 0.1 s, the feed starts at 0.05 s, the kiln turns 0.05 s to a "steady" state (a
           # loose tolerance) over 0.1 s and 0.1 s more (grains fed and discharged)
           "rotary_kiln": ["--set", "stages.0.duration=0.1", "--set", "inflows.0.start=0.05",
                           "--set", "inflows.0.mass_rate=0.1", *QUICK_STEADY, "--set", "stages.2.duration=0.1"],
           # a 6 cm slice of the GPU kiln (~7,600 grains), its chute moved into it, no dam (grains leave at once)
           "rotary_kiln_gpu": ["--set", "drum.length=0.06", "--set", "inflows.0.center=[0.0, -0.0126, -0.0494]",
                               "--set", "drum.dam_height=0.0", "--set", "simulation.output_interval=0.02",
                               "--set", "stages.0.duration=0.02", *QUICK_STEADY, "--set", "stages.2.duration=0.02"]}
NO_USD = {"rotary_kiln", "rotary_kiln_gpu"}
"""Scenes whose grains change (fed and discharged): no USD trajectory (its grains are fixed)."""


SLOW_SCENES = {"rotary_kiln_gpu", "flighted_drum"}
"""Marked slow (62 s on the 2-core CI machine, the suite near its 20 minutes): the GPU kiln's
code path is the CPU kiln's, which runs in the suite; the flighted drum runs from the CLI in
tests/test_mesh_walls.py (with --vtk, its mesh checked in every output), and its resume from a
checkpoint, bitwise, is what this test adds for it; `pytest -m slow` runs both here."""


@pytest.mark.parametrize("scene", [pytest.param(s, marks=pytest.mark.slow) if s.stem in SLOW_SCENES else s
                                   for s in SCENES], ids=[s.stem for s in SCENES])
def test_scene_runs_and_writes_outputs(scene, tmp_path):
    out = tmp_path / scene.stem
    assert main(["run", str(scene), "--out", str(out), "--device", "cpu", "--quiet",
                 *SHORTER.get(scene.stem, [])]) == 0
    with open(out / "energy.csv") as file:
        rows = list(csv.DictReader(file))
    assert tuple(rows[0])[: len(ENERGY_COLUMNS)] == ENERGY_COLUMNS and len(rows) >= 2
    assert all(math.isfinite(float(r["kinetic_total"])) for r in rows)
    state = np.load(out / "state.npz")
    n = state["radius"].shape[0]
    for key, shape in (("position", (n, 3)), ("velocity", (n, 3)), ("angular_velocity", (n, 3)),
                       ("orientation", (n, 4)), ("id", (n,))):
        assert state[key].shape == shape, key
    assert float(state["time"]) == pytest.approx(float(rows[-1]["time"]))
    summary = json.loads((out / "summary.json").read_text())
    for key in ("particles", "steps", "dt", "device", "wall_seconds", "particle_steps_per_second"):
        assert key in summary
    assert summary["particles"] == n and summary["device"] == "cpu"
    # every scene gets the same outputs: a USD trajectory (its last frame the final state),
    # checkpoints, plots; and resumes from the end of its first stage to the same state, bitwise
    from warpdem.io.usd import read_frames

    if scene.stem not in NO_USD:
        frames = read_frames(out / "trajectory.usdc")
        assert len(frames["times"]) == summary["frames"] >= 2
        assert frames["times"][-1] == pytest.approx(float(state["time"]), abs=1e-12)
    else:
        assert not (out / "trajectory.usdc").exists()
        _check_books(out)
    assert (out / "energy.png").is_file() and (out / "checkpoints" / "latest.ckpt.npz").is_file()
    first_stage = sorted((out / "checkpoints").glob("stage-1-*.ckpt.npz"))[0]
    copy = tmp_path / "resumed"
    assert main(["resume", str(first_stage), "--out", str(copy), "--quiet"]) == 0
    again = np.load(copy / "state.npz")
    for key in ("position", "velocity", "angular_velocity", "orientation", "time"):
        assert np.array_equal(state[key], again[key]), key
    assert (copy / "energy.csv").read_text() == (out / "energy.csv").read_text()
    if scene.stem not in NO_USD:
        assert len(read_frames(copy / "trajectory.usdc")["times"]) == summary["frames"]
    else:
        assert np.array_equal(state["id"], again["id"])
        for name in ("mass.csv", "exits.csv"):
            assert (copy / name).read_text() == (out / name).read_text(), name


def _check_books(out):
    """mass.csv: at every row the grains at the start plus those fed equal those inside plus those
    discharged, exactly (integers); some were fed and some discharged."""
    with open(out / "mass.csv") as file:
        rows = list(csv.DictReader(file))
    assert len(rows) >= 3
    for r in rows:
        assert int(r["initial"]) + int(r["inserted"]) == int(r["inside"]) + int(r["removed"])
    assert int(rows[-1]["inserted"]) > 0 and int(rows[-1]["removed"]) > 0
    state = np.load(out / "state.npz")
    assert len(state["id"]) == int(rows[-1]["inside"]) and len(np.unique(state["id"])) == len(state["id"])


def test_pair_impact_scene_rebounds_with_its_restitution(tmp_path):
    # Tolerance 1%: the accuracy at 20 steps per contact (test_impacts).
    assert main(["run", str(SCENES[0].parent / "pair_impact.toml"), "--out", str(tmp_path), "--quiet"]) == 0
    v = np.load(tmp_path / "state.npz")["velocity"]
    assert (v[1, 2] - v[0, 2]) / 1.0 == pytest.approx(0.5, rel=0.01)


def test_wall_impact_scene_uses_the_mixed_pair_properties(tmp_path):
    # steel on glass: e = sqrt(0.9 * 0.8) (geometric mean), m_eff = m_steel, k = 2e5 N/m
    assert main(["run", str(SCENES[0].parent / "wall_impact.toml"), "--out", str(tmp_path), "--quiet"]) == 0
    v = np.load(tmp_path / "state.npz")["velocity"]
    assert v[0, 2] == pytest.approx(math.sqrt(0.72), rel=0.01)
    summary = json.loads((tmp_path / "summary.json").read_text())
    _, contact_time = linear_contact(2e5, sphere_mass(7800.0, 0.004), math.sqrt(0.72))
    assert summary["contact_time"] <= contact_time * (1 + 1e-9)  # the shortest over all pairs
