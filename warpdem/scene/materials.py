"""Materials and the material-pair table.

A contact between materials a and b uses one entry of a symmetric pair table, built from the two
materials by the mixing rules below and then overridden key by key by any ``[[material_pairs]]``
entry (``SceneBuilder.set_material_pair``).

Per material (SI units):

============================  ===========  =============================================
key                           unit         meaning
============================  ===========  =============================================
density                       kg/m^3       mass = density 4/3 pi R^3, inertia 2/5 m R^2
normal_stiffness              N/m          k_n directly ...
youngs_modulus                Pa           ... or from E and nu (needs poisson_ratio)
poisson_ratio                 -            in (-1, 0.5)
tangential_stiffness          N/m          k_t directly (not with youngs_modulus)
restitution                   -            in (0, 1] ...
normal_damping                1/s          ... or gamma_n directly
tangential_damping            1/s          gamma_t (default 0) ...
tangential_damping_ratio      -            ... or gamma_t = this times the pair's gamma_n
                                           (LAMMPS gran/hooke/history's default: 0.5)
friction                      -            Coulomb mu >= 0
clip_normal_force             -            true: no attractive normal force (default false)
normal_model                  -            "linear" (default) or "hertz" (needs youngs_modulus,
                                           poisson_ratio and restitution)
tangential_model              -            "linear" with a linear normal law, "mindlin" with
                                           "hertz" (the default of each)
tangential_convention         -            "lammps" (default) or "liggghts": the tangential
                                           spring's variant (below)
rolling_model                 -            "none" (default), "constant" or "epsd"
rolling_friction              -            mu_r >= 0 (needs a rolling_model other than "none")
rolling_damping               -            eta_r of "epsd"'s dashpot, >= 0 (default 0.3, Ai et al.)
cohesion_model                -            "none" (default), "sjkr" or "jkr" (with normal_model
                                           = "hertz")
cohesion_energy_density       J/m^3        k_c of "sjkr": an attraction k_c times the contact area
surface_energy                J/m^2        w of "jkr": the work of adhesion (pull-off 3/2 pi w R*)
============================  ===========  =============================================

Contact models (``warpdem.kernels.contact_law``, ``warpdem.kernels.contact_torques``):
``normal_model = "hertz"`` is Hertz-Mindlin with the damping LIGGGHTS and EDEM derive from the
restitution; the pair's E*, G* and restitution follow the mixing rules below. Rolling resistance
(Ai et al. 2011, Powder Technol. 206, 269): "constant" is their model A (LIGGGHTS ``cdt``), a
torque mu_r R_eff F_n against the relative rolling; "epsd" their model C, an elastic-plastic
spring-dashpot with k_r = 2.25 k_n mu_r^2 R_eff^2 capped at mu_r R_eff F_n, whose spring each
contact keeps beside its tangential one. Cohesion "sjkr" is
LIGGGHTS' simplified JKR: an attraction k_c A with A = 2 pi R_eff h the contact area; "jkr" is
JKR proper on a Hertz pair (Johnson, Kendall and Roberts 1971): the contact radius a of the
overlap h = a^2/R* - sqrt(2 pi w a / E*), the force 4 E* a^3 / (3 R*) - sqrt(8 pi w E* a^3), a
contact that snaps in at touching (-4/3 pi w R*) and holds while pulled apart down to the
breaking overlap h_c < 0 (``warpdem.kernels.contact_law.jkr_break_overlap``).
``tangential_convention`` picks the tangential spring's variant: "lammps" (LAMMPS'
``gran/hooke/history``) rotates the spring onto the tangent plane keeping its length and caps
spring plus dashpot at mu |F_n|; "liggghts" (LIGGGHTS' ``tangential history``) projects it
without restoring its length, caps the spring alone and drops the dashpot while sliding: for
runs that must match LIGGGHTS' numbers (``tools/peers/compare_liggghts.py``).

Mixing rules for a pair (a, b), each reducing to the material's own value when a = b:

* ``normal_stiffness``: k_n = 2 k_a k_b / (k_a + k_b) (two half-contacts in series).
* ``youngs_modulus``: k_n = 2 E* R_eff with the Hertz effective modulus
  1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b and R_eff = R_i R_j / (R_i + R_j) (R_i for a
  plane or cylinder). This is the tangent stiffness of a Hertz contact, 2 E* a, taken at a
  contact radius a = R_eff: far stiffer than Hertz at small overlaps, like every linear model
  fitted to a modulus; give ``normal_stiffness`` to choose the stiffness yourself.
* tangential stiffness: ``tangential_stiffness`` on both: harmonic mean as above. Otherwise
  k_t = r k_n with the Mindlin ratio r = 4 G*/E* (1/G* = (2 - nu_a)/G_a + (2 - nu_b)/G_b,
  G = E / (2 (1 + nu))) when both give E and nu, i.e. 2 (1 - nu)/(2 - nu) for one material;
  else the mean of the materials' ratios, each 2 (1 - nu)/(2 - nu) from poisson_ratio, or
  **2/7 when a material gives neither** (the ratio at which the tangential and normal
  oscillations of a sphere contact have the same frequency).
* ``restitution``: e = sqrt(e_a e_b), turned into the damping ratio
  zeta = -ln e / sqrt(pi^2 + ln^2 e) so that each contact, whatever its effective mass, has
  restitution e. ``normal_damping``: arithmetic mean.
* ``tangential_damping`` and ``tangential_damping_ratio``: arithmetic means (each 0 where a
  material does not give it; gamma_t = their mean constant plus their mean ratio times gamma_n).
  ``friction``: mu = sqrt(mu_a mu_b).
* ``clip_normal_force``: clipped if either material clips.
* ``normal_model``: a Hertz pair needs both materials Hertz (or a ``[[material_pairs]]``
  ``normal_model``; a pair set to "hertz" needs both materials' E and nu). Its tangential
  damping is Mindlin's, gamma_t = sqrt(S_t / S_n) gamma_n (no tangential_damping keys).
* ``rolling_model``, ``cohesion_model`` and ``tangential_convention``: the same on both
  materials, or the pair's;
  ``rolling_friction``: sqrt(mu_r,a mu_r,b); ``rolling_damping``: the mean;
  ``cohesion_energy_density``: sqrt(k_a k_b), ``surface_energy``: sqrt(w_a w_b) (0 where a
  material has none).

Two materials that give a quantity in different ways (a stiffness and a modulus, a restitution
and a damping rate, a tangential stiffness and a ratio) have no mixing rule: the pair then
needs a ``[[material_pairs]]`` entry for that quantity.

Pair properties that ``[[material_pairs]]`` may set: ``normal_stiffness`` (N/m),
``tangential_stiffness`` (N/m), ``tangential_stiffness_ratio`` (-), ``restitution`` (-),
``normal_damping`` (1/s), ``tangential_damping`` (1/s), ``tangential_damping_ratio`` (-),
``friction`` (-), ``clip_normal_force``, ``normal_model``, ``rolling_model``, ``rolling_friction``,
``rolling_damping``, ``cohesion_model``, ``cohesion_energy_density``, ``surface_energy``,
``tangential_convention``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from warpdem.errors import SceneError
from warpdem.scene import validate

DEFAULT_TANGENTIAL_STIFFNESS_RATIO = 2.0 / 7.0
"""k_t / k_n when a material gives neither tangential_stiffness nor poisson_ratio."""

MATERIAL_KEYS = (
    "density",
    "normal_stiffness",
    "youngs_modulus",
    "poisson_ratio",
    "tangential_stiffness",
    "restitution",
    "normal_damping",
    "tangential_damping",
    "tangential_damping_ratio",
    "friction",
    "clip_normal_force",
    "normal_model",
    "tangential_model",
    "tangential_convention",
    "rolling_model",
    "rolling_friction",
    "rolling_damping",
    "cohesion_model",
    "cohesion_energy_density",
    "surface_energy",
)
MODEL_CHOICES = {
    "normal_model": ("linear", "hertz"),
    "tangential_model": ("linear", "mindlin"),
    "rolling_model": ("none", "constant", "epsd"),
    "cohesion_model": ("none", "sjkr", "jkr"),
    "tangential_convention": ("lammps", "liggghts"),
}
"""The allowed values of each model key; a model's index in its tuple is its number on the device
(``PairParameters.normal_model``, ``rolling_model``, ``cohesion_model``)."""
PAIR_KEYS = (
    "normal_stiffness",
    "tangential_stiffness",
    "tangential_stiffness_ratio",
    "restitution",
    "normal_damping",
    "tangential_damping",
    "tangential_damping_ratio",
    "friction",
    "clip_normal_force",
    "normal_model",
    "rolling_model",
    "rolling_friction",
    "rolling_damping",
    "cohesion_model",
    "cohesion_energy_density",
    "surface_energy",
    "tangential_convention",
)
DEFAULT_ROLLING_DAMPING = 0.3
"""eta_r of the EPSD rolling dashpot when a material gives none (Ai et al. 2011 use 0.3)."""


def damping_ratio_from_restitution(restitution: float) -> float:
    """zeta = -ln e / sqrt(pi^2 + ln^2 e): the damping ratio of a linear contact with restitution e."""
    log_e = math.log(restitution)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def mindlin_ratio(poisson_ratio: float) -> float:
    """k_t / k_n = 2 (1 - nu) / (2 - nu) for two spheres of one material (Mindlin over Hertz)."""
    return 2.0 * (1.0 - poisson_ratio) / (2.0 - poisson_ratio)


def _check_range(key: str, value, low=None, high=None, low_open=False, high_open=False, allowed: str = ""):
    return validate.number(value, key, low=low, high=high, low_open=low_open, high_open=high_open,
                           allowed=f"a number {allowed}")


_VALUE_RULES = {
    "density": dict(low=0.0, low_open=True, allowed="> 0 kg/m^3"),
    "normal_stiffness": dict(low=0.0, low_open=True, allowed="> 0 N/m"),
    "youngs_modulus": dict(low=0.0, low_open=True, allowed="> 0 Pa"),
    "poisson_ratio": dict(low=-1.0, high=0.5, low_open=True, high_open=True, allowed="in (-1, 0.5)"),
    "tangential_stiffness": dict(low=0.0, allowed=">= 0 N/m"),
    "tangential_stiffness_ratio": dict(low=0.0, allowed=">= 0"),
    "restitution": dict(low=0.0, high=1.0, low_open=True, allowed="in (0, 1]"),
    "normal_damping": dict(low=0.0, allowed=">= 0 1/s"),
    "tangential_damping": dict(low=0.0, allowed=">= 0 1/s"),
    "tangential_damping_ratio": dict(low=0.0, allowed=">= 0 (gamma_t over the pair's gamma_n)"),
    "friction": dict(low=0.0, allowed=">= 0"),
    "rolling_friction": dict(low=0.0, allowed=">= 0"),
    "rolling_damping": dict(low=0.0, allowed=">= 0"),
    "cohesion_energy_density": dict(low=0.0, allowed=">= 0 J/m^3"),
    "surface_energy": dict(low=0.0, low_open=True, allowed="> 0 J/m^2"),
}


def _check_value(key: str, value):
    if key == "clip_normal_force":
        if not isinstance(value, bool):
            raise SceneError(f"must be true or false, got {value!r}", key=key)
        return value
    if key in MODEL_CHOICES:
        choices = MODEL_CHOICES[key]
        if value not in choices:
            raise SceneError(f"{value!r} is not allowed: must be one of " + ", ".join(f'"{c}"' for c in choices), key=key)
        return value
    return _check_range(key, value, **_VALUE_RULES[key])


@dataclass(frozen=True)
class Material:
    """A particle or wall material (SI units); build with :func:`make_material`."""

    name: str
    density: float
    friction: float
    normal_stiffness: float | None = None
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None
    tangential_stiffness: float | None = None
    restitution: float | None = None
    normal_damping: float | None = None
    tangential_damping: float = 0.0
    tangential_damping_ratio: float = 0.0
    clip_normal_force: bool = False
    normal_model: str = "linear"
    tangential_model: str = "linear"
    tangential_convention: str = "lammps"
    rolling_model: str = "none"
    rolling_friction: float = 0.0
    rolling_damping: float = DEFAULT_ROLLING_DAMPING
    cohesion_model: str = "none"
    cohesion_energy_density: float = 0.0
    surface_energy: float = 0.0

    @property
    def tangential_stiffness_ratio(self) -> float:
        if self.poisson_ratio is not None:
            return mindlin_ratio(self.poisson_ratio)
        return DEFAULT_TANGENTIAL_STIFFNESS_RATIO

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


def _exactly_one(props: dict, keys: tuple[str, str], required: bool = True):
    given = [k for k in keys if props.get(k) is not None]
    if len(given) > 1:
        raise SceneError(f"give either {keys[0]} or {keys[1]}, not both", key=given[1])
    if required and not given:
        raise SceneError(f"missing: give {keys[0]} or {keys[1]}", key=f"{keys[0]} | {keys[1]}")


def make_material(name: str, **props) -> Material:
    """Validate a material's properties (see the module docstring for keys and units)."""
    if not isinstance(name, str) or not name:
        raise SceneError(f"a material needs a non-empty name, got {name!r}", key="name")
    unknown = [k for k in props if k not in MATERIAL_KEYS]
    if unknown:
        from warpdem.scene.validate import unknown_key_message

        raise SceneError(unknown_key_message(unknown[0], MATERIAL_KEYS), key=unknown[0])
    values = {k: _check_value(k, v) for k, v in props.items() if v is not None}
    for key in ("density", "friction"):
        if key not in values:
            raise SceneError("missing (required for every material)", key=key)
    _exactly_one(values, ("normal_stiffness", "youngs_modulus"))
    _exactly_one(values, ("restitution", "normal_damping"))
    _exactly_one(values, ("tangential_stiffness", "poisson_ratio"), required=False)
    _exactly_one(values, ("tangential_damping", "tangential_damping_ratio"), required=False)
    if "youngs_modulus" in values and "poisson_ratio" not in values:
        raise SceneError("youngs_modulus needs poisson_ratio too (for E* and the tangential stiffness)", key="poisson_ratio")
    _check_models(values)
    return Material(name=name, **values)


