"""Contact forces and torques with persistent tangential history: one thread per particle.

Each particle walks its row of the half pair list (``kernels/pair_list.py``): each pair
is met once, by its lower id, which adds the pair force to itself and subtracts it from the
partner with atomics (Newton's third law; half the pair work of full lists). Wall spheres are
list entries too. Analytic walls (planes, cylinders) have their own kernel,
``analytic_wall_contact_forces``, run after the pairs' by the grains the list build marked near
a wall.

Contact keys (stable across list rebuilds; the list and this stage meet contacts in ascending
key order):

    key >= 0                      the partner particle's index (a reorder by cell re-keys the
                                  history, ``kernels/reorder.py``; the host's views map indices
                                  to stable ids, ``Model.particle_order``)
    key = -(1 + w)                analytic wall w (plane or cylinder)
    key = -(1 + wall_count + s)   wall sphere s (global index over all sphere walls)

History. A pair's tangential displacement xi and whether it touched at the previous force
evaluation live in its list entry (analytic walls: in ``wall_displacement``/``wall_touching``,
one row per analytic wall) and are updated in place: a contact that persists carries its xi,
a new one starts from 0, one that broke is corrected for its switch-off (``exit_correction``)
and reset. Evaluations outside the step loop (``store_history`` 0) leave the history alone.
A scene with EPSD rolling resistance keeps each contact's rolling spring torque beside xi, in
``pair_rolling`` (and ``wall_rolling``) entry for entry, moved wherever xi moves (list builds,
reorders, insertion and removal, checkpoints); elsewhere those arrays are empty and skipped.

Laws compiled per scene. The per-contact functions and the two kernels are made by factories
(``contact_functions``, ``particle_contact_kernel``, ``analytic_wall_kernel``) for the set of
contact laws a scene's pair table uses (``contact_law.ContactModels``): a law the scene does not
use is not compiled, so the linear law runs the arithmetic, registers and branches it had alone
(the Hertz, rolling and JKR branches, never taken by a linear pair, cost a linear drum 8 % on an
H100 and 6 % on the CPU; docs/performance.md, "Contact models of real materials").

Order of sums. On the CPU (one thread after another) every particle receives its forces in
the same order whatever the list holds beyond the touching pairs, so results do not depend on
the skin or on when lists were rebuilt, bit for bit. On CUDA the atomics add in a varying
order: results agree to float32 round-off, not bitwise, from run to run.
"""

import functools
from types import SimpleNamespace

import warp as wp

from .contact_law import (COHESION_JKR, ContactModels, PairParameters, PairTable, ROLLING_CONSTANT, ROLLING_EPSD,
                          jkr_break_overlap, make_contact_law)
from .geometry import (
    analytic_wall_apart,
    analytic_wall_contact,
    pair_contact_velocity,
    wall_contact_velocity,
    arm_length,
    wall_to_world,
)
from .diagnostics import TOTAL_ELASTIC, TOTAL_PARTICLE_CONTACTS, TOTAL_WALL_CONTACTS
from .indexing import nonnegative
from .mass import sphere_mass
from .periodic import minimum_image, PeriodicBox
from .precision import contact_reach, overlap_and_normal
from .status import run_halted, beyond_count
from .wall_sphere_cells import WallSpheres

wp.set_module_options({"enable_backward": False})


NEAR_WALL_BITS = wp.constant(8)
"""Analytic walls (by history row) whose nearness each particle records in its ``wall_near``
byte at a list build (``pair_list.mark_near_walls``); walls of later rows are tried by
every particle at every force evaluation."""


@wp.kernel
def clear_forces(
    # inputs
    status_in: wp.array[wp.int32],
    # outputs
    force_out: wp.array[wp.vec3],
    torque_out: wp.array[wp.vec3],
):
    """Zero the force (N) and torque (N m) before the contact kernels add into them; a halted
    step leaves them alone: between its list build and the forces they lend their memory to the
    build's scratch, and a build that ran out of entries keeps its stash there for the redo
    (``warpdem.engine.neighbors.NeighborList.lent``)."""
    i = nonnegative(wp.tid())
    if beyond_count(i, status_in):
        return
    if run_halted(status_in):
        return
    force_out[i] = wp.vec3(0.0)
    torque_out[i] = wp.vec3(0.0)


