"""The same physics anywhere in the domain: float64 centres and velocities (kernels/precision.py).

Each scene is built at the origin and translated as a whole by 10, 100, 1000 and 10000 m along
each axis; what it measures must agree with the origin's within 0.1 % (the issue's bound; with
float32 world coordinates the rest overlap of a 4 mm grain was off by +167 % at 10 m, and a
settled grain's by 29x at 1 km). float64 resolves 1.8e-12 m at 1e4 m, so the differences left
are round-off, parts in 1e6 of these overlaps.
"""

import math

import numpy as np
import pytest
import warp as wp

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation

G = 9.81
DISTANCES = (10.0, 100.0, 1000.0, 10000.0)
# (the suite runs the farthest offset along each axis and the nearest along gravity; the others,
# which round off less, under -m slow: CI time)
OFFSETS = [pytest.param(np.eye(3)[axis] * d, id=f"{'xyz'[axis]}{d:g}",
                        marks=() if d == DISTANCES[-1] or (axis == 2 and d == DISTANCES[0]) else pytest.mark.slow)
           for axis in range(3) for d in DISTANCES]


def stack_overlaps(offset):
    """Rest overlaps (m) of two 4 mm glass grains stacked on a plane (k_n = 1000 N/m): against
    the plane (weight 2 m g) and between them (m g)."""
    radius, k = 0.002, 1000.0
    o = np.asarray(offset, dtype=np.float64)
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("glass", density=2500.0, normal_stiffness=k, restitution=0.3, friction=0.5)
    b.add_particle("glass", radius, o + [0.0, 0.0, radius])
    b.add_particle("glass", radius, o + [0.0, 0.0, 3.0 * radius])
    b.add_plane(o, (0.0, 0.0, 1.0), "glass")
    sim = Simulation(b.finalize("cpu"))
    sim.step(int(0.4 / sim.dt))
    x = sim.particle_state()["position"]
    r = sim.model.initial["radius"]
    return r[0] - (x[0, 2] - o[2]), r[0] + r[1] - float(np.linalg.norm(x[1] - x[0]))


def oblique_rebound(offset):
    """Restitution and rebound spin of an oblique impact in gross sliding on a plane."""
    radius, vn, vt, mu = 0.005, 0.5, 2.0, 0.2
    o = np.asarray(offset, dtype=np.float64)
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=1200.0, normal_stiffness=5e4, tangential_stiffness=4e4, restitution=0.7,
                   friction=mu, clip_normal_force=True)
    b.add_particle("m", radius, o + [0.0, 0.0, radius + 0.0005], velocity=(vt, 0.0, -vn))
    b.add_plane(o, (0.0, 0.0, 1.0), "m")
    sim = Simulation(b.finalize("cpu"))
    sim.step(int(0.005 / sim.dt))
    state = sim.particle_state()
    return state["velocity"][0, 2] / vn, state["angular_velocity"][0, 1], state["velocity"][0, 0]


def sliding_stop(offset):
    """Where a grain sliding on a plane (mu = 0.3, no spin at first) stands after 0.15 s, from the
    start, and its spin: friction stops its slip at 5/7 of the initial speed."""
    radius = 0.005
    o = np.asarray(offset, dtype=np.float64)
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.3, friction=0.3)
    rest = sphere_mass(2500.0, radius) * G / 1e5  # start at the rest overlap: in contact from the first step
    b.add_particle("m", radius, o + [0.0, 0.0, radius - rest], velocity=(1.0, 0.0, 0.0))
    b.add_plane(o, (0.0, 0.0, 1.0), "m")
    sim = Simulation(b.finalize("cpu"))
    sim.step(int(0.15 / sim.dt))
    state = sim.particle_state()
    return state["position"][0, 0] - o[0], state["velocity"][0, 0], state["angular_velocity"][0, 1]


@pytest.fixture(scope="module")
def at_origin():
    return dict(stack=stack_overlaps(np.zeros(3)), oblique=oblique_rebound(np.zeros(3)),
                sliding=sliding_stop(np.zeros(3)))


def test_the_references_at_the_origin_are_the_physics(at_origin):
    # Rest overlaps k h = weight (2 m g on the plane, m g between the grains); tolerance 1e-4: the
    # damped oscillation (e = 0.3) has decayed far below it in 0.4 s.
    mg = sphere_mass(2500.0, 0.002) * G
    wall, pair = at_origin["stack"]
    assert wall == pytest.approx(2.0 * mg / 1000.0, rel=1e-4)
    assert pair == pytest.approx(mg / 1000.0, rel=1e-4)
    # Gross sliding through the impact: v_t = 2 - mu (1 + e) v_n, spin 5 mu (1 + e) v_n / (2 R)
    # (1 %: the contact point's lever R - h/2, as in test_walls_and_rest).
    e, spin, vt = at_origin["oblique"]
    assert 0.6 < e < 0.8
    assert spin == pytest.approx(5 * 0.2 * (1 + e) * 0.5 / (2 * 0.005), rel=0.01)
    # The slide ends rolling at 5/7 of the initial speed (1 %: the tangential spring's creep).
    _, v, w = at_origin["sliding"]
    assert v == pytest.approx(5.0 / 7.0, rel=0.01) and w * 0.005 == pytest.approx(v, rel=0.01)