def _check_models(values: dict) -> None:
    """The model keys' combinations: what each model needs and what it cannot take."""
    normal = values.get("normal_model", "linear")
    tangential = values.setdefault("tangential_model", "mindlin" if normal == "hertz" else "linear")
    if normal == "hertz":
        for key in ("normal_stiffness", "normal_damping", "tangential_stiffness", "tangential_damping",
                    "tangential_damping_ratio"):
            if key in values:
                raise SceneError("not allowed with normal_model = \"hertz\" (Hertz-Mindlin takes its stiffness and "
                                 "damping from youngs_modulus, poisson_ratio and restitution)", key=key)
        for key, why in (("youngs_modulus", "E* of the Hertz law"), ("restitution", "the Hertz dashpot")):
            if key not in values:
                raise SceneError(f"missing: normal_model = \"hertz\" needs {key} ({why})", key=key)
    if (normal == "hertz") != (tangential == "mindlin"):
        raise SceneError(f"tangential_model = \"{tangential}\" does not go with normal_model = \"{normal}\": "
                         "\"mindlin\" goes with \"hertz\", \"linear\" with \"linear\"", key="tangential_model")
    rolling = values.get("rolling_model", "none")
    if rolling == "none":
        for key in ("rolling_friction", "rolling_damping"):
            if key in values:
                raise SceneError("needs rolling_model = \"constant\" or \"epsd\"", key=key)
    elif "rolling_friction" not in values:
        raise SceneError(f"missing: rolling_model = \"{rolling}\" needs rolling_friction (mu_r)", key="rolling_friction")
    elif rolling == "constant" and "rolling_damping" in values:
        raise SceneError("rolling_damping belongs to rolling_model = \"epsd\" (model A has no dashpot)",
                         key="rolling_damping")
    cohesion = values.get("cohesion_model", "none")
    for key, model, unit in (("cohesion_energy_density", "sjkr", "J/m^3"), ("surface_energy", "jkr", "J/m^2")):
        if key in values and cohesion != model:
            raise SceneError(f"needs cohesion_model = \"{model}\"", key=key)
        if cohesion == model and key not in values:
            raise SceneError(f"missing: cohesion_model = \"{model}\" needs {key} ({unit})", key=key)
    if cohesion == "jkr" and normal == "linear":
        raise SceneError("cohesion_model = \"jkr\" needs normal_model = \"hertz\" (JKR is Hertz's contact with "
                         "adhesion); \"sjkr\" goes with either", key="cohesion_model")
    if cohesion == "jkr" and values.get("clip_normal_force"):
        raise SceneError("not allowed with cohesion_model = \"jkr\", whose contacts pull", key="clip_normal_force")


