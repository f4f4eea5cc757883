"""Angle records: the angles.csv contract (docs/contracts.md)."""

import csv
import math
from dataclasses import dataclass, field, replace
from itertools import repeat
from pathlib import Path

import numpy as np

from fitting._errors import InputError
from fitting._units import to_rad
from stabfit_common import (
    MAX_ANGLE_RAD,
    QUALITY_FLAGS,
    TRACKED_FLAGS,
    check_increasing,
    csv_chunks,
)
from stabfit_common import read_csv_table as _read_csv_table

MIN_SAMPLES = 10
AXES = ("alpha", "beta")


@dataclass(frozen=True, eq=False)
class Record:
    """One release: measured angles at sample times.

    Attributes
    ----------
    t : ndarray of shape (N,) [s]
        Strictly increasing sample times.
    alpha, beta : ndarray of shape (N,) [rad]
        Measured angles; NaN marks a missing sample.
    sigma_alpha, sigma_beta : ndarray of shape (N,) [rad] or None
        Per-sample measurement standard deviations, when the record carries them.
    quality : ndarray of shape (N,) of str or None
        The tracker's per-frame quality flag, as written.
    frame : ndarray of shape (N,) of int or None
        Frame numbers.
    name : str
        A label (the file stem when loaded from a file).
    comments : tuple of str
        The ``#`` metadata lines, without the ``#``.
    axes : tuple of str
        The measured axes: ``("alpha", "beta")``, or one of them for a one-axis release
        (the other axis is locked at zero: its angles are exact zeros, not measurements).
    """

    t: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    sigma_alpha: np.ndarray | None = None
    sigma_beta: np.ndarray | None = None
    quality: np.ndarray | None = None
    frame: np.ndarray | None = None
    name: str = "record"
    comments: tuple = field(default=())
    axes: tuple = ("alpha", "beta")

    def __len__(self):
        return len(self.t)

    @property
    def measured_axes(self):
        """Boolean (alpha measured, beta measured), shape (2,)."""
        return np.array([a in self.axes for a in AXES])

    @property
    def measured(self):
        """Measured (alpha, beta), shape (N, 2) [rad], NaN where missing."""
        return np.column_stack([self.alpha, self.beta])

    @property
    def sigma(self):
        """Per-sample sigmas, shape (N, 2) [rad], or None when the record has none.

        A locked axis of a one-axis release has no sigmas of its own: ones stand in (its
        samples are not measurements and carry no weight in a fit).
        """
        columns = []
        for axis, s in zip(AXES, (self.sigma_alpha, self.sigma_beta), strict=True):
            if axis not in self.axes:
                s = np.ones(len(self.t))
            elif s is None:
                return None
            columns.append(s)
        return np.column_stack(columns)


def _check_quality(quality, record, path, lines):
    """Refuse an unknown quality flag, or angles in a row whose flag says it has none."""
    known = np.isin(quality, QUALITY_FLAGS) | (quality == "")
    if not known.all():
        i = int(np.flatnonzero(~known)[0])
        raise InputError(
            f"{path}: line {lines[i]}, column 'quality': '{quality[i]}' is not a flag; "
            f"expected one of {', '.join(QUALITY_FLAGS)} (or empty)"
        )
    # a one-axis release's locked axis holds exact zeros, not measurements: its own cells
    # are what a lost row must leave empty
    angles = np.isfinite(record.measured[:, record.measured_axes]).any(axis=1)
    contradicts = angles & ~np.isin(quality, TRACKED_FLAGS) & (quality != "")
    if contradicts.any():
        i = int(np.flatnonzero(contradicts)[0])
        raise InputError(
            f"{path}: line {lines[i]}: quality '{quality[i]}' says the frame has no angles, "
            "but the row has some; empty its angle cells, or give the row its flag"
        )


def record_from_arrays(t, alpha, beta, sigma_alpha=None, sigma_beta=None, name="record"):
    """Build a validated :class:`Record` from arrays in seconds and radians (NaN = missing).

    ``alpha`` or ``beta`` None makes a one-axis release: that axis is locked at zero.
    """
    if alpha is None and beta is None:
        raise InputError(f"{name}: give alpha, beta or both")
    columns = {"t_s": t}
    if alpha is not None:
        columns["alpha_rad"] = alpha
    if beta is not None:
        columns["beta_rad"] = beta
    if sigma_alpha is not None:
        columns["sigma_alpha_rad"] = sigma_alpha
    if sigma_beta is not None:
        columns["sigma_beta_rad"] = sigma_beta
    arrays = {k: np.asarray(v, dtype=float).ravel() for k, v in columns.items()}
    n = len(arrays["t_s"])
    for key, values in arrays.items():
        if len(values) != n:
            raise InputError(f"{name}: {key} has {len(values)} values, t_s has {n}")
    return _validated(arrays, name, rows=None)


