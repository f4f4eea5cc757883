"""The known incidences of wind-off calibration frames, read from a known-angles CSV."""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stabfit_common import MAX_ANGLE_RAD, read_csv_table
from tracking._errors import InputError


@dataclass(frozen=True, eq=False)
class KnownAngles:
    """Incidences at which wind-off frames were taken.

    Attributes
    ----------
    frame : ndarray of shape (N,) of int, or None
        Frame numbers of the source (``frame`` column); None: the rows are the source's
        frames in order.
    alpha, beta : ndarray of shape (N,) [rad]
    path : str
        Where they were read from.
    """

    frame: np.ndarray | None
    alpha: np.ndarray
    beta: np.ndarray
    path: str = ""

    def __len__(self):
        return len(self.alpha)


def _cell(row, key, where):
    text = (row.get(key) or "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: column {key!r} holds {text!r}, expected a number") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: column {key!r} holds {text!r}, expected a finite number")
    return value


def load_known_angles(path):
    """Read a known-angles CSV (an angles.csv: ``alpha_rad|alpha_deg``, ``beta_rad|beta_deg``).

    An optional ``frame`` column names the frame of the source each row belongs to (rows with
    an empty ``frame``, such as synth's dropped camera slots, are skipped); without it the
    rows are the source's frames in order. Rows with empty angles are skipped; ``#`` lines
    are comments.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    KnownAngles

    Raises
    ------
    InputError
        Missing file, missing column, a cell that is not a number, an angle beyond half a
        turn (degrees in a ``_rad`` column), a repeated frame, no rows.
    """
    path = Path(path)
    columns, cells, line_numbers, _ = read_csv_table(
        path, "known-angles", "alpha_rad, beta_rad", InputError
    )
    scale = {}
    for axis in ("alpha", "beta"):
        if f"{axis}_rad" in columns:
            scale[axis] = (f"{axis}_rad", 1.0)
        elif f"{axis}_deg" in columns:
            scale[axis] = (f"{axis}_deg", math.pi / 180.0)
        else:
            raise InputError(f"{path}: no column {axis}_rad or {axis}_deg; the header is {columns}")
    has_frame = "frame" in columns
    frames, alpha, beta = [], [], []
    for i, (line, row) in enumerate(zip(line_numbers, cells, strict=True)):
        where = f"{path} line {line}"
        row = dict(zip(columns, row, strict=False))
        values = {}
        for axis, (key, factor) in scale.items():
            v = _cell(row, key, where)
            values[axis] = None if v is None else v * factor
            if v is not None and abs(values[axis]) > MAX_ANGLE_RAD:
                raise InputError(
                    f"{where}: column {key!r} holds {v:g}, beyond half a turn "
                    f"({MAX_ANGLE_RAD:.6g} rad); degrees in a _rad column? name it {axis}_deg"
                )
        number = _cell(row, "frame", where) if has_frame else float(i)
        if number is None or values["alpha"] is None or values["beta"] is None:
            continue
        if number != int(number):
            raise InputError(f"{where}: frame {number!r} is not a whole number")
        frames.append(int(number))
        alpha.append(values["alpha"])
        beta.append(values["beta"])
    if not alpha:
        raise InputError(f"{path}: no rows with both angles; nothing to calibrate from")
    if has_frame and len(set(frames)) != len(frames):
        dup = sorted({f for f in frames if frames.count(f) > 1})[0]
        raise InputError(f"{path}: frame {dup} appears twice; give each frame once")
    return KnownAngles(
        frame=np.array(frames) if has_frame else None,
        alpha=np.array(alpha),
        beta=np.array(beta),
        path=str(path),
    )
