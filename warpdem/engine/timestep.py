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

Hertz contacts (``normal_model = "hertz"``) stiffen with the overlap, so their duration depends
on the impact speed v: T_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) (elastic; the damping lengthens
it), with the largest overlap h_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5). Each Hertz kind
of contact is taken at ``simulation.max_impact_speed`` (``"auto"``: ``impact_speed_estimate``)
and linearised at h_max, its stiffest point (tangent stiffness S_n = 2 E* sqrt(R* h_max)), for
the stability checks of a single contact; a dense bed's collective modes are checked, as a
linear bed's are, on a second kind linearised at the overlap of a resting contact that carries
the weight of a column of grains as tall as the scene (m g H / (2 R); H as for the impact speed;
at h_max where there is no gravity), since a bed's contacts are pressed, not struck. A Hertz
scene's "auto" step is also held to ``simulation.rayleigh_fraction`` (default 0.2, EDEM's
guidance) of the Rayleigh time T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766) of its smallest
grain of each Hertz material:
the time a surface wave takes to cross a grain, which bounds how fast force travels through a
packed bed of real moduli however slow the impacts are. ``TimeStep.limited_by`` (in
summary.json) says which limit set dt.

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
    collective: bool = True
    """Whether this contact's stiffness also stands for a dense bed's collective modes (the
    stability checks at ``PACKING_FACTOR``). False for a Hertz impact at its peak overlap: a
    binary collision, whose stiffness no bed of resting contacts shares."""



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


def scene_height(model) -> float:
    """The scene's extent along gravity (m): its grains', wall spheres' and cylinders' (0 without gravity)."""
    g = float(np.linalg.norm(model.gravity))
    if g == 0.0:
        return 0.0
    points = [model.initial["position"]]
    for wall in model.walls:
        if wall.kind == "spheres":
            points.append(wall.sphere_positions)
        elif wall.kind == "cylinder":
            points.append(np.array([wall.point - wall.radius, wall.point + wall.radius]))
    along = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points]) @ (model.gravity / g)
    return float(along.max() - along.min()) if along.size else 0.0


def impact_speed_estimate(model) -> float:
    """The largest impact speed (m/s) a scene is expected to see when ``simulation.max_impact_speed``
    is "auto": a grain at the fastest initial speed (its centre's, plus its spin at its surface, or
    an inflow's), falling freely over the scene's height along gravity (its grains', its wall
    spheres' and cylinders' extent), against a wall at the fastest wall speed; twice that for two
    grains meeting head-on (the relative speed). At least 0.1 m/s (a scene at rest still settles)."""
    velocity = model.initial["velocity"]
    spin = np.linalg.norm(model.initial["angular_velocity"], axis=1) * model.initial["radius"]
    speeds = [float(np.max(np.linalg.norm(velocity, axis=1) + spin, initial=0.0))]
    speeds += [float(np.linalg.norm(inflow.velocity)) for inflow in model.inflows]
    g = float(np.linalg.norm(model.gravity))
    wall_speed = 0.0
    for wall in model.walls:
        if wall.kind == "spheres":
            reach = float(np.max(np.linalg.norm(wall.sphere_positions - wall.rotation_center, axis=1), initial=0.0))
        elif wall.kind == "cylinder":
            reach = wall.radius + float(np.linalg.norm(wall.point - wall.rotation_center))
        else:
            reach = 0.0
        wall_speed = max(wall_speed, float(np.linalg.norm(wall.motion.velocity))
                         + float(np.linalg.norm(wall.motion.angular_velocity)) * reach)
    grain = math.sqrt(max(speeds) ** 2 + 2.0 * g * scene_height(model))
    return max(2.0 * grain, grain + wall_speed, 0.1)


def rayleigh_time(material, radius: float) -> float:
    """T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (s) of a sphere of ``radius`` (m)."""
    return (math.pi * radius * math.sqrt(material.density / material.shear_modulus)
            / (0.1631 * material.poisson_ratio + 0.8766))


def rayleigh_limit(model) -> tuple[float, str]:
    """The shortest Rayleigh time (s) of the smallest grain of each material in a Hertz pair, and
    which grain it is; (inf, "") for a scene without Hertz contacts."""
    hertz = {m for m in range(model.material_count)
             if any(model.pair_table[m * model.material_count + other].is_hertz for other in range(model.material_count))}
    best = (math.inf, "")
    for m in sorted(hertz):
        members = np.flatnonzero(model.initial["material"] == m)
        if members.size == 0:
            continue
        radius = float(model.initial["radius"][members].min())
        material = model.materials[m]
        best = min(best, (rayleigh_time(material, radius), f"particle '{material.name}' R={radius:g} m"))
    return best