def load_record(path, progress=None):
    """Read an angles.csv file (the contract of docs/contracts.md).

    Units come from the column names (``alpha_rad`` or ``alpha_deg``, and likewise for beta
    and the sigma columns); ``#`` lines are metadata; an empty cell is a missing sample.
    The file is read as a stream, :data:`_CHUNK_BYTES` at a time, each column parsed
    by numpy: memory is that of the arrays (some tens of bytes per sample), not of the text.

    Parameters
    ----------
    path : path-like
    progress : callable, optional
        Called after each chunk with the characters read since the previous call (bytes,
        for the ASCII of any angles.csv): a long record's reading can drive a progress bar
        whose total is the file's size.

    Returns
    -------
    Record

    Raises
    ------
    InputError
        Empty or garbled file, missing or misnamed columns, non-numeric cells, time not
        strictly increasing, too few samples, an all-missing channel, an angle or sigma
        beyond :data:`MAX_ANGLE_RAD`.
    """
    path = Path(path)
    comments = []
    header, numbers, parts, extras = None, [], {}, {}
    for rows, lines in _data_chunks(path, "angles", comments, progress):
        if header is None:
            header = [h.strip() for h in _split_quoted([lines[0]], rows[:1], 0, path)[0]]
            if len(set(header)) != len(header):
                raise InputError(f"{path}: repeated column name in header {header}")
            selected = _select_columns(header, path)
            parts = {key: [] for key in selected}
            extras = {column: [] for column in ("quality", "frame") if column in header}
            rows, lines = rows[1:], lines[1:]
            if not lines:
                continue
        cells = _cells(lines, rows, len(header), path)
        numbers.append(rows)
        for key, (column, _) in selected.items():
            parts[key].append(_floats(cells[header.index(column)], rows, path, column))
        if "quality" in extras:
            extras["quality"].append(np.array([c.strip() for c in cells[header.index("quality")]]))
        if "frame" in extras:
            extras["frame"].append(_frames(cells[header.index("frame")], rows, path))
    if header is None:
        raise InputError(f"{path}: no header row; expected columns {_EXPECTED}")
    line_numbers = np.concatenate(numbers) if numbers else np.zeros(0, np.int64)
    arrays = {}
    for key, (_, unit) in selected.items():
        values = np.concatenate(parts.pop(key)) if numbers else np.zeros(0)
        arrays[key] = to_rad(values, unit) if unit else values
    record = _validated(arrays, str(path), rows=line_numbers)
    frame = np.concatenate(extras["frame"]) if extras.get("frame") else None
    quality = np.concatenate(extras["quality"]) if extras.get("quality") else None
    if quality is not None:
        _check_quality(quality, record, path, line_numbers)
    return replace(record, quality=quality, frame=frame, name=path.stem, comments=tuple(comments))


#: Bytes of an angles.csv read and parsed at a time: the text in memory at once (some
#: 30 000 lines), whatever the record's length.
_CHUNK_BYTES = 1 << 21
#: The columns named when an angles file has no header row.
_EXPECTED = "t_s, alpha_rad, beta_rad"


def _data_chunks(path, what, comments, progress=None):
    """A CSV file's data lines in chunks of :data:`_CHUNK_BYTES` (``stabfit_common.csv_chunks``)."""
    return csv_chunks(path, what, comments, progress, InputError, _CHUNK_BYTES)


def _split_quoted(texts, numbers, n_columns, path):
    """Rows of cells of lines with quotes, each line parsed alone (csv quoting rules)."""
    rows = []
    for text, number in zip(texts, numbers, strict=True):
        try:
            cells = next(csv.reader([text]), [])
        except csv.Error as exc:
            raise InputError(f"{path}: line {number}: garbled CSV ({exc})") from None
        if n_columns and len(cells) != n_columns:
            raise InputError(
                f"{path}: line {number} has {len(cells)} cells, the header has {n_columns}"
            )
        rows.append(cells)
    return rows