@dataclass(frozen=True)
class PairProperties:
    """Host copy of one pair-table entry; fields as in ``warpdem.kernels.contact_law.PairParameters``
    (a Hertz pair keeps 2 E* in ``normal_stiffness_per_radius``, 4 G*/E* in
    ``tangential_stiffness_ratio``, sqrt(4 G*/E*) in ``tangential_damping_ratio``)."""

    normal_stiffness: float = 0.0
    normal_stiffness_per_radius: float = 0.0
    tangential_stiffness: float = 0.0
    tangential_stiffness_ratio: float = 0.0
    normal_damping: float = 0.0
    normal_damping_ratio: float = 0.0
    tangential_damping: float = 0.0
    tangential_damping_ratio: float = 0.0
    friction: float = 0.0
    clip_normal_force: bool = False
    normal_model: str = "linear"
    rolling_model: str = "none"
    rolling_friction: float = 0.0
    rolling_damping: float = DEFAULT_ROLLING_DAMPING
    cohesion_model: str = "none"
    cohesion_energy_density: float = 0.0
    surface_energy: float = 0.0
    tangential_convention: str = "lammps"

    @property
    def is_hertz(self) -> bool:
        return self.normal_model == "hertz"

    @property
    def effective_modulus(self) -> float:
        """E* (Pa) of a Hertz pair."""
        return 0.5 * self.normal_stiffness_per_radius

    def hertz_overlap(self, effective_radius: float, effective_mass: float, impact_speed: float) -> float:
        """Largest overlap (m) of an elastic Hertz impact at ``impact_speed`` (m/s):
        (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)."""
        return (15.0 * effective_mass * impact_speed**2
                / (16.0 * self.effective_modulus * math.sqrt(effective_radius))) ** 0.4

    def hertz_contact_time(self, effective_radius: float, effective_mass: float, impact_speed: float) -> float:
        """Duration (s) of an elastic Hertz impact: 2.868 (m*^2 / (R* E*^2 v))^(1/5)."""
        return 2.868 * (effective_mass**2 / (effective_radius * self.effective_modulus**2 * impact_speed)) ** 0.2

    def _dashpot_stiffness(self, effective_radius: float, overlap: float | None) -> float:
        if not self.is_hertz:
            return self.normal_stiffness + self.normal_stiffness_per_radius * effective_radius
        if overlap is None:
            raise ValueError("a Hertz contact's stiffness needs its overlap")
        return self.normal_stiffness_per_radius * math.sqrt(effective_radius * max(overlap, 0.0))

    def normal_stiffness_at(self, effective_radius: float, overlap: float | None = None) -> float:
        """k_n (N/m) of a contact with this effective radius (m); for Hertz, its tangent stiffness
        S_n = 2 E* sqrt(R* h) at ``overlap`` h (m), the stiffness of small oscillations there."""
        return self._dashpot_stiffness(effective_radius, overlap)

    def tangential_stiffness_at(self, effective_radius: float, overlap: float | None = None) -> float:
        return self.tangential_stiffness + self.tangential_stiffness_ratio * self.normal_stiffness_at(effective_radius,
                                                                                                     overlap)

    def normal_damping_at(self, effective_radius: float, effective_mass: float, overlap: float | None = None) -> float:
        """gamma_n (1/s) of a contact with this effective radius (m) and mass (kg) (for Hertz at ``overlap``)."""
        k = self.normal_stiffness_at(effective_radius, overlap)
        factor = 5.0 / 6.0 if self.is_hertz else 1.0
        return self.normal_damping + 2.0 * self.normal_damping_ratio * math.sqrt(factor * k / effective_mass)

    def tangential_damping_at(self, effective_radius: float, effective_mass: float,
                              overlap: float | None = None) -> float:
        """gamma_t (1/s) of a contact with this effective radius (m) and mass (kg) (for Hertz at ``overlap``)."""
        return self.tangential_damping + self.tangential_damping_ratio * self.normal_damping_at(
            effective_radius, effective_mass, overlap)


