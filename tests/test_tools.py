"""The study tools run (quick mode, CPU): outputs only, never timings (those are measured, not tested)."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))


def test_scaling_tool_quick_mode_writes_csv_json_and_plot(tmp_path):
    import scaling

    code = scaling.main([str(ROOT / "scenes" / "rotating_drum.toml"), "--vary", "drum.length=0.02,0.03",
                         "--set", 'simulation.device="cpu"', "--warmup", "5", "--steps", "10", "--out", str(tmp_path)])
    assert code == 0
    report = json.loads((tmp_path / "scaling.json").read_text())
    assert [p["particles"] for p in report["points"]][0] < report["points"][1]["particles"]
    assert all(p["bytes_per_particle"] > 0 for p in report["points"])
    assert (tmp_path / "scaling.csv").read_text().startswith("label,device,particles")
    assert (tmp_path / "scaling.png").stat().st_size > 0


def test_scaling_tool_tiles_a_settled_slice(tmp_path):
    import scaling

    # the README's drum with a settle stage cut short (quick mode)
    text = (ROOT / "scenes" / "rotating_drum.toml").read_text()
    scene = tmp_path / "drum.toml"
    scene.write_text(text.replace("min_duration = 0.2", "min_duration = 0.005").replace("max_duration = 1.5",
                                                                                          "max_duration = 0.01"))
    code = scaling.main([str(scene), "--vary", "drum.length=0.01,0.02", "--tile", "0.01",
                         "--set", 'simulation.device="cpu"', "--warmup", "5", "--steps", "5", "--out", str(tmp_path)])
    assert code == 0
    points = json.loads((tmp_path / "scaling.json").read_text())["points"]
    assert points[1]["particles"] == 2 * points[0]["particles"]
    # copies of one bed in copies of its wall: the same contacts per grain (10 steps on, the
    # copies' rounding differs a little: 5 %)
    a, b = points[0]["contacts_per_particle"], points[1]["contacts_per_particle"]
    assert a > 0 and abs(b - a) < 0.05 * a, (a, b)


def test_memory_report_adds_up():
    from helpers import free_cloud
    from warpdem import Simulation

    sim = Simulation(free_cloud())
    report = sim.memory_report()
    parts = ("model", "state", "contacts", "forces", "evaluation_state", "neighbor_lists")
    assert report["total"] == sum(report[p] for p in parts)
    # two tables of C slots, each an int32 key and a vec3 spring, plus a count per particle
    n, c = sim.model.particle_count, sim.contact_capacity
    assert report["contacts"] == 2 * (n * c * (4 + 12) + 4 * n)
    # K int32 neighbours, a count and a reference position per particle, plus the hash grid
    k = sim.neighbors.capacity
    assert report["neighbor_lists"] >= n * (4 * k + 4 + 12)


def test_step_profile_and_bandwidth_tools_run(tmp_path):
    import bandwidth
    import step_profile

    assert step_profile.main([str(ROOT / "scenes" / "rotating_drum.toml"), "--set", "drum.length=0.01", "--set",
                              'simulation.device="cpu"', "--warmup", "2", "--steps", "3", "--out", str(tmp_path)]) == 0
    profile = json.loads((tmp_path / "step_profile.json").read_text())
    assert "particle_contact_forces" in profile["seconds_per_step"]
    assert bandwidth.main(["--device", "cpu", "--mib", "4", "--repeats", "2", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "bandwidth.json").read_text())["bytes_per_second"] > 0