def _cells(lines, rows, n_columns, path):
    """The cells of a chunk of data lines, column by column (lists of str)."""
    text = "".join(lines)
    if '"' in text or "\0" in text:  # quoting (or a NUL): the csv module, line by line
        texts = [line.rstrip("\r\n") for line in lines]
        columns = zip(*_split_quoted(texts, rows, n_columns, path), strict=True)
        return [list(column) for column in columns]
    counts = np.fromiter(map(str.count, lines, repeat(",")), dtype=np.int64, count=len(lines))
    if np.any(counts != n_columns - 1):
        i = int(np.flatnonzero(counts != n_columns - 1)[0])
        raise InputError(
            f"{path}: line {rows[i]} has {counts[i] + 1} cells, the header has {n_columns}"
        )
    flat = text.removesuffix("\n").replace("\n", ",").split(",")
    return [flat[k::n_columns] for k in range(n_columns)]


def _floats(cells, rows, path, column):
    """A column's cells as floats (NaN where empty); the first bad cell is named."""
    try:
        values = np.array(cells, dtype=float)  # the common case: every cell a number
        blank = None
    except ValueError:
        blank = np.array([not c.strip() for c in cells])
        filled = np.where(blank, "nan", np.array(cells, dtype=str))
        try:
            values = filled.astype(float)
        except ValueError:
            values = None
    bad = None
    if values is None:
        bad = next(i for i, c in enumerate(cells) if c.strip() and not _parses(c))
    else:
        nonfinite = ~np.isfinite(values)
        if blank is not None:
            nonfinite &= ~blank
        if nonfinite.any():
            bad = int(np.flatnonzero(nonfinite)[0])
    if bad is not None:
        _number(cells[bad], path, int(rows[bad]), column)  # raises, naming line and column
    return values


def _parses(cell):
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _frames(cells, rows, path):
    """The ``frame`` column as int64 (-1 where empty); ``rows``: the cells' line numbers."""
    try:
        return np.array(cells, dtype=np.int64)
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(cells), dtype=np.int64)
    for i, c in enumerate(cells):
        try:
            out[i] = int(c) if c.strip() else -1
        except (ValueError, OverflowError):
            raise InputError(
                f"{path}: line {rows[i]}, column 'frame': {c.strip()!r} is not a whole "
                "number (the camera's frame number)"
            ) from None
    return out


def read_csv_table(path, what):
    """Header, rows, their line numbers and the ``#`` comments of a CSV file.

    ``stabfit_common.read_csv_table`` with this package's :class:`InputError`.

    Parameters
    ----------
    path : Path
    what : str
        What the file is ("angles", "motion"), for the error messages.

    Raises
    ------
    InputError
        A missing, unreadable, non-text, special (FIFO, device) or garbled file, or one
        without a header row.
    """
    return _read_csv_table(path, what, _EXPECTED, InputError, _CHUNK_BYTES)


def _select_columns(header, path):
    """Map our keys to (column name, unit) from the header; unit None for time."""
    selected = {}
    if "t_s" not in header:
        raise InputError(f"{path}: missing column 't_s' (time in seconds); header is {header}")
    selected["t_s"] = ("t_s", None)
    known = {f"{p}{a}_{u}" for p in ("", "sigma_") for a in AXES for u in ("rad", "deg")}
    known |= {f"{a}_dot_rad_s" for a in AXES}  # the rates of synth's truth.csv, not read
    for column in header:
        if column.startswith(("alpha", "beta", "sigma")) and column not in known:
            stem = column.removesuffix("_rad").removesuffix("_deg")
            raise InputError(
                f"{path}: column {column!r} is not understood; name it '{stem}_rad' or '{stem}_deg'"
            )
    if not any(f"{base}_{u}" in header for base in AXES for u in ("rad", "deg")):
        raise InputError(
            f"{path}: missing column 'alpha_rad' or 'beta_rad' (or '_deg'): give one axis at "
            f"least; header is {header}"
        )
    for base in AXES:
        for prefix in ("", "sigma_"):
            found = [u for u in ("rad", "deg") if f"{prefix}{base}_{u}" in header]
            if len(found) > 1:
                raise InputError(
                    f"{path}: both {prefix}{base}_rad and {prefix}{base}_deg given; keep one"
                )
            if found:
                selected[f"{prefix}{base}_rad"] = (f"{prefix}{base}_{found[0]}", found[0])
    for base in AXES:
        if f"sigma_{base}_rad" in selected and f"{base}_rad" not in selected:
            raise InputError(f"{path}: column sigma_{base} is given without {base}; drop it")
    return selected


def _number(cell, path, line, column):
    cell = cell.strip()
    if not cell:
        return math.nan
    try:
        value = float(cell)
    except ValueError:
        raise InputError(
            f"{path}: line {line}, column '{column}': {cell!r} is not a number"
        ) from None
    if not math.isfinite(value):
        raise InputError(
            f"{path}: line {line}, column '{column}': {cell!r} is not finite; "
            "leave the cell empty for a missing sample"
        )
    return value


