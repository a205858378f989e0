"""JKR cohesion proper (``cohesion_model = "jkr"`` on a Hertz pair) against JKR theory in float64.

Johnson, Kendall and Roberts (1971), with R = R_eff, E*, w the work of adhesion: the contact
radius a and the overlap h are tied by h = a^2/R - sqrt(2 pi w a / E*) and the force is
F = 4 E* a^3 / (3 R) - sqrt(8 pi w E* a^3). At rest with no load F = 0: a^3 = 9 pi w R^2 / (2 E*).
Pulled apart under displacement control the force falls to its least, -3/2 pi w R (the
pull-off), and the contact breaks where h(a) turns, h_c = -(3/4) (pi^2 w^2 R / E*^2)^(1/3).
"""

import math

import numpy as np
import pytest
import warp as wp

from test_contact_law import evaluate_law
from warpdem import SceneBuilder, Simulation
from warpdem.errors import SceneError
from warpdem.kernels.contact_law import COHESION_JKR, HERTZ_MINDLIN, PairParameters

E, NU, W, RHO, R = 1.0e7, 0.3, 0.05, 2500.0, 0.001


def jkr_reference(h, e_star, r, w):
    """(a, F) of JKR at overlap h, float64: the largest real root x = sqrt(a) of x^4 - R c x - R h."""
    c = math.sqrt(2 * math.pi * w / e_star)
    roots = np.roots([1.0, 0.0, 0.0, -r * c, -r * h])
    x = max(z.real for z in roots if abs(z.imag) < 1e-6 * abs(z))
    a = x * x
    return a, 4 * e_star * a**3 / (3 * r) - math.sqrt(8 * math.pi * w * e_star * a**3)


def test_jkr_force_matches_float64_theory_from_breaking_to_compression():
    # Tolerance 2e-4 of the pull-off force (float32 force of a difference of two terms each up
    # to a few times it); the law's own Newton solve runs in float64.
    e_star, r = E / (2 * (1 - NU**2)), R / 2
    params = PairParameters()
    params.normal_model = HERTZ_MINDLIN
    params.normal_stiffness_per_radius = 2 * e_star
    params.tangential_stiffness_ratio = 0.8
    params.friction = 0.5
    params.cohesion_model = COHESION_JKR
    params.surface_energy = W
    h_c = -0.75 * (math.pi**2 * W**2 * r / e_star**2) ** (1 / 3)
    overlaps = np.concatenate([np.linspace(0.998 * h_c, 0.0, 40), np.linspace(0.0, 30 * abs(h_c), 40)[1:]])
    n = len(overlaps)
    normal = wp.array(np.tile([0.0, 0.0, 1.0], (n, 1)), dtype=wp.vec3)
    outputs = [wp.zeros(n, dtype=wp.vec3) for _ in range(3)] + [wp.zeros(n, dtype=float)]
    wp.launch(evaluate_law, n, inputs=[params, normal, wp.array(overlaps, dtype=float), wp.full(n, r, dtype=float),
                                      wp.full(n, 1e-5, dtype=float), wp.zeros(n, dtype=wp.vec3),
                                      wp.zeros(n, dtype=wp.vec3), 0.0], outputs=outputs, device="cpu")
    force = outputs[0].numpy()[:, 2].astype(np.float64)
    pull_off = 1.5 * math.pi * W * r
    reference = np.array([jkr_reference(h, e_star, r, W)[1] for h in overlaps.astype(np.float32)])
    np.testing.assert_allclose(force, reference, atol=2e-4 * pull_off, rtol=0)
    assert reference.min() == pytest.approx(-pull_off, rel=1e-3)  # (the sampled curve passes its least)
    assert force[np.argmin(np.abs(overlaps))] == pytest.approx(-4 / 3 * math.pi * W * r, rel=1e-3)  # snap-in at h = 0


def jkr_pair(separating_speed: float, restitution=1.0, dt="auto"):
    """Two grains at JKR's equilibrium overlap flying apart at ``separating_speed`` (no dashpot
    by default: the force is then JKR's own along the way)."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("g", density=RHO, normal_model="hertz", youngs_modulus=E, poisson_ratio=NU, restitution=restitution,
                   friction=0.5, cohesion_model="jkr", surface_energy=W)
    e_star, r = E / (2 * (1 - NU**2)), R / 2
    a_eq = (9 * math.pi * W * r**2 / (2 * e_star)) ** (1 / 3)
    h_eq = a_eq**2 / r - math.sqrt(2 * math.pi * W * a_eq / e_star)
    b.add_particle("g", R, (0.0, 0.0, -(R - h_eq / 2)), velocity=(0.0, 0.0, -separating_speed / 2))
    b.add_particle("g", R, (0.0, 0.0, R - h_eq / 2), velocity=(0.0, 0.0, separating_speed / 2))
    return Simulation(b.finalize("cpu"), max_impact_speed=0.01, dt=dt), h_eq, e_star, r


def test_a_jkr_pair_rests_at_its_equilibrium_overlap():
    # Started at h_eq at rest: it stays there (within 0.5 % of h_eq = 6.7e-7 m after 200 steps;
    # measured 0.013 %).
    sim, h_eq, _, _ = jkr_pair(0.0, restitution=0.2)
    sim.step(200)
    p = sim.state.position.numpy().astype(np.float64)
    assert 2 * R - (p[1, 2] - p[0, 2]) == pytest.approx(h_eq, rel=0.005)


def test_a_jkr_pair_pulled_apart_pulls_off_at_three_halves_pi_w_r_and_breaks_at_h_c():
    # Separating at 0.3 m/s (enough to break free: the work to break, 1.0e-10 J, needs 6.2e-3 m/s;
    # a pair at 0.002 m/s stays bound)
    # through the stable branch: the largest pull within 2 % of 3/2 pi w R* (measured 0.007 %),
    # the last overlap with a force within 5 % of h_c (measured 1.2 %: a step of 4e-8 s moves
    # the grains 2 % of |h_c|).
    sim, h_eq, e_star, r = jkr_pair(0.3, dt=4e-8)
    pulls, last_touching = [], None
    for _ in range(4000):
        sim.step(1)
        p = sim.state.position.numpy().astype(np.float64)
        h = 2 * R - (p[1, 2] - p[0, 2])
        f = float(sim.forces.force.numpy()[1, 2])  # on the upper grain: negative while it pulls
        if f != 0.0:
            pulls.append(-f)
            last_touching = h
        elif last_touching is not None:
            break
    pull_off = 1.5 * math.pi * W * r
    h_c = -0.75 * (math.pi**2 * W**2 * r / e_star**2) ** (1 / 3)
    assert max(pulls) == pytest.approx(pull_off, rel=0.02)
    assert last_touching == pytest.approx(h_c, rel=0.05)
    v = sim.state.velocity.numpy()
    assert v[1, 2] - v[0, 2] > 0.0  # apart, and flying apart
    bound, _, _, _ = jkr_pair(0.002, dt=4e-8)
    bound.step(4000)
    assert bound.measure().contacts == 1


@pytest.mark.parametrize("props, key", [
    (dict(normal_stiffness=1e5, restitution=0.5, cohesion_model="jkr", surface_energy=0.1), "cohesion_model"),
    (dict(normal_model="hertz", youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, cohesion_model="jkr"),
     "surface_energy"),
    (dict(normal_model="hertz", youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, surface_energy=0.1),
     "surface_energy"),
])
def test_bad_jkr_keys_name_the_key(props, key):
    with pytest.raises(SceneError) as error:
        SceneBuilder().add_material("m", density=2500.0, friction=0.3, **props)
    assert error.value.key == f"materials.m.{key}"
