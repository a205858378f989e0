"""Hostile input and killed runs: every bad input is one line and exit 2 (a few hundred seeded
mutations, ``fuzz_inputs``), a run killed at any moment leaves only complete files and resumes
to the bits of an uninterrupted run, damaged checkpoints and scene changes on resume are refused,
a state that goes non-finite stops the run (exit 1) with the last good checkpoint kept."""

import csv
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import warpdem as wd
from fuzz_inputs import Case, make_cases, run_case
from warpdem.cli import main
from warpdem.io.usd import read_frames
from warpdem.run import writers as writer_module
from warpdem.run.checkpoint import load_checkpoint
from warpdem.run.scene_runs import resume_run, run_scene
from warpdem.scene.file import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
QUIET = dict(progress=False, log=lambda s: None)
STATE_KEYS = ("position", "velocity", "angular_velocity", "orientation", "time", "contact_pairs", "contact_springs")
DRUM = ["drum.fill_fraction=0.15", "stages.0.relative_kinetic_energy_below=0.5", "stages.0.min_duration=0.02",
        "stages.1.revolutions=0.02", "simulation.device=\"cpu\""]
BOX = ["lattices.0.counts=[4,4,4]", "simulation.duration=0.03", "simulation.device=\"cpu\""]
FUZZ_CASES = make_cases(seed=20, count=300)


@pytest.mark.parametrize("case", FUZZ_CASES, ids=[f"{k}-{c.name}" for k, c in enumerate(FUZZ_CASES)])
def test_hostile_input_is_refused_in_one_line_or_runs(case, tmp_path):
    # 300 seeded cases (fuzz_inputs.make_cases): "bad" ones exit 2 with one "warpdem: error:"
    # line; the others (values that may stay valid) exit 0, 2 or 1, each with its one line; no
    # exception escapes (a traceback), none runs past its time limit (a hang).
    outcome = run_case(case, tmp_path)
    assert not outcome.problems(case.expect), (case.args, outcome.stderr[-2000:])
    if outcome.code == 0:
        assert (tmp_path / "out" / "summary.json").is_file() and (tmp_path / "out" / "state.npz").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_more_hostile_input(seed, tmp_path):
    failures = []
    for k, case in enumerate(make_cases(seed=seed, count=400)):
        outcome = run_case(case, tmp_path / f"case{k}")
        if outcome.problems(case.expect):
            failures.append((case.name, outcome.problems(case.expect)))
    assert not failures


