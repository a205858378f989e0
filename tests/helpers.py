"""Small scenes and analytic references shared by the tests (float64 NumPy)."""

from __future__ import annotations

import math

import numpy as np

from warpdem import SceneBuilder, Simulation


def sphere_mass(density: float, radius: float) -> float:
    return density * 4.0 / 3.0 * math.pi * radius**3


def linear_contact(k: float, m_eff: float, e: float) -> tuple[float, float]:
    """(gamma_n 1/s, contact time s) of the linear spring-dashpot with restitution e."""
    log_e = math.log(e)
    gamma = 2.0 * math.sqrt(k / m_eff) * (-log_e) / math.sqrt(math.pi**2 + log_e**2)
    return gamma, math.pi / math.sqrt(k / m_eff - gamma**2 / 4.0)


def head_on(e: float, *, wall: bool, k=1e5, radius=0.005, density=2500.0, speed=0.5, gap=0.001, friction=0.0,
            device="cpu"):
    """Two equal spheres approaching head-on at +-speed (or one sphere against a plane at z = 0)."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=density, normal_stiffness=k, restitution=e, friction=friction)
    if wall:
        b.add_particle("m", radius, (0.0, 0.0, radius + gap), velocity=(0.0, 0.0, -speed))
        b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    else:
        b.add_particle("m", radius, (0.0, 0.0, -(radius + gap / 2)), velocity=(0.0, 0.0, speed))
        b.add_particle("m", radius, (0.0, 0.0, radius + gap / 2), velocity=(0.0, 0.0, -speed))
    return b.finalize(device)


def run_until(sim: Simulation, seconds: float) -> None:
    sim.step(max(1, int(math.ceil(seconds / sim.dt))))


def free_cloud(count_per_axis=4, radius=0.005, spacing_factor=1.02, speed=0.3, restitution=1.0, friction=0.0, seed=3,
               device="cpu", k=1e5, check_overlaps=True):
    """A box of spheres on a lattice with random velocities, no gravity, no walls."""
    rng = np.random.default_rng(seed)
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=2500.0, normal_stiffness=k, restitution=restitution, friction=friction,
                   poisson_ratio=0.3)
    s = 2.0 * radius * spacing_factor
    axis = s * np.arange(count_per_axis)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    v = rng.normal(size=grid.shape) * speed
    v -= v.mean(axis=0)  # zero total momentum, so drift is visible
    w = rng.normal(size=grid.shape) * speed / radius
    b.add_particles("m", radius, grid, velocities=v, angular_velocities=w)
    return b.finalize(device, check_overlaps=check_overlaps)


def nvrtc_available() -> bool:
    """Whether this Warp build can compile CUDA code here (NVRTC), with or without a GPU."""
    try:
        from warp._src import context
    except ImportError:  # Warp < 1.15 keeps it at the top level
        from warp import context
    runtime = context.runtime
    return bool(getattr(runtime, "is_cuda_enabled", False) and getattr(runtime, "nvrtc_supported_archs", None))
