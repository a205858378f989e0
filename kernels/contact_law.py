"""Linear spring-dashpot contact with a persistent tangential spring and a Coulomb cap.

One function serves particle-particle, particle-wall-sphere and particle-analytic-wall contacts;
only the geometry, the effective mass and the partner's velocity differ between them.

Conventions (the seed's notation): the normal ``n`` is a unit vector from the partner into
particle i (``n_ij = (x_i - x_j)/|x_i - x_j|`` for two spheres); the overlap ``h > 0`` (m); the
relative velocity ``v = v_ci - v_cj`` (m/s) is the velocity of i's material at the contact point
minus the partner's there, both including ``omega x d`` (see ``contact_forces``).

Normal force on i (N), not clipped by default so that the restitution maps exactly to damping:

    F_n = (k_n h - gamma_n m_eff (v . n)) n

Tangential force on i (N), with the tangential displacement xi (m) of the contact carried from
step to step (keyed by the partner, see ``contact_forces``):

    xi   <- xi rotated onto the current tangent plane (projected, its length kept)
    xi   <- xi + v_t dt                     v_t = v - (v . n) n
    F_t  =  -k_t xi - gamma_t m_eff v_t
    if |F_t| > mu |F_n|:  F_t <- mu |F_n| F_t / |F_t|,   xi <- -(F_t + gamma_t m_eff v_t) / k_t

(the cap acts on spring plus dashpot, and xi is rescaled so that the spring matches the capped
force, as LAMMPS ``gran/hooke/history`` does). xi is dropped when the contact breaks.

LIGGGHTS' ``tangential history`` (its ``tangential_model_history.h``) differs in three details,
available per pair as ``tangential_convention`` TANGENTIAL_PROJECTED for comparisons with it:
xi is projected onto the tangent plane without its length restored, the spring's force
-k_t xi alone is compared with mu |F_n| (and cut back to it, xi with it), and the dashpot acts
only while the contact sticks:

    xi   <- xi - (xi . n) n + v_t dt
    F_t  =  -k_t xi                                      if k_t |xi| > mu |F_n|: cut back
    F_t  =  -k_t xi - gamma_t m_eff v_t                  otherwise

Per-pair parameters come from the material-pair table (``PairParameters``); stiffness and
damping are affine in the contact's effective radius and mass, so that both the "direct" inputs
(a stiffness in N/m, a damping rate in 1/s) and the derived ones (a Young's modulus, a
restitution coefficient) are one formula with no branch:

    k_n     = normal_stiffness + normal_stiffness_per_radius * R_eff          (N/m)
    k_t     = tangential_stiffness + tangential_stiffness_ratio * k_n         (N/m)
    gamma_n = normal_damping + 2 normal_damping_ratio sqrt(k_n / m_eff)       (1/s)
    gamma_t = tangential_damping + tangential_damping_ratio * gamma_n         (1/s)

with ``normal_damping_ratio = -ln e / sqrt(pi^2 + ln^2 e)`` for a restitution e, which gives that
restitution exactly for every pair whatever its m_eff.

Hertz-Mindlin (``normal_model`` HERTZ_MINDLIN; LIGGGHTS' ``model hertz tangential history`` and
EDEM's Hertz-Mindlin no-slip), from the same fields: ``normal_stiffness_per_radius`` = 2 E*,
``tangential_stiffness_ratio`` = 4 G*/E*, ``normal_damping_ratio`` = zeta = -beta,
``tangential_damping_ratio`` = sqrt(4 G*/E*):

    S_n = 2 E* sqrt(R_eff h)                       (N/m, the normal tangent stiffness)
    k_n = 2/3 S_n        F_n = k_n h = 4/3 E* sqrt(R_eff) h^(3/2)
    k_t = S_t = 8 G* sqrt(R_eff h)
    gamma_n m_eff = 2 sqrt(5/6) zeta sqrt(S_n m_eff),   gamma_t m_eff = 2 sqrt(5/6) zeta sqrt(S_t m_eff)

and the tangential spring as above: xi integrates v_t over the contact's life and F_t = -k_t xi
with the k_t of the current overlap (LIGGGHTS' ``tangential history`` variant, its docs), so the
spring's force follows the normal load as k_t ~ sqrt(h) when that load changes, and xi is cut back
to the Coulomb cap as in the linear law. This damping gives the restitution e exactly (its
h^(1/4) dashpot makes e independent of the impact speed; the rebound ends at h = 0 with F_n = 0,
checked against a float64 integration in tests/test_hertz.py).

Rolling resistance (``rolling_resistance``, model A; ``rolling_spring``, model C) and cohesion
(the simplified JKR, an attraction k_c 2 pi R_eff h; JKR proper, ``jkr_contact_radius``, whose
force replaces the Hertz one) are further terms of the same contact, chosen per pair.

The functions that branch on a pair's laws are made per set of laws present in a scene
(``make_contact_law(ContactModels)``): a law no pair uses is not compiled. The module's own
``spring_dashpot_contact`` and ``contact_spring_energy`` carry every law.
"""

