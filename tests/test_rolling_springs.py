"""EPSD rolling resistance (``rolling_model = "epsd"``, Ai et al. 2011 model C): the motion it
gives, and its rolling spring carried exactly wherever the tangential spring is carried: list
rebuilds, reorders, removal of grains, checkpoints.

On a slope below the rolling angle an elastic rolling spring holds a grain still (model A only
to within a creep); while it rolls it decelerates at 5/7 mu_r g, as model A does, once the spring
has reached its cap mu_r R_eff k_n h (the cap is model A's torque).
"""

import math

import numpy as np
import pytest

from test_reorder import mixed_bed, snapshot, assert_same
from test_rolling_cohesion import G, R, rolling_scene
from warpdem import Simulation
from warpdem.errors import SceneError

EPSD = dict(rolling_model="epsd", rolling_friction=0.2)


def test_epsd_holds_a_grain_on_a_slope_below_mu_r_exactly():
    # tan(3 deg) < mu_r = 0.1: from 0.1 s to 0.4 s the grain moves less than 1e-9 m (float64
    # positions; model A creeps 3e-5 m/s here, 9e-6 m in that time); at 8 deg it rolls away.
    sim = rolling_scene(0.1, 0.0, slope_deg=3.0, rolling_model="epsd")
    sim.step(int(0.1 / sim.dt))
    x = float(sim.state.position.numpy()[0, 0])
    sim.step(int(0.3 / sim.dt))
    assert abs(float(sim.state.position.numpy()[0, 0]) - x) < 1e-9
    steep = rolling_scene(0.1, 0.0, slope_deg=8.0, rolling_model="epsd")
    steep.step(int(0.2 / steep.dt))
    assert float(steep.state.position.numpy()[0, 0]) > 0.1 * R


def test_epsd_decelerates_a_rolling_grain_at_five_sevenths_mu_r_g_once_mobilised():
    # The rate between 0.1 and 0.2 s (the spring at its cap since the first milliseconds) within
    # 0.5 % (measured 0.01 %); the elastic start adds a fixed 7e-4 m/s, its dashpot's share.
    sim = rolling_scene(0.1, 0.5, rolling_model="epsd")
    sim.step(int(0.1 / sim.dt))
    v1, t1 = float(sim.state.velocity.numpy()[0, 0]), sim.time
    sim.step(int(0.1 / sim.dt))
    v2, t2 = float(sim.state.velocity.numpy()[0, 0]), sim.time
    assert (v1 - v2) / (t2 - t1) == pytest.approx(5.0 / 7.0 * 0.1 * G, rel=0.005)


def rolling_snapshot(sim):
    pairs, springs = sim.contact_springs(rolling=True)
    return {tuple(p): s for p, s in zip(pairs.tolist(), springs)}


def assert_same_rolling(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=str(key))


def test_rolling_springs_survive_a_reorder_bitwise():
    sim = Simulation(mixed_bed(**EPSD), sort_interval=0)
    sim.step(400)
    before, springs = snapshot(sim), rolling_snapshot(sim)
    kinds = {p[1] >= 0 for p in springs} | {-sim.model.wall_count <= p[1] < 0 for p in springs}
    assert kinds == {True, False} and np.mean([np.linalg.norm(s) > 0 for s in springs.values()]) > 0.5
    sim.reorder()
    assert not np.array_equal(sim.state.particle_order, np.arange(sim.model.particle_count))
    assert_same(before, snapshot(sim))
    assert_same_rolling(springs, rolling_snapshot(sim))


def test_rolling_springs_do_not_depend_on_when_lists_are_rebuilt():
    # Bitwise on the CPU: a skin of 0 rebuilds the lists every step (each build stashes the
    # springs and takes them back by key), the default skin every ~20 steps.
    every = Simulation(mixed_bed(side=6, **EPSD), sort_interval=0, neighbor_skin=0.0)
    seldom = Simulation(mixed_bed(side=6, **EPSD), sort_interval=0)
    every.step(300)
    seldom.step(300)
    assert int(every.neighbors.builds.numpy()[0]) > 5 * int(seldom.neighbors.builds.numpy()[0])
    assert_same(snapshot(every), snapshot(seldom))
    assert_same_rolling(rolling_snapshot(every), rolling_snapshot(seldom))


def test_removal_keeps_the_other_grains_rolling_springs():
    sim = Simulation(mixed_bed(side=6, **EPSD), sort_interval=0)
    sim.step(300)
    springs = rolling_snapshot(sim)
    order = sim.state.particle_order.copy()
    victims = order[[2, 11, len(order) - 1]]
    sim.population.remove(victims)
    kept = {p: s for p, s in springs.items() if p[0] not in victims and p[1] not in victims}
    assert len(kept) < len(springs)
    assert_same_rolling(kept, rolling_snapshot(sim))


def test_checkpoint_of_an_epsd_run_resumes_bit_for_bit(tmp_path):
    from warpdem.run.checkpoint import load_checkpoint, restore, save_checkpoint

    sim = Simulation(mixed_bed(side=6, **EPSD), sort_interval=100)
    sim.step(250)
    save_checkpoint(tmp_path / "c.npz", sim, {})
    sim.step(150)
    resumed = Simulation(mixed_bed(side=6, **EPSD), sort_interval=100)
    restore(resumed, *load_checkpoint(tmp_path / "c.npz"))
    resumed.step(150)
    assert_same(snapshot(sim), snapshot(resumed))
    assert_same_rolling(rolling_snapshot(sim), rolling_snapshot(resumed))


def test_a_scene_without_epsd_keeps_no_rolling_springs():
    sim = Simulation(mixed_bed(side=4))
    assert sim.neighbors.pair_rolling.shape[0] == 0 and sim.neighbors.wall_rolling.shape[0] == 0
    with pytest.raises(Exception, match="no rolling springs"):
        sim.contact_springs(rolling=True)
    with pytest.raises(SceneError, match="model A has no dashpot"):
        mixed_bed(side=2, rolling_model="constant", rolling_friction=0.1, rolling_damping=0.3)
    assert math.isfinite(mixed_bed(side=2, rolling_damping=0.5, **EPSD).pair_table[0].rolling_damping)
