"""Calibration boards: a chessboard or ChArUco board's size, square and marker, checked.

Board lengths are in whatever unit the caller uses (the rig's length unit); intrinsics do not
depend on it.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from tracking._errors import InputError

#: Names of OpenCV's predefined ArUco dictionaries accepted for ChArUco boards.
DICTIONARIES = {
    name: getattr(cv2.aruco, name)
    for name in dir(cv2.aruco)
    if name.startswith("DICT_") and name.upper() == name
}


# Fewest ChArUco corners an image must show to take part: the per-view homography that seeds
# calibrateCamera needs 4 non-collinear points, 6 leaves a margin against a bad one.
MIN_CHARUCO_CORNERS = 6

# Fewest inner corners each way of a chessboard: OpenCV's findChessboardCorners refuses a
# pattern of 2 in either direction ("should have bigger than 2").
MIN_CHESSBOARD_CORNERS = 3

# Square and marker sides a real board can have in any length unit, from a 1 mm square given
# in km (1e-6) to a 1 m square given in micrometres (1e6). Outside it the side is a typo, and
# the fit breaks on it: the board coordinates go to calibrateCamera as float32, which
# overflows near 3e38 (a square of 1e300 raised numpy's overflow warning, then OpenCV's
# assertion on a zero homography scale).
LENGTH_RANGE = (1e-6, 1e6)


def _positive(value, name):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"board {name}: expected a positive length, got {value!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"board {name}: expected a positive length, got {value!r}")
    lo, hi = LENGTH_RANGE
    if not lo <= value <= hi:
        raise InputError(
            f"board {name}: {value:g} is outside {lo:g} to {hi:g}, the range of a real board "
            f"in any length unit (a typo in --{name}?)"
        )
    return value


@dataclass(frozen=True)
class BoardSpec:
    """A calibration target: a plain chessboard or a ChArUco board.

    Parameters
    ----------
    kind : {"chessboard", "charuco"}
        Type of target.
    size : tuple of (int, int)
        Chessboard: inner corners ``(cols, rows)`` (OpenCV's ``patternSize``, e.g. ``(9, 6)``).
        ChArUco: squares ``(squares_x, squares_y)`` (e.g. ``(5, 7)``). At least 3 each way.
    square : float
        Side of one square [length unit of the caller, e.g. m], within :data:`LENGTH_RANGE`.
    marker : float, optional
        ChArUco only: side of one ArUco marker, smaller than ``square`` [same unit].
    dictionary : str, optional
        ChArUco only: name of an OpenCV predefined dictionary, e.g. ``"DICT_6X6_250"``.
    legacy_pattern : bool
        ChArUco only: the board follows the layout of OpenCV < 4.6 (and calib.io), which differs
        from today's for an even number of rows.
    """

    kind: str
    size: tuple
    square: float
    marker: float | None = None
    dictionary: str | None = None
    legacy_pattern: bool = False

    def __post_init__(self):
        if self.kind not in ("chessboard", "charuco"):
            raise InputError(f"board kind: expected 'chessboard' or 'charuco', got {self.kind!r}")
        try:
            size = tuple(int(n) for n in self.size)
        except (TypeError, ValueError):
            raise InputError(f"board size: expected two integers, got {self.size!r}") from None
        smallest = MIN_CHESSBOARD_CORNERS if self.kind == "chessboard" else 3
        what = "inner corners" if self.kind == "chessboard" else "squares"
        if len(size) != 2 or min(size) < smallest:
            raise InputError(
                f"board size: expected two counts of {what} >= {smallest}, got {self.size!r}"
            )
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "square", _positive(self.square, "square"))
        if self.kind == "chessboard":
            if self.marker is not None or self.dictionary is not None or self.legacy_pattern:
                raise InputError(
                    "board: a chessboard takes no marker size, dictionary or legacy pattern"
                )
            return
        if self.marker is None:
            raise InputError("board marker: a ChArUco board needs the marker side (--marker)")
        marker = _positive(self.marker, "marker")
        if marker >= self.square:
            raise InputError(
                f"board marker: the marker side {marker:g} must be smaller than the square "
                f"side {self.square:g}"
            )
        object.__setattr__(self, "marker", marker)
        if self.dictionary not in DICTIONARIES:
            known = ", ".join(sorted(DICTIONARIES))
            raise InputError(f"board dictionary: unknown name {self.dictionary!r}; known: {known}")
        n_markers = size[0] * size[1] // 2
        capacity = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary]).bytesList
        if n_markers > capacity.shape[0]:
            raise InputError(
                f"board dictionary: {self.dictionary} holds {capacity.shape[0]} markers, a "
                f"{size[0]}x{size[1]} board needs {n_markers}"
            )

    @classmethod
    def chessboard(cls, cols, rows, square):
        """A chessboard with ``cols x rows`` inner corners and squares of side ``square``."""
        return cls("chessboard", (cols, rows), square)

    @classmethod
    def charuco(cls, squares_x, squares_y, square, marker, dictionary, legacy_pattern=False):
        """A ChArUco board of ``squares_x x squares_y`` squares."""
        return cls("charuco", (squares_x, squares_y), square, marker, dictionary, legacy_pattern)

    @property
    def n_corners(self):
        """Number of chessboard corners the board carries."""
        if self.kind == "chessboard":
            return self.size[0] * self.size[1]
        return (self.size[0] - 1) * (self.size[1] - 1)

    @property
    def object_points(self):
        """Corner positions on the board plane, ndarray of shape (n_corners, 3) [length].

        Row ``i`` is the corner with id ``i``; ``z = 0`` on the board. Chessboard corners are
        in OpenCV's detection order, ``(col, row) -> (col * square, row * square)``.
        """
        if self.kind == "charuco":
            return np.asarray(self.opencv_board().getChessboardCorners(), dtype=float)
        cols, rows = self.size
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
        return np.column_stack([grid * self.square, np.zeros(len(grid))])

    @property
    def extent(self):
        """Board-plane rectangle covered by squares: ``(x0, y0, x1, y1)`` [length]."""
        s = self.square
        if self.kind == "chessboard":
            return (-s, -s, self.size[0] * s, self.size[1] * s)
        return (0.0, 0.0, self.size[0] * s, self.size[1] * s)

    def aruco_dictionary(self):
        """The ``cv2.aruco`` dictionary of the spec's markers."""
        return cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])

    def opencv_board(self):
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco spec."""
        if self.kind != "charuco":
            raise InputError("board: only a ChArUco board has an OpenCV board object")
        board = cv2.aruco.CharucoBoard(self.size, self.square, self.marker, self.aruco_dictionary())
        board.setLegacyPattern(bool(self.legacy_pattern))
        return board

    def describe(self):
        """One-line human description, e.g. ``chessboard 9x6 inner corners, square 0.025``."""
        if self.kind == "chessboard":
            return f"chessboard {self.size[0]}x{self.size[1]} inner corners, square {self.square:g}"
        legacy = ", legacy layout" if self.legacy_pattern else ""
        return (
            f"ChArUco {self.size[0]}x{self.size[1]} squares, square {self.square:g}, "
            f"marker {self.marker:g}, {self.dictionary}{legacy}"
        )

    def to_dict(self):
        """JSON/TOML-safe description."""
        out = {"board": self.kind, "board_size": list(self.size), "square": self.square}
        if self.kind == "charuco":
            out.update(
                marker=self.marker, dictionary=self.dictionary, legacy_pattern=self.legacy_pattern
            )
        return out


def parse_board_size(text, option):
    """Parse ``"9x6"`` into ``(9, 6)``; ``option`` names the command-line option in errors."""
    parts = str(text).lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        size = (int(parts[0]), int(parts[1]))
    except ValueError:
        raise InputError(f"{option} {text}: expected two counts like 9x6") from None
    return size