import functools
from dataclasses import dataclass
from types import SimpleNamespace

import warp as wp

wp.set_module_options({"enable_backward": False})

LINEAR = wp.constant(0)
"""``PairParameters.normal_model``: the linear spring-dashpot."""
HERTZ_MINDLIN = wp.constant(1)
"""``PairParameters.normal_model``: Hertz normal, Mindlin tangential (module docstring)."""
ROLLING_CONSTANT = wp.constant(1)
"""``PairParameters.rolling_model``: Ai et al.'s model A (0: no rolling resistance)."""
ROLLING_EPSD = wp.constant(2)
"""``PairParameters.rolling_model``: Ai et al.'s model C, the elastic-plastic spring-dashpot
(``rolling_spring``), whose spring torque is kept per contact beside xi."""
EPSD_STIFFNESS_FACTOR = wp.constant(2.25)
"""k_r = 2.25 k_n mu_r^2 R_eff^2 (Ai et al. 2011, after Iwashita and Oda; LIGGGHTS' epsd)."""
COHESION_SJKR = wp.constant(1)
"""``PairParameters.cohesion_model``: LIGGGHTS' simplified JKR (0: no cohesion)."""
COHESION_JKR = wp.constant(2)
"""``PairParameters.cohesion_model``: JKR proper on a Hertz pair (``jkr_contact_radius``)."""
TANGENTIAL_PROJECTED = wp.constant(1)
"""``PairParameters.tangential_convention``: LIGGGHTS' tangential spring (module docstring; 0: the
default, LAMMPS' ``gran/hooke/history``)."""
HERTZ_DAMPING_FACTOR = wp.constant(0.9128709291752769)
"""sqrt(5/6), the factor of the Hertz dashpot (Tsuji et al. 1992, as LIGGGHTS and EDEM use it)."""


@wp.struct
class PairParameters:
    """One entry of the material-pair table (``Model.pair_parameters``), symmetric in the pair."""

    normal_stiffness: float
    """Constant part of k_n, N/m."""
    normal_stiffness_per_radius: float
    """Part of k_n proportional to the effective radius R_eff, N/m^2 (2 E* for a Young's modulus)."""
    tangential_stiffness: float
    """Constant part of k_t, N/m."""
    tangential_stiffness_ratio: float
    """Part of k_t proportional to k_n, dimensionless."""
    normal_damping: float
    """Constant part of gamma_n, 1/s."""
    normal_damping_ratio: float
    """Damping ratio zeta_n, dimensionless: gamma_n += 2 zeta_n sqrt(k_n / m_eff)."""
    tangential_damping: float
    """Constant part of gamma_t, 1/s."""
    tangential_damping_ratio: float
    """Part of gamma_t proportional to gamma_n, dimensionless (LAMMPS' gran/hooke/history: 1/2)."""
    friction: float
    """Coulomb friction coefficient mu, dimensionless."""
    clip_normal_force: int
    """1: the normal force is never attractive (F_n . n >= 0); 0 (default): not clipped."""
    normal_model: int
    """LINEAR (0) or HERTZ_MINDLIN (1)."""
    rolling_model: int
    """0: none; ROLLING_CONSTANT (``rolling_resistance``); ROLLING_EPSD (``rolling_spring``)."""
    rolling_friction: float
    """Rolling friction coefficient mu_r, dimensionless."""
    rolling_damping: float
    """eta_r of the EPSD rolling dashpot C_r = eta_r 2 sqrt(I_r k_r), dimensionless."""
    cohesion_model: int
    """0: none; COHESION_SJKR; COHESION_JKR."""
    cohesion_energy_density: float
    """k_c of the simplified JKR, J/m^3: an attraction k_c A, A = 2 pi R_eff h."""
    surface_energy: float
    """Work of adhesion w of JKR, J/m^2 (pull-off force 3/2 pi w R_eff)."""
    tangential_convention: int
    """0: the spring rotated with its length kept, spring plus dashpot capped (LAMMPS);
    TANGENTIAL_PROJECTED: LIGGGHTS' (module docstring)."""