CONTACT_BLOCKS_PER_SM = 2
"""CUDA blocks of 256 threads each multiprocessor must hold of ``particle_contact_forces``
(``__launch_bounds__(256, 2)``: at most 128 registers per thread). The kernel is bound by its
gathers of the partners' state, so it needs the threads to hide their latency: one block per
multiprocessor was 1.6 times slower on an H100 (docs/performance.md, "Measured design choices": contact kernel occupancy)."""


@functools.cache
def contact_functions(models: ContactModels) -> SimpleNamespace:
    """``listed_contact`` and ``add_pair_row`` (with what they call) for the laws in ``models``
    (``warpdem.kernels.contact_law.make_contact_law``)."""
    law = make_contact_law(models)
    spring_dashpot_contact = law.spring_dashpot_contact
    contact_spring_energy = law.contact_spring_energy
    rolling_resistance = law.rolling_resistance
    rolling_spring = law.rolling_spring

    @wp.func
    def touch_sample(
        params: PairParameters,
        normal: wp.vec3,
        radius_i: float,
        radius_j: float,
        effective_radius: float,
        effective_mass: float,
        relative_velocity: wp.vec3,
        displacement: wp.vec3,
        weight: float,
    ):
        """``weight`` times the contact force at zero overlap with spring ``displacement`` (the event
        correction's extra sample, see ``resolve_contact``): force (N) on i, torques (N m) on i and
        on j, the friction acting at the touching point R_i from i's centre and R_j from j's."""
        f_n, f_t, xi = spring_dashpot_contact(params, normal, 0.0, effective_radius, effective_mass,
                                              relative_velocity, displacement, 0.0)
        turn = weight * wp.cross(normal, f_t)  # both arms along n: cross(-R_i n, f_t), cross(R_j n, -f_t)
        return weight * (f_n + f_t), -radius_i * turn, -radius_j * turn


    @wp.func
    def resolve_contact(
        params: PairParameters,
        normal: wp.vec3,
        overlap: float,
        radius_i: float,
        radius_j: float,
        effective_radius: float,
        effective_mass: float,
        relative_velocity: wp.vec3,
        touched_before: int,
        xi_in: wp.vec3,
        rolling_in: wp.vec3,
        angular_velocity_difference: wp.vec3,
        mass_i: float,
        mass_j: float,
        history_dt: float,
        transition_weight: float,
    ):
        """Force (N) on i from a touching partner (overlap > 0), torques (N m) on i and on the
        partner j of radius ``radius_j`` (unused for walls), the new xi (m) and the new rolling
        spring (N m, EPSD; zero otherwise). ``touched_before`` is 0 for a new contact; ``xi_in`` and
        ``rolling_in`` are the springs it carries.
        ``angular_velocity_difference`` w_i - w_j (rad/s) and the masses m_i, m_j (kg; m_j = 0 for a
        wall, of infinite mass) serve the rolling resistance (``contact_law.rolling_resistance``), with
        the rolling inertia I_r = 1 / (1/(I_i + m_i R_i^2) + 1/(I_j + m_j R_j^2)), I = 2/5 m R^2 (Ai et
        al. 2011), formed only where a pair has rolling resistance (its divisions cost every pair else).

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
        ``exit_correction``.
        """
        normal_speed = wp.dot(relative_velocity, normal)
        phi = float(1.0)
        # (A JKR contact's force jumps at touching and at breaking by its adhesion, not its dashpot:
        # it is sampled as it comes, without the event correction.)
        corrected = transition_weight >= 0.0
        if wp.static(models.jkr):
            if params.cohesion_model == COHESION_JKR:
                corrected = False
        if corrected and touched_before == 0 and normal_speed < 0.0:
            phi = wp.min(overlap / (-normal_speed * history_dt), 1.0)
        f_n, f_t, xi = spring_dashpot_contact(
            params, normal, overlap, effective_radius, effective_mass, relative_velocity, xi_in, history_dt * phi)
        force = f_n + f_t
        # The lever arms d_i = -(R_i - h/2) n and d_j = (R_j - h/2) n lie along n: cross(d_i, f_t)
        # and cross(d_j, -f_t) from one cross product.
        turn = wp.cross(normal, f_t)
        torque_i = -arm_length(radius_i, overlap) * turn
        torque_j = -arm_length(radius_j, overlap) * turn
        rolling_out = wp.vec3(0.0)
        if wp.static(models.rolling):
            if params.rolling_model != 0:
                own = mass_i * radius_i * radius_i  # m R^2: I + m R^2 = 7/5 m R^2
                rolling_inertia = 1.4 * own
                if mass_j > 0.0:
                    rolling_inertia = 1.4 / (1.0 / own + 1.0 / (mass_j * radius_j * radius_j))
                rolling = wp.vec3(0.0)
                if wp.static(models.rolling_epsd):
                    if params.rolling_model == ROLLING_EPSD:
                        rolling, rolling_out = rolling_spring(params, normal, overlap, effective_radius, rolling_inertia,
                                                              angular_velocity_difference, rolling_in, history_dt * phi)
                if wp.static(models.rolling_constant):
                    if params.rolling_model == ROLLING_CONSTANT:
                        rolling = rolling_resistance(params, normal, overlap, effective_radius, rolling_inertia,
                                                     angular_velocity_difference, history_dt * phi)
                torque_i = torque_i + rolling
                torque_j = torque_j - rolling
        if corrected and touched_before == 0:
            # At the touching instant with the spring this step ends with: in gross sliding that is
            # the Coulomb force mu |F_n| of the missing normal impulse, as the seed's impacts need.
            t_f, t_i, t_j = touch_sample(params, normal, radius_i, radius_j, effective_radius, effective_mass,
                                         relative_velocity, xi, phi - transition_weight)
            force = force + t_f
            torque_i = torque_i + t_i
            torque_j = torque_j + t_j
        return force, torque_i, torque_j, xi, rolling_out


    @wp.func
    def exit_correction(
        params: PairParameters,
        normal: wp.vec3,
        overlap: float,
        radius_i: float,
        radius_j: float,
        effective_radius: float,
        effective_mass: float,
        relative_velocity: wp.vec3,
        previous_displacement: wp.vec3,
        history_dt: float,
        transition_weight: float,
    ):
        """Force (N) on i and torques (N m) on i and j that correct the switch-off of a contact that
        touched at the previous force sample and is open now (overlap <= 0): ``F_touch (phi - (1 - W))``
        with phi the fraction of the step it still existed (see ``resolve_contact``)."""
        zero = wp.vec3(0.0)
        normal_speed = wp.dot(relative_velocity, normal)
        if transition_weight < 0.0 or normal_speed <= 0.0:
            return zero, zero, zero
        if wp.static(models.jkr):
            if params.cohesion_model == COHESION_JKR:
                return zero, zero, zero
        # It touched at the previous force sample, so it broke within this step: phi in [0, 1]
        # (the clamp matters: the predicted speed is not the step's mean speed).
        phi = wp.clamp(1.0 + overlap / (normal_speed * history_dt), 0.0, 1.0)
        return touch_sample(params, normal, radius_i, radius_j, effective_radius, effective_mass, relative_velocity,
                            previous_displacement, phi - (1.0 - transition_weight))


    @wp.func
    def listed_contact(
        params: PairParameters,
        normal: wp.vec3,
        overlap: float,
        radius_i: float,
        radius_j: float,
        effective_radius: float,
        effective_mass: float,
        relative_velocity: wp.vec3,
        touched: int,
        previous_displacement: wp.vec3,
        previous_rolling: wp.vec3,
        angular_velocity_difference: wp.vec3,
        mass_i: float,
        mass_j: float,
        history_dt: float,
        transition_weight: float,
        compute_totals: int,
    ):
        """A contact that touches now (``overlap`` > 0) or touched at the previous evaluation (the
        caller skips the others), of any kind: force on i, torques on i and on the partner (N, N m),
        the springs (tangential, m; rolling, N m) and touching flag to store, and its elastic energy
        (J, with ``compute_totals``). One that broke within the step gets its switch-off corrected
        and its springs reset. A JKR contact that touched holds down to its breaking overlap (< 0)."""
        hold = float(0.0)
        if wp.static(models.jkr):
            if touched != 0 and params.cohesion_model == COHESION_JKR:
                hold = jkr_break_overlap(params, effective_radius)
        if overlap > hold:
            f, t, t_j, xi, rolling = resolve_contact(params, normal, overlap, radius_i, radius_j, effective_radius,
                                                     effective_mass, relative_velocity, touched, previous_displacement,
                                                     previous_rolling, angular_velocity_difference, mass_i, mass_j,
                                                     history_dt, transition_weight)
            energy = float(0.0)
            if compute_totals != 0:
                energy = contact_spring_energy(params, effective_radius, overlap, xi)
            return f, t, t_j, xi, rolling, int(1), energy
        f, t, t_j = exit_correction(params, normal, overlap, radius_i, radius_j, effective_radius, effective_mass,
                                    relative_velocity, previous_displacement, history_dt, transition_weight)
        return f, t, t_j, wp.vec3(0.0), wp.vec3(0.0), int(0), float(0.0)

    @wp.func
    def listed_springs(
        entry: int,
        touched: int,
        pair_displacement_in: wp.array[wp.vec3],
        pair_rolling_in: wp.array[wp.vec3],
    ):
        """The springs (tangential xi, m; EPSD rolling, N m) list entry ``entry`` carries: zero for a
        contact that did not touch at the previous evaluation (a new contact starts from zero)."""
        xi = wp.vec3(0.0)
        rolling = wp.vec3(0.0)
        if touched != 0:
            xi = pair_displacement_in[entry]
            if wp.static(models.rolling_epsd):
                if pair_rolling_in.shape[0] > 0:
                    rolling = pair_rolling_in[entry]
        return xi, rolling

    @wp.func
    def store_listed(
        entry: int,
        xi: wp.vec3,
        rolling: wp.vec3,
        touching: int,
        pair_displacement_out: wp.array[wp.vec3],
        pair_rolling_out: wp.array[wp.vec3],
        pair_touching_out: wp.array[wp.uint8],
    ):
        """Writes a list entry's springs and touching flag back (the pair rows' and the wall
        spheres' alike)."""
        pair_displacement_out[entry] = xi
        if wp.static(models.rolling_epsd):
            if pair_rolling_out.shape[0] > 0:
                pair_rolling_out[entry] = rolling
        pair_touching_out[entry] = wp.uint8(touching)

    @wp.func
    def add_pair_row(
        particle_radius: wp.array[float],
        particle_material: wp.array[wp.int32],
        pairs: PairTable,
        pair_key_in: wp.array[wp.int32],
        position_in: wp.array[wp.vec3d],
        velocity_in: wp.array[wp.vec3],
        angular_velocity_in: wp.array[wp.vec3],
        periodic: PeriodicBox,
        history_dt: float,
        transition_weight: float,
        store_history: int,
        compute_totals: int,
        pair_displacement_out: wp.array[wp.vec3],
        pair_rolling_out: wp.array[wp.vec3],
        pair_touching_out: wp.array[wp.uint8],
        force_out: wp.array[wp.vec3],
        torque_out: wp.array[wp.vec3],
        first_particle: int,
        end: int,
        x_i: wp.vec3d,
        v_i: wp.vec3,
        w_i: wp.vec3,
        radius_i: float,
        mass_i: float,
        material_i: int,
        force_in: wp.vec3,
        torque_in: wp.vec3,
        energy_in: float,
    ):
        """Particle i's pairs (the row's keys >= 0, all > i: each pair once) from entry
        ``first_particle`` to ``end``: the partners get their share through atomics; i's force,
        torque and elastic energy come back added to the running sums passed in, with the number of
        touching pairs."""
        force = force_in
        torque = torque_in
        energy = energy_in
        particle_contacts = int(0)
        for listed in range(first_particle, end):
            entry = nonnegative(listed)
            j = nonnegative(pair_key_in[entry])  # (a particle's key is its index)
            touched = int(pair_touching_out[entry])
            # The separation, distance and overlap in float64 (``kernels.precision``).
            separation = minimum_image(x_i - position_in[j], periodic)
            radius_j = particle_radius[j]
            reach = contact_reach(radius_i, radius_j)
            distance_squared = wp.dot(separation, separation)
            if distance_squared >= reach * reach and touched == 0:
                continue  # most entries: apart now and before, no square root needed
            distance = wp.sqrt(distance_squared)
            if distance <= wp.float64(0.0):
                continue
            overlap, normal = overlap_and_normal(separation, distance, reach)
            w_j = angular_velocity_in[j]
            relative_velocity = pair_contact_velocity(normal, overlap, radius_i, radius_j, v_i, w_i, velocity_in[j],
                                                      w_j)
            material_j = particle_material[j]
            params = pairs.parameters[material_i * pairs.material_count + material_j]
            mass_j = sphere_mass(radius_j, pairs.material_mass[material_j])
            effective_radius = radius_i * radius_j / (radius_i + radius_j)
            effective_mass = mass_i * mass_j / (mass_i + mass_j)
            xi_in, rolling_in = listed_springs(entry, touched, pair_displacement_out, pair_rolling_out)
            # A distance rounded up to the reach. (Tested here rather than right after the overlap,
            # as the analytic walls do: there, CPU steps measured slower, same bits; docs/performance.md,
            # "Measured design choices".)
            if overlap <= 0.0 and touched == 0:
                continue
            f, t, t_j, xi, rolling, touching, e = listed_contact(
                params, normal, overlap, radius_i, radius_j, effective_radius, effective_mass, relative_velocity,
                touched, xi_in, rolling_in, w_i - w_j, mass_i, mass_j, history_dt, transition_weight, compute_totals)
            energy = energy + e
            particle_contacts = particle_contacts + touching
            if store_history != 0:
                store_listed(entry, xi, rolling, touching, pair_displacement_out, pair_rolling_out, pair_touching_out)
            force = force + f
            torque = torque + t
            wp.atomic_sub(force_out, j, f)  # Newton's third law: the partner gets -f
            wp.atomic_add(torque_out, j, t_j)

        return force, torque, energy, particle_contacts

    return SimpleNamespace(listed_contact=listed_contact, add_pair_row=add_pair_row, listed_springs=listed_springs,
                           store_listed=store_listed)