def _mismatch(a: Material, b: Material, what: str, key: str) -> SceneError:
    return SceneError(
        f"materials '{a.name}' and '{b.name}' give the {what} in different ways, which has no mixing rule: "
        f"add a [[material_pairs]] entry with materials = [\"{a.name}\", \"{b.name}\"] and {key}",
        key=f"materials.{b.name}",
    )


def _effective_modulus(a: Material, b: Material) -> float:
    """Hertz E* (Pa): 1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b."""
    return 1.0 / ((1 - a.poisson_ratio**2) / a.youngs_modulus + (1 - b.poisson_ratio**2) / b.youngs_modulus)


def _harmonic_mean(x: float, y: float) -> float:
    return 2.0 * x * y / (x + y) if x + y > 0 else 0.0


def _mix_normal_stiffness(a: Material, b: Material) -> dict:
    if a.normal_stiffness is not None and b.normal_stiffness is not None:
        return dict(normal_stiffness=_harmonic_mean(a.normal_stiffness, b.normal_stiffness))
    if a.youngs_modulus is not None and b.youngs_modulus is not None:
        return dict(normal_stiffness_per_radius=2.0 * _effective_modulus(a, b))
    raise _mismatch(a, b, "normal stiffness", "normal_stiffness")


def _mix_tangential_stiffness(a: Material, b: Material) -> dict:
    if a.tangential_stiffness is not None and b.tangential_stiffness is not None:
        return dict(tangential_stiffness=_harmonic_mean(a.tangential_stiffness, b.tangential_stiffness))
    if a.tangential_stiffness is not None or b.tangential_stiffness is not None:
        raise _mismatch(a, b, "tangential stiffness", "tangential_stiffness (or tangential_stiffness_ratio)")
    if a.youngs_modulus is not None and b.youngs_modulus is not None:
        effective_shear = 1.0 / ((2 - a.poisson_ratio) / a.shear_modulus + (2 - b.poisson_ratio) / b.shear_modulus)
        return dict(tangential_stiffness_ratio=4.0 * effective_shear / _effective_modulus(a, b))
    return dict(tangential_stiffness_ratio=0.5 * (a.tangential_stiffness_ratio + b.tangential_stiffness_ratio))