def cli(*args, timeout=120):
    """The command line in a fresh process: (exit code, stderr)."""
    done = subprocess.run([sys.executable, "-m", "warpdem.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    return done.returncode, done.stderr


@pytest.mark.parametrize("args", [
    ["run", "{png}"],
    ["run", SCENES / "rotating_drum.toml", "--set", "drum.radius=10.0"],
    ["run", SCENES / "pair_impact.toml", "--set", "simulation.min_steps_per_contact=1e12"],
    ["run", SCENES / "pair_impact.toml", "--set", "simulation.dt=3e-5"],
    ["run", SCENES / "pair_impact.toml", "--out", "/dev/null/x"],
], ids=["png scene", "drum of 10 m", "1e12 steps per contact", "dt too large", "out under /dev/null"])
def test_a_refusal_is_one_line_from_a_fresh_process(args, tmp_path):
    # In a fresh process Warp starts too: on a machine without a GPU driver its native warning
    # line is left out, so the refusal is the only line (errors found after Warp starts included).
    (tmp_path / "scene.png.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    args = [str(a).replace("{png}", str(tmp_path / "scene.png.toml")) for a in args]
    code, stderr = cli(*args, *([] if "--out" in args else ["--out", tmp_path / "out"]), "--device", "cpu")
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and stderr.startswith("warpdem: error: "), stderr


def usd_frames(path: Path) -> dict:
    """Grain positions, frame times and the drum's pose (translate, orient) of every frame."""
    from pxr import Usd, UsdGeom

    frames = read_frames(path)
    stage = Usd.Stage.Open(str(path))
    drum = stage.GetPrimAtPath("/World/Drum")
    poses = []
    if drum:
        ops = UsdGeom.Xformable(drum).GetOrderedXformOps()
        for k in range(len(frames["times"])):
            q = ops[1].Get(float(k))
            poses.append([*ops[0].Get(float(k)), q.GetReal(), *q.GetImaginary()])
    frames["drum"] = np.asarray(poses)
    return frames


def assert_same_run(reference: Path, other: Path) -> None:
    a, b = np.load(reference / "state.npz"), np.load(other / "state.npz")
    for key in STATE_KEYS:
        assert np.array_equal(a[key], b[key]), key
    assert (reference / "energy.csv").read_text() == (other / "energy.csv").read_text()
    x, y = usd_frames(reference / "trajectory.usdc"), usd_frames(other / "trajectory.usdc")
    for key in ("times", "positions", "drum"):
        assert np.array_equal(x[key], y[key]), key


def test_the_usd_animates_the_drum_frame_by_frame(tmp_path):
    run_scene(load_scene(SCENES / "rotating_drum.toml", DRUM), tmp_path, **QUIET)
    frames = usd_frames(tmp_path / "trajectory.usdc")
    state = json.loads((tmp_path / "summary.json").read_text())
    # the drum is at rest while the bed settles (angle 0) and turns at its speed after
    angles = 2.0 * np.arccos(np.clip(frames["drum"][:, 3], -1, 1))
    settle_end = state["stages"][0]["end_time"]
    assert np.all(angles[frames["times"] <= settle_end] == 0.0)
    turning = frames["times"] > settle_end
    omega = 30.0 * 2 * np.pi / 60.0
    np.testing.assert_allclose(angles[turning], omega * (frames["times"][turning] - settle_end), rtol=1e-6)
    assert len(np.unique(angles)) >= 3


def test_resume_from_every_checkpoint_gives_the_same_bits(tmp_path, monkeypatch):
    # A checkpoint at every check of the run (every energy row), those at the stage ends
    # included, each resumed into its own folder: the same state, energy.csv and trajectory
    # (the drum's pose frame by frame) as the run that was never interrupted.
    kept = tmp_path / "kept"
    kept.mkdir()
    save = writer_module.Checkpoints.save

    def save_and_keep(self, run, path=None):
        written = save(self, run, path)
        shutil.copy2(written, kept / f"{len(list(kept.iterdir())):03d}-step{run.sim.step_count}-{written.name}")
        return written

    overrides = DRUM + ["simulation.checkpoint_interval=1e-9"]
    reference = run_scene(load_scene(SCENES / "rotating_drum.toml", DRUM), tmp_path / "whole", **QUIET)
    monkeypatch.setattr(writer_module.Checkpoints, "save", save_and_keep)
    run_scene(load_scene(SCENES / "rotating_drum.toml", overrides), tmp_path / "first", **QUIET)
    monkeypatch.setattr(writer_module.Checkpoints, "save", save)
    checkpoints = sorted(kept.iterdir())
    stage_ends = [c for c in checkpoints if "stage-" in c.name]
    assert len(checkpoints) >= 8 and len(stage_ends) == 2
    for k, checkpoint in enumerate(checkpoints):
        out = tmp_path / f"resumed{k}"
        resume_run(checkpoint, out_dir=out, **QUIET)
        assert_same_run(tmp_path / "whole", out)
    assert reference.simulation.step_count > 0


def read_outputs(folder: Path) -> None:
    """Every output a killed run left must read (complete), or be absent."""
    if (folder / "energy.csv").exists():
        rows = list(csv.DictReader(open(folder / "energy.csv")))
        assert rows and all(len(r) == len(rows[0]) for r in rows)
    for name in ("state.npz",):
        if (folder / name).exists():
            assert "position" in np.load(folder / name).files
    if (folder / "summary.json").exists():
        json.loads((folder / "summary.json").read_text())
    if (folder / "trajectory.usdc").exists():
        assert np.all(np.isfinite(read_frames(folder / "trajectory.usdc")["positions"]))
    for checkpoint in (folder / "checkpoints").glob("*.npz") if (folder / "checkpoints").exists() else ():
        load_checkpoint(checkpoint)
    if (folder / "trajectory.pvd").exists():
        import xml.etree.ElementTree as ET

        ET.parse(folder / "trajectory.pvd")


@pytest.mark.slow  # (61 s on the 2-core CI machine; the Ctrl-C and every-checkpoint resume tests stay in the suite)
def test_runs_killed_at_random_moments_resume_to_the_same_bits(tmp_path):
    # SIGKILL at seeded random moments of a run (while it writes checkpoints, frames, CSVs) and of
    # its resumes: what is on disk always reads, the next resume removes the partial files, and
    # the run finished through any number of kills equals the uninterrupted run bit for bit.
    scene = SCENES / "box_fill.toml"
    overrides = BOX + ["simulation.checkpoint_interval=1e-9", "simulation.vtk=true"]
    sets = [a for o in overrides for a in ("--set", o)]
    start = time.perf_counter()
    assert main(["run", str(scene), "--out", str(tmp_path / "whole"), "--quiet", *sets]) == 0
    span = time.perf_counter() - start + 3.0  # (the killed runs also start Python and Warp)
    rng = random.Random(7)
    kills = 0
    for k in range(6):
        out = tmp_path / f"cut{k}"
        command = [sys.executable, "-m", "warpdem.cli", "run", str(scene), "--out", str(out), "--quiet", *sets]
        while True:
            process = subprocess.Popen(command, stderr=subprocess.DEVNULL)
            try:
                process.wait(timeout=rng.uniform(1.0, span))
            except subprocess.TimeoutExpired:
                process.send_signal(signal.SIGKILL)
                process.wait()
                kills += 1
            read_outputs(out)
            if process.returncode == 0:
                break
            latest = out / "checkpoints" / "latest.ckpt.npz"
            if latest.exists():  # the next attempt resumes (and may be killed too)
                command = [sys.executable, "-m", "warpdem.cli", "resume", str(latest), "--quiet"]
        assert not [p for p in out.rglob(".*") if ".partial" in p.name], "partial files left after the last resume"
        assert_same_run(tmp_path / "whole", out)
        assert (tmp_path / "whole" / "trajectory.pvd").read_text() == (out / "trajectory.pvd").read_text()
    assert kills >= 4


def test_ctrl_c_stops_between_steps_with_a_checkpoint_that_resumes_bitwise(tmp_path):
    # SIGINT while the run steps: it finishes the steps under way, writes a checkpoint of that
    # consistent state, exits 130; the resume ends with the bits of the run never interrupted.
    sets = [a for o in BOX + ["simulation.duration=0.15", "lattices.0.counts=[8,8,8]"] for a in ("--set", o)]
    scene = str(SCENES / "box_fill.toml")
    assert main(["run", scene, "--out", str(tmp_path / "whole"), "--quiet", *sets]) == 0
    out = tmp_path / "cut"
    process = subprocess.Popen([sys.executable, "-m", "warpdem.cli", "run", scene, "--out", str(out), "--quiet",
                                *sets], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "trajectory.frames" / "frame_000002.usdc").exists() and time.time() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    stderr = process.communicate(timeout=120)[1]
    if process.returncode == 0:
        pytest.skip("the run ended before the signal came")
    assert process.returncode == 130 and "to go on: warpdem resume" in stderr, stderr
    assert main(["resume", str(out / "checkpoints" / "latest.ckpt.npz"), "--quiet"]) == 0
    assert_same_run(tmp_path / "whole", out)


def test_damaged_checkpoints_are_refused_in_one_line(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(SCENES / "pair_impact.toml"), "--out", str(out), "--quiet", "--device", "cpu",
                 "--set", "simulation.duration=0.002"]) == 0
    good = out / "checkpoints" / "latest.ckpt.npz"
    data = good.read_bytes()
    rng = random.Random(3)
    damaged = {"truncated": data[: len(data) // 2], "empty": b"", "text": b"hello\n"}
    for k in range(12):
        flipped = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            flipped[rng.randrange(len(flipped))] ^= 1 << rng.randrange(8)
        damaged[f"flipped {k}"] = bytes(flipped)
    meta, arrays = load_checkpoint(good)
    for name, edit in {"meta not json": None, "no writers": "writers", "no step": "step_count",
                       "scene text": "scene_text", "stage index text": "stage_index", "rows": "rows"}.items():
        changed = dict(meta)
        if edit is None:
            record = b"{not json"
        else:
            if edit == "scene_text":
                changed["scene_text"] = "[simulation\nnot toml"
            elif edit == "stage_index":
                changed["stage_index"] = "zero"
            elif edit == "rows":
                changed["writers"] = [dict(w, progress={"rows": [{"bad": 1}]}) for w in meta["writers"]]
            else:
                changed.pop(edit)
            record = json.dumps(changed).encode()
        path = tmp_path / f"{name}.npz"
        np.savez(path, meta=np.frombuffer(record, dtype=np.uint8), **arrays)
        damaged[name] = path.read_bytes()
    outcomes = {}
    for name, content in damaged.items():
        path = tmp_path / "damaged.ckpt.npz"
        path.write_bytes(content)
        outcome = run_case(Case(name, ["resume", str(path), "--out", "{tmp}/out", "--quiet"], "either"), tmp_path / "c")
        outcomes[name] = outcome.code
        assert not outcome.problems("either"), (name, outcome.stderr)
        if outcome.code != 0:  # a flip may hit bytes no reader checks (zip padding): then it resumes
            assert outcome.code == 2 and "checkpoint" in outcome.stderr, (name, outcome.stderr)
    assert sum(code == 2 for code in outcomes.values()) >= len(damaged) - 4, outcomes


def test_resume_refuses_scene_changes_and_takes_stage_changes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(SCENES / "pair_impact.toml"), "--out", str(out), "--quiet", "--device", "cpu",
                 "--set", "simulation.duration=0.002"]) == 0
    latest = out / "checkpoints" / "latest.ckpt.npz"
    for change in ("materials.glass.friction=0.1", "simulation.dt=1e-6", "particles.0.radius=0.004",
                   "stages.0.type=\"settle\"", "simulation.gravity=[0,0,-1]"):
        capsys.readouterr()
        assert main(["resume", str(latest), "--quiet", "--set", change]) == 2, change
        assert "a resume continues the same scene" in capsys.readouterr().err
    assert main(["resume", str(latest), "--quiet", "--set", "simulation.checkpoint_interval=100"]) == 0


def test_partial_files_of_a_killed_run_are_removed_by_the_next(tmp_path):
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "trajectory.frames").mkdir()
    stale = [out / ".state.npz.ab12cd34.partial.tmp", out / "checkpoints" / ".latest.ckpt.npz.x9y8z7w6.partial.tmp",
             out / "trajectory.frames" / ".frame_000003.usdc.qwertyui.partial.usdc",
             out / ".energy.csv.abcdefgh.tmp"]
    for path in stale:
        path.write_bytes(b"half")
    keep = out / ".hidden-user-file"
    keep.write_text("mine")
    assert main(["run", str(SCENES / "pair_impact.toml"), "--out", str(out), "--quiet", "--device", "cpu",
                 "--set", "simulation.duration=0.002"]) == 0
    assert not any(p.exists() for p in stale) and keep.exists()


class Blowup(wd.Writer):
    """A fault for the test: at step 50 one grain's velocity becomes NaN (what an exploding
    contact does), as if written by the kernels."""

    def __init__(self):
        super().__init__(every_steps=25)

    def write(self, run):
        if run.sim.step_count == 50:
            velocity = run.sim.state.velocity.numpy()
            velocity[2] = np.nan
            run.sim.state.velocity.assign(velocity)


def test_a_state_that_goes_non_finite_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path):
    # The device checks every step's new state: the run stops (exit 1 from the command line)
    # naming the grain and the step it went non-finite; energy.csv and summary.json say how far
    # it got; no state.npz or checkpoint of the bad state is written, so latest.ckpt.npz is the
    # last good one (step 40, the last check before the fault).
    builder = wd.SceneBuilder(gravity=(0.0, 0.0, -9.81))
    builder.add_material("glass", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.3)
    for k in range(4):
        builder.add_particle("glass", 0.005, (0.0, 0.0, 0.006 + 0.011 * k))
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "glass")
    sim = wd.Simulation(builder.finalize("cpu"))
    run = wd.Run(sim, [wd.RunFor(duration=400 * sim.dt)],
                 [wd.EnergyCsv(every_steps=20), wd.Summary(), wd.StateFile(), Blowup(),
                  wd.Checkpoints(every_seconds=1e-9)], check_every=20 * sim.dt, **QUIET)
    with pytest.raises(wd.SimulationError) as stop:
        run.execute(tmp_path)
    message = str(stop.value)
    assert "non-finite" in message and "at step 51" in message and "grain id 2" in message, message
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] is False and "non-finite" in summary["stopped"]
    assert not (tmp_path / "state.npz").exists()
    meta, arrays = load_checkpoint(tmp_path / "checkpoints" / "latest.ckpt.npz")
    assert meta["step_count"] == 40 and np.all(np.isfinite(arrays["state.velocity"]))
    rows = list(csv.DictReader(open(tmp_path / "energy.csv")))
    assert [int(r["step"]) for r in rows] == [0, 20, 40]


