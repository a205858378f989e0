"""Contact detection, persistent tangential history and contact forces: one thread per particle.

Each particle walks its own neighbours (a full Verlet list, ``kernels/neighbor_list.py``; no
atomics): the pair force on i from j and on j from i are computed by the two threads from
bitwise-negated geometry, so they are equal and opposite, the result does not depend on thread
scheduling, and CPU and CUDA sum every particle's forces in the same order (ascending partner
index: the lists are sorted). Wall spheres are list entries too (``kernels/neighbor_list.py``).

History. Particle i owns a table of contact slots ``[capacity, N]`` (slot-major, so that the
threads of a warp read neighbouring addresses). A slot holds the partner's *key* and the
contact's tangential displacement xi. Keys are stable across neighbour-grid rebuilds and
reorderings:

    key >= 0                      the partner particle's stable id (``Model.particle_id``)
    key = -(1 + w)                analytic wall w (plane or cylinder)
    key = -(1 + wall_count + s)   wall sphere s (global index over all sphere walls)

The step reads the slots written by the previous step (``*_in``) and writes a fresh table
(``*_out``): a contact that persists carries its xi, a new one starts from 0, and one that broke
is simply not written (its spring is reset). If a particle has more contacts than slots, the
step records the number it needed and halts the run (``status``); the host grows the table and
redoes the step, so no contact is ever dropped.
"""

import warp as wp

from .contact_law import PairParameters, spring_dashpot_contact
from .geometry import (
    WALL_CYLINDER,
    WALL_PLANE,
    WALL_SPHERES,
    cylinder_contact,
    lever_arm,
    plane_contact,
    rigid_point_velocity,
    wall_to_world,
)
from .status import HALT_CONTACT_OVERFLOW, STATUS_HALT, STATUS_PARTICLE, STATUS_REQUIRED_CAPACITY, run_halted


@wp.func
def periodic_image_shift(image: int, along: float, query_radius: float, axis: wp.vec3, length: float):
    """Shift (m) from x_i to the image it searches from: image 0 none; 1: +L axis when i is
    within the query radius of the lower end; 2: -L axis near the upper end; else zero (skip)."""
    if image == 1 and along < query_radius:
        return length * axis
    if image == 2 and along > length - query_radius:
        return -length * axis
    return wp.vec3(0.0)


@wp.func
def minimum_image(separation: wp.vec3, axis: wp.vec3, length: float):
    """The separation (m) moved by whole periods along ``axis`` to its shortest image; unchanged
    where space is not periodic (length 0)."""
    if length <= 0.0:
        return separation
    periods = wp.round(wp.dot(separation, axis) / length)
    return separation - (periods * length) * axis


@wp.func
def pair_contact(separation: wp.vec3, distance: float, overlap: float, radius_i: float, radius_j: float,
                 v_i: wp.vec3, w_i: wp.vec3, v_j: wp.vec3, w_j: wp.vec3):
    """Normal n_ij and contact-point relative velocity v_ci - v_cj (m/s) of two spheres."""
    normal = separation / distance
    d_i = lever_arm(normal, radius_i, overlap)
    d_j = lever_arm(-normal, radius_j, overlap)
    return normal, (v_i + wp.cross(w_i, d_i)) - (v_j + wp.cross(w_j, d_j))


@wp.func
def wall_contact_velocity(normal: wp.vec3, overlap: float, radius_i: float, x_i: wp.vec3, v_i: wp.vec3,
                          w_i: wp.vec3, wall_v: wp.vec3, wall_omega: wp.vec3, wall_center: wp.vec3):
    """Contact-point velocity of particle i relative to the wall material there (m/s)."""
    d_i = lever_arm(normal, radius_i, overlap)
    return (v_i + wp.cross(w_i, d_i)) - rigid_point_velocity(wall_v, wall_omega, wall_center, x_i + d_i)


@wp.func
def analytic_wall_contact(kind: int, point: wp.vec3, direction: wp.vec3, cylinder_radius: float, side: float,
                          x: wp.vec3, radius: float):
    """Overlap (m) and normal of a sphere against a plane or cylinder wall posed at (point, direction)."""
    if kind == WALL_PLANE:
        return plane_contact(point, direction, x, radius)
    if kind == WALL_CYLINDER:
        return cylinder_contact(point, direction, cylinder_radius, side, x, radius)
    return float(-1.0e30), wp.vec3(0.0)