def _mix_normal_damping(a: Material, b: Material) -> dict:
    if a.restitution is not None and b.restitution is not None:
        return dict(normal_damping_ratio=damping_ratio_from_restitution(math.sqrt(a.restitution * b.restitution)))
    if a.normal_damping is not None and b.normal_damping is not None:
        return dict(normal_damping=0.5 * (a.normal_damping + b.normal_damping))
    raise _mismatch(a, b, "normal damping", "restitution (or normal_damping)")


def _mix_tangential_damping(a: Material, b: Material) -> dict:
    return dict(tangential_damping=0.5 * (a.tangential_damping + b.tangential_damping),
                tangential_damping_ratio=0.5 * (a.tangential_damping_ratio + b.tangential_damping_ratio))


# Override keys that replace a whole family's mixing rule (the family needs no common rule then).
_FAMILY_OF_KEY = {
    "normal_stiffness": "normal_stiffness",
    "tangential_stiffness": "tangential_stiffness",
    "tangential_stiffness_ratio": "tangential_stiffness",
    "restitution": "normal_damping",
    "normal_damping": "normal_damping",
    "tangential_damping": "tangential_damping",
    "tangential_damping_ratio": "tangential_damping",
}
_FAMILY_RULES = {
    "normal_stiffness": _mix_normal_stiffness,
    "tangential_stiffness": _mix_tangential_stiffness,
    "normal_damping": _mix_normal_damping,
    "tangential_damping": _mix_tangential_damping,
}


