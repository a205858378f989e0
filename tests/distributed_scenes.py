"""Scenes of the distributed-run checks (tests/mpi_distributed_check.py, tests/test_decomposition.py):
the same on every rank, small enough for this CPU."""

import numpy as np

from warpdem import SceneBuilder

R = 0.002
DT = 2e-6
STEPS = 600
SKIN = 0.2 * R


def material(b):
    b.add_material("m", density=2500.0, normal_stiffness=1e5, restitution=0.5, friction=0.4)


def pair_across_the_cut():
    """Two grains touching across x = 0 on a floor, sliding along y; more grains apart."""
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    material(b)
    b.add_plane((0, 0, 0), (0, 0, 1), "m")
    b.add_plane((-0.05, 0, 0), (1, 0, 0), "m")
    b.add_plane((0.05, 0, 0), (-1, 0, 0), "m")
    b.add_particle("m", R, (-R + 2e-6, 0.0, R), velocity=(0.0, 0.05, 0.0), angular_velocity=(0.0, 0.0, 3.0))
    b.add_particle("m", R, (R - 2e-6, 0.001, R), velocity=(0.0, -0.03, 0.0))
    for k, x in enumerate((-0.03, -0.015, 0.015, 0.03)):
        b.add_particle("m", R, (x, 0.0, R), velocity=(0.01 * k, 0.0, 0.0))
    return b


def chain_across_the_cut():
    """Three grains in a row along x pressed together, the middle one just past the cut: rank 0
    holds it as a ghost but not its other partner (beyond the reach), so the ghost's own forces
    there are wrong and only the exchange keeps it right (the test of the exchange itself)."""
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    material(b)
    b.add_plane((0, 0, 0), (0, 0, 1), "m")
    b.add_plane((-0.05, 0, 0), (1, 0, 0), "m")
    b.add_plane((0.05, 0, 0), (-1, 0, 0), "m")
    b.add_particle("m", R, (-R + 2e-7, 0.0, R), velocity=(0.02, 0.0, 0.0))
    b.add_particle("m", R, (R + 1e-7, 0.0, R), velocity=(0.0, 0.02, 0.0))
    b.add_particle("m", R, (3 * R, 0.0, R), velocity=(-0.02, 0.0, 0.0), angular_velocity=(0.0, 0.0, 5.0))
    return b