def test_a_drum_scene_with_extra_grains_writes_every_output(tmp_path):
    # A [[particles]] grain beside the drum's fill is its own species ("other grains") in the
    # plots, the USD and state.npz; the run writes everything.
    text = (SCENES / "rotating_drum.toml").read_text() + (
        '\n[[particles]]\nmaterial = "glass"\nradius = 0.002\nposition = [0.0, 0.0, 0.03]\n')
    (tmp_path / "scene.toml").write_text(text)
    assert main(["run", str(tmp_path / "scene.toml"), "--out", str(tmp_path / "out"), "--quiet",
                 *[a for o in DRUM for a in ("--set", o)]]) == 0
    for name in ("summary.json", "state.npz", "snapshot.png", "energy.png", "trajectory.usdc"):
        assert (tmp_path / "out" / name).is_file(), name
    species = np.load(tmp_path / "out" / "state.npz")["species"]
    assert species[0] == 1 and np.all(species[1:] == 0)  # (the [[particles]] grain comes first)


def test_a_failing_writer_does_not_lose_the_others(tmp_path, monkeypatch):
    def broken(self, run, complete):
        raise IndexError("a plot failed")

    monkeypatch.setattr(writer_module.Plots, "finish", broken)
    code = main(["run", str(SCENES / "pair_impact.toml"), "--out", str(tmp_path), "--quiet", "--device", "cpu",
                 "--set", "simulation.duration=0.002"])
    assert code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "a plot failed" in summary["writer_failures"][0]
    assert (tmp_path / "state.npz").is_file() and (tmp_path / "trajectory.usdc").is_file()


