"""Totals reported at output times: kinetic, gravitational and elastic energy, contact counts."""

import warp as wp

TOTAL_KINETIC_TRANSLATIONAL = wp.constant(0)
TOTAL_KINETIC_ROTATIONAL = wp.constant(1)
TOTAL_POTENTIAL_GRAVITY = wp.constant(2)
TOTAL_ELASTIC = wp.constant(3)
TOTAL_PARTICLE_CONTACT_SLOTS = wp.constant(4)
TOTAL_WALL_CONTACTS = wp.constant(5)
TOTAL_COUNT = 6


@wp.kernel
def accumulate_totals(
    # model
    particle_mass: wp.array(dtype=float),
    particle_inertia: wp.array(dtype=float),
    # inputs
    position_in: wp.array(dtype=wp.vec3),
    velocity_in: wp.array(dtype=wp.vec3),
    angular_velocity_in: wp.array(dtype=wp.vec3),
    elastic_energy_in: wp.array(dtype=float),
    contact_count_in: wp.array(dtype=wp.int32),
    contact_partner_in: wp.array2d(dtype=wp.int32),
    # scalars
    gravity: wp.vec3,
    # outputs
    totals_out: wp.array(dtype=wp.float64),
):
    """Adds each particle's share into ``totals_out`` (J; counts as float64).

    Kinetic energy m v^2/2 and I omega^2/2; gravitational potential -m g.x (zero at the origin);
    elastic energy of the contact springs; particle-contact slots (each pair contact counts on
    both partners) and wall contacts (keys < 0).
    """
    i = wp.tid()
    m = particle_mass[i]
    v = velocity_in[i]
    w = angular_velocity_in[i]
    wp.atomic_add(totals_out, TOTAL_KINETIC_TRANSLATIONAL, wp.float64(0.5 * m * wp.dot(v, v)))
    wp.atomic_add(totals_out, TOTAL_KINETIC_ROTATIONAL, wp.float64(0.5 * particle_inertia[i] * wp.dot(w, w)))
    wp.atomic_add(totals_out, TOTAL_POTENTIAL_GRAVITY, -wp.float64(m) * wp.float64(wp.dot(gravity, position_in[i])))
    wp.atomic_add(totals_out, TOTAL_ELASTIC, wp.float64(elastic_energy_in[i]))
    walls = int(0)
    count = contact_count_in[i]
    for slot in range(count):
        if contact_partner_in[slot, i] < 0:
            walls = walls + 1
    wp.atomic_add(totals_out, TOTAL_PARTICLE_CONTACT_SLOTS, wp.float64(count - walls))
    wp.atomic_add(totals_out, TOTAL_WALL_CONTACTS, wp.float64(walls))
