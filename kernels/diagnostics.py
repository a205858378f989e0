"""Totals reported at output times: kinetic and gravitational energy here; the elastic energy and
the contact counts are added by the contact-force kernel (``compute_totals``)."""

import warp as wp

from .mass import sphere_mass

wp.set_module_options({"enable_backward": False})

TOTAL_KINETIC_TRANSLATIONAL = wp.constant(0)
TOTAL_KINETIC_ROTATIONAL = wp.constant(1)
TOTAL_POTENTIAL_GRAVITY = wp.constant(2)
TOTAL_ELASTIC = wp.constant(3)
TOTAL_PARTICLE_CONTACTS = wp.constant(4)
TOTAL_WALL_CONTACTS = wp.constant(5)
TOTAL_COUNT = 6


@wp.kernel
def accumulate_totals(
    # model
    particle_radius: wp.array[float],
    particle_material: wp.array[wp.int32],
    material_mass: wp.array[float],
    # inputs
    position_in: wp.array[wp.vec3d],
    velocity_in: wp.array[wp.vec3d],
    angular_velocity_in: wp.array[wp.vec3d],
    # scalars
    gravity: wp.vec3,
    # outputs
    totals_out: wp.array[wp.float64],
):
    """Adds each particle's kinetic energy m v^2/2 and I omega^2/2 and gravitational potential
    -m g.x (zero at the origin) into ``totals_out`` (J, float64)."""
    i = wp.tid()
    radius = particle_radius[i]
    m = sphere_mass(radius, material_mass[particle_material[i]])
    v = velocity_in[i]
    w = angular_velocity_in[i]
    mass = wp.float64(m)
    wp.atomic_add(totals_out, TOTAL_KINETIC_TRANSLATIONAL, wp.float64(0.5) * mass * wp.dot(v, v))
    wp.atomic_add(totals_out, TOTAL_KINETIC_ROTATIONAL, wp.float64(0.2 * m * radius * radius) * wp.dot(w, w))
    wp.atomic_add(totals_out, TOTAL_POTENTIAL_GRAVITY, -mass * wp.dot(wp.vec3d(gravity), position_in[i]))
