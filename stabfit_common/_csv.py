"""The one CSV table reader: angles.csv, motion files and known-angles files all come through.

A file is read as a stream of chunks (memory is that of one chunk, whatever the file's
length), ``#`` lines are comments, blank lines are skipped, and every data line keeps its
number in the file, so that an error can name the line a user sees in an editor. Special
files (FIFOs, devices) are refused unopened. The time column of every such table must
increase, checked (and reported) the one way of :func:`check_increasing`.
"""

import csv
import io
import math
import os
import stat
from pathlib import Path

from stabfit_common._errors import InputError

#: Bytes of a CSV file read and parsed at a time: the text in memory at once (some
#: 30 000 lines of an angles.csv), whatever the file's length.
CHUNK_BYTES = 1 << 21
#: angles.csv's ``quality`` flags (docs/tracking.md), and those of the rows that carry angles:
#: a ``lost``, ``unreadable`` or ``duplicate`` row has empty angle cells.
QUALITY_FLAGS = ("ok", "partial", "unregistered", "lost", "unreadable", "duplicate")
TRACKED_FLAGS = ("ok", "partial", "unregistered")
#: Largest |angle| and sigma an angles table may hold [rad]: the gimbal turns less than half
#: a revolution, so a larger value is a unit error (degrees in a ``_rad`` column) or a
#: corrupt cell. The one bound of the library, the command line, synth's motion files and
#: the rig calibration's known angles (docs/contracts.md; ``fitting.MAX_ANGLE_RAD``).
MAX_ANGLE_RAD = math.pi


def csv_chunks(path, what, comments, progress=None, error=InputError, chunk_bytes=CHUNK_BYTES):
    """A CSV file's non-blank, non-comment lines as a stream of chunks.

    Parameters
    ----------
    path : Path
    what : str
        What the file is ("angles", "motion", "known-angles"), for the error messages.
    comments : list
        The ``#`` lines are appended to it (without the ``#``) as they go by.
    progress : callable, optional
        ``progress(n)`` hears the characters of each chunk read.
    error : type of InputError
        The package's error class to raise.
    chunk_bytes : int
        About how many bytes a chunk holds.

    Yields
    ------
    (ndarray of int64, list of str)
        The file line numbers (from 1) and the lines as read (newline kept). A chunk without
        comments or blank lines (the body of any long record) is passed on whole, without a
        Python step per line.
    """
    import numpy as np  # here, not at import: the command line's --help loads no numpy

    number = 0
    try:
        mode = os.stat(path).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            # a FIFO blocks the open, a device such as /dev/zero has no end: never open them
            raise error(f"{path}: not a regular file; give an {what} CSV file")
        with open(path, encoding="utf-8-sig") as f:
            while lines := f.readlines(chunk_bytes):
                if progress is not None:
                    progress(sum(map(len, lines)))
                first, number = number + 1, number + len(lines)
                plain = not lines[0].startswith("#") and "\n#" not in "".join(lines)
                if plain and all(map(str.strip, lines)):
                    yield np.arange(first, number + 1, dtype=np.int64), lines
                    continue
                keep, numbers = [], []
                for i, line in enumerate(lines, start=first):
                    if line.startswith("#"):
                        comments.append(line[1:].strip())
                    elif line.strip():
                        keep.append(line)
                        numbers.append(i)
                if keep:
                    yield np.array(numbers, dtype=np.int64), keep
    except FileNotFoundError:
        raise error(f"{path}: {what} file not found") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text CSV file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror})") from None


def read_csv_table(path, what, expected, error=InputError, chunk_bytes=CHUNK_BYTES):
    """Header, rows, their line numbers and the ``#`` comments of a CSV file.

    Parameters
    ----------
    path : path-like
    what : str
        What the file is ("angles", "motion", "known-angles"), for the error messages.
    expected : str
        The columns the file should have, named when it has no header row.
    error : type of InputError
        The package's error class to raise.
    chunk_bytes : int

    Returns
    -------
    header : list of str
        Column names, stripped.
    rows : list of list of str
    line_numbers : list of int
        The file line of each row.
    comments : list of str

    Raises
    ------
    InputError (``error``)
        A missing, unreadable, non-text, special (FIFO, device) or garbled file, or one
        without a header row.
    """
    comments, lines, numbers = [], [], []
    for chunk_numbers, chunk in csv_chunks(Path(path), what, comments, None, error, chunk_bytes):
        lines += chunk
        numbers += chunk_numbers.tolist()
    if not lines:
        raise error(f"{path}: no header row; expected columns {expected}")
    try:
        rows = list(csv.reader(io.StringIO("".join(lines))))
    except csv.Error as exc:
        raise error(f"{path}: garbled CSV ({exc})") from None
    header = [h.strip() for h in rows[0]]
    return header, rows[1:], numbers[1:], comments


__all__ = ["CHUNK_BYTES", "QUALITY_FLAGS", "TRACKED_FLAGS", "csv_chunks", "read_csv_table"]


def check_increasing(t, where, error=InputError, advice=""):
    """The steps of a time column, or an error at the first time that does not increase.

    Parameters
    ----------
    t : ndarray of shape (N,) [s]
    where : callable
        ``where(i)`` names sample i for the message (``"run.csv: line 12"``).
    error : type, optional
        The exception raised (the calling package's ``InputError``).
    advice : str, optional
        Appended to the message.

    Returns
    -------
    ndarray of shape (N - 1,) [s]
        ``t[1:] - t[:-1]``, every one positive.
    """
    steps = t[1:] - t[:-1]
    back = (steps <= 0).nonzero()[0]
    if len(back):
        i = int(back[0]) + 1
        raise error(
            f"{where(i)}: time {float(t[i])!r} s does not increase "
            f"(previous {float(t[i - 1])!r} s){advice}"
        )
    return steps
