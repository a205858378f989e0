"""The stable time step: warpdem.engine.stability's linear maps against the kernels, and dt = "auto" on a
settled dense bed over the damping, restitution and stiffness ratios a user may give."""

import numpy as np
import pytest

from helpers import sphere_mass
from warpdem import SceneBuilder, Simulation
from warpdem.engine import stability
from warpdem.engine.timestep import contact_kinds

G = 9.81


def resting_ball(k_t_ratio: float, damping_ratio: float, restitution: float, friction: float = 10.0):
    """A 4 mm ball resting on a plane at its rest overlap, nudged sideways: with a friction this
    high its contact sticks, and the contact point oscillates tangentially (and its normal
    overlap about the rest value)."""
    radius, k = 0.002, 1000.0
    rest = sphere_mass(2500.0, radius) * G / k
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("m", density=2500.0, normal_stiffness=k, tangential_stiffness=k_t_ratio * k,
                   restitution=restitution, friction=friction, tangential_damping_ratio=damping_ratio)
    b.add_particle("m", radius, (0.0, 0.0, radius - 0.7 * rest), velocity=(1e-4, 0.0, 0.0))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    return b


def growth(builder, dt: float, integrator: str) -> float:
    """How much the contact's motion grows over 200 steps: the largest slip velocity v_x - R
    omega_y, and normal velocity, over steps 300-400 against steps 100-200, the larger of the two
    (early: an unstable mode grows until friction caps it; the ball's steady roll is a mode of
    no frequency, which the slip leaves out)."""
    sim = Simulation(builder.finalize("cpu"), integrator=integrator, dt=dt, check_time_step=False)
    slip, normal = [], []
    for _ in range(400):
        sim.step(1)
        v, w = sim.particle_state()["velocity"][0], sim.particle_state()["angular_velocity"][0]
        slip.append(abs(v[0] - 0.002 * w[1]))
        normal.append(abs(v[2]))
    return max(max(a[300:]) / max(a[100:200]) for a in (slip, normal))


@pytest.mark.parametrize("k_t_ratio, damping_ratio", [(2.0 / 7.0, 0.0), (2.0 / 7.0, 0.5), (1.0, 1.0)])
def test_the_kernels_go_unstable_where_the_linear_map_says(k_t_ratio, damping_ratio):
    # The largest stable dt of the contact alone (its normal and sticking tangential modes, the
    # spring summed by the force stage): 3 % below it the ball's motion decays, 3 % above it
    # grows (the margin covers what linearising leaves out: the contact's normal turning with
    # the roll, the lever R - h/2). gear5: the limits of dt = "auto"; verlet's lie at 2-6 steps
    # per contact, where the ball leaves the plane within a step (the linear contact is gone),
    # and far below the 10 steps per contact warpdem allows anyway.
    integrator = "gear5"
    builder = resting_ball(k_t_ratio, damping_ratio, restitution=0.5)
    kind = next(k for k in contact_kinds(builder.finalize("cpu")) if "wall" in k.description)  # (the plane's)
    limit = stability.largest_stable_dt(integrator, kind, kind.seconds)
    # (an undamped mode neither grows nor decays below the limit: Gear's own 1e-7 per step)
    assert growth(resting_ball(k_t_ratio, damping_ratio, 0.5), 0.97 * limit, integrator) < 1.001
    assert growth(resting_ball(k_t_ratio, damping_ratio, 0.5), 1.03 * limit, integrator) > 1.05


@pytest.fixture(scope="module")
def settled_box():
    return settled_box_bed()