@wp.struct
class PairTable:
    """The material-pair table (``Model.pairs``): entry a * material_count + b for materials a, b,
    and each material's (4/3) pi rho, from which the kernels form masses (``kernels.mass``)."""

    material_mass: wp.array[float]
    """(4/3) pi rho of each material, kg/m^3 (M,)."""
    material_count: int
    parameters: wp.array[PairParameters]
    """(M * M,)."""


@wp.func
def jkr_contact_radius(params: PairParameters, effective_radius: float, overlap: float):
    """JKR's contact radius a (m) at overlap h (m; negative while a stretched neck holds):
    the root on the stable branch of h = a^2/R - sqrt(2 pi w a / E*) (Johnson, Kendall and
    Roberts 1971; R = R_eff, w the work of adhesion). With x = sqrt(a) it is the largest root of
    x^4 - R c x - R h = 0, c = sqrt(2 pi w / E*): a convex function, increasing past its
    minimum, so Newton's iteration from x0 = (R c)^(1/3) + (R |h|)^(1/4), where it is >= 0,
    descends onto the root without overshoot (float64: h is a small difference of two terms)."""
    r = wp.float64(effective_radius)
    h = wp.float64(overlap)
    e_star = wp.float64(0.5 * params.normal_stiffness_per_radius)
    rc = r * wp.sqrt(wp.float64(2.0 * wp.pi) * wp.float64(params.surface_energy) / e_star)
    x = wp.pow(rc, wp.float64(1.0 / 3.0)) + wp.pow(r * wp.abs(h), wp.float64(0.25))
    for _ in range(12):
        step = (x * x * x * x - rc * x - r * h) / (wp.float64(4.0) * x * x * x - rc)
        x = x - step
        if step <= wp.float64(1.0e-12) * x:
            break
    return float(x * x)


@wp.func
def jkr_normal_force(params: PairParameters, effective_radius: float, contact_radius: float):
    """JKR's elastic and adhesive normal force (N, repulsive > 0): 4 E* a^3 / (3 R) - sqrt(8 pi w E* a^3)."""
    e_star = 0.5 * params.normal_stiffness_per_radius
    a3 = contact_radius * contact_radius * contact_radius
    return 4.0 * e_star * a3 / (3.0 * effective_radius) - wp.sqrt(8.0 * wp.pi * params.surface_energy * e_star * a3)


@wp.func
def jkr_break_overlap(params: PairParameters, effective_radius: float):
    """The overlap (m, negative) at which a JKR contact pulled apart breaks: where h(a) turns,
    dh/da = 0, a_c = (pi w R^2 / (8 E*))^(1/3) (the end of the stable branch under
    displacement control); a contact that touched holds until then."""
    e_star = 0.5 * params.normal_stiffness_per_radius
    a_c = wp.pow(wp.pi * params.surface_energy * effective_radius * effective_radius / (8.0 * e_star), 1.0 / 3.0)
    return a_c * a_c / effective_radius - wp.sqrt(2.0 * wp.pi * params.surface_energy * a_c / e_star)


