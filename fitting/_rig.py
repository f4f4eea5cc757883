"""Rig physics: the ``[units]``, ``[flow]`` and ``[model]`` tables of rig.toml, K <-> C."""

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fitting._errors import InputError
from fitting._units import ANGLE_UNITS, polynomial_scale

# Table name -> {key: required?}. Other tables of rig.toml (geometry) are not ours to check.
_PHYSICS_KEYS = {
    "units": {"system": False, "polynomial_angle": False},
    "flow": {"speed": True, "density": False, "dynamic_pressure": False},
    "model": {"reference_length": True, "reference_area": False, "Iy": True, "Iz": True},
}

#: Range of every physical constant of ``[flow]`` and ``[model]``, in its unit of ``system``.
#: Real rigs lie many decades inside it (d from 1e-3 to 10, Iy from 1e-8 to 1e3, Q from 1
#: to 1e6, in ft or m); outside it a value is a unit or typing error. Within it every
#: product of the physics (Q = rho u^2 / 2, S = pi d^2 / 4, Q S d^2 / (2 u Iy), about
#: 1e-110 to 1e110 at worst), its square and its reciprocal are normal floats: none
#: underflows to zero or overflows (K = f C, C = K / f and their variances).
PHYSICS_RANGE = (1e-12, 1e12)
_PHYSICS_UNITS = {
    "speed": "{length}/s",
    "density": "{mass}/{length}^3",
    "dynamic_pressure": "{force}/{length}^2",
    "reference_length": "{length}",
    "reference_area": "{length}^2",
    "Iy": "{mass}·{length}^2",
    "Iz": "{mass}·{length}^2",
}

UNIT_SYSTEMS = {
    "imperial": {"length": "ft", "mass": "slug", "force": "lbf", "torque": "ft·lbf"},
    "si": {"length": "m", "mass": "kg", "force": "N", "torque": "N·m"},
}

# The aerodynamic coefficients in the order of docs/contracts.md, with the K each one scales.
COEFFICIENT_NAMES = ("Cma0", "Cma2", "Cmq0", "Cmq2", "Cnb0", "Cnb2", "Cnr0", "Cnr2")
COEFFICIENT_K = {
    "Cmq0": "K1",
    "Cmq2": "K2",
    "Cma0": "K3",
    "Cma2": "K4",
    "Cnr0": "K6",
    "Cnr2": "K7",
    "Cnb0": "K8",
    "Cnb2": "K9",
}
K_NAMES = tuple(f"K{i}" for i in range(1, 11))