@wp.func
def history_slot(i: int, key: int, start: int, count: int, contact_partner: wp.array2d(dtype=wp.int32)):
    """Slot of the contact with ``key`` among entries ``start`` .. ``count`` - 1 of i's table (or
    -1), and where the next search starts. Tables ascend by key and each step meets its contacts
    in ascending key order, so one forward walk over the table serves all of a particle's lookups."""
    slot = start
    while slot < count:
        if contact_partner[slot, i] >= key:
            break
        slot = slot + 1
    if slot < count:
        if contact_partner[slot, i] == key:
            return slot, slot + 1
    return -1, slot


@wp.func
def previous_spring(i: int, key: int, start: int, count_in: int, contact_partner_in: wp.array2d(dtype=wp.int32),
                    contact_displacement_in: wp.array2d(dtype=wp.vec3)):
    """The previous step's slot of ``key`` (-1: a new contact), its spring xi (m; 0 if new) and
    where the next lookup starts (see ``history_slot``)."""
    slot, next_start = history_slot(i, key, start, count_in, contact_partner_in)
    xi = wp.vec3(0.0)
    if slot >= 0:
        xi = contact_displacement_in[slot, i]
    return slot, xi, next_start


@wp.func
def store_contact(
    i: int,
    slot: int,
    key: int,
    displacement: wp.vec3,
    contact_partner_out: wp.array2d(dtype=wp.int32),
    contact_displacement_out: wp.array2d(dtype=wp.vec3),
):
    if slot < contact_partner_out.shape[0]:
        contact_partner_out[slot, i] = key
        contact_displacement_out[slot, i] = displacement


@wp.func
def resolve_contact(
    params: PairParameters,
    normal: wp.vec3,
    overlap: float,
    radius_i: float,
    effective_radius: float,
    effective_mass: float,
    relative_velocity: wp.vec3,
    previous: int,
    xi_in: wp.vec3,
    history_dt: float,
    transition_weight: float,
):
    """Force (N) and torque (N m) on i from a touching partner (overlap > 0), its new xi (m),
    and spring energy (J). ``previous`` is the contact's slot in the
    previous table (-1: it is new) and ``xi_in`` its spring there.

    Event correction (``transition_weight`` W >= 0). The dashpot makes the force jump at the
    instant of touching (0 -> -gamma_n m_eff v_n) and of separating (tensile -> 0). A fixed-step
    integrator treats a jump seen between two force samples as if it happened at a fixed point of
    the step (W = 1/2 for gear5 and verlet, W = 0 for euler, which samples at the step's start),
    an error of order gamma_n dt in the restitution whatever the step count. The fraction phi of
    the step during which the contact really existed follows from the overlap and the normal
    speed (phi = h / (-v_n dt) after touching, 1 - |h| / (v_n dt) after separating), and one
    extra force sample ``F_touch (phi - W)`` (resp. ``(phi - (1 - W))``) puts the right impulse
    back (both schemes integrate a single-sample pulse exactly). F_touch is the contact force at
    zero overlap (with the step's spring, so that a sliding contact gets its friction share). A
    new contact's spring starts at v_t phi dt instead of v_t dt. W < 0 disables
    all this (measurements and start-up evaluations). Contacts that broke are corrected by
    ``exit_correction`` from the previous step's table.
    """
    d_i = lever_arm(normal, radius_i, overlap)
    normal_speed = wp.dot(relative_velocity, normal)
    phi = float(1.0)
    if transition_weight >= 0.0 and previous < 0 and normal_speed < 0.0:
        phi = wp.min(overlap / (-normal_speed * history_dt), 1.0)
    f_n, f_t, xi, e = spring_dashpot_contact(
        params, normal, overlap, effective_radius, effective_mass, relative_velocity, xi_in, history_dt * phi)
    force = f_n + f_t
    torque = wp.cross(d_i, f_t)
    if transition_weight >= 0.0 and previous < 0:
        # At the touching instant with the spring this step ends with: in gross sliding that is
        # the Coulomb force mu |F_n| of the missing normal impulse, as the seed's impacts need.
        t_n, t_t, t_xi, t_e = spring_dashpot_contact(
            params, normal, 0.0, effective_radius, effective_mass, relative_velocity, xi, 0.0)
        weight = phi - transition_weight
        force = force + weight * (t_n + t_t)
        torque = torque + weight * wp.cross(-radius_i * normal, t_t)
    return force, torque, xi, e


