"""The contact law (``spring_dashpot_contact``, ``contact_spring_energy``) against an independent float64 NumPy version of
the documented formulas, over random contacts: sticking and sliding, new springs and old ones
whose contact normal has turned by small and by large angles (the two paths of the spring's
rotation onto the tangent plane); in both tangential conventions (LAMMPS' default and
LIGGGHTS' projected spring)."""

import numpy as np
import pytest
import warp as wp

from warpdem.kernels.contact_law import (PairParameters, TANGENTIAL_PROJECTED, contact_spring_energy,
                                        spring_dashpot_contact)


@wp.kernel
def evaluate_law(
    params: PairParameters,
    normal_in: wp.array(dtype=wp.vec3),
    overlap_in: wp.array(dtype=float),
    effective_radius_in: wp.array(dtype=float),
    effective_mass_in: wp.array(dtype=float),
    velocity_in: wp.array(dtype=wp.vec3),
    displacement_in: wp.array(dtype=wp.vec3),
    history_dt: float,
    normal_force_out: wp.array(dtype=wp.vec3),
    tangential_force_out: wp.array(dtype=wp.vec3),
    displacement_out: wp.array(dtype=wp.vec3),
    energy_out: wp.array(dtype=float),
):
    i = wp.tid()
    f_n, f_t, xi = spring_dashpot_contact(params, normal_in[i], overlap_in[i], effective_radius_in[i],
                                          effective_mass_in[i], velocity_in[i], displacement_in[i], history_dt)
    e = contact_spring_energy(params, effective_radius_in[i], overlap_in[i], xi)
    normal_force_out[i] = f_n
    tangential_force_out[i] = f_t
    displacement_out[i] = xi
    energy_out[i] = e


def reference_law(p, n, h, radius, mass, v, d, dt, projected=False):
    """The law of ``warpdem.kernels.contact_law``'s docstring, in float64, one contact at a time;
    ``projected``: LIGGGHTS' tangential convention."""
    k_n = p["normal_stiffness"] + p["normal_stiffness_per_radius"] * radius
    k_t = p["tangential_stiffness"] + p["tangential_stiffness_ratio"] * k_n
    gamma_n = p["normal_damping"] + 2.0 * p["normal_damping_ratio"] * np.sqrt(k_n / mass)
    v_n = v @ n
    v_t = v - v_n * n
    f_n_magnitude = k_n * h - gamma_n * mass * v_n
    gamma_t = p["tangential_damping"] + p["tangential_damping_ratio"] * gamma_n
    limit = p["friction"] * abs(f_n_magnitude)
    if projected:  # projected, the spring alone capped, no dashpot while sliding
        xi = d - (d @ n) * n + v_t * dt
        spring = -k_t * xi
        trial = np.linalg.norm(spring)
        sliding = trial > limit
        near_limit = abs(trial - limit) <= 1e-4 * max(limit, trial)
        f_t = spring * limit / trial if sliding else spring - gamma_t * mass * v_t
        if sliding:
            xi = -f_t / k_t
        energy = 0.5 * k_n * h * h + 0.5 * k_t * xi @ xi
        return f_n_magnitude * n, f_t, xi, np.linalg.norm(xi), energy, sliding, near_limit
    xi = d - (d @ n) * n  # rotated onto the tangent plane: projected, its length kept
    if np.linalg.norm(xi) > 0.0:
        xi = xi * np.linalg.norm(d) / np.linalg.norm(xi)
    xi = xi + v_t * dt
    f_t = -k_t * xi - gamma_t * mass * v_t
    trial = np.linalg.norm(f_t)
    sliding = trial > limit
    near_limit = abs(trial - limit) <= 1e-4 * max(limit, trial)
    spring_scale = np.linalg.norm(xi)
    if sliding:
        f_t = f_t * limit / np.linalg.norm(f_t)
        xi = (-gamma_t * mass * v_t - f_t) / k_t
        # A difference of two forces over k_t: float32 rounds it relative to the larger of them.
        spring_scale = max(np.linalg.norm(xi), (np.linalg.norm(gamma_t * mass * v_t) + np.linalg.norm(f_t)) / k_t)
    energy = 0.5 * k_n * h * h + 0.5 * k_t * xi @ xi
    return f_n_magnitude * n, f_t, xi, spring_scale, energy, sliding, near_limit