@dataclass(frozen=True)
class Rig:
    """Physical constants of a gimbal rig in one consistent unit system.

    Attributes
    ----------
    system : {"imperial", "si"}
        Unit system (ft, slug, s, lbf) or (m, kg, s, N).
    polynomial_angle : {"rad", "deg"}
        Unit of delta in the ``*2`` coefficients.
    speed : float
        Flow speed u [ft/s | m/s].
    dynamic_pressure : float
        Q [lbf/ft^2 | Pa].
    reference_length : float
        Body diameter d [ft | m].
    reference_area : float
        S [ft^2 | m^2], pi d^2 / 4 unless given.
    Iy, Iz : float
        Pitch and yaw moments of inertia [slug ft^2 | kg m^2].
    source : str
        Where the constants came from (the rig file :func:`load_rig` read), named by the
        refusals that concern the rig; not compared.

    Raises
    ------
    InputError
        A unit that is not one of its names, or a constant that is not a positive number in
        :data:`PHYSICS_RANGE` (built in Python as from a rig file: a rig in mm or g is
        refused, not fitted).
    """

    system: str
    polynomial_angle: str
    speed: float
    dynamic_pressure: float
    reference_length: float
    reference_area: float
    Iy: float
    Iz: float
    source: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        source = self.source or "Rig"
        if not isinstance(self.system, str) or self.system not in UNIT_SYSTEMS:
            raise InputError(f"{source}: system = {self.system!r}; use 'imperial' or 'si'")
        if not isinstance(self.polynomial_angle, str) or self.polynomial_angle not in ANGLE_UNITS:
            raise InputError(
                f"{source}: polynomial_angle = {self.polynomial_angle!r}; use 'rad' or 'deg'"
            )
        for key in _RIG_CONSTANTS:
            value = _physical(source, key, key, getattr(self, key), self.system)
            object.__setattr__(self, key, value)

    @property
    def units(self):
        """Names of the length, mass, force and torque units of ``system``."""
        return UNIT_SYSTEMS[self.system]

    def physics_factors(self):
        """The rig factor of each parameter scaling (see ``fitting.effects.SCALINGS``).

        Returns
        -------
        dict
            ``pitch_damping`` = Q S d^2 / (2 u Iy) [1/s per 1/rad], ``pitch_stiffness`` =
            Q S d / Iy [1/s^2 per 1/rad], ``pitch_inertia`` = 1 / Iy, the yaw ones with Iz,
            ``none`` = 1.
        """
        q, s, d, u = self.dynamic_pressure, self.reference_area, self.reference_length, self.speed
        return {
            "pitch_damping": q * s * d**2 / (2.0 * u * self.Iy),
            "pitch_stiffness": q * s * d / self.Iy,
            "pitch_inertia": 1.0 / self.Iy,
            "yaw_damping": q * s * d**2 / (2.0 * u * self.Iz),
            "yaw_stiffness": q * s * d / self.Iz,
            "yaw_inertia": 1.0 / self.Iz,
            "none": 1.0,
        }

    def k_scales(self):
        """Return the factor ``f`` with ``K = f * C`` for each coefficient (delta in rad).

        ``K8 = -(Q S d / Iz) Cnb0`` and ``K9`` likewise carry the sign of the yaw equation.
        """
        f = self.physics_factors()
        pitch_damping, pitch_stiffness = f["pitch_damping"], f["pitch_stiffness"]
        yaw_damping, yaw_stiffness = f["yaw_damping"], f["yaw_stiffness"]
        scale2 = polynomial_scale(self.polynomial_angle)  # delta_unit^2 per delta_rad^2
        return {
            "Cmq0": pitch_damping,
            "Cmq2": pitch_damping * scale2,
            "Cma0": pitch_stiffness,
            "Cma2": pitch_stiffness * scale2,
            "Cnr0": yaw_damping,
            "Cnr2": yaw_damping * scale2,
            "Cnb0": -yaw_stiffness,
            "Cnb2": -yaw_stiffness * scale2,
        }


def default_rig():
    """The seed rig of docs/contracts.md (an assumption: the Note gives no Q, d, Iy, Iz)."""
    return rig_from_dict(
        {
            "units": {"system": "imperial", "polynomial_angle": "rad"},
            "flow": {"speed": 50.0, "density": 0.002377},
            "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4},
        }
    )