@wp.func
def exit_correction(
    params: PairParameters,
    normal: wp.vec3,
    overlap: float,
    radius_i: float,
    effective_radius: float,
    effective_mass: float,
    relative_velocity: wp.vec3,
    previous_displacement: wp.vec3,
    history_dt: float,
    transition_weight: float,
):
    """Force (N) and torque (N m) that correct the switch-off of a contact that touched at the
    previous force sample and is open now (overlap <= 0): ``F_touch (phi - (1 - W))`` with phi
    the fraction of the step it still existed (see ``resolve_contact``)."""
    zero = wp.vec3(0.0)
    normal_speed = wp.dot(relative_velocity, normal)
    if transition_weight < 0.0 or normal_speed <= 0.0:
        return zero, zero
    # It touched at the previous force sample, so it broke within this step: phi in [0, 1]
    # (the clamp matters: the predicted speed is not the step's mean speed).
    phi = wp.clamp(1.0 + overlap / (normal_speed * history_dt), 0.0, 1.0)
    f_n, f_t, xi, e = spring_dashpot_contact(params, normal, 0.0, effective_radius, effective_mass,
                                             relative_velocity, previous_displacement, 0.0)
    weight = phi - (1.0 - transition_weight)
    return weight * (f_n + f_t), weight * wp.cross(-radius_i * normal, f_t)