def _override_values(key: str, value) -> dict:
    if key == "restitution":
        return dict(normal_damping_ratio=damping_ratio_from_restitution(value))
    return {key: value}


def _common(a: Material, b: Material, key: str, overrides: dict):
    """A model key both materials share, or the pair's override of it."""
    if key in overrides:
        return overrides[key]
    if getattr(a, key) != getattr(b, key):
        raise SceneError(
            f"materials '{a.name}' and '{b.name}' have different {key} (\"{getattr(a, key)}\" and "
            f"\"{getattr(b, key)}\"), which has no mixing rule: add a [[material_pairs]] entry with materials = "
            f"[\"{a.name}\", \"{b.name}\"] and {key}", key=f"materials.{b.name}")
    return getattr(a, key)


def _mix_hertz(a: Material, b: Material, overrides: dict) -> dict:
    """A Hertz-Mindlin pair's entry from the materials' E, nu and restitution (module docstring)."""
    for m in (a, b):
        if m.youngs_modulus is None or m.restitution is None and "restitution" not in overrides:
            raise SceneError(f"a Hertz pair needs youngs_modulus, poisson_ratio and restitution on material "
                             f"'{m.name}'", key=f"materials.{m.name}")
    effective_shear = 1.0 / ((2 - a.poisson_ratio) / a.shear_modulus + (2 - b.poisson_ratio) / b.shear_modulus)
    ratio = 4.0 * effective_shear / _effective_modulus(a, b)
    restitution = overrides.get("restitution")
    if restitution is None:
        restitution = math.sqrt(a.restitution * b.restitution)
    return dict(normal_stiffness_per_radius=2.0 * _effective_modulus(a, b), tangential_stiffness_ratio=ratio,
                normal_damping_ratio=damping_ratio_from_restitution(restitution),
                tangential_damping_ratio=math.sqrt(ratio))