def load_rig(path):
    """Read the physics part of a rig.toml file.

    Parameters
    ----------
    path : path-like
        A rig.toml file (see docs/contracts.md and docs/rig.md).

    Returns
    -------
    Rig

    Raises
    ------
    InputError
        Unreadable or garbled file, a missing, unknown or wrong-typed key, a physical
        constant that is not positive or lies outside :data:`PHYSICS_RANGE`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: rig file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read rig file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    return rig_from_dict(data, source=str(path))


def rig_from_dict(data, source=None):
    """Build a :class:`Rig` from the parsed tables of a rig.toml (see :func:`load_rig`).

    ``source`` names the file in the refusals (``Rig.source``); "rig" when None.

    Raises
    ------
    InputError
        A table that is not a table, a missing or unknown key, a unit that is not one of its
        names, or a physical constant that is not a number in :data:`PHYSICS_RANGE`.
    """
    label = source or "rig"
    for table, keys in _PHYSICS_KEYS.items():
        section = data.get(table, {})
        if not isinstance(section, dict):
            raise InputError(f"{label}: [{table}] must be a table")
        for key in section:
            if key not in keys:
                raise InputError(
                    f"{label}: unknown key '{key}' in [{table}]; expected one of " + ", ".join(keys)
                )
        for key, required in keys.items():
            if required and key not in section:
                raise InputError(f"{label}: missing key '{key}' in [{table}]")
    units = data.get("units", {})
    system = units.get("system", "imperial")
    # a list or table is no name either (and is unhashable: test the type first)
    if not isinstance(system, str) or system not in UNIT_SYSTEMS:
        raise InputError(f"{label}: [units] system = {system!r}; use 'imperial' or 'si'")
    angle = units.get("polynomial_angle", "rad")
    if not isinstance(angle, str) or angle not in ANGLE_UNITS:
        raise InputError(f"{label}: [units] polynomial_angle = {angle!r}; use 'rad' or 'deg'")

    flow, model = data["flow"], data["model"]
    # every key given is checked, the ones that another key overrides too
    given = {
        key: _physical(label, f"[{table}] {key}", key, data[table][key], system)
        for table in ("flow", "model")
        for key in data[table]
    }
    speed = given["speed"]
    if "dynamic_pressure" in flow:
        q = given["dynamic_pressure"]
    elif "density" in flow:
        q = 0.5 * given["density"] * speed**2
    else:
        raise InputError(f"{label}: [flow] needs 'density' or 'dynamic_pressure'")
    d = given["reference_length"]
    area = given["reference_area"] if "reference_area" in model else math.pi * d**2 / 4
    return Rig(
        system=system,
        polynomial_angle=angle,
        speed=speed,
        dynamic_pressure=q,
        reference_length=d,
        reference_area=area,
        Iy=given["Iy"],
        Iz=given["Iz"],
        source=source or "",
    )


#: The physical constants of a :class:`Rig`, each checked by :func:`_physical`.
_RIG_CONSTANTS = ("speed", "dynamic_pressure", "reference_length", "reference_area", "Iy", "Iz")


def _physical(source, label, key, value, system):
    """``value`` of the constant ``key`` (named ``label``) as a float, or a refusal.

    A number (not a bool), finite, positive and in :data:`PHYSICS_RANGE` in its unit of
    ``system``.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{source}: {label} = {value!r} is not a number")
    if not math.isfinite(value):
        raise InputError(f"{source}: {label} = {value!r} is not a finite number")
    if value <= 0:
        raise InputError(f"{source}: {label} = {value!r} must be positive")
    low, high = PHYSICS_RANGE
    if not low <= value <= high:
        name = _PHYSICS_UNITS[key].format(**UNIT_SYSTEMS[system])
        raise InputError(
            f"{source}: {label} = {value!r} {name} is outside {low:g} to {high:g}, "
            f"far from any tunnel rig; give it in {name} ([units] system = {system!r})"
        )
    return float(value)


def coefficients_to_K(coefficients, rig, trims=(0.0, 0.0)):
    """System parameters K1..K10 from aerodynamic coefficients.

    Parameters
    ----------
    coefficients : mapping
        ``Cma0, Cma2, Cmq0, Cmq2, Cnb0, Cnb2, Cnr0, Cnr2`` (``*2`` per ``rig.polynomial_angle``
        squared); missing ones are zero.
    rig : Rig
    trims : (float, float)
        K5 = M_de de / Iy and K10 = N_dr dr / Iz [rad/s^2].

    Returns
    -------
    dict
        ``K1`` .. ``K10`` [1/s, 1/(s rad^2), 1/s^2, 1/(s^2 rad^2), rad/s^2, ...].
    """
    unknown = set(coefficients) - set(COEFFICIENT_NAMES)
    if unknown:
        raise InputError(
            f"unknown coefficient(s) {sorted(unknown)}; expected {', '.join(COEFFICIENT_NAMES)}"
        )
    scales = rig.k_scales()
    K = dict.fromkeys(K_NAMES, 0.0)
    for name, k in COEFFICIENT_K.items():
        K[k] = scales[name] * float(coefficients.get(name, 0.0))
    K["K5"], K["K10"] = float(trims[0]), float(trims[1])
    return K


