"""Angle units: the one place where degrees meet radians (the code is radians inside)."""

import numpy as np

DEG = np.pi / 180.0

ANGLE_UNITS = ("rad", "deg")


def to_rad(values, unit):
    """Convert angles (or angular rates) in ``unit`` ("rad" or "deg") to radians."""
    return np.asarray(values, dtype=float) * (DEG if unit == "deg" else 1.0)


def from_rad(values, unit):
    """Convert angles (or angular rates) in radians to ``unit`` ("rad" or "deg")."""
    return np.asarray(values, dtype=float) / (DEG if unit == "deg" else 1.0)


def polynomial_scale(unit):
    """Return ``s`` such that ``delta_unit**2 = s * delta_rad**2`` for the ``*2`` coefficients.

    A coefficient C2 defined per ``unit**2`` equals ``C2_per_rad2 / s``.
    """
    return 1.0 if unit == "rad" else (1.0 / DEG) ** 2