_HERTZ_OVERRIDABLE = ("restitution", "friction", "clip_normal_force", "normal_model", "rolling_model",
                      "rolling_friction", "rolling_damping", "cohesion_model", "cohesion_energy_density",
                      "surface_energy", "tangential_convention")


def mix(a: Material, b: Material, overrides: dict | None = None) -> PairProperties:
    """Pair-table entry of materials a and b: the mixing rules, then the pair's overrides."""
    overrides = overrides or {}
    normal_model = _common(a, b, "normal_model", overrides)
    values: dict = {}
    if normal_model == "hertz":
        fixed = [k for k in overrides if k not in _HERTZ_OVERRIDABLE]
        if fixed:
            raise SceneError(f"not allowed for a Hertz pair (its stiffness and damping follow from E, nu and the "
                             f"restitution); allowed: {', '.join(_HERTZ_OVERRIDABLE)}", key=fixed[0])
        values.update(_mix_hertz(a, b, overrides))
    else:
        overridden = {_FAMILY_OF_KEY[k] for k in overrides if k in _FAMILY_OF_KEY}
        for family, rule in _FAMILY_RULES.items():
            if family not in overridden:
                values.update(rule(a, b))
    rolling_model = _common(a, b, "rolling_model", overrides)
    cohesion_model = _common(a, b, "cohesion_model", overrides)
    values.update(
        tangential_convention=_common(a, b, "tangential_convention", overrides),
        friction=math.sqrt(a.friction * b.friction),
        clip_normal_force=a.clip_normal_force or b.clip_normal_force,
        normal_model=normal_model,
        rolling_model=rolling_model,
        rolling_friction=math.sqrt(a.rolling_friction * b.rolling_friction),
        rolling_damping=0.5 * (a.rolling_damping + b.rolling_damping),
        cohesion_model=cohesion_model,
        cohesion_energy_density=math.sqrt(a.cohesion_energy_density * b.cohesion_energy_density),
        surface_energy=math.sqrt(a.surface_energy * b.surface_energy),
    )
    for key, value in overrides.items():
        if normal_model == "hertz" and key == "restitution":
            continue  # (in _mix_hertz)
        values.update(_override_values(key, value))
    if cohesion_model == "jkr" and (normal_model != "hertz" or values["surface_energy"] <= 0.0):
        raise SceneError(f"the pair of '{a.name}' and '{b.name}' has cohesion_model = \"jkr\": it needs normal_model = "
                         "\"hertz\" and a surface_energy > 0 (give them in a [[material_pairs]] entry)",
                         key="cohesion_model")
    if rolling_model != "none" and values["rolling_friction"] <= 0.0 and "rolling_friction" not in overrides:
        raise SceneError(f"the pair of '{a.name}' and '{b.name}' has rolling_model = \"{rolling_model}\" but no "
                         "rolling_friction: give it in a [[material_pairs]] entry", key="rolling_friction")
    return PairProperties(**values)


def validate_pair_overrides(overrides: dict) -> dict:
    """Check a [[material_pairs]] entry's property values; returns them as floats/bools."""
    unknown = [k for k in overrides if k not in PAIR_KEYS]
    if unknown:
        from warpdem.scene.validate import unknown_key_message

        raise SceneError(unknown_key_message(unknown[0], PAIR_KEYS), key=unknown[0])
    values = {k: _check_value(k, v) for k, v in overrides.items()}
    for pair in (("restitution", "normal_damping"), ("tangential_stiffness", "tangential_stiffness_ratio"),
                 ("tangential_damping", "tangential_damping_ratio")):
        _exactly_one(values, pair, required=False)
    return values


def pair_table(materials: list[Material], overrides: dict[frozenset, dict]) -> list[PairProperties]:
    """Symmetric table, row-major: entry ``a * len(materials) + b`` is the pair (a, b).

    ``overrides`` maps ``frozenset({name_a, name_b})`` to that pair's validated properties.
    """
    count = len(materials)
    table: list = [None] * (count * count)
    for a in range(count):
        for b in range(a, count):
            key = frozenset((materials[a].name, materials[b].name))
            entry = mix(materials[a], materials[b], overrides.get(key))
            table[a * count + b] = table[b * count + a] = entry
    return table
