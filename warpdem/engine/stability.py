"""Linear stability of the integrators on a contact, alone and in a dense bed, and the largest
stable time step.

**A contact, linearised.** About its state, a contact is a normal spring-dashpot (k_n, and
c_n = gamma_n m_eff) and, while it sticks, a tangential spring-dashpot (k_t, c_t = gamma_t
m_eff) whose spring is the displacement xi that the force stage sums from the contact-point slip
velocity of each force evaluation (xi += v_t dt, at the predicted velocity: not an integrator
variable). The slip velocity includes the spheres' spin, v_t = u'_t - a (omega x n), and the
tangential force turns them back (torque -a n x F_t). For two solid spheres the relative motion
is exactly that of one sphere of mass m_eff = m_i m_j / (m_i + m_j) and moment of inertia
(2/5) m_eff R^2 against a fixed wall (the rotational compliance a_i^2/I_i + a_j^2/I_j =
2.5 / m_eff whatever the radii; a wall contact has m_eff = m_i). Each step of an integrator
maps the normal state linearly (``_gear5``, ``_verlet``, ``_euler``: the position's derivative
rows, the force at the predicted state) and the tangential state (``_gear5_tangential``, ...:
the slip's derivative rows, the spin's, and xi); a mode is stable when the spectral radius of
its map is at most 1 (undamped: no larger than the scheme's own undamped value, since Gear is
not symplectic and grows by ~1e-7 per step there).

**A dense bed.** Its contacts form a network whose fastest collective modes move grains against
several neighbours at once: stiffer and more damped than any single contact, by up to the
coordination number. Their stability was measured with the exact linear step map of whole
settled beds (every contact with its own normal, arms, stiffnesses, dashpots and spring xi,
the walls' contacts included: ``tools/stability_study.py``, results in docs/validation.md,
"Stable time step"): a bed behaves, to within a few percent over e = 0.3-0.9, k_t/k_n =
2/7-1 and gamma_t/gamma_n = 0-1, as one contact of mass m_eff / c with c between 3 and 4 for
gear5 (the dashpots, evaluated at the predicted velocity, limit it: Gamma dt below about 0.15).
``dt = "auto"`` takes every contact kind of the scene (the lightest and heaviest grain of each
material against each other and against every wall) as that equivalent contact with c =
``PACKING_FACTOR``, normal and tangential together, and keeps ``STABILITY_MARGIN`` of the
largest step at which all of them are stable. An explicit dt that a single contact cannot take
is refused; one that only a dense bed's collective modes cannot take is accepted with a warning
(an impact or a dilute flow has none).
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np

GEAR5_CORRECTOR = np.array([3 / 16, 251 / 360, 1.0, 11 / 18, 1 / 6, 1 / 60])
_PASCAL = np.array([[comb(j, i) if j >= i else 0 for j in range(6)] for i in range(6)], dtype=float)
STABILITY_MARGIN = 0.9
"""``dt = "auto"`` stays at or below this fraction of the largest stable dt."""
PACKING_FACTOR = 4.0
"""c of the dense-bed equivalent contact (mass m_eff / c; see the module docstring)."""
SPIN_COMPLIANCE = 2.5
"""m a^2 / I of a solid sphere (I = 2/5 m a^2): how much a tangential force turns the contact
point through the spin, per unit of what it moves it through the translation."""


def _gear5(w: float, g: float) -> np.ndarray:
    """Normal: Nordsieck map y -> (I + c f^T) P y with dt^2/2 a = -(w^2/2) y0 - (g/2) y1 (w = Omega dt, g = Gamma dt)."""
    f = np.zeros(6)
    f[0], f[1], f[2] = -0.5 * w * w, -0.5 * g, -1.0
    return (np.eye(6) + np.outer(GEAR5_CORRECTOR, f)) @ _PASCAL


def _verlet(w: float, g: float) -> np.ndarray:
    """Normal: (x, v dt, a dt^2) -> next, as in kernels/verlet.py."""
    # x_p = x + v + a/2; v_p = v + a; a_new = -w^2 x_p - g v_p; v_new = v + (a + a_new)/2
    xp = np.array([1.0, 1.0, 0.5])
    vp = np.array([0.0, 1.0, 1.0])
    a_new = -w * w * xp - g * vp
    v_new = np.array([0.0, 1.0, 0.5]) + 0.5 * a_new
    return np.vstack([xp, v_new, a_new])


def _euler(w: float, g: float) -> np.ndarray:
    """Normal: (x, v dt) -> next, as in kernels/euler.py."""
    v_new = np.array([-w * w, 1.0 - g])
    return np.vstack([np.array([1.0, 0.0]) + v_new, v_new])


def _gear5_tangential(w: float, g: float) -> np.ndarray:
    """Tangential: (y1..y5 of the slip's translation, z1..z5 of its spin part in arc length, xi)
    -> next (w^2 = k_t dt^2 / m, g = c_t dt / m). The force stage sums xi += v_t dt at the
    prediction; the correction D = dt^2/2 F/m - y2 moves the translation rows, -2.5 dt^2/2 F/m - z2
    the spin's."""
    rows = _PASCAL[1:, 1:]  # the predictor on rows 1..5 (row 0, the slip's position, feeds nothing back)
    matrix = np.zeros((11, 11))
    predicted = np.zeros((11, 11))
    predicted[:5, :5] = rows
    predicted[5:10, 5:10] = rows
    predicted[10, 10] = 1.0
    slip = predicted[0] - predicted[5]  # v_t dt at the prediction (y1p - z1p)
    xi = predicted[10] + slip
    force = -0.5 * w * w * xi - 0.5 * g * slip  # dt^2/2 F/m
    translation = force - predicted[1]  # D (y2p is row 1 here)
    spin = -SPIN_COMPLIANCE * force - predicted[6]
    for k in range(5):
        matrix[k] = predicted[k] + GEAR5_CORRECTOR[k + 1] * translation
        matrix[5 + k] = predicted[5 + k] + GEAR5_CORRECTOR[k + 1] * spin
    matrix[10] = xi
    return matrix


def _verlet_tangential(w: float, g: float) -> np.ndarray:
    """Tangential: (v dt, a dt^2, spin's omega dt, alpha dt^2 in arc length, xi) -> next."""
    slip = np.array([1.0, 1.0, -1.0, -1.0, 0.0])  # v_p dt - omega_p dt at the prediction
    xi = np.array([0.0, 0.0, 0.0, 0.0, 1.0]) + slip
    a_new = -w * w * xi - g * slip
    alpha_new = -SPIN_COMPLIANCE * a_new
    return np.vstack([np.array([1.0, 0.5, 0.0, 0.0, 0.0]) + 0.5 * a_new, a_new,
                      np.array([0.0, 0.0, 1.0, 0.5, 0.0]) + 0.5 * alpha_new, alpha_new, xi])


def _euler_tangential(w: float, g: float) -> np.ndarray:
    """Tangential: (v dt, spin's omega dt in arc length, xi) -> next."""
    slip = np.array([1.0, -1.0, 0.0])
    xi = np.array([0.0, 0.0, 1.0]) + slip
    a_new = -w * w * xi - g * slip
    return np.vstack([np.array([1.0, 0.0, 0.0]) + a_new, np.array([0.0, 1.0, 0.0]) - SPIN_COMPLIANCE * a_new, xi])


_MAPS = {"gear5": (_gear5, _gear5_tangential), "verlet": (_verlet, _verlet_tangential),
         "euler": (_euler, _euler_tangential)}


def spectral_radius(integrator: str, omega_dt: float, gamma_dt: float, tangential: bool = False) -> float:
    """Of one step's map of a normal (or, with ``tangential``, a sticking tangential) contact
    mode of stiffness rate Omega^2 = k/m and damping rate Gamma = c/m (both times dt)."""
    normal, sticking = _MAPS[integrator]
    matrix = (sticking if tangential else normal)(omega_dt, gamma_dt)
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def _mode_stable(integrator: str, omega_dt: float, gamma_dt: float, tangential: bool) -> bool:
    damped = spectral_radius(integrator, omega_dt, gamma_dt, tangential)
    undamped = spectral_radius(integrator, omega_dt, 0.0, tangential)
    return damped <= max(1.0, undamped) + 1e-12 and undamped < 1.0 + 1e-6


def is_stable(integrator: str, contact, dt: float, packing: float = 1.0) -> bool:
    """Whether a contact (``timestep.ContactTime``: k_n, k_t, gamma_n, gamma_t, m_eff) is stable at
    ``dt`` (s), alone (``packing`` 1) or as a dense bed's equivalent contact of mass m_eff / c."""
    return _stable(integrator, *_rates(contact), float(dt), float(packing))


def _rates(contact) -> tuple[float, float, float, float]:
    """(k_n/m, c_n/m, k_t/m, c_t/m) of a contact: Omega^2 and Gamma of its two modes, 1/s^2 and 1/s."""
    return (contact.stiffness / contact.effective_mass, contact.normal_damping,
            contact.tangential_stiffness / contact.effective_mass, contact.tangential_damping)


@lru_cache(maxsize=4096)
def _stable(integrator: str, kn: float, cn: float, kt: float, ct: float, dt: float, packing: float) -> bool:
    normal = _mode_stable(integrator, (packing * kn) ** 0.5 * dt, packing * cn * dt, tangential=False)
    sticking = kt <= 0.0 and ct <= 0.0 or _mode_stable(integrator, (packing * kt) ** 0.5 * dt, packing * ct * dt,
                                                        tangential=True)
    return normal and sticking


def largest_stable_dt(integrator: str, contact, upper: float, packing: float = 1.0) -> float:
    """Largest dt <= upper (s) at which the contact is stable (bisection; stability is monotone here)."""
    rates = _rates(contact)
    if _stable(integrator, *rates, float(upper), float(packing)):
        return upper
    low, high = 0.0, upper
    for _ in range(50):
        middle = 0.5 * (low + high)
        if _stable(integrator, *rates, middle, float(packing)):
            low = middle
        else:
            high = middle
    return low