@wp.func
def jkr_energy(params: PairParameters, effective_radius: float, contact_radius: float):
    """Work (J) done on a JKR contact from touching (h = 0) to contact radius a: the integral of
    F dh along the stable branch, in a (module docstring's F(a), h(a))."""
    e_star = 0.5 * params.normal_stiffness_per_radius
    r = effective_radius
    k1 = wp.sqrt(8.0 * wp.pi * params.surface_energy * e_star)
    k2 = 0.5 * wp.sqrt(2.0 * wp.pi * params.surface_energy / e_star)
    a0 = wp.pow(2.0 * wp.pi * params.surface_energy * r * r / e_star, 1.0 / 3.0)
    c5 = 8.0 * e_star / (15.0 * r * r)
    c7 = (4.0 * e_star * k2 / (3.0 * r) + 2.0 * k1 / r) * (2.0 / 7.0)
    c2 = 0.5 * k1 * k2
    a = contact_radius
    return (c5 * wp.pow(a, 5.0) - c7 * wp.pow(a, 3.5) + c2 * a * a) - (
        c5 * wp.pow(a0, 5.0) - c7 * wp.pow(a0, 3.5) + c2 * a0 * a0)


@wp.func
def onto_tangent_plane(spring: wp.vec3, normal: wp.vec3):
    """A contact's stored spring (the tangential xi, or EPSD's rolling torque) carried onto the
    current tangent plane: its normal part projected out and its length restored, so that a
    rotating contact neither loses nor gains stored energy. The length factor |s| / |projected|
    = 1 / sqrt(1 - t), t = sin^2 of the spring's tilt out of the plane; a contact's normal turns
    little per step (t ~ 1e-6), and there the series to t^2 (error below 5 t^3 / 16 < 4e-10,
    under float32's resolution) replaces the square root (docs/performance.md, "Measured design
    choices": spring rotation series)."""
    along_normal = wp.dot(spring, normal)
    carried = spring - along_normal * normal
    length_squared = wp.dot(spring, spring)
    if length_squared > 0.0:
        tilt = along_normal * along_normal / length_squared
        if tilt < 1.0e-3:
            carried = carried * (1.0 + tilt * (0.5 + 0.375 * tilt))
        else:
            projected_squared = wp.dot(carried, carried)
            if projected_squared > 0.0:
                carried = carried * wp.sqrt(length_squared / projected_squared)
    return carried




@dataclass(frozen=True)
class ContactModels:
    """Which laws a contact kernel carries code for: the set present in a scene's pair table
    (``warpdem.engine.model.Model.contact_models``). A law left out is not compiled at all
    (``wp.static``), so a scene pays in registers, branches and compile time only for the laws
    it uses: the linear law alone runs the arithmetic it ran before the other laws existed
    (docs/performance.md, "Contact models of real materials"). Each flag only adds code: a
    kernel made with a flag on gives the same results for pairs that do not use that law."""

    hertz: bool = True
    """A pair with ``normal_model`` HERTZ_MINDLIN."""
    rolling_constant: bool = True
    """A pair with ``rolling_model`` ROLLING_CONSTANT."""
    rolling_epsd: bool = True
    """A pair with ``rolling_model`` ROLLING_EPSD."""
    sjkr: bool = True
    """A pair with ``cohesion_model`` COHESION_SJKR."""
    jkr: bool = True
    """A pair with ``cohesion_model`` COHESION_JKR."""
    projected_spring: bool = True
    """A pair with ``tangential_convention`` TANGENTIAL_PROJECTED (LIGGGHTS' convention)."""

    @property
    def rolling(self) -> bool:
        return self.rolling_constant or self.rolling_epsd

    def covers(self, other: "ContactModels") -> bool:
        """Whether every law of ``other`` is among these (a kernel of these serves its pairs)."""
        return all(getattr(self, name) or not getattr(other, name) for name in self.__dataclass_fields__)


ALL_MODELS = ContactModels()
"""Every law: the kernels of the tests and of evaluations that must serve any pair."""
LINEAR_ONLY = ContactModels(hertz=False, rolling_constant=False, rolling_epsd=False, sjkr=False, jkr=False,
                            projected_spring=False)
"""The linear spring-dashpot with the default tangential convention, nothing else."""


