"""Contact time and the choice of the time step.

A linear spring-dashpot contact of stiffness k, damping rate gamma and effective mass m_eff
lasts (until the overlap returns to zero)

    T_c = pi / sqrt(k / m_eff - gamma^2 / 4)        (s)

``dt = "auto"`` takes T_c / min_steps_per_contact for the shortest T_c of the scene, so that
every contact is resolved in at least that many steps (default 20; the seed asks for >= 10).
A dt leaving fewer than 10 steps per contact is refused. Both "auto" and a given dt are also
checked against the integrator's linear stability on every contact kind, its normal and its
sticking tangential mode with their dashpots, alone and as a dense bed's collective modes
(``warpdem.engine.stability``): "auto" shrinks to stay stable in all of them; a given dt that a single
contact cannot take is refused, one that only a dense bed cannot take is run with a warning.

The shortest contact is found among the extreme particles of each material: k / m_eff grows
as particles get lighter (for a constant stiffness, and for k = 2 E* R_eff, where
m_eff / k ~ R^2), so the lightest particle of each material against the lightest of every
other material and against every wall gives the minimum. The heaviest ones are checked too,
since a constant damping rate is relatively strongest for them (a contact must not be
overdamped: it could not rebound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from warpdem.errors import SceneError

MIN_STEPS_PER_CONTACT = 10
"""Fewest time steps per contact that warpdem accepts (the seed's criterion)."""


@dataclass(frozen=True)
class ContactTime:
    """One kind of contact of a scene (the extreme particles of a material against a partner)."""

    seconds: float
    """Contact time T_c, s."""
    description: str
    """Which contact it is, for messages."""
    stiffness: float
    """k_n, N/m."""
    effective_mass: float
    """m_eff, kg."""
    normal_damping: float = 0.0
    """gamma_n, 1/s."""
    tangential_stiffness: float = 0.0
    """k_t, N/m."""
    tangential_damping: float = 0.0
    """gamma_t, 1/s."""



def contact_duration(stiffness: float, damping_rate: float, effective_mass: float) -> float | None:
    """pi / sqrt(k/m - gamma^2/4) in s, or None for an overdamped contact."""
    discriminant = stiffness / effective_mass - 0.25 * damping_rate**2
    if discriminant <= 0.0:
        return None
    return math.pi / math.sqrt(discriminant)


def _extreme_particles(model) -> list[tuple[int, float, float]]:
    """(material, radius, mass) of the lightest and heaviest particle of each material."""
    material = model.initial["material"]
    radius = model.initial["radius"]
    mass = model.particle_mass_host
    out = []
    for m in np.unique(material):
        members = np.flatnonzero(material == m)
        for i in sorted({int(members[np.argmin(mass[members])]), int(members[np.argmax(mass[members])])}):
            out.append((int(m), float(radius[i]), float(mass[i])))
    return out


def contact_kinds(model) -> list[ContactTime]:
    """Every kind of contact the scene can have, among its extreme particles and its walls."""
    names = model.material_names
    reps = _extreme_particles(model)
    candidates = []  # (effective radius, effective mass, pair properties, description)
    for n, (ma, ra, mass_a) in enumerate(reps):
        for mb, rb, mass_b in reps[n:]:
            candidates.append((ra * rb / (ra + rb), mass_a * mass_b / (mass_a + mass_b),
                               model.pair_table[ma * model.material_count + mb],
                               f"particle '{names[ma]}' R={ra:g} m against particle '{names[mb]}' R={rb:g} m"))
        for wall in model.walls:
            pair = model.pair(names[ma], wall.material)
            if wall.kind == "spheres":
                for rw in sorted({float(wall.sphere_radii.min()), float(wall.sphere_radii.max())}):
                    candidates.append((ra * rw / (ra + rw), mass_a, pair,
                                       f"particle '{names[ma]}' R={ra:g} m against {wall.label} (R={rw:g} m)"))
            else:
                candidates.append((ra, mass_a, pair, f"particle '{names[ma]}' R={ra:g} m against {wall.label}"))
    kinds = []
    for effective_radius, effective_mass, pair, description in candidates:
        try:
            k = pair.normal_stiffness_at(effective_radius)
            gamma = pair.normal_damping_at(effective_radius, effective_mass)
            t = contact_duration(k, gamma, effective_mass)
            k_t = pair.tangential_stiffness_at(effective_radius)
            gamma_t = pair.tangential_damping_at(effective_radius, effective_mass)
            derived = (k, gamma, k / effective_mass, k_t / effective_mass, gamma_t, t if t is not None else 1.0)
        except (ZeroDivisionError, OverflowError, ValueError):
            derived = (math.nan,)
        if not all(math.isfinite(v) and abs(v) < 1e30 for v in derived):
            raise SceneError(f"the contact {description} has a stiffness, damping or contact time beyond the range "
                             f"float arithmetic holds (m_eff = {effective_mass:.3g} kg): its materials' density, "
                             "radius, stiffness or modulus are too extreme", key="materials")
        if t is None:
            critical = 2.0 * math.sqrt(k / effective_mass)
            raise SceneError(
                f"the contact {description} is overdamped (gamma_n = {gamma:g} 1/s >= 2 sqrt(k_n/m_eff) = {critical:g} 1/s) "
                f"and could not rebound: lower normal_damping below {critical:g} 1/s or give a restitution",
                key="materials")
        kinds.append(ContactTime(t, description, k, effective_mass, gamma,
                                 pair.tangential_stiffness_at(effective_radius),
                                 pair.tangential_damping_at(effective_radius, effective_mass)))
    return kinds


def shortest_contact(model) -> ContactTime:
    """The shortest contact time over all particle-particle and particle-wall pairs of ``model``."""
    return min(contact_kinds(model), key=lambda c: c.seconds)


@dataclass(frozen=True)
class TimeStep:
    """The chosen time step and why."""

    dt: float
    """s."""
    contact: ContactTime
    """The shortest contact."""
    limited_by: str
    """"contact time", or the contact whose stability limits dt (``warpdem.engine.stability``)."""
    warning: str = ""
    """For a given dt that a dense bed's collective modes cannot take (a single contact can): why
    a settled bed would not settle at it, and the limit; "" otherwise."""


def floor_digits(value: float, digits: int = 4) -> str:
    """``value`` to ``digits`` significant digits, rounded down: a limit printed this way is itself accepted."""
    if not (value > 0 and math.isfinite(value)):
        return f"{value:g}"
    scale = 10.0 ** (math.floor(math.log10(value)) - digits + 1)
    return f"{math.floor(value / scale) * scale:.{digits}g}"


def choose_time_step(dt, min_steps_per_contact, kinds: list[ContactTime], integrator: str = "gear5") -> TimeStep:
    """The time step from the scene's ``dt`` ("auto" or seconds) and ``min_steps_per_contact``."""
    from warpdem.engine.stability import PACKING_FACTOR, STABILITY_MARGIN, is_stable, largest_stable_dt

    contact = min(kinds, key=lambda c: c.seconds)
    if isinstance(min_steps_per_contact, bool) or not isinstance(min_steps_per_contact, (int, float)) \
            or not math.isfinite(min_steps_per_contact) or min_steps_per_contact < MIN_STEPS_PER_CONTACT:
        raise SceneError(f"{min_steps_per_contact!r} is not allowed: must be a number >= {MIN_STEPS_PER_CONTACT} "
                         "(every contact must be resolved in at least 10 steps)", key="simulation.min_steps_per_contact")
    limit = contact.seconds / MIN_STEPS_PER_CONTACT
    if dt == "auto":
        chosen = contact.seconds / float(min_steps_per_contact)
        reason = "contact time"
        for kind in kinds:
            # Every mode of the contact alone and of a dense bed's equivalent contact (mass m_eff / c):
            # normal and tangential, with their dashpots; a margin below the largest stable step.
            for packing, what in ((1.0, "the contact"), (PACKING_FACTOR, "a dense bed's collective modes with")):
                stable = STABILITY_MARGIN * largest_stable_dt(integrator, kind, chosen / STABILITY_MARGIN, packing)
                if stable < chosen:
                    chosen, reason = stable, f"{integrator} stability of {what} {kind.description}"
        return TimeStep(chosen, contact, reason)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
        raise SceneError(f"{dt!r} is not allowed: must be \"auto\" or a time step > 0 s (at most {limit:.4g} s here)",
                         key="simulation.dt")
    if dt > limit * (1.0 + 1e-12):
        accepted = min([limit] + [largest_stable_dt(integrator, kind, limit) for kind in kinds])
        why = "" if accepted >= limit else f": the {integrator} integrator's stability on one contact sets that limit"
        raise SceneError(
            f"dt = {dt:g} s leaves {contact.seconds / dt:.2f} steps per contact, fewer than {MIN_STEPS_PER_CONTACT} "
            f"(shortest contact T_c = {contact.seconds:.4g} s, {contact.description}): use dt <= "
            f"{floor_digits(accepted)} s or dt = \"auto\"{why}", key="simulation.dt")
    warning = ""
    for kind in kinds:
        if not is_stable(integrator, kind, dt):
            stable = largest_stable_dt(integrator, kind, dt)
            raise SceneError(
                f"dt = {dt:g} s is unstable for the {integrator} integrator on the contact {kind.description} "
                f"(its normal or sticking tangential mode, with their damping): use dt <= "
                f"{floor_digits(min([stable] + [largest_stable_dt(integrator, other, dt) for other in kinds]))} s, or "
                f"dt = \"auto\"", key="simulation.dt")
        if not warning and not is_stable(integrator, kind, dt, PACKING_FACTOR):
            stable = largest_stable_dt(integrator, kind, dt, PACKING_FACTOR)
            warning = (f"dt = {dt:g} s is unstable for a dense bed's collective modes with the {integrator} integrator "
                       f"({kind.description}): a settled bed will not settle (it heats up); fine for impacts and "
                       f"dilute flows. The limit is dt <= {floor_digits(stable)} s (dt = \"auto\" takes "
                       f"{STABILITY_MARGIN:g} of it)")
    return TimeStep(float(dt), contact, "given", warning)