@functools.cache
def particle_contact_kernel(models: ContactModels, walk_wall_spheres: bool) -> wp.Kernel:
    """The pair kernel for the laws in ``models``, with or without its loop over the row's wall
    spheres (``wp.static``: code not taken is not compiled); each in a module of its own, so that
    a scene compiles only the variant it runs."""
    functions = contact_functions(models)
    listed_contact = functions.listed_contact
    add_pair_row = functions.add_pair_row
    listed_springs = functions.listed_springs
    store_listed = functions.store_listed

    @wp.kernel(launch_bounds=(256, CONTACT_BLOCKS_PER_SM), module="unique")
    def particle_contact_forces(
        # model
        particle_radius: wp.array[float],
        particle_material: wp.array[wp.int32],
        pairs: PairTable,
        wall_kind: wp.array[wp.int32],
        wall_material: wp.array[wp.int32],
        wall_center_initial: wp.array[wp.vec3d],
        wall_spheres: WallSpheres,
        # inputs
        pair_count_in: wp.array[wp.int32],
        pair_first_in: wp.array[wp.int32],
        pair_key_in: wp.array[wp.int32],
        position_in: wp.array[wp.vec3d],
        velocity_in: wp.array[wp.vec3],
        angular_velocity_in: wp.array[wp.vec3],
        wall_center_in: wp.array[wp.vec3d],
        wall_rotation_in: wp.array[wp.quatd],
        wall_velocity_in: wp.array[wp.vec3],
        wall_angular_velocity_in: wp.array[wp.vec3],
        status_in: wp.array[wp.int32],
        # scalars
        periodic: PeriodicBox,
        history_dt: float,
        transition_weight: float,
        store_history: int,
        compute_totals: int,
        # outputs (the history arrays are read and updated in place)
        pair_displacement_out: wp.array[wp.vec3],
        pair_rolling_out: wp.array[wp.vec3],
        pair_touching_out: wp.array[wp.uint8],
        force_out: wp.array[wp.vec3],
        torque_out: wp.array[wp.vec3],
        totals_out: wp.array[wp.float64],
    ):
        """Adds the contact forces (N) and torques (N m) of particle pairs and wall spheres at the
        given (predicted) state into ``force_out`` and ``torque_out`` (zeroed before the launch);
        the analytic walls' follow in ``analytic_wall_contact_forces``. Made by
        ``particle_contact_kernel``: without ``walk_wall_spheres`` the wall-sphere loop is not
        compiled at all (a scene without wall spheres, whose rows hold particles only), the same
        arithmetic in the same order, so the same bits, and faster (docs/performance.md, "Measured
        design choices": pair kernel without the wall-sphere loop).

        ``history_dt`` (s) advances the tangential springs; ``transition_weight`` is the integrator's W
        of the event correction (< 0: none, see ``resolve_contact``); with ``store_history`` 0 the
        springs and touching flags are read, not written. With ``compute_totals`` 1 the elastic energy
        (J) and the contact counts (each pair once) are added into ``totals_out``.
        """
        i = nonnegative(wp.tid())
        if beyond_count(i, status_in):
            return
        if run_halted(status_in):
            return

        x_i = position_in[i]
        v_i = velocity_in[i]
        w_i = angular_velocity_in[i]
        radius_i = particle_radius[i]
        material_i = particle_material[i]
        mass_i = sphere_mass(radius_i, pairs.material_mass[material_i])

        force = wp.vec3(0.0)
        torque = wp.vec3(0.0)
        energy = float(0.0)
        wall_contacts = int(0)

        first = pair_first_in[i]
        end = first + pair_count_in[i]

        # Contacts are met in ascending key order: wall spheres (the row's negative keys, sorted),
        # then particles (the row's keys >= 0); the analytic walls (keys -W .. -1) have their own
        # kernel, which adds after this one.

        # --- wall spheres: the negative keys of i's row ------------------------------------------------
        first_particle = first
        if wp.static(walk_wall_spheres):
            wall_count = wall_kind.shape[0]
            first_particle = end
            for listed in range(first, end):
                entry = nonnegative(listed)
                key = pair_key_in[entry]
                if key >= 0:
                    first_particle = entry
                    break
                touched = int(pair_touching_out[entry])
                # Wall sphere s of wall w, where the wall's pose puts it now.
                s = nonnegative(-key - 1 - wall_count)
                w = wall_spheres.wall[s]
                center = wall_center_in[w]
                sphere_radius = wall_spheres.radius[s]
                x_s = wall_to_world(wall_center_initial[w], center, wall_rotation_in[w], wall_spheres.position[s])
                separation = minimum_image(x_i - x_s, periodic)
                reach = contact_reach(radius_i, sphere_radius)
                distance_squared = wp.dot(separation, separation)
                if distance_squared >= reach * reach and touched == 0:
                    continue
                distance = wp.sqrt(distance_squared)
                if distance <= wp.float64(0.0):
                    continue
                overlap, normal = overlap_and_normal(separation, distance, reach)
                # (at i's image beside the sphere: a wall of spheres repeats with the period)
                relative_velocity = wall_contact_velocity(normal, overlap, radius_i,
                                                          wp.vec3((x_s - center) + separation), v_i, w_i,
                                                          wall_velocity_in[w], wall_angular_velocity_in[w])
                params = pairs.parameters[material_i * pairs.material_count + wall_material[w]]
                effective_radius = radius_i * sphere_radius / (radius_i + sphere_radius)
                xi_in, rolling_in = listed_springs(entry, touched, pair_displacement_out, pair_rolling_out)
                if overlap <= 0.0 and touched == 0:
                    continue
                f, t, t_j, xi, rolling, touching, e = listed_contact(
                    params, normal, overlap, radius_i, sphere_radius, effective_radius, mass_i, relative_velocity,
                    touched, xi_in, rolling_in, w_i - wall_angular_velocity_in[w], mass_i, 0.0, history_dt,
                    transition_weight, compute_totals)
                force = force + f
                torque = torque + t
                energy = energy + e
                wall_contacts = wall_contacts + touching
                if store_history != 0:
                    store_listed(entry, xi, rolling, touching, pair_displacement_out, pair_rolling_out,
                                 pair_touching_out)

        force, torque, energy, particle_contacts = add_pair_row(
            particle_radius, particle_material, pairs, pair_key_in, position_in,
            velocity_in, angular_velocity_in, periodic, history_dt, transition_weight, store_history,
            compute_totals, pair_displacement_out, pair_rolling_out, pair_touching_out, force_out, torque_out,
            first_particle, end, x_i, v_i,
            w_i, radius_i, mass_i, material_i, force, torque, energy)

        wp.atomic_add(force_out, i, force)
        wp.atomic_add(torque_out, i, torque)
        if compute_totals != 0:
            wp.atomic_add(totals_out, TOTAL_ELASTIC, wp.float64(energy))
            wp.atomic_add(totals_out, TOTAL_PARTICLE_CONTACTS, wp.float64(particle_contacts))
            if wp.static(walk_wall_spheres):
                wp.atomic_add(totals_out, TOTAL_WALL_CONTACTS, wp.float64(wall_contacts))

    return particle_contact_forces