def pair_crossing_the_cut():
    """Two grains side by side along y, pressed together between two walls, one spinning (a
    loaded spring), both sliding along +x at 2 m/s across x = 0: they migrate to rank 1 with
    their springs mid-run."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    material(b)
    b.add_plane((-0.05, 0, 0), (1, 0, 0), "m")
    b.add_plane((0.05, 0, 0), (-1, 0, 0), "m")
    b.add_plane((0, -2 * R + 1e-6, 0), (0, 1, 0), "m")
    b.add_plane((0, 2 * R - 1e-6, 0), (0, -1, 0), "m")
    b.add_particle("m", R, (-0.001, -R + 1e-6, 0.0), velocity=(2.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 20.0))
    b.add_particle("m", R, (-0.001, R - 1e-6, 0.0), velocity=(2.0, 0.0, 0.0))
    return b


def pair_across_the_wrap():
    """Periodic along x: one pair touching across the wrap, one across the cut at x = 0."""
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    material(b)
    b.add_plane((0, 0, 0), (0, 0, 1), "m")
    b.set_periodic((1, 0, 0), 0.1, origin=(-0.05, 0.0, 0.0))
    b.add_particle("m", R, (0.05 - R + 2e-6, 0.0, R), velocity=(0.0, 0.04, 0.0))
    b.add_particle("m", R, (-0.05 + R - 2e-6, 0.0005, R), velocity=(0.0, -0.02, 0.0), angular_velocity=(1.0, 0, 0))
    b.add_particle("m", R, (-R + 1e-6, 0.02, R), velocity=(0.0, 0.03, 0.0))
    b.add_particle("m", R, (R - 1e-6, 0.02, R))
    return b


def grain_on_wall_spheres_across_the_cut():
    """A row of wall spheres along x through the cut; a grain rolls on them across x = 0."""
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    material(b)
    b.add_plane((-0.05, 0, 0), (1, 0, 0), "m")
    b.add_plane((0.05, 0, 0), (-1, 0, 0), "m")
    xs = np.arange(-0.02, 0.0201, 2 * R)
    b.add_wall_spheres(np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]), R, "m")
    b.add_particle("m", R, (-1e-4, 0.0, 2 * R - 1e-6), velocity=(0.02, 0.0, 0.0))
    b.add_particle("m", R, (0.03, 0.0, 0.01))
    return b


def grain_on_a_mesh_crossing_the_cut():
    """Two floors of 200 triangles (mesh walls) between end planes, gravity tilted 20 degrees
    towards +x: a grain rolls down it across x = 0 (migrating with its mesh contact, whose spring
    holds the static friction of rolling: a spring lost on the way would change the run's bits);
    another starts at rest astride the cut."""
    from warpdem.scene.meshes import square_floor

    slope = np.radians(20.0)
    b = SceneBuilder(gravity=(9.81 * np.sin(slope), 0.0, -9.81 * np.cos(slope)))
    material(b)
    for side in (-1.0, 1.0):  # two floors (y < 0 and y > 0): the grains' contacts have different keys
        b.add_mesh(*square_floor(10, 0.05), "m", scale=(1.0, 0.5, 1.0), translate=(0.0, 0.025 * side, 0.0))
    b.add_plane((-0.05, 0, 0), (1, 0, 0), "m")
    b.add_plane((0.05, 0, 0), (-1, 0, 0), "m")
    sag = 2500.0 * 4.0 / 3.0 * np.pi * R**3 * 9.81 * np.cos(slope) / 1e5  # (at rest on it: m g cos / k_n)
    b.add_particle("m", R, (-0.0003, -0.01, R - sag), velocity=(0.5, 0.0, 0.0), angular_velocity=(0.0, 0.5 / R, 0.0))
    b.add_particle("m", R, (1e-4, 0.01, R - sag))
    return b


def box():
    """A floor and four side walls around 42.4 x 21.2 mm, gravity down z: the beds' box."""
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    material(b)
    b.add_plane((0, 0, 0), (0, 0, 1), "m")
    b.add_plane((-0.0212, 0, 0), (1, 0, 0), "m")
    b.add_plane((0.0212, 0, 0), (-1, 0, 0), "m")
    b.add_plane((0, -0.0106, 0), (0, 1, 0), "m")
    b.add_plane((0, 0.0106, 0), (0, -1, 0), "m")
    return b


def bed():
    """150 grains on a lattice 1 micron apart, each at 0.05 m/s in a random direction: they press
    on each other and the walls at once, across the cut and beyond the halo (a ghost's partners
    past the reach are missing on the rank that holds it, so only the exchange keeps it right)."""
    b = box()
    spacing = 2 * R + 1e-6
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(5), np.arange(3), indexing="ij"), -1).reshape(-1, 3)
    centres = (grid - [4.5, 2.0, 0.0]) * spacing + [0.0, 0.0, R + 1e-6]
    directions = np.random.default_rng(4).normal(size=centres.shape)
    b.add_particles("m", R, centres, velocities=0.05 * directions / np.linalg.norm(directions, axis=1, keepdims=True))
    return b


def migrating_bed():
    """The bed above at 0.5 m/s: grains cross the cut and the halos go out of date within a few
    tens of steps, so the run migrates grains and rebuilds the halos many times."""
    b = bed()
    grains = b.particle_arrays()
    b.clear_particles()
    b.add_particles("m", R, grains["position"], velocities=10.0 * grains["velocity"])
    return b


def piled_bed():
    """150 grains piled in the low-x half of the bed's box (5 columns, 6 layers), at 0.05 m/s in
    random directions: cut uniformly at x = 0, one rank owns them all and the other none but its
    ghosts, until the load balancer moves the cut."""
    b = box()
    spacing = 2 * R + 1e-6
    grid = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(6), indexing="ij"), -1).reshape(-1, 3)
    centres = grid * spacing + [-0.0190, -2.0 * spacing, R + 1e-6]
    directions = np.random.default_rng(6).normal(size=centres.shape)
    b.add_particles("m", R, centres, velocities=0.05 * directions / np.linalg.norm(directions, axis=1, keepdims=True))
    return b