def _validated(arrays, source, rows):
    t = arrays["t_s"]

    def where(i):
        return f"line {rows[i]}" if rows is not None else f"sample {i}"

    if len(t) < MIN_SAMPLES:
        raise InputError(f"{source}: {len(t)} samples; at least {MIN_SAMPLES} are needed")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError(f"{source}: {where(i)}: time t_s is empty; every row needs a time")
    check_increasing(t, lambda i: f"{source}: {where(i)}", InputError)
    axes = tuple(a for a in AXES if f"{a}_rad" in arrays)
    for key in (f"{a}_rad" for a in axes):
        values = arrays[key]
        if not np.all(np.isfinite(values) | np.isnan(values)):
            raise InputError(f"{source}: {key} holds a non-finite value")
        n_valid = int(np.sum(np.isfinite(values)))
        if n_valid == 0:
            axis = key.split("_")[0]
            raise InputError(
                f"{source}: channel {key} has no values (all samples missing); for a one-axis "
                f"release leave the {axis} columns out of the file"
            )
        if n_valid < MIN_SAMPLES:
            raise InputError(
                f"{source}: channel {key} has {n_valid} samples; at least {MIN_SAMPLES} needed"
            )
    for key in (k for k in arrays if k != "t_s"):
        beyond = np.abs(arrays[key]) > MAX_ANGLE_RAD  # NaN (missing) compares False
        if np.any(beyond):
            i = int(np.flatnonzero(beyond)[0])
            raise InputError(
                f"{source}: {where(i)}: {key.removesuffix('_rad')} = {arrays[key][i]:.6g} rad "
                "is more than half a turn; degrees in a _rad column? Name the column _deg "
                "for degrees"
            )
    if len(axes) == 2 and ("sigma_alpha_rad" in arrays) != ("sigma_beta_rad" in arrays):
        given, other = (
            ("sigma_alpha", "sigma_beta")
            if "sigma_alpha_rad" in arrays
            else ("sigma_beta", "sigma_alpha")
        )
        raise InputError(f"{source}: {given} is given without {other}; give both or neither")
    sigmas = []
    for key, angle in (("sigma_alpha_rad", "alpha_rad"), ("sigma_beta_rad", "beta_rad")):
        s = arrays.get(key)
        if s is not None and angle in arrays:
            bad = np.isfinite(arrays[angle]) & ~(np.isfinite(s) & (s > 0))
            if np.any(bad):
                i = int(np.flatnonzero(bad)[0])
                raise InputError(
                    f"{source}: {where(i)}: {key} must be positive where {angle} is given"
                )
        sigmas.append(s)
    locked = np.zeros(len(t))  # a locked axis stands exactly at zero
    return Record(
        t=t,
        alpha=arrays.get("alpha_rad", locked),
        beta=arrays.get("beta_rad", locked),
        sigma_alpha=sigmas[0],
        sigma_beta=sigmas[1],
        name=Path(source).stem if rows is not None else source,
        axes=axes,
    )


def record_csv(record, comments=(), extra=None):
    """The angles.csv text of a record (radians; empty cells where missing).

    Parameters
    ----------
    record : Record
    comments : iterable of str
        Metadata lines, written as ``# ...``.
    extra : mapping of str to ndarray of shape (N,), optional
        More columns (for instance ``alpha_dot_rad_s`` of a truth.csv).
    """
    columns = {"t_s": record.t}
    for axis, values in zip(AXES, (record.alpha, record.beta), strict=True):
        if axis in record.axes:
            columns[f"{axis}_rad"] = values
    if record.frame is not None:
        columns = {"frame": record.frame, **columns}
    if record.sigma_alpha is not None and "alpha" in record.axes:
        columns["sigma_alpha_rad"] = record.sigma_alpha
    if record.sigma_beta is not None and "beta" in record.axes:
        columns["sigma_beta_rad"] = record.sigma_beta
    columns.update(extra or {})
    if record.quality is not None:
        columns["quality"] = record.quality

    def cell(value):
        if isinstance(value, str | np.str_):
            return str(value)
        if isinstance(value, int | np.integer):
            return str(int(value)) if value >= 0 else ""  # -1: a row without a frame
        return "" if not np.isfinite(value) else repr(float(value))

    lines = [f"# {c}" for c in comments]
    lines.append(",".join(columns))
    for i in range(len(record.t)):
        lines.append(",".join(cell(values[i]) for values in columns.values()))
    return "\n".join(lines) + "\n"
