"""The linear stability of a whole bed: every contact of a Simulation linearised, and the exact
linear step map of an integrator on them.

``warpdem.engine.stability`` chooses dt from single contacts and a dense bed's equivalent contact (mass
m_eff / c); this module measures c on real beds (``tools/stability_study.py``) and lets a user
check a time step against their own settled bed:

    network = BedNetwork.of(simulation)                 # the touching contacts, all sticking
    network.growth_per_step("gear5", dt)                # > 1: the bed's modes grow at this dt
    network.largest_stable_dt("gear5", upper=sim.dt * 2)

Linearisation (about the current state): each touching contact is a normal spring-dashpot
(k_n, c_n = gamma_n m_eff; a Hertz contact's at its overlap h: the tangent stiffness
2 E* sqrt(R* h)) along its normal n and a sticking tangential spring-dashpot (k_t,
c_t) whose spring xi the force stage sums from the predicted slip velocity, with the lever arms
R - h/2 of both partners (walls and wall spheres fixed); the spheres' translations and spins are
integrated as the kernels do (Gear-5's Nordsieck rows, velocity Verlet, semi-implicit Euler).
The contacts' normals and arms are frozen (a geometric stiffness from the preload and a
Coulomb cap are left out: small, and a slip only removes stiffness). The growth per step comes
from power iteration: the norm over everything but the positions (a free or rolling grain's
steady motion grows its position linearly, which is no instability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from warpdem.engine.stability import GEAR5_CORRECTOR, _PASCAL


@dataclass
class BedNetwork:
    """The touching contacts of a bed, linearised (arrays over K contacts, N particles; SI)."""

    i: np.ndarray
    """First partner of each contact (a particle index), (K,)."""
    j: np.ndarray
    """Second partner (a particle index, or -1 for a wall or wall sphere), (K,)."""
    normal: np.ndarray
    """Unit normal from j into i, (K, 3)."""
    arm_i: np.ndarray
    """R_i - h/2, m, (K,)."""
    arm_j: np.ndarray
    """R_j - h/2 (0 for a wall), m, (K,)."""
    k_n: np.ndarray
    """N/m, (K,)."""
    k_t: np.ndarray
    """N/m, (K,)."""
    c_n: np.ndarray
    """gamma_n m_eff, kg/s, (K,)."""
    c_t: np.ndarray
    """gamma_t m_eff, kg/s, (K,)."""
    mass: np.ndarray
    """kg, (N,)."""
    inertia: np.ndarray
    """kg m^2, (N,)."""

    @property
    def count(self) -> int:
        return len(self.mass)

    @classmethod
    def of(cls, sim) -> "BedNetwork":
        """The contacts that touched at ``sim``'s last step (its device order)."""
        return _network_of(sim)

    def _relative_velocity(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        wall = self.j < 0
        j = np.maximum(self.j, 0)
        vj = np.where(wall[:, None], 0.0, v[j])
        wj = np.where(wall[:, None], 0.0, w[j])
        return v[self.i] - vj - np.cross(self.arm_i[:, None] * w[self.i] + self.arm_j[:, None] * wj, self.normal)

    def slip_velocity(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The contacts' tangential relative velocity (K, 3) from velocities and spins (N, 3)."""
        relative = self._relative_velocity(v, w)
        return relative - np.sum(relative * self.normal, axis=1)[:, None] * self.normal

    def forces(self, dx: np.ndarray, v: np.ndarray, w: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force and torque (N, 3) on each particle at displacements ``dx``, velocities, spins and
        tangential springs ``xi`` (K, 3)."""
        relative = self._relative_velocity(v, w)
        normal_speed = np.sum(relative * self.normal, axis=1)
        slip = relative - normal_speed[:, None] * self.normal
        wall = self.j < 0
        dxj = np.where(wall[:, None], 0.0, dx[np.maximum(self.j, 0)])
        deeper = -np.sum((dx[self.i] - dxj) * self.normal, axis=1)
        tangential = -self.k_t[:, None] * xi - self.c_t[:, None] * slip
        f = (self.k_n * deeper - self.c_n * normal_speed)[:, None] * self.normal + tangential
        turn = np.cross(self.normal, tangential)
        force, torque = np.zeros((self.count, 3)), np.zeros((self.count, 3))
        np.add.at(force, self.i, f)
        np.add.at(torque, self.i, -self.arm_i[:, None] * turn)
        np.add.at(force, self.j[~wall], -f[~wall])
        np.add.at(torque, self.j[~wall], -self.arm_j[~wall, None] * turn[~wall])
        return force, torque

    def step_map(self, integrator: str, dt: float):
        """(size, step): one step of ``integrator`` at ``dt`` on a flat state vector (positions
        first; the rest as the kernels hold it, scaled to lengths)."""
        n, k = self.count, len(self.i)
        m, inertia = self.mass[:, None], self.inertia[:, None]
        rows = 6 if integrator == "gear5" else 3
        size = 2 * rows * n * 3 + k * 3

        def step(state: np.ndarray) -> np.ndarray:
            y = state[: rows * n * 3].reshape(rows, n, 3)
            z = state[rows * n * 3: 2 * rows * n * 3].reshape(rows, n, 3)
            xi = state[2 * rows * n * 3:].reshape(k, 3)
            xi = xi - np.sum(xi * self.normal, axis=1)[:, None] * self.normal
            if integrator == "gear5":  # Nordsieck rows of the translation (y) and of the spin (z, row 0 unused)
                yp, zp = np.einsum("ij,jnk->ink", _PASCAL, y), np.einsum("ij,jnk->ink", _PASCAL, z)
                zp[0] = 0.0
                vp, wp = yp[1] / dt, zp[1] / dt
                xi = xi + self.slip_velocity(vp, wp) * dt
                f, t = self.forces(yp[0], vp, wp, xi)
                y = yp + GEAR5_CORRECTOR[:, None, None] * (0.5 * dt * dt * f / m - yp[2])[None]
                z = zp + GEAR5_CORRECTOR[:, None, None] * (0.5 * dt * dt * t / inertia - zp[2])[None]
                z[0] = 0.0
            else:  # (x, v dt, a dt^2) and (omega dt, alpha dt^2, -)
                x, v, a = y[0], y[1] / dt, y[2] / (dt * dt)
                w, alpha = z[0] / dt, z[1] / (dt * dt)
                if integrator == "verlet":
                    xp, vp, wp = x + v * dt + 0.5 * dt * dt * a, v + a * dt, w + alpha * dt
                    xi = xi + self.slip_velocity(vp, wp) * dt
                    f, t = self.forces(xp, vp, wp, xi)
                    v, w = v + 0.5 * dt * (a + f / m), w + 0.5 * dt * (alpha + t / inertia)
                    x, a, alpha = xp, f / m, t / inertia
                else:
                    xi = xi + self.slip_velocity(v, w) * dt
                    f, t = self.forces(x, v, w, xi)
                    a, alpha = f / m, t / inertia
                    v, w = v + dt * a, w + dt * alpha
                    x = x + dt * v
                y = np.stack([x, v * dt, a * dt * dt])
                z = np.stack([w * dt, alpha * dt * dt, np.zeros_like(w)])
            return np.concatenate([y.ravel(), z.ravel(), xi.ravel()])

        return size, step

    def growth_per_step(self, integrator: str, dt: float, steps: int = 3000, seed: int = 0) -> float:
        """The factor by which the bed's fastest growing mode grows per step at ``dt`` (power
        iteration over ``steps`` steps, measured over the second half; <= 1: stable)."""
        size, step = self.step_map(integrator, dt)
        state = np.random.default_rng(seed).normal(size=size)
        state /= np.linalg.norm(state)
        positions = self.count * 3
        log_growth, counted = 0.0, 0
        for k in range(steps):
            state = step(state)
            if (k + 1) % 50 == 0:
                norm = float(np.linalg.norm(state[positions:]))
                if k + 1 > steps // 2:
                    log_growth += math.log(norm)
                    counted += 50
                state /= norm
        return math.exp(log_growth / max(counted, 1))

    def largest_stable_dt(self, integrator: str, upper: float, lower: float = 0.0, steps: int = 3000,
                          tolerance: float = 2e-4, bisections: int = 9) -> float:
        """The largest dt in [lower, upper] (s) at which the growth per step stays below
        1 + ``tolerance`` (geometric bisection; ``lower`` > 0 taken as stable)."""
        if self.growth_per_step(integrator, upper, steps) <= 1.0 + tolerance:
            return upper
        low, high = (lower if lower > 0 else upper / 64.0), upper
        for _ in range(bisections):
            middle = math.sqrt(low * high)
            if self.growth_per_step(integrator, middle, steps) <= 1.0 + tolerance:
                low = middle
            else:
                high = middle
        return low


def _network_of(sim) -> BedNetwork:
    model, lists = sim.model, sim.neighbors
    order = sim.state.particle_order
    x = sim.state.position.numpy()
    radius = sim.state.radius.numpy().astype(np.float64)
    material = sim.state.material.numpy()
    mass = model.particle_mass_host[order]
    inertia = model.particle_inertia_host[order]
    owner, entries = lists._entries()
    touching = lists.pair_touching.numpy()[entries].astype(bool)
    owner, key = owner[touching], lists.pair_key.numpy()[entries][touching]
    period, axis = model.periodic_length, np.asarray(model.periodic_axis)
    sphere_x = sim.wall_sphere_positions() if model.wall_sphere_count else np.zeros((0, 3))
    sphere_wall = model.wall_sphere_wall.numpy()
    wall_material = model.wall_material.numpy()
    rows = []

    def record(i, j, normal, h, other_radius, other_material, r_eff, m_eff):
        pair = model.pair_table[material[i] * model.material_count + other_material]
        rows.append((i, j, normal, radius[i] - h / 2, other_radius - h / 2 if j >= 0 else 0.0,
                     pair.normal_stiffness_at(r_eff, h), pair.tangential_stiffness_at(r_eff, h),
                     pair.normal_damping_at(r_eff, m_eff, h) * m_eff,
                     pair.tangential_damping_at(r_eff, m_eff, h) * m_eff))

    def sphere_contact(i, j, d, other_radius, other_material, other_mass):
        if period > 0:
            d = d - np.round((d @ axis) / period) * period * axis
        distance = float(np.linalg.norm(d))
        m_eff = mass[i] * other_mass / (mass[i] + other_mass) if np.isfinite(other_mass) else mass[i]
        record(i, j, d / distance, radius[i] + other_radius - distance, other_radius, other_material,
               radius[i] * other_radius / (radius[i] + other_radius), m_eff)

    walls = model.wall_count
    for i, p in zip(owner, key):
        if p >= 0:
            sphere_contact(i, p, x[i] - x[p], radius[p], material[p], mass[p])
        else:
            s = -p - 1 - walls
            sphere_contact(i, -1, x[i] - sphere_x[s], model.wall_sphere_radius_host[s], wall_material[sphere_wall[s]],
                           np.inf)
    sim.forces.update_walls(sim.state, 0.0)
    points, directions = sim.forces.wall_point.numpy(), sim.forces.wall_direction.numpy()
    wall_touching, history_row = lists.wall_touching.numpy(), lists.wall_history_row.numpy()
    for w in range(walls):
        if history_row[w] < 0:
            continue
        for i in np.flatnonzero(wall_touching[history_row[w]]):  # (a plane or cylinder: R_eff = R_i, m_eff = m_i)
            normal, h = _wall_normal_and_overlap(model.walls[w], points[w], directions[w], x[i], radius[i])
            record(i, -1, normal, h, 0.0, wall_material[w], radius[i], mass[i])
    if not rows:
        raise ValueError("the bed has no touching contacts")
    columns = [np.array(c) for c in zip(*rows)]
    return BedNetwork(i=columns[0].astype(np.int64), j=columns[1].astype(np.int64), normal=np.stack(columns[2]),
                      arm_i=columns[3], arm_j=columns[4], k_n=columns[5], k_t=columns[6], c_n=columns[7],
                      c_t=columns[8], mass=mass, inertia=inertia)


def _wall_normal_and_overlap(wall, point: np.ndarray, direction: np.ndarray, x: np.ndarray, radius: float):
    """A plane's or cylinder's unit normal into the grain at x and the grain's overlap h (m)."""
    if wall.kind == "plane":
        return direction, radius - (x - point) @ direction
    offset = x - point
    radial = offset - (offset @ direction) * direction
    rho = float(np.linalg.norm(radial))
    side = 1.0 if wall.side == "inside" else -1.0
    return -side * radial / rho, radius - side * (wall.radius - rho)