def test_device_memory_counts_the_host_copies_only_where_they_share_the_memory():
    # A GPU's budget holds its arrays alone; on the CPU the host's own copies sit in the same
    # memory and count once (8,000 B of arrays + 5,000 B of host copies against 10,000 B).
    from types import SimpleNamespace

    from warpdem.engine.limits import check_device_memory
    from warpdem.errors import SceneError

    parts = dict(particles=6000.0, neighbour_lists=2000.0)
    gpu = SimpleNamespace(is_cpu=False, is_cuda=True, alias="cuda:0", total_memory=10_000)
    check_device_memory(gpu, parts, host_bytes=5000.0)  # 8,000 <= 95 % of 10,000
    check_device_memory(SimpleNamespace(is_cpu=True, is_cuda=False), parts, 13_000, host_bytes=5000.0)
    with pytest.raises(SceneError) as error:
        check_device_memory(SimpleNamespace(is_cpu=True, is_cuda=False), parts, 12_999, host_bytes=5000.0)
    assert "12.7 KiB" in str(error.value) and "host's own copies" in str(error.value)
    with pytest.raises(SceneError):
        check_device_memory(gpu, dict(parts, particles=7501.0), host_bytes=0.0)


def test_a_max_memory_below_the_arrays_is_refused_before_they_are_made(capsys, tmp_path):
    code = main(["run", str(SCENES / "box_fill.toml"), "--device", "cpu", "--quiet", "--out", str(tmp_path),
                 "--set", "simulation.max_memory=1e5"])
    assert code == 2 and "simulation.max_memory" in capsys.readouterr().err