@functools.cache
def analytic_wall_kernel(models: ContactModels) -> wp.Kernel:
    """The analytic walls' kernel (``analytic_wall_contact_forces``) for the laws in ``models``."""
    listed_contact = contact_functions(models).listed_contact

    @wp.kernel(module="unique")
    def analytic_wall_contact_forces(
        # model
        particle_radius: wp.array[float],
        particle_material: wp.array[wp.int32],
        pairs: PairTable,
        wall_kind: wp.array[wp.int32],
        wall_material: wp.array[wp.int32],
        wall_radius: wp.array[wp.float64],
        wall_side: wp.array[float],
        wall_history_row: wp.array[wp.int32],
        # inputs
        wall_near_in: wp.array[wp.uint8],
        position_in: wp.array[wp.vec3d],
        velocity_in: wp.array[wp.vec3],
        angular_velocity_in: wp.array[wp.vec3],
        wall_center_in: wp.array[wp.vec3d],
        wall_point_in: wp.array[wp.vec3d],
        wall_direction_in: wp.array[wp.vec3d],
        wall_velocity_in: wp.array[wp.vec3],
        wall_angular_velocity_in: wp.array[wp.vec3],
        status_in: wp.array[wp.int32],
        # scalars
        history_dt: float,
        transition_weight: float,
        store_history: int,
        compute_totals: int,
        # outputs (the history arrays are read and updated in place)
        wall_displacement_out: wp.array2d[wp.vec3],
        wall_rolling_out: wp.array2d[wp.vec3],
        wall_touching_out: wp.array2d[wp.uint8],
        force_out: wp.array[wp.vec3],
        torque_out: wp.array[wp.vec3],
        totals_out: wp.array[wp.float64],
    ):
        """Adds the contact forces (N) and torques (N m) of the analytic walls (planes, cylinders)
        at the given state into ``force_out`` and ``torque_out``, after ``particle_contact_forces``
        (same arguments' meaning). Its own kernel: inside the pair kernel this loop, though run by
        the few grains near a wall, slowed the whole kernel (the compiled pair loop's cost, not the
        walls' work; docs/performance.md, "Measured design choices": analytic walls' own kernel)."""
        i = nonnegative(wp.tid())
        if beyond_count(i, status_in):
            return
        if run_halted(status_in):
            return
        # Only the walls the list build found near i (or touching): a grain far from every wall
        # returns at once (most grains of a drum).
        near = int(wall_near_in[i])
        wall_count = wall_kind.shape[0]
        if near == 0 and wall_count <= NEAR_WALL_BITS:  # (then every analytic wall's row is below 8)
            return
        x_i = position_in[i]
        v_i = velocity_in[i]
        w_i = angular_velocity_in[i]
        radius_i = particle_radius[i]
        material_i = particle_material[i]
        mass_i = sphere_mass(radius_i, pairs.material_mass[material_i])
        force = wp.vec3(0.0)
        torque = wp.vec3(0.0)
        energy = float(0.0)
        wall_contacts = int(0)
        for descending in range(wall_count):
            w = wall_count - 1 - descending
            kind = wall_kind[w]
            row = wall_history_row[w]
            if row < 0:  # (wall spheres and meshes have kernels of their own)
                continue
            if row < NEAR_WALL_BITS and (near >> row) & 1 == 0:
                continue
            touched = int(wall_touching_out[row, i])
            if touched == 0 and analytic_wall_apart(kind, wall_point_in[w], wall_direction_in[w], wall_radius[w],
                                                    wall_side[w], x_i, radius_i):
                continue
            center = wall_center_in[w]
            overlap, normal = analytic_wall_contact(kind, wall_point_in[w], wall_direction_in[w], wall_radius[w],
                                                    wall_side[w], x_i, radius_i)
            if overlap <= 0.0 and touched == 0:
                continue
            relative_velocity = wall_contact_velocity(normal, overlap, radius_i, wp.vec3(x_i - center), v_i, w_i,
                                                      wall_velocity_in[w], wall_angular_velocity_in[w])
            params = pairs.parameters[material_i * pairs.material_count + wall_material[w]]
            xi_in = wp.vec3(0.0)
            rolling_in = wp.vec3(0.0)
            if touched != 0:
                xi_in = wall_displacement_out[row, i]
                if wp.static(models.rolling_epsd):
                    if wall_rolling_out.shape[0] > 0:
                        rolling_in = wall_rolling_out[row, i]
            f, t, t_j, xi, rolling, touching, e = listed_contact(
                params, normal, overlap, radius_i, 0.0, radius_i, mass_i, relative_velocity, touched, xi_in, rolling_in,
                w_i - wall_angular_velocity_in[w], mass_i, 0.0, history_dt, transition_weight, compute_totals)
            force = force + f
            torque = torque + t
            energy = energy + e
            wall_contacts = wall_contacts + touching
            if store_history != 0:
                wall_displacement_out[row, i] = xi
                if wp.static(models.rolling_epsd):
                    if wall_rolling_out.shape[0] > 0:
                        wall_rolling_out[row, i] = rolling
                wall_touching_out[row, i] = wp.uint8(touching)

        wp.atomic_add(force_out, i, force)
        wp.atomic_add(torque_out, i, torque)
        if compute_totals != 0:
            wp.atomic_add(totals_out, TOTAL_ELASTIC, wp.float64(energy))
            wp.atomic_add(totals_out, TOTAL_WALL_CONTACTS, wp.float64(wall_contacts))

    return analytic_wall_contact_forces