@functools.cache
def make_contact_law(models: ContactModels) -> SimpleNamespace:
    """The contact law's functions with the code of the laws in ``models`` and no other
    (``wp.static`` removes the rest at code generation); one set per distinct ``models``."""

    @wp.func
    def contact_stiffnesses(params: PairParameters, effective_radius: float, overlap: float):
        """k_n and k_t (N/m) of a contact of effective radius R_eff (m) at overlap h (m), from the
        pair's entry, and S_n (N/m), the normal stiffness its dashpot uses (k_n for the linear law,
        the tangent stiffness 3/2 k_n for Hertz; 0 at h <= 0)."""
        if wp.static(models.hertz):
            if params.normal_model == HERTZ_MINDLIN:
                normal_tangent = params.normal_stiffness_per_radius * wp.sqrt(wp.max(effective_radius * overlap, 0.0))
                return (2.0 / 3.0) * normal_tangent, params.tangential_stiffness_ratio * normal_tangent, normal_tangent
        k_n = params.normal_stiffness + params.normal_stiffness_per_radius * effective_radius
        k_t = params.tangential_stiffness + params.tangential_stiffness_ratio * k_n
        return k_n, k_t, k_n

    @wp.func
    def normal_dashpot_coefficient(params: PairParameters, dashpot_stiffness: float, effective_mass: float):
        """gamma_n m_eff (kg/s) of a contact whose dashpot stiffness (``contact_stiffnesses``) is given."""
        if wp.static(models.hertz):
            if params.normal_model == HERTZ_MINDLIN:
                return 2.0 * params.normal_damping_ratio * wp.sqrt(HERTZ_DAMPING_FACTOR * HERTZ_DAMPING_FACTOR
                                                                     * dashpot_stiffness * effective_mass)
        return params.normal_damping * effective_mass + 2.0 * params.normal_damping_ratio * wp.sqrt(
            dashpot_stiffness * effective_mass)

    @wp.func
    def spring_dashpot_contact(
        params: PairParameters,
        normal: wp.vec3,
        overlap: float,
        effective_radius: float,
        effective_mass: float,
        relative_velocity: wp.vec3,
        displacement_in: wp.vec3,
        history_dt: float,
    ):
        """Contact force on particle i.

        Returns ``(normal_force, tangential_force, displacement_out)``: forces in N and the updated
        tangential displacement xi in m (its stored energy: ``contact_spring_energy``).
        ``history_dt`` (s) is the time over which xi integrates v_t: the step's dt, or 0 for an
        evaluation that must leave the history as it is.
        """
        # (Arranged for few divisions and square roots, the costliest operations of this stage on
        # the CPU: gamma_n m_eff = c_n m_eff + 2 zeta_n sqrt(k_n m_eff); squared lengths compared.)
        k_n, k_t, dashpot_stiffness = contact_stiffnesses(params, effective_radius, overlap)
        normal_elastic = k_n * overlap
        load_shift = float(0.0)
        if wp.static(models.jkr):
            if params.cohesion_model == COHESION_JKR:
                # JKR: the force of the contact radius a; its stiffnesses S_n = 2 E* a, S_t = 8 G* a;
                # the Coulomb cap on |F_n + 2 F_c| (F_c = 3/2 pi w R, the pull-off: as LAMMPS'
                # granular jkr).
                contact_radius = jkr_contact_radius(params, effective_radius, overlap)
                dashpot_stiffness = params.normal_stiffness_per_radius * contact_radius
                k_t = params.tangential_stiffness_ratio * dashpot_stiffness
                normal_elastic = jkr_normal_force(params, effective_radius, contact_radius)
                load_shift = 3.0 * wp.pi * params.surface_energy * effective_radius
        normal_dashpot = normal_dashpot_coefficient(params, dashpot_stiffness, effective_mass)  # gamma_n m_eff, kg/s

        normal_speed = wp.dot(relative_velocity, normal)
        tangential_velocity = relative_velocity - normal_speed * normal

        normal_magnitude = normal_elastic - normal_dashpot * normal_speed
        if params.clip_normal_force != 0:
            normal_magnitude = wp.max(normal_magnitude, 0.0)
        # Cohesion pulls along -n; the Coulomb cap below sees the contact law's force alone (as
        # LIGGGHTS' sjkr beside its tangential models).
        cohesion = float(0.0)
        if wp.static(models.sjkr):
            if params.cohesion_model == COHESION_SJKR and overlap > 0.0:
                cohesion = params.cohesion_energy_density * (2.0 * wp.pi) * effective_radius * overlap
        normal_force = (normal_magnitude - cohesion) * normal

        tangential_dashpot = (params.tangential_damping * effective_mass
                              + params.tangential_damping_ratio * normal_dashpot)  # gamma_t m_eff, kg/s
        damping_force = -tangential_dashpot * tangential_velocity
        limit = params.friction * wp.abs(normal_magnitude + load_shift)
        if wp.static(models.projected_spring):
            if params.tangential_convention == TANGENTIAL_PROJECTED:
                # LIGGGHTS' convention (module docstring): projected without its length restored,
                # the spring's force alone capped, the dashpot only while the contact sticks.
                xi_projected = displacement_in - wp.dot(displacement_in, normal) * normal
                xi_projected = xi_projected + tangential_velocity * history_dt
                spring_force = -k_t * xi_projected
                spring_squared = wp.dot(spring_force, spring_force)
                if spring_squared > limit * limit:
                    spring_force = spring_force * (limit / wp.sqrt(spring_squared))
                    if k_t > 0.0:
                        xi_projected = spring_force * (-1.0 / k_t)
                    return normal_force, spring_force, xi_projected
                return normal_force, spring_force + damping_force, xi_projected

        xi = onto_tangent_plane(displacement_in, normal) + tangential_velocity * history_dt
        tangential_force = -k_t * xi + damping_force
        tangential_squared = wp.dot(tangential_force, tangential_force)
        if tangential_squared > limit * limit:
            # Gross sliding: cap at the Coulomb limit and shorten the spring to match it.
            tangential_force = tangential_force * (limit / wp.sqrt(tangential_squared))
            if k_t > 0.0:
                xi = (damping_force - tangential_force) * (1.0 / k_t)
            else:
                xi = wp.vec3(0.0)

        return normal_force, tangential_force, xi

    @wp.func
    def rolling_resistance(
        params: PairParameters,
        normal: wp.vec3,
        overlap: float,
        effective_radius: float,
        rolling_inertia: float,
        angular_velocity_difference: wp.vec3,
        history_dt: float,
    ):
        """Rolling-resistance torque (N m) on particle i (its partner gets the opposite), Ai et al.'s
        model A (LIGGGHTS ``rolling_friction cdt``): M_r = -mu_r R_eff k_n h w_r / |w_r| with w_r the
        relative angular velocity w_i - w_j less its twist about n. Its magnitude is held to
        I_r |w_r| / dt, the torque that stops the relative rolling within one step (I_r the rolling
        inertia, ``warpdem.kernels.contact_forces``): the bare model A flips sign every step about
        w_r = 0 and makes a grain at rest chatter, which this removes without changing a rolling
        grain's torque. ``history_dt`` 0 (an evaluation outside the step loop) leaves it uncapped."""
        rolling = angular_velocity_difference - wp.dot(angular_velocity_difference, normal) * normal
        rolling_squared = wp.dot(rolling, rolling)
        if overlap <= 0.0 or rolling_squared <= 0.0:
            return wp.vec3(0.0)
        k_n, k_t, dashpot_stiffness = contact_stiffnesses(params, effective_radius, overlap)
        rolling_speed = wp.sqrt(rolling_squared)
        magnitude = params.rolling_friction * effective_radius * k_n * overlap
        if history_dt > 0.0:
            magnitude = wp.min(magnitude, rolling_inertia * rolling_speed / history_dt)
        return rolling * (-magnitude / rolling_speed)

    @wp.func
    def rolling_spring(
        params: PairParameters,
        normal: wp.vec3,
        overlap: float,
        effective_radius: float,
        rolling_inertia: float,
        angular_velocity_difference: wp.vec3,
        spring_in: wp.vec3,
        history_dt: float,
    ):
        """Ai et al.'s model C (LIGGGHTS ``rolling_friction epsd``): the rolling torque (N m) on
        particle i (its partner gets the opposite) and the spring torque M_k (N m) to store.

            M_k <- M_k rotated onto the current tangent plane (projected, its length kept)
            M_k <- M_k - k_r w_r dt,    k_r = 2.25 k_n mu_r^2 R_eff^2,   w_r = w_i - w_j less its twist
            |M_k| <= M_m = mu_r R_eff k_n h      (full mobilisation: cut back to M_m)
            M_d  = -eta_r 2 sqrt(I_r k_r) w_r    (0 at full mobilisation: Ai's f = 0)

        returning M_k + M_d. Unlike model A it holds a grain at rest on a slope below the rolling
        angle exactly (the spring carries the torque), and it does not flip sign about w_r = 0.
        ``history_dt`` 0 leaves the spring as it was (an evaluation outside the step loop)."""
        rolling = angular_velocity_difference - wp.dot(angular_velocity_difference, normal) * normal
        if overlap <= 0.0:
            return wp.vec3(0.0), wp.vec3(0.0)
        k_n, k_t, dashpot_stiffness = contact_stiffnesses(params, effective_radius, overlap)
        lever = params.rolling_friction * effective_radius
        k_r = EPSD_STIFFNESS_FACTOR * k_n * lever * lever
        spring = onto_tangent_plane(spring_in, normal) - (k_r * history_dt) * rolling
        limit = lever * k_n * overlap
        spring_squared = wp.dot(spring, spring)
        if spring_squared > limit * limit:
            spring = spring * (limit / wp.sqrt(spring_squared))
            return spring, spring
        return spring - (params.rolling_damping * 2.0 * wp.sqrt(rolling_inertia * k_r)) * rolling, spring

    @wp.func
    def contact_spring_energy(params: PairParameters, effective_radius: float, overlap: float,
                              displacement: wp.vec3):
        """Elastic energy stored in a contact's springs (J): ``k_n h^2 / 2 + k_t |xi|^2 / 2`` for the
        linear law, ``2/5 k_n h^2 + k_t |xi|^2 / 2`` for Hertz (the work of F_n = k_n h ~ h^(3/2);
        the tangential part at the current k_t).

        Apart from the force so that only evaluations that report energies pay for it
        (docs/performance.md, "Measured design choices": spring energy apart)."""
        if wp.static(models.jkr):
            if params.cohesion_model == COHESION_JKR:
                contact_radius = jkr_contact_radius(params, effective_radius, overlap)
                k_t_jkr = params.tangential_stiffness_ratio * params.normal_stiffness_per_radius * contact_radius
                return jkr_energy(params, effective_radius, contact_radius) + 0.5 * k_t_jkr * wp.dot(
                    displacement, displacement)
        k_n, k_t, dashpot_stiffness = contact_stiffnesses(params, effective_radius, overlap)
        normal_share = float(0.5)
        if wp.static(models.hertz):
            if params.normal_model == HERTZ_MINDLIN:
                normal_share = 0.4
        energy = normal_share * k_n * overlap * overlap + 0.5 * k_t * wp.dot(displacement, displacement)
        if wp.static(models.sjkr):
            if params.cohesion_model == COHESION_SJKR and overlap > 0.0:
                energy = energy - params.cohesion_energy_density * wp.pi * effective_radius * overlap * overlap
        return energy

    return SimpleNamespace(contact_stiffnesses=contact_stiffnesses,
                           normal_dashpot_coefficient=normal_dashpot_coefficient,
                           spring_dashpot_contact=spring_dashpot_contact, rolling_resistance=rolling_resistance,
                           rolling_spring=rolling_spring, contact_spring_energy=contact_spring_energy)


_EVERY_LAW = make_contact_law(ALL_MODELS)
spring_dashpot_contact = _EVERY_LAW.spring_dashpot_contact
"""The contact force of any pair (``make_contact_law``'s, with every law)."""
contact_spring_energy = _EVERY_LAW.contact_spring_energy
"""The springs' energy of any pair (with every law)."""
