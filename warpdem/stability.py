"""Linear stability of the integrators on a damped contact, x'' = -Omega^2 x - Gamma x'.

A contact is a damped oscillator in its normal direction (Omega^2 = k_n/m_eff, Gamma =
gamma_n) and, while it sticks, in its tangential direction (Omega^2 = 3.5 k_t/m_eff, Gamma =
3.5 gamma_t: a tangential force F changes the contact-point slip rate by F (1/m + R^2/I) =
3.5 F/m for each solid sphere). One step of each integrator maps its state linearly; the step is
stable when the spectral radius of that map is at most 1 (or, undamped, no larger than the
scheme's own undamped value: Gear is not symplectic and grows by ~1e-7 per step there).

The Gear predictor-corrector with one force evaluation per step evaluates the dashpot at the
*predicted* velocity; that is unstable once Gamma dt exceeds about 0.15 (0.163 for small Omega dt,
0.140 at Omega dt = 0.3), which a restitution below ~0.25 reaches at 20 steps per contact.
``dt = "auto"`` therefore also keeps every contact within STABILITY_MARGIN of that limit, for a
single contact and for the faster collective modes of a dense packing (PACKING_FACTOR).
"""

from __future__ import annotations

from math import comb

import numpy as np

GEAR5_CORRECTOR = np.array([3 / 16, 251 / 360, 1.0, 11 / 18, 1 / 6, 1 / 60])
_PASCAL = np.array([[comb(j, i) if j >= i else 0 for j in range(6)] for i in range(6)], dtype=float)
STABILITY_MARGIN = 0.8
"""``dt = "auto"`` stays at or below this fraction of the largest stable dt."""
PACKING_FACTOR = 3.0
"""In a dense packing the fastest collective mode of the normal springs has several times a single
contact's stiffness and damping rate (the contact network's Laplacian has eigenvalues up to
twice the coordination number times a pair's): Omega sqrt(c), Gamma c. ``dt = "auto"`` keeps
those modes stable too. Measured on the rotating-drum bed (e = 0.5, gear5): at 20 and 24 steps
per contact the kinetic energy stalls at ~1e-2 of its peak (a weak instability of the collective
modes, saturating) and never settles; at 27 and 30 it settles to 1e-7 of its peak. c = 3 puts
"auto" at 34 steps there (c = 2.5 would give 28.7, too close to the measured edge)."""


def packing_modes(omega: float, gamma: float) -> list[tuple[float, float]]:
    """The single-contact mode and the fastest collective mode of a dense packing."""
    return [(omega, gamma), (omega * PACKING_FACTOR ** 0.5, gamma * PACKING_FACTOR)]


def _gear5(w: float, g: float) -> np.ndarray:
    """Nordsieck map y -> (I + c f^T) P y with dt^2/2 a = -(w^2/2) y0 - (g/2) y1 (w = Omega dt, g = Gamma dt)."""
    f = np.zeros(6)
    f[0], f[1], f[2] = -0.5 * w * w, -0.5 * g, -1.0
    return (np.eye(6) + np.outer(GEAR5_CORRECTOR, f)) @ _PASCAL


def _verlet(w: float, g: float) -> np.ndarray:
    """(x, v dt, a dt^2) -> next, as in kernels/verlet.py."""
    # x_p = x + v + a/2; v_p = v + a; a_new = -w^2 x_p - g v_p; v_new = v + (a + a_new)/2
    xp = np.array([1.0, 1.0, 0.5])
    vp = np.array([0.0, 1.0, 1.0])
    a_new = -w * w * xp - g * vp
    v_new = np.array([0.0, 1.0, 0.5]) + 0.5 * a_new
    return np.vstack([xp, v_new, a_new])


def _euler(w: float, g: float) -> np.ndarray:
    """(x, v dt) -> next, as in kernels/euler.py."""
    v_new = np.array([-w * w, 1.0 - g])
    return np.vstack([np.array([1.0, 0.0]) + v_new, v_new])


_MAPS = {"gear5": _gear5, "verlet": _verlet, "euler": _euler}


def spectral_radius(integrator: str, omega_dt: float, gamma_dt: float) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(_MAPS[integrator](omega_dt, gamma_dt)))))


def is_stable(integrator: str, omega: float, gamma: float, dt: float, collective: bool = False) -> bool:
    """Whether one mode (Omega in rad/s, Gamma in 1/s) is stable at time step dt (s).

    A single contact must also be stable undamped (up to Gear's own ~1e-7 growth per step); a
    collective mode (``collective``) only with its damping, which every settling bed has.
    """
    damped = spectral_radius(integrator, omega * dt, gamma * dt)
    if collective:
        return damped <= 1.0 + 1e-12
    undamped = spectral_radius(integrator, omega * dt, 0.0)
    return damped <= max(1.0, undamped) + 1e-12 and undamped < 1.0 + 1e-6


def largest_stable_dt(integrator: str, omega: float, gamma: float, upper: float, collective: bool = False) -> float:
    """Largest dt <= upper (s) at which the mode is stable (bisection; stability is monotone here)."""
    if is_stable(integrator, omega, gamma, upper, collective):
        return upper
    low, high = 0.0, upper
    for _ in range(60):
        middle = 0.5 * (low + high)
        if is_stable(integrator, omega, gamma, middle, collective):
            low = middle
        else:
            high = middle
    return low