@wp.kernel
def particle_contact_forces(
    # model
    particle_radius: wp.array(dtype=float),
    particle_mass: wp.array(dtype=float),
    particle_material: wp.array(dtype=wp.int32),
    particle_id: wp.array(dtype=wp.int32),
    material_count: int,
    pair_parameters: wp.array(dtype=PairParameters),
    wall_kind: wp.array(dtype=wp.int32),
    wall_material: wp.array(dtype=wp.int32),
    wall_point: wp.array(dtype=wp.vec3),
    wall_direction: wp.array(dtype=wp.vec3),
    wall_radius: wp.array(dtype=float),
    wall_side: wp.array(dtype=float),
    wall_center_initial: wp.array(dtype=wp.vec3),
    wall_sphere_position: wp.array(dtype=wp.vec3),
    wall_sphere_radius: wp.array(dtype=float),
    wall_sphere_wall: wp.array(dtype=wp.int32),
    # inputs
    neighbor_count_in: wp.array(dtype=wp.int32),
    neighbor_in: wp.array2d(dtype=wp.int32),
    position_in: wp.array(dtype=wp.vec3),
    velocity_in: wp.array(dtype=wp.vec3),
    angular_velocity_in: wp.array(dtype=wp.vec3),
    wall_center_in: wp.array(dtype=wp.vec3),
    wall_rotation_in: wp.array(dtype=wp.quat),
    wall_velocity_in: wp.array(dtype=wp.vec3),
    wall_angular_velocity_in: wp.array(dtype=wp.vec3),
    contact_count_in: wp.array(dtype=wp.int32),
    contact_partner_in: wp.array2d(dtype=wp.int32),
    contact_displacement_in: wp.array2d(dtype=wp.vec3),
    # scalars
    periodic_axis: wp.vec3,
    periodic_length: float,
    history_dt: float,
    transition_weight: float,
    compute_energy: int,
    # outputs
    contact_count_out: wp.array(dtype=wp.int32),
    contact_partner_out: wp.array2d(dtype=wp.int32),
    contact_displacement_out: wp.array2d(dtype=wp.vec3),
    force_out: wp.array(dtype=wp.vec3),
    torque_out: wp.array(dtype=wp.vec3),
    elastic_energy_out: wp.array(dtype=float),
    status_out: wp.array(dtype=wp.int32),
):
    """Contact force (N) and torque (N m) on each particle at the given (predicted) state.

    ``history_dt`` (s) advances the tangential springs (0 for a measurement that must not);
    ``transition_weight`` is the integrator's W of the event correction (< 0: none, see
    ``resolve_contact``; contacts that broke in the step are found in the previous table, not
    by the search, which only looks for touching partners).
    When ``compute_energy`` is 1, ``elastic_energy_out[i]`` gets the elastic energy (J) of i's
    wall contacts plus half of its particle contacts.
    """
    i = wp.tid()
    if run_halted(status_out):
        return

    x_i = position_in[i]
    v_i = velocity_in[i]
    w_i = angular_velocity_in[i]
    radius_i = particle_radius[i]
    mass_i = particle_mass[i]
    material_i = particle_material[i]
    count_in = contact_count_in[i]

    force = wp.vec3(0.0)
    torque = wp.vec3(0.0)
    energy = float(0.0)
    slot = int(0)

    wall_count = wall_kind.shape[0]
    neighbor_count = neighbor_count_in[i]
    lookup = int(0)  # where the next history lookup starts in the previous table

    # Contacts are met in ascending key order, the order of the tables: wall spheres (the list's
    # negative keys, sorted), analytic walls (keys -W .. -1), then particles (the list's keys >= 0).

    # --- wall spheres: the negative keys of i's neighbour list -----------------------------------
    first_particle = neighbor_count
    for neighbor in range(neighbor_count):
        key = neighbor_in[neighbor, i]
        if key >= 0:
            first_particle = neighbor
            break
        # Wall sphere s of wall w, where the wall's pose puts it now.
        s = -key - 1 - wall_count
        w = wall_sphere_wall[s]
        center = wall_center_in[w]
        sphere_radius = wall_sphere_radius[s]
        x_s = wall_to_world(wall_center_initial[w], center, wall_rotation_in[w], wall_sphere_position[s])
        separation = x_i - x_s
        separation = minimum_image(separation, periodic_axis, periodic_length)
        distance = wp.length(separation)
        overlap = radius_i + sphere_radius - distance
        if overlap <= 0.0 or distance <= 0.0:
            continue
        normal = separation / distance
        # (at i's image beside the sphere: a wall of spheres repeats with the period)
        relative_velocity = wall_contact_velocity(normal, overlap, radius_i, x_s + separation, v_i, w_i,
                                                  wall_velocity_in[w], wall_angular_velocity_in[w], center)
        previous, xi_in, lookup = previous_spring(i, key, lookup, count_in, contact_partner_in,
                                                  contact_displacement_in)
        f, t, xi, e = resolve_contact(
            pair_parameters[material_i * material_count + wall_material[w]], normal, overlap, radius_i,
            radius_i * sphere_radius / (radius_i + sphere_radius), mass_i, relative_velocity, previous, xi_in,
            history_dt, transition_weight)
        force = force + f
        torque = torque + t
        energy = energy + e
        store_contact(i, slot, key, xi, contact_partner_out, contact_displacement_out)
        slot = slot + 1

    # --- analytic walls (planes, cylinders), keys -W .. -1 ----------------------------------------
    for descending in range(wall_count):
        w = wall_count - 1 - descending
        kind = wall_kind[w]
        if kind == WALL_SPHERES:
            continue
        center = wall_center_in[w]
        rotation = wall_rotation_in[w]
        overlap, normal = analytic_wall_contact(
            kind, wall_to_world(wall_center_initial[w], center, rotation, wall_point[w]),
            wp.quat_rotate(rotation, wall_direction[w]), wall_radius[w], wall_side[w], x_i, radius_i)
        if overlap > 0.0:
            relative_velocity = wall_contact_velocity(normal, overlap, radius_i, x_i, v_i, w_i, wall_velocity_in[w],
                                                      wall_angular_velocity_in[w], center)
            key = -(1 + w)
            previous, xi_in, lookup = previous_spring(i, key, lookup, count_in, contact_partner_in,
                                                      contact_displacement_in)
            f, t, xi, e = resolve_contact(
                pair_parameters[material_i * material_count + wall_material[w]], normal, overlap, radius_i,
                radius_i, mass_i, relative_velocity, previous, xi_in, history_dt, transition_weight)
            force = force + f
            torque = torque + t
            energy = energy + e
            store_contact(i, slot, key, xi, contact_partner_out, contact_displacement_out)
            slot = slot + 1

    # --- particles: the keys >= 0 of i's neighbour list --------------------------------------------
    for neighbor in range(first_particle, neighbor_count):
        j = neighbor_in[neighbor, i]  # stable ids are the particles' indices (Model.particle_id)
        separation = x_i - position_in[j]
        # (bitwise the negation of j's view: the pair forces stay exactly opposite)
        separation = minimum_image(separation, periodic_axis, periodic_length)
        radius_j = particle_radius[j]
        reach = radius_i + radius_j
        distance_squared = wp.dot(separation, separation)
        if distance_squared >= reach * reach:
            continue  # most list entries: apart, no square root needed
        distance = wp.sqrt(distance_squared)
        overlap = reach - distance
        if overlap <= 0.0 or distance <= 0.0:
            continue
        normal, relative_velocity = pair_contact(separation, distance, overlap, radius_i, radius_j, v_i, w_i,
                                                 velocity_in[j], angular_velocity_in[j])
        mass_j = particle_mass[j]
        previous, xi_in, lookup = previous_spring(i, j, lookup, count_in, contact_partner_in, contact_displacement_in)
        f, t, xi, e = resolve_contact(
            pair_parameters[material_i * material_count + particle_material[j]], normal, overlap, radius_i,
            radius_i * radius_j / (radius_i + radius_j), mass_i * mass_j / (mass_i + mass_j), relative_velocity,
            previous, xi_in, history_dt, transition_weight)
        force = force + f
        torque = torque + t
        energy = energy + 0.5 * e
        store_contact(i, slot, j, xi, contact_partner_out, contact_displacement_out)
        slot = slot + 1

    # --- contacts that broke during this step ------------------------------------------------
    # Those of the previous table that the search did not find touching: correct their switch-off.
    capacity = contact_partner_out.shape[0]
    if transition_weight >= 0.0:
        stored = wp.min(slot, capacity)
        still = int(0)  # forward walk over the new table (both ascend by key)
        for previous in range(count_in):
            key = contact_partner_in[previous, i]
            found, still = history_slot(i, key, still, stored, contact_partner_out)
            if found >= 0:
                continue  # still touching: handled by the search
            xi_previous = contact_displacement_in[previous, i]
            f = wp.vec3(0.0)
            t = wp.vec3(0.0)
            if key >= 0:
                j = key  # stable ids are the particles' indices (Model.particle_id)
                separation = x_i - position_in[j]
                separation = minimum_image(separation, periodic_axis, periodic_length)
                distance = wp.length(separation)
                radius_j = particle_radius[j]
                overlap = radius_i + radius_j - distance
                if overlap <= 0.0 and distance > 0.0:
                    normal, relative_velocity = pair_contact(separation, distance, overlap, radius_i, radius_j, v_i,
                                                             w_i, velocity_in[j], angular_velocity_in[j])
                    mass_j = particle_mass[j]
                    f, t = exit_correction(
                        pair_parameters[material_i * material_count + particle_material[j]], normal, overlap, radius_i,
                        radius_i * radius_j / (radius_i + radius_j), mass_i * mass_j / (mass_i + mass_j),
                        relative_velocity, xi_previous, history_dt, transition_weight)
            else:
                w = -key - 1
                s = int(-1)
                if w >= wall_count:
                    s = w - wall_count
                    w = wall_sphere_wall[s]
                center0 = wall_center_initial[w]
                center = wall_center_in[w]
                rotation = wall_rotation_in[w]
                params = pair_parameters[material_i * material_count + wall_material[w]]
                overlap = float(1.0)
                normal = wp.vec3(0.0)
                effective_radius = radius_i
                if s >= 0:
                    sphere_radius = wall_sphere_radius[s]
                    separation = x_i - wall_to_world(center0, center, rotation, wall_sphere_position[s])
                    separation = minimum_image(separation, periodic_axis, periodic_length)
                    distance = wp.length(separation)
                    if distance > 0.0:
                        overlap = radius_i + sphere_radius - distance
                        normal = separation / distance
                        effective_radius = radius_i * sphere_radius / (radius_i + sphere_radius)
                else:
                    overlap, normal = analytic_wall_contact(
                        wall_kind[w], wall_to_world(center0, center, rotation, wall_point[w]),
                        wp.quat_rotate(rotation, wall_direction[w]), wall_radius[w], wall_side[w], x_i, radius_i)
                if overlap <= 0.0:
                    # (a periodic image shift is along the axis a drum turns about: same wall velocity)
                    relative_velocity = wall_contact_velocity(normal, overlap, radius_i, x_i, v_i, w_i,
                                                              wall_velocity_in[w], wall_angular_velocity_in[w], center)
                    f, t = exit_correction(params, normal, overlap, radius_i, effective_radius, mass_i,
                                           relative_velocity, xi_previous, history_dt, transition_weight)
            force = force + f
            torque = torque + t

    if slot > capacity:
        wp.atomic_max(status_out, STATUS_REQUIRED_CAPACITY, slot)
        wp.atomic_max(status_out, STATUS_PARTICLE, i)
        wp.atomic_max(status_out, STATUS_HALT, HALT_CONTACT_OVERFLOW)
        slot = capacity
    contact_count_out[i] = slot
    force_out[i] = force
    torque_out[i] = torque
    if compute_energy != 0:
        elastic_energy_out[i] = energy