def contact_kinds(model, impact_speed=None) -> list[ContactTime]:
    """Every kind of contact the scene can have, among its extreme particles and its walls; Hertz
    kinds at ``impact_speed`` (m/s; None: ``impact_speed_estimate``), see the module docstring."""
    if impact_speed in (None, "auto"):
        impact_speed = impact_speed_estimate(model)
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
    bed_load_height = scene_height(model)
    for effective_radius, effective_mass, pair, description in candidates:
        if pair.is_hertz:
            impact = pair.hertz_overlap(effective_radius, effective_mass, impact_speed)
            # m g H / (2 R): a grain's weight times the grains of a column the scene's height
            # (m_eff / R_eff = m / R for two equal grains and for a grain on a wall)
            load = effective_mass * float(np.linalg.norm(model.gravity)) * bed_load_height / (2.0 * effective_radius)
            resting = (0.75 * load / (pair.effective_modulus * math.sqrt(effective_radius))) ** (2.0 / 3.0)
            hertz = [(impact, f"{description} (Hertz, at {impact_speed:.3g} m/s)", False),
                     (resting if load > 0.0 else impact, f"{description} (Hertz, resting under the scene's height)",
                      True)]
        else:
            hertz = [(None, description, True)]
        for overlap, described, collective in hertz:
            kinds.append(_contact_kind(pair, effective_radius, effective_mass, overlap, described, collective,
                                       impact_speed))
    return kinds


def _contact_kind(pair, effective_radius: float, effective_mass: float, overlap, description: str,
                  collective: bool, impact_speed: float) -> ContactTime:
    """One ContactTime, checked for float range and overdamping."""
    try:
        k = pair.normal_stiffness_at(effective_radius, overlap)
        gamma = pair.normal_damping_at(effective_radius, effective_mass, overlap)
        t = contact_duration(k, gamma, effective_mass)
        if pair.is_hertz and not collective:
            t = pair.hertz_contact_time(effective_radius, effective_mass, impact_speed)
        k_t = pair.tangential_stiffness_at(effective_radius, overlap)
        gamma_t = pair.tangential_damping_at(effective_radius, effective_mass, overlap)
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
    return ContactTime(t, description, k, effective_mass, gamma, k_t, gamma_t, collective)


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


DEFAULT_RAYLEIGH_FRACTION = 0.2
"""dt / T_R that ``dt = "auto"`` keeps to in a Hertz scene (module docstring)."""


def choose_time_step(dt, min_steps_per_contact, kinds: list[ContactTime], integrator: str = "gear5",
                     rayleigh: tuple[float, str] = (math.inf, ""),
                     rayleigh_fraction: float = DEFAULT_RAYLEIGH_FRACTION) -> TimeStep:
    """The time step from the scene's ``dt`` ("auto" or seconds) and ``min_steps_per_contact``;
    ``rayleigh`` is ``rayleigh_limit``'s (T_R, which grain)."""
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
        if rayleigh_fraction * rayleigh[0] < chosen:
            chosen = rayleigh_fraction * rayleigh[0]
            reason = f"Rayleigh time ({rayleigh_fraction:g} T_R of {rayleigh[1]})"
        for kind in kinds:
            # Every mode of the contact alone and of a dense bed's equivalent contact (mass m_eff / c):
            # normal and tangential, with their dashpots; a margin below the largest stable step.
            modes = ((1.0, "the contact"), (PACKING_FACTOR, "a dense bed's collective modes with"))
            for packing, what in modes if kind.collective else modes[:1]:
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
    if dt > rayleigh_fraction * rayleigh[0] * (1.0 + 1e-12):
        warning = (f"dt = {dt:g} s is {dt / rayleigh[0]:.3g} of the Rayleigh time T_R = {rayleigh[0]:.4g} s of "
                   f"{rayleigh[1]}, more than simulation.rayleigh_fraction = {rayleigh_fraction:g}: a packed bed of "
                   "these moduli may not transmit its forces stably")
    for kind in kinds:
        if not is_stable(integrator, kind, dt):
            stable = largest_stable_dt(integrator, kind, dt)
            raise SceneError(
                f"dt = {dt:g} s is unstable for the {integrator} integrator on the contact {kind.description} "
                f"(its normal or sticking tangential mode, with their damping): use dt <= "
                f"{floor_digits(min([stable] + [largest_stable_dt(integrator, other, dt) for other in kinds]))} s, or "
                f"dt = \"auto\"", key="simulation.dt")
        if not warning and kind.collective and not is_stable(integrator, kind, dt, PACKING_FACTOR):
            stable = largest_stable_dt(integrator, kind, dt, PACKING_FACTOR)
            warning = (f"dt = {dt:g} s is unstable for a dense bed's collective modes with the {integrator} integrator "
                       f"({kind.description}): a settled bed will not settle (it heats up); fine for impacts and "
                       f"dilute flows. The limit is dt <= {floor_digits(stable)} s (dt = \"auto\" takes "
                       f"{STABILITY_MARGIN:g} of it)")
    return TimeStep(float(dt), contact, "given", warning)