def K_to_coefficients(K, rig, covariance=None):
    """Aerodynamic coefficients from K1..K10, with their covariance propagated.

    Parameters
    ----------
    K : mapping
        Values of ``K1`` .. ``K10`` (K5 and K10 are trims and map to no coefficient).
    rig : Rig
    covariance : ndarray of shape (10, 10), optional
        Covariance of ``K1`` .. ``K10`` in that order.

    Returns
    -------
    values : dict
        Coefficient name -> value, in :data:`COEFFICIENT_NAMES` order.
    covariance : ndarray of shape (8, 8) or None
        Their covariance (the rig constants are taken as exact).
    """
    scales = rig.k_scales()
    values = {c: K[COEFFICIENT_K[c]] / scales[c] for c in COEFFICIENT_NAMES}
    if covariance is None:
        return values, None
    T = np.zeros((len(COEFFICIENT_NAMES), len(K_NAMES)))
    for i, c in enumerate(COEFFICIENT_NAMES):
        T[i, K_NAMES.index(COEFFICIENT_K[c])] = 1.0 / scales[c]
    return values, T @ np.asarray(covariance) @ T.T


def as_rigs(rig, n_records):
    """One :class:`Rig` per record from a rig (or path), or a sequence of one per record.

    Raises
    ------
    InputError
        A count that matches neither one nor ``n_records``, or rigs in different unit systems
        or polynomial-angle units (the shared coefficients would mean different things).
    """
    if isinstance(rig, Rig | str | Path):
        return [rig if isinstance(rig, Rig) else load_rig(rig)] * n_records
    given = list(rig)
    rigs = [r if isinstance(r, Rig) else load_rig(r) for r in given]
    if len(rigs) == 1:
        return rigs * n_records
    if len(rigs) != n_records:
        raise InputError(
            f"{len(rigs)} rigs for {n_records} records; give one rig for all records or one "
            "per record, in the records' order"
        )
    first = rigs[0]
    names = [
        str(g) if isinstance(g, str | Path) else r.source or f"rig of record {i + 1}"
        for i, (g, r) in enumerate(zip(given, rigs, strict=True))
    ]
    for i, r in enumerate(rigs[1:], start=1):
        if (r.system, r.polynomial_angle) != (first.system, first.polynomial_angle):
            raise InputError(
                f"{names[i]}: [units] system = {r.system!r}, polynomial_angle = "
                f"{r.polynomial_angle!r}, but {names[0]} (the first record's) has "
                f"{first.system!r}, {first.polynomial_angle!r}; give every rig in one unit system"
            )
    return rigs


#: Relative difference under which two rigs' constants are one condition: the rounding of
#: a dynamic pressure given as a number against the same one made from density and speed
#: (2.97125 against 0.5 * 0.002377 * 50**2 = 2.9712500000000004), far under any real
#: change of tunnel condition.
SAME_CONDITION = 1e-9


def conditions(rigs):
    """How many distinct dynamic pressures the rigs hold (relative difference above 1e-9)."""
    qs = sorted(r.dynamic_pressure for r in rigs)
    return 1 + sum(1 for a, b in zip(qs, qs[1:], strict=False) if b - a > SAME_CONDITION * b)


def parameter_scales(parameters, rigs):
    """Per record, the factor from the shared parameters to that record's own.

    The shared parameters are the record-0 (reference) rig's; a record's parameter ``i`` is
    ``s[r, i]`` times it, with ``s[r, i]`` the ratio of the record's rig factor to the
    reference's for the parameter's scaling, times ``Q_r / Q_ref - 1`` for a trend parameter.

    Parameters
    ----------
    parameters : sequence of Parameter
        A model's global parameters.
    rigs : sequence of Rig
        One per record.

    Returns
    -------
    ndarray of shape (n_records, n_parameters)
        All ones when every record has the reference rig's physics (and no trend parameter).
        A ratio within :data:`SAME_CONDITION` of one is one (and such a ``Q_r / Q_ref - 1``
        zero), as :func:`conditions` counts them: a rig giving the same physics in other
        words fits exactly as the reference's.
    """
    ref = rigs[0].physics_factors()
    out = np.empty((len(rigs), len(parameters)))
    for r, rig in enumerate(rigs):
        own = rig.physics_factors()
        x = _same(rig.dynamic_pressure / rigs[0].dynamic_pressure) - 1.0
        for i, p in enumerate(parameters):
            out[r, i] = _same(own[p.scaling] / ref[p.scaling]) * (x if p.trend else 1.0)
    return out


def _same(ratio):
    """``ratio``, or exactly 1 within :data:`SAME_CONDITION`."""
    return 1.0 if abs(ratio - 1.0) <= SAME_CONDITION else ratio
