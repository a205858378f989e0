"""Force stage on the host side: wall poses, neighbour lists and the contact-force kernels.

It meets the integrators only through arrays: it reads an evaluation state (position, velocity,
angular velocity, the displacement since the list build) and writes force and torque; the contacts' history lives in the neighbour
lists (``warpdem.engine.neighbors``) and is updated there.
"""

from __future__ import annotations

import warp as wp

from warpdem.kernels.contact_forces import analytic_wall_kernel, clear_forces, particle_contact_kernel
from warpdem.kernels.contact_law import ContactModels
from warpdem.kernels.mesh_contact import MESH_GRAINS_PER_CPU_THREAD, MESH_THREADS_PER_SM, mesh_wall_kernel
from warpdem.kernels.wall_motion import update_wall_poses
from warpdem.engine.model import Model
from warpdem.engine.neighbors import NeighborList


def mesh_contact_threads(device, grains: int) -> tuple[int, int]:
    """(grains a thread, threads) of the mesh contact kernel on ``device`` for a bed of ``grains``
    (``kernels.mesh_contact.mesh_wall_kernel`` says why: on the CPU 64 grains a thread, on CUDA one
    and about as many threads as are resident at once)."""
    if device.is_cpu:
        return MESH_GRAINS_PER_CPU_THREAD, max(1, -(-grains // MESH_GRAINS_PER_CPU_THREAD))
    return 1, max(1, min(grains, MESH_THREADS_PER_SM * device.sm_count))


class ContactForces:
    """Evaluates contact forces of all particles; launches only, never waits for the device."""

    force: wp.array
    """Contact force on each particle, N, vec3 (N,)."""
    torque: wp.array
    """Contact torque on each particle about its centre, N m, vec3 (N,)."""
    wall_center: wp.array
    """Current rotation centre c(t) of each wall, m, vec3d (W,)."""
    wall_rotation: wp.array
    """Current rotation q(t) of each wall, quatd (W,)."""
    wall_point: wp.array
    """Current position of each wall's reference point, m, vec3d (W,)."""
    wall_direction: wp.array
    """Current direction of each wall (plane normal, cylinder axis), vec3d (W,)."""

    def __init__(self, model: Model, state, neighbor_skin: float, neighbor_capacity: float | None = None):
        self.model = model
        self.particles = state
        """The State whose per-particle radii and materials the kernels read (a reorder permutes
        them in place, so the captured graphs stay valid)."""
        with wp.ScopedDevice(model.device):
            self._force_storage = wp.zeros(state.capacity, dtype=wp.vec3)
            self._torque_storage = wp.zeros(state.capacity, dtype=wp.vec3)
        self._views(state.particle_count)
        self.neighbors = NeighborList(model, state, neighbor_skin, neighbor_capacity,
                                      lent=(self._force_storage, self._torque_storage))
        """Half Verlet lists of candidate partners (particles and wall spheres) with the history;
        a build's scratch (the cell list, the stash's row index) lives in the force and torque
        arrays, which every evaluation writes only after its build."""
        self.pair_kernel_walks_wall_spheres = model.wall_sphere_count > 0
        """Use the pair kernel with the wall-sphere loop, or, in a scene without wall spheres, the
        one without it (same arithmetic, same bits, faster)."""
        self.use_models(model.contact_models)
        with wp.ScopedDevice(model.device):
            self.wall_center = wp.zeros(model.wall_count, dtype=wp.vec3d)
            self.wall_rotation = wp.zeros(model.wall_count, dtype=wp.quatd)
            self.wall_point = wp.zeros(model.wall_count, dtype=wp.vec3d)
            self.wall_direction = wp.zeros(model.wall_count, dtype=wp.vec3d)
            self._no_totals = wp.zeros(1, dtype=wp.float64)

    def use_models(self, models: ContactModels) -> None:
        """Launch the contact kernels compiled for ``models`` (``ContactModels``), which must
        cover every law of the scene's pair table: by default exactly those laws; more (e.g.
        ``ALL_MODELS``) only to measure what the laws' code costs, with the same results."""
        if not models.covers(self.model.contact_models):
            raise ValueError(f"{models} lacks a contact law the scene uses ({self.model.contact_models})")
        self.contact_models = models
        """The laws the contact kernels carry code for."""
        self.pair_kernel = particle_contact_kernel(models, self.pair_kernel_walks_wall_spheres)
        self.analytic_wall_kernel = analytic_wall_kernel(models)
        self.mesh_wall_kernel = mesh_wall_kernel(models) if self.model.meshes.count else None

    def _views(self, count: int) -> None:
        self.force = self._force_storage[:count]
        self.torque = self._torque_storage[:count]

    def resize(self, count: int) -> None:
        """Arrays of ``count`` particles (the State's count; storage at its capacity, the lists'
        per-particle arrays with them). A grown State gets new storage, lent to the lists again."""
        if self._force_storage.shape[0] != self.particles.capacity:
            with wp.ScopedDevice(self.model.device):
                self._force_storage = wp.zeros(self.particles.capacity, dtype=wp.vec3)
                self._torque_storage = wp.zeros(self.particles.capacity, dtype=wp.vec3)
            self.neighbors._lent = (self._force_storage, self._torque_storage)  # (lent again as the lists grow)
        self._views(count)
        self.neighbors.resize(count)

    def nbytes(self) -> int:
        """Bytes of the force stage's own arrays (the lists count theirs)."""
        walls = (self.wall_center, self.wall_rotation, self.wall_point, self.wall_direction, self._no_totals)
        return self._force_storage.capacity + self._torque_storage.capacity + sum(a.capacity for a in walls)

    def update_walls(self, state, time_offset: float) -> None:
        """Wall poses at ``state.time[0] + time_offset`` (s) from the walls' motion in ``state``."""
        m = self.model
        if m.wall_count:
            wp.launch(update_wall_poses, m.wall_count,
                      inputs=[m.wall_center_initial, m.wall_point, m.wall_direction, state.wall_velocity, state.wall_angular_velocity, state.wall_start_time,
                              state.wall_start_center, state.wall_start_rotation, state.time, wp.float64(time_offset)],
                      outputs=[self.wall_center, self.wall_rotation, self.wall_point, self.wall_direction],
                      device=m.device)

    def mesh_wall_contacts(self, evaluation, state, status: wp.array, flags: list, totals_out: wp.array) -> None:
        """The mesh walls' contact kernel at the evaluation state (its forces added; ``flags``:
        history_dt, transition weight, store_history, compute_totals as ``evaluate`` passes them;
        the walls posed by the last ``update_walls``). Benchmarks launch it alone."""
        m, lists = self.model, self.neighbors
        per_thread, threads = mesh_contact_threads(m.device, self.particles.particle_count)
        wp.launch(self.mesh_wall_kernel, threads,
                  inputs=[state.radius, state.material, m.pairs, m.meshes.wall_mesh, m.wall_material,
                          m.wall_center_initial, m.meshes.walls, lists.first_mesh_row, lists.mesh_near,
                          lists.mesh_near_count, lists.mesh_near_list, evaluation.position, evaluation.velocity, evaluation.angular_velocity, self.wall_center,
                          self.wall_rotation, state.wall_velocity, state.wall_angular_velocity, status, per_thread,
                          threads, lists.skin, *flags],
                  outputs=[lists.wall_displacement, lists.wall_rolling, lists.wall_touching, lists.mesh_feature,
                           self.force, self.torque, totals_out],
                  device=m.device)

    def evaluate(self, evaluation, state, time_offset: float, history_dt: float, status: wp.array,
                 transition_weight: float = -1.0, store_history: bool = True, totals: wp.array | None = None) -> None:
        """Forces at the evaluation state (``warpdem.engine.integrators.EvaluationState``: its positions,
        velocities and displacement since the list build), with walls posed at
        ``state.time[0] + time_offset``.

        ``transition_weight`` is the integrator's weight of the contact-event correction (< 0 for
        none: measurements, start-up evaluations); ``history_dt`` (s) advances the springs, which
        are written back only with ``store_history``. With ``totals`` (float64, zeroed by the
        caller) the elastic energy and the contact counts are added into it
        (``warpdem.kernels.diagnostics``).
        """
        m = self.model
        position, velocity, angular_velocity = evaluation.position, evaluation.velocity, evaluation.angular_velocity
        self.update_walls(state, time_offset)
        lists = self.neighbors
        lists.update(position, evaluation.displacement_since_build, self.wall_center, self.wall_rotation,
                     self.wall_point, self.wall_direction, status)
        wp.launch(clear_forces, self.particles.particle_count, inputs=[status], outputs=[self.force, self.torque],
                  device=m.device)
        totals_out = self._no_totals if totals is None else totals
        flags = [history_dt, transition_weight, 1 if store_history else 0, 0 if totals is None else 1]
        pair_arrays = [lists.pair_count, lists.pair_first, lists.pair_key, position, velocity, angular_velocity]
        pair_outputs = [lists.pair_displacement, lists.pair_rolling, lists.pair_touching, self.force, self.torque,
                        totals_out]
        particles = [state.radius, state.material, m.pairs]
        scalars = [m.periodic, *flags]
        wp.launch(self.pair_kernel, self.particles.particle_count,
                  inputs=[*particles, m.wall_kind, m.wall_material, m.wall_center_initial, m.wall_spheres, *pair_arrays,
                          self.wall_center, self.wall_rotation, state.wall_velocity, state.wall_angular_velocity,
                          status, *scalars],
                  outputs=pair_outputs, device=m.device)
        if lists.analytic_wall_count:  # planes or cylinders
            wp.launch(self.analytic_wall_kernel, self.particles.particle_count,
                      inputs=[*particles, m.wall_kind, m.wall_material, m.wall_radius, m.wall_side,
                              lists.wall_history_row, lists.wall_near, position, velocity, angular_velocity,
                              self.wall_center, self.wall_point, self.wall_direction, state.wall_velocity,
                              state.wall_angular_velocity, status, *flags],
                      outputs=[lists.wall_displacement, lists.wall_rolling, lists.wall_touching, self.force, self.torque,
                               totals_out],
                      device=m.device)
        if self.mesh_wall_kernel is not None:  # triangle meshes (kernels.mesh_contact)
            self.mesh_wall_contacts(evaluation, state, status, flags, totals_out)
