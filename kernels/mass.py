"""A sphere's mass and moment of inertia from its radius and its material: no per-particle arrays.

m = rho (4/3) pi R^3 and I = (2/5) m R^2 (a solid sphere). The model keeps (4/3) pi rho per
material (``Model.material_mass``); kernels form m and I from the radius and the material they
read anyway: per-particle mass and inertia arrays would cost memory per grain and one more
gather per partner in the contact stage (docs/performance.md, "Measured design choices": masses from radii).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def sphere_mass(radius: float, mass_per_cubed_radius: float):
    """m = (4/3 pi rho) R^3, kg."""
    return mass_per_cubed_radius * (radius * radius * radius)


@wp.func
def inverse_mass_and_inertia(radius: float, mass_per_cubed_radius: float):
    """1/m (1/kg) and 1/I (1/(kg m^2)) of a solid sphere: I = 2/5 m R^2."""
    inverse_mass = 1.0 / sphere_mass(radius, mass_per_cubed_radius)
    return inverse_mass, 2.5 * inverse_mass / (radius * radius)