@pytest.mark.parametrize("offset", OFFSETS)
def test_a_scene_far_from_the_origin_measures_what_it_measures_at_the_origin(offset, at_origin):
    # 0.1 % of each quantity (the bound); the round-off of float64 centres at 1e4 m is
    # 1.8e-12 m, 2e-6 of the smallest overlap here.
    for got, want in zip(stack_overlaps(offset), at_origin["stack"]):
        assert got == pytest.approx(want, rel=1e-3)
    for got, want in zip(oblique_rebound(offset), at_origin["oblique"]):
        assert got == pytest.approx(want, rel=1e-3)
    for got, want in zip(sliding_stop(offset), at_origin["sliding"]):
        assert got == pytest.approx(want, rel=1e-3)


@wp.kernel
def count_wall_contact(wall_touching: wp.array2d(dtype=wp.uint8), counter: wp.array(dtype=wp.int32)):
    if wall_touching[0, 0] != wp.uint8(0):
        counter[0] = counter[0] + 1


class ContactCounter:
    """Steps of a Simulation that count whether particle 0 touched the first analytic wall at each
    force evaluation: a graph of ``chunk`` steps, each followed by a counting kernel (the
    Simulation's own step, ``_launch_step``, with one launch after it), captured once."""

    def __init__(self, sim, chunk: int):
        self.sim, self.chunk = sim, chunk
        self.counter = wp.zeros(1, dtype=wp.int32, device=sim.device)
        with wp.ScopedCapture(device=sim.device) as capture:
            for k in range(chunk):
                sim._launch_step(first=k == 0)
                wp.launch(count_wall_contact, 1, inputs=[sim.neighbors.wall_touching], outputs=[self.counter],
                          device=sim.device)
        self.graph = capture.graph

    def step(self) -> None:
        self.sim.evaluation.stale.fill_(1)  # (as Simulation.step: the first step predicts afresh)
        wp.capture_launch(self.graph)
        self.sim.step_count += self.chunk

    @property
    def touching(self) -> int:
        assert self.sim.status.numpy()[0] == 0
        return int(self.counter.numpy()[0])


def incline_run(theta_deg: float, mu: float, offset, duration: float = 1.0):
    """A 5 mm ball (k_n = 1e6 N/m: rest overlap 1.2e-8 m) released at its rest overlap on an
    incline through ``offset``: steps in contact, steps, and its motion sampled every 5 ms."""
    theta = math.radians(theta_deg)
    radius, k = 0.005, 1e6
    normal = np.array([math.sin(theta), 0.0, math.cos(theta)])
    downhill = np.array([math.cos(theta), 0.0, -math.sin(theta)])
    o = np.asarray(offset, dtype=np.float64)
    rest = sphere_mass(2500.0, radius) * G * math.cos(theta) / k
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=2500.0, normal_stiffness=k, restitution=0.5, friction=mu)
    b.add_particle("m", radius, o + normal * (radius - rest))
    b.add_plane(o, normal, "m")
    sim = Simulation(b.finalize("cpu"))
    frame = max(1, int(round(0.005 / sim.dt)))
    frames = int(duration / (frame * sim.dt))
    counter = ContactCounter(sim, frame)
    times, along, spin = [], [], []
    for _ in range(frames):
        counter.step()
        state = sim.particle_state()
        times.append(sim.time)
        along.append(float((state["position"][0] - o) @ downhill))
        spin.append(float(state["angular_velocity"][0, 1]))
    return counter.touching, frames * frame, np.array(times), np.array(along), np.array(spin), radius


CASES = {
    # tan 40 deg = 0.84 > 3.5 mu = 0.35: gross sliding, a = g (sin - mu cos), spin 5 mu g cos / (2 R)
    "slides, 0.15 m from the origin": (40.0, 0.1, (0.15, 0.0, 0.1)),
    # tan 20 deg = 0.36 < 3.5 mu = 1.75: rolling without slip, a = 5/7 g sin, omega R = v
    "rolls, 1e4 m from the origin": (20.0, 0.5, (7071.0, 3000.0, -6400.0)),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_stiff_ball_on_an_incline_stays_in_contact_every_step_and_moves_as_analysed(case):
    # Tolerance 0.5 % (the issue's); the fit starts after 20 ms (the release's oscillation about
    # the rest overlap, e = 0.5, has died out by then).
    theta_deg, mu, offset = CASES[case]
    theta = math.radians(theta_deg)
    touching, steps, times, along, spin, radius = incline_run(theta_deg, mu, offset)
    assert touching == steps, f"{steps - touching} of {steps} steps out of contact"
    keep = times > 0.02
    a = 2.0 * np.polyfit(times[keep], along[keep], 2)[0]
    spin_rate = np.polyfit(times[keep], spin[keep], 1)[0]
    if "slides" in case:
        assert a == pytest.approx(G * (math.sin(theta) - mu * math.cos(theta)), rel=5e-3)
        assert spin_rate == pytest.approx(5.0 * mu * G * math.cos(theta) / (2.0 * radius), rel=5e-3)
    else:
        assert a == pytest.approx(5.0 / 7.0 * G * math.sin(theta), rel=5e-3)
        assert spin_rate * radius == pytest.approx(a, rel=5e-3)