def pair_across_the_corner():
    """Two grains pressed together across the corner where the cuts x = 0 and y = 0 meet (each
    in the box diagonal to the other's), sliding along x and spinning, and one more grain in
    each of the four boxes: on a 2 x 2 grid the pair's spring lives on two ranks that share
    only a corner."""
    b = SceneBuilder(gravity=(0.0, 0.0, -9.81))
    material(b)
    b.add_plane((0, 0, 0), (0, 0, 1), "m")
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            point, normal = np.zeros(3), np.zeros(3)
            point[axis], normal[axis] = sign * 0.05, -sign
            b.add_plane(point, normal, "m")
    a = (R - 1e-6) / np.sqrt(2.0)
    b.add_particle("m", R, (-a, -a, R), velocity=(0.04, 0.0, 0.0), angular_velocity=(0.0, 0.0, 4.0))
    b.add_particle("m", R, (a, a, R), velocity=(-0.01, 0.02, 0.0))
    for x, y in ((-0.03, -0.02), (0.03, -0.025), (-0.025, 0.03), (0.02, 0.035)):
        b.add_particle("m", R, (x, y, R), velocity=(0.01, -0.01, 0.0))
    return b


def pair_crossing_the_corner():
    """Two grains side by side, pressed together between two walls parallel to the diagonal
    x = y, one spinning (a loaded spring), both sliding at 2 m/s along it; the first runs along
    the diagonal itself, through the corner where the cuts x = 0 and y = 0 meet: on a 2 x 2
    grid it migrates to the diagonal box, with its springs, mid-run."""
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    material(b)
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            point, normal = np.zeros(3), np.zeros(3)
            point[axis], normal[axis] = sign * 0.05, -sign
            b.add_plane(point, normal, "m")
    along, across = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0), np.array([-1.0, 1.0, 0.0]) / np.sqrt(2.0)
    first = -0.0008 * along
    second = first + 2 * (R - 1e-6) * across
    b.add_plane(first - (R - 1e-6) * across, across, "m")
    b.add_plane(second + (R - 1e-6) * across, -across, "m")
    b.add_particle("m", R, first, velocity=2.0 * along, angular_velocity=(0.0, 0.0, 20.0))
    b.add_particle("m", R, second, velocity=2.0 * along)
    return b


THIN_HALO = dict(halo_skin=2 * SKIN)
"""Halos only twice the lists' skin thick: they go out of date within tens of steps, so that a
short run migrates grains and rebuilds the halos many times."""

SCENES = [("pair across the cut", pair_across_the_cut, True, {}),
          ("chain across the cut", chain_across_the_cut, True, {}),
          ("pair crossing the cut (migrates with its spring)", pair_crossing_the_cut, True, THIN_HALO),
          ("pair across the periodic wrap", pair_across_the_wrap, True, {}),
          ("grain on wall spheres across the cut", grain_on_wall_spheres_across_the_cut, True, {}),
          ("grain on a mesh floor crossing the cut (migrates with its mesh spring)", grain_on_a_mesh_crossing_the_cut,
           True, dict(THIN_HALO, cuts="uniform", balance_threshold=None)),
          ("bed of 150 grains", bed, False, {}),
          ("bed of 150 grains at 0.5 m/s (migrations)", migrating_bed, False, THIN_HALO),
          ("bed piled on one side, uniform cuts (the load balancer moves them)", piled_bed, False,
           dict(cuts="uniform"))]
"""(name, builder, whether a one-process run must agree bitwise on the CPU, options)."""

GRID = dict(grid=[2, 2])
CORNER = dict(GRID, cuts="uniform", balance_threshold=None)
"""The cuts at x = 0 and y = 0 for good (the balancer would move them off the corner)."""
GRID_SCENES = [("pair across the corner of 2 x 2 boxes", pair_across_the_corner, True, CORNER),
               ("pair crossing the corner (migrates to the diagonal box with its spring)", pair_crossing_the_corner, True,
                dict(CORNER, **THIN_HALO)),
               ("pair across the periodic wrap, 2 x 2 boxes", pair_across_the_wrap, True, GRID),
               ("bed of 150 grains, 2 x 2 boxes", bed, False, GRID),
               ("bed of 150 grains at 0.5 m/s (migrations), 2 x 2 boxes", migrating_bed, False, dict(GRID, **THIN_HALO))]
"""The scenes of ``tests/mpi_distributed_check.py --grid`` (under ``mpiexec -n 4``): cut along x
and across it, along y (at right angles to x and gravity)."""