@pytest.mark.parametrize("convention", ["lammps", "liggghts"])
@pytest.mark.parametrize("tangential_damping_ratio", [0.0, 0.5])
def test_contact_law_matches_a_float64_reference(tangential_damping_ratio, convention):
    """gamma_t is the sum of a fixed rate and a ratio of the pair's gamma_n: the ratio's case
    has both parts non-zero, so that each is checked."""
    projected = convention == "liggghts"
    rng = np.random.default_rng(11)
    count = 4000
    p = dict(normal_stiffness=2.0e4, normal_stiffness_per_radius=3.0e6, tangential_stiffness=1.0e3,
             tangential_stiffness_ratio=2.0 / 7.0, normal_damping=5.0, normal_damping_ratio=0.2,
             tangential_damping=30.0, tangential_damping_ratio=tangential_damping_ratio, friction=0.4)
    params = PairParameters()
    for key, value in p.items():
        setattr(params, key, value)
    params.clip_normal_force = 0
    params.tangential_convention = TANGENTIAL_PROJECTED if projected else 0
    dt = 2.0e-5
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    overlap = rng.uniform(1e-7, 5e-5, count)
    radius = rng.uniform(1e-3, 3e-3, count)
    mass = rng.uniform(1e-5, 1e-4, count)
    v = rng.normal(size=(count, 3)) * rng.choice([1e-4, 1e-2, 0.3], count)[:, None]
    # Springs of old contacts: in the plane of the last step's normal, which has turned by an
    # angle from 1e-5 rad (the series path, tilt = sin^2 < 1e-3) to 0.3 rad (the exact path).
    angle = 10.0 ** rng.uniform(-5, np.log10(0.3), count)
    in_plane = np.cross(n, rng.normal(size=(count, 3)))
    in_plane /= np.linalg.norm(in_plane, axis=1)[:, None]
    d = (np.cos(angle)[:, None] * in_plane + np.sin(angle)[:, None] * n) * rng.uniform(1e-8, 2e-5, count)[:, None]
    d[: count // 10] = 0.0  # new contacts
    tilt = np.sin(angle) ** 2
    assert (tilt[count // 10:] < 1e-3).sum() > 500 and (tilt[count // 10:] >= 1e-3).sum() > 500

    f32 = lambda a, t=float: wp.array(a.astype(np.float32), dtype=t)  # noqa: E731
    outs = [wp.zeros(count, dtype=wp.vec3) for _ in range(3)] + [wp.zeros(count, dtype=float)]
    wp.launch(evaluate_law, count, inputs=[params, f32(n, wp.vec3), f32(overlap), f32(radius), f32(mass),
                                           f32(v, wp.vec3), f32(d, wp.vec3), dt], outputs=outs, device="cpu")
    got = [o.numpy().astype(np.float64) for o in outs]

    # The inputs as float32 sees them, so that only the law's own arithmetic is compared.
    as32 = lambda a: a.astype(np.float32).astype(np.float64)  # noqa: E731
    n, overlap, radius, mass, v, d = map(as32, (n, overlap, radius, mass, v, d))
    sliding_count = 0
    compared = 0
    for i in range(count):
        f_n, f_t, xi, spring_scale, energy, sliding, near_limit = reference_law(p, n[i], overlap[i], radius[i], mass[i], v[i],
                                                                  d[i], dt, projected)
        sliding_count += sliding
        if near_limit:  # within 1e-4 of the Coulomb limit float32 may take the other branch
            continue
        compared += 1
        # float32 evaluation of a few dozen operations: a relative 1e-5 of each quantity's scale
        # (about 100 float32 roundings of 6e-8).
        for name, want, have, scale in (("normal force", f_n, got[0][i], np.linalg.norm(f_n)),
                                        ("tangential force", f_t, got[1][i], np.linalg.norm(f_t)),
                                        ("spring", xi, got[2][i], spring_scale)):
            scale = max(scale, 1e-30)
            assert np.linalg.norm(have - want) <= 1e-5 * scale, (name, i, want, have)
        assert abs(got[3][i] - energy) <= 1e-5 * max(energy, 1e-30), ("energy", i)
    assert compared > 0.99 * count
    assert count // 10 < sliding_count < count - count // 10  # both regimes are exercised