def settled_box_bed():
    """About 200 grains of 4 mm settled into a box with verlet at a small step: their positions
    and the box's half width (m)."""
    rng = np.random.default_rng(5)
    radius = 0.002
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("glass", density=2500.0, normal_stiffness=1e3, restitution=0.5, friction=0.5)
    side, layers, pitch = 6, 6, 2.2 * radius
    grid = np.stack(np.meshgrid(*(np.arange(side),) * 2, np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    points = (grid - [side / 2 - 0.5, side / 2 - 0.5, 0.0]) * pitch + [0.0, 0.0, 1.2 * radius]
    b.add_particles("glass", radius, points + rng.uniform(-0.05, 0.05, points.shape) * radius,
                    velocities=rng.normal(scale=0.05, size=points.shape))
    add_box(b, "glass", 0.5 * side * pitch + 0.5 * radius)
    sim = Simulation(b.finalize("cpu"), integrator="verlet", min_steps_per_contact=40)
    sim.step(int(0.8 / sim.dt))
    return sim.particle_state()["position"], 0.5 * side * pitch + 0.5 * radius


def add_box(builder, material: str, half: float) -> None:
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material)
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            point, normal = np.zeros(3), np.zeros(3)
            point[axis], normal[axis] = -sign * half, sign
            builder.add_plane(point, normal, material)


SWEEP = [(e, k_t, g_t) for e in (0.3, 0.5, 0.9) for k_t in (2.0 / 7.0, 1.0) for g_t in (0.0, 0.5, 1.0)]


@pytest.mark.parametrize("restitution, k_t_ratio, damping_ratio", SWEEP,
                         ids=[f"e{e}-kt{k:.2f}-gt{g}" for e, k, g in SWEEP])
def test_gear5_at_the_auto_step_keeps_a_settled_bed_at_rest(settled_box, restitution, k_t_ratio, damping_ratio):
    # The settled bed restarted (its springs unloaded) shifts a little while friction loads, then
    # settles again: its kinetic energy must end below 1e-2 of its first peak. An unstable step
    # (at the old "auto", gamma_t = gamma_n / 2 took 34 steps per contact where the bed needs 53)
    # lets the collective modes grow from round-off instead: by orders of magnitude in 0.2 s.
    positions, half = settled_box
    b = SceneBuilder(gravity=(0.0, 0.0, -G))
    b.add_material("glass", density=2500.0, normal_stiffness=1e3, tangential_stiffness=k_t_ratio * 1e3,
                   restitution=restitution, friction=0.5, tangential_damping_ratio=damping_ratio)
    b.add_particles("glass", 0.002, positions)
    add_box(b, "glass", half)
    sim = Simulation(b.finalize("cpu"), integrator="gear5")
    energies = []
    for _ in range(20):
        sim.step(max(1, int(0.01 / sim.dt)))
        energies.append(sim.measure().kinetic_total)
    assert energies[-1] < 1e-2 * max(energies), (sim.steps_per_contact, energies)


@pytest.mark.parametrize("integrator", ["gear5", "verlet", "euler"])
@pytest.mark.parametrize("partner", ["wall", "sphere"])
def test_the_bed_map_of_one_contact_is_the_single_contact_map(integrator, partner):
    """bed_stability's step map of a network of one contact (a grain on a wall, or two equal
    grains touching) has the single contact's spectral radius and largest stable dt: the two
    modules build their maps independently (state vectors of grains, against one of the
    relative motion in arc length)."""
    from types import SimpleNamespace

    from warpdem.analysis.bed_stability import BedNetwork

    radius, mass, k_n = 0.002, 8.4e-5, 1000.0
    k_t, gamma_n, gamma_t = 0.5 * k_n, 120.0, 60.0  # gamma: 1/s, of the contact's m_eff
    grains = 1 if partner == "wall" else 2
    m_eff = mass if partner == "wall" else 0.5 * mass
    network = BedNetwork(
        i=np.array([0]), j=np.array([-1 if partner == "wall" else 1]), normal=np.array([[0.0, 0.6, 0.8]]),
        arm_i=np.array([radius]), arm_j=np.array([0.0 if partner == "wall" else radius]),
        k_n=np.array([k_n]), k_t=np.array([k_t]), c_n=np.array([gamma_n * m_eff]), c_t=np.array([gamma_t * m_eff]),
        mass=np.full(grains, mass), inertia=np.full(grains, 0.4 * mass * radius**2))
    contact = SimpleNamespace(stiffness=k_n, effective_mass=m_eff, normal_damping=gamma_n,
                              tangential_stiffness=k_t, tangential_damping=gamma_t)
    limit = stability.largest_stable_dt(integrator, contact, upper=1e-2)

    def single(dt):  # the contact's two modes; the network also has free modes (1: a spin about n, ...)
        return max(1.0, stability.spectral_radius(integrator, (k_n / m_eff) ** 0.5 * dt, gamma_n * dt),
                   stability.spectral_radius(integrator, (k_t / m_eff) ** 0.5 * dt, gamma_t * dt, tangential=True))

    for factor in (0.9, 1.2, 1.4):  # stable and not (gear5's limit is its undamped mode's: above it, damped ones)
        want = single(factor * limit)
        # Power iteration over 1000 steps (the growth of the last 500): the dominant modulus to ~1e-4.
        assert abs(network.growth_per_step(integrator, factor * limit, steps=1000) - want) < 1e-3 * want, factor
    # The edge where the growth passes 1 + 2e-4 (network's tolerance), bisected on the single
    # contact's maps, against nine geometric bisections of [0.8, 1.6] x limit (0.1 % apart).
    low, high = 0.8 * limit, 1.6 * limit
    for _ in range(40):
        low, high = ((low + high) / 2, high) if single((low + high) / 2) <= 1.0002 else (low, (low + high) / 2)
    got = network.largest_stable_dt(integrator, upper=1.6 * limit, lower=0.8 * limit, steps=1000)
    assert abs(got / low - 1.0) < 0.005
