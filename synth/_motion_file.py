"""Motion files: a recorded or designed motion, read to be rendered exactly (docs/synth.md)."""

import logging
import math
from pathlib import Path

import numpy as np

from stabfit_common import check_increasing
from synth._errors import InputError
from synth._motion import motion_from_arrays

logger = logging.getLogger(__name__)


def _read_motion_csv(path):
    from fitting import InputError as RecordError
    from fitting import read_csv_table

    path = Path(path)
    try:
        header, rows, line_numbers, _ = read_csv_table(path, "motion")
    except RecordError as exc:
        raise InputError(str(exc)) from None
    return path, header, rows, line_numbers


def _column(header, base, path, required, rate=False):
    units = ("rad_s", "deg_s") if rate else ("rad", "deg")
    found = [u for u in units if f"{base}_{u}" in header]
    if len(found) > 1:
        raise InputError(f"{path}: both {base}_{units[0]} and {base}_{units[1]} given; keep one")
    if not found:
        if required:
            raise InputError(
                f"{path}: missing column '{base}_{units[0]}' (or '{base}_{units[1]}'); "
                f"header is {header}"
            )
        return None
    return f"{base}_{found[0]}", found[0].startswith("deg")


def _check_angles(angles, path, numbers, column, degrees):
    """Refuse an angle beyond half a turn: degrees in a ``_rad`` column, or a corrupt cell.

    The bound is the angle records' (``fitting.MAX_ANGLE_RAD``, docs/contracts.md):
    footage of a motion the fitter would refuse to read back is no test of it.
    """
    from fitting import MAX_ANGLE_RAD

    beyond = np.abs(angles) > MAX_ANGLE_RAD
    if not np.any(beyond):
        return
    i = int(np.flatnonzero(beyond)[0])
    value = f"{np.degrees(angles[i]):.6g} deg" if degrees else f"{angles[i]:.6g} rad"
    hint = "" if degrees else "; degrees in a _rad column? Name the column _deg for degrees"
    raise InputError(
        f"{path}: line {numbers[i]}, column '{column}': {value} is more than half a turn{hint}"
    )


def load_motion(path):
    """Read a motion file to render exactly.

    Columns: ``t_s``, ``alpha_rad`` (or ``alpha_deg``), ``beta_rad`` (or ``beta_deg``) and
    optionally ``alpha_dot_rad_s`` and ``beta_dot_rad_s`` (or ``_deg_s``). One frame is
    rendered per row, at exactly the row's angles (mid-exposure); between rows (the
    sub-exposures of motion blur) the motion is a cubic Hermite interpolant through the
    given rates, or a not-a-knot cubic spline when no rates are given.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    Motion

    Raises
    ------
    InputError
        Unreadable file, missing columns, an empty or non-numeric cell, an angle beyond half
        a turn (``fitting.MAX_ANGLE_RAD``), time not strictly increasing, fewer than
        2 rows.
    """
    path, header, rows, numbers = _read_motion_csv(path)
    if "t_s" not in header:
        raise InputError(f"{path}: missing column 't_s' (time in seconds); header is {header}")
    columns = {
        "t": ("t_s", False),
        "alpha": _column(header, "alpha", path, True),
        "beta": _column(header, "beta", path, True),
        "alpha_dot": _column(header, "alpha_dot", path, False, rate=True),
        "beta_dot": _column(header, "beta_dot", path, False, rate=True),
    }
    if (columns["alpha_dot"] is None) != (columns["beta_dot"] is None):
        raise InputError(f"{path}: give both rate columns (alpha_dot_*, beta_dot_*) or neither")
    if len(rows) < 2:
        raise InputError(f"{path}: {len(rows)} data rows; a motion needs at least 2")
    values = {}
    for key, spec in columns.items():
        if spec is None:
            continue
        name, degrees = spec
        index = header.index(name)
        out = np.empty(len(rows))
        for r, row in enumerate(rows):
            if len(row) != len(header):
                raise InputError(
                    f"{path}: line {numbers[r]} has {len(row)} cells, the header has {len(header)}"
                )
            cell = row[index].strip()
            try:
                out[r] = float(cell)
            except ValueError:
                what = "empty" if not cell else f"{cell!r} is not a number"
                raise InputError(
                    f"{path}: line {numbers[r]}, column '{name}': {what}; "
                    "a motion file needs every value"
                ) from None
            if not math.isfinite(out[r]):
                raise InputError(f"{path}: line {numbers[r]}, column '{name}': not finite")
        values[key] = np.radians(out) if degrees else out
        if key in ("alpha", "beta"):
            _check_angles(values[key], path, numbers, name, degrees)
    t = values["t"]
    steps = check_increasing(
        t, lambda i: f"{path}: line {numbers[i]}", InputError, "; times must be strictly increasing"
    )
    if np.ptp(steps) > 1e-6 * np.mean(steps):
        logger.warning("%s: sample times are not evenly spaced; frames are rendered at them", path)
    return motion_from_arrays(
        t,
        values["alpha"],
        values["beta"],
        values.get("alpha_dot"),
        values.get("beta_dot"),
        source=str(path),
    )
