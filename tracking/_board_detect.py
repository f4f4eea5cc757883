"""Finding a calibration board in a photo, and the board's pose in a calibrated camera.

Detection uses OpenCV's chessboard detector refined by ``cornerSubPix``, or its ChArUco board
detector. Pixel coordinates are ``(x, y) = (column, row)`` with the origin at the centre of the
top-left pixel (OpenCV's convention, docs/rig.md).
"""

import os
import sys
import tempfile
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tracking._calibration_board import DICTIONARIES, MIN_CHARUCO_CORNERS
from tracking._errors import InputError

# The same decode as the tracker's frame reader (tracking/_src_folder.py, IMREAD_UNCHANGED, which
# ignores a JPEG's EXIF orientation): grey, native depth and the sensor's pixel order. Without
# IGNORE_ORIENTATION a photo tagged "rotate 90" is calibrated as a 480x640 camera with cx and
# cy swapped, while the films it is meant for are read 640x480.
_IMREAD_FLAGS = cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH | cv2.IMREAD_IGNORE_ORIENTATION

# Fewest pixels a board square may take for an image to be worth searching: findChessboardCorners
# needs about 6 px a square on a sharp fronto-parallel render (5 fails), so an image that cannot
# hold the board's squares at 4 px each cannot show the board.
_MIN_SQUARE_PX = 4

# One capture of file descriptor 2 at a time (it is the process's, not the thread's).
_STDERR_LOCK = threading.Lock()


@contextmanager
def _native_stderr():
    """Capture what native code writes on file descriptor 2 inside the block.

    libpng and libjpeg print their complaints (``libpng error: Read Error``, ``Corrupt JPEG
    data: premature end of data segment``) with ``fprintf(stderr)``, out of reach of OpenCV's
    log level (``cv2.setLogLevel`` governs only OpenCV's own messages) and of
    Python's ``sys.stderr``; redirecting the descriptor is the only way to keep them off the
    terminal, and what they say is how a damaged file is told from one without a board.
    Yields a list that holds the captured text (stripped) once the block ends. Keep the
    block short (one decode): what another thread prints meanwhile lands in the capture too.
    """
    captured = []
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):  # no descriptor 2: nothing to silence
            saved = None
        if saved is None:
            captured.append("")
            yield captured
            return
        try:
            with tempfile.TemporaryFile() as sink:
                os.dup2(sink.fileno(), 2)
                try:
                    yield captured
                finally:
                    os.dup2(saved, 2)
                    sink.seek(0)
                    captured.append(sink.read().decode("utf-8", "replace").strip())
        finally:
            os.close(saved)


def read_image(path):
    """Read one calibration image as 2-D grey, with what the decoder said about it.

    Parameters
    ----------
    path : path-like
        Any format OpenCV reads; colour is converted to grey, 16-bit is kept. A JPEG's EXIF
        orientation is ignored, as the tracker's frame reader ignores it.

    Returns
    -------
    image : ndarray of shape (height, width), uint8 or uint16
    complaint : str
        The decoder's warnings, one line (empty for a sound file). libjpeg decodes a JPEG
        whose data are corrupt with a warning (``Corrupt JPEG data: premature end of data
        segment``), filling what it lost with grey: such an image is damaged.

    Raises
    ------
    tracking.InputError
        No such file, or one OpenCV cannot decode at all: damaged (OpenCV knows its format,
        e.g. a truncated PNG or JPEG) or not an image.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    data = np.fromfile(path, dtype=np.uint8)
    with _native_stderr() as said:
        image = cv2.imdecode(data, _IMREAD_FLAGS) if data.size else None
        known = image is not None or (data.size > 0 and cv2.haveImageReader(str(path)))
    complaint = "; ".join(line.strip() for line in said[0].splitlines() if line.strip())
    if image is None or image.size == 0:
        # OpenCV knows the format by its signature but cannot decode the rest: a damaged file
        # (a truncated JPEG decodes to nothing from memory, and says nothing), not a stranger
        if complaint or known:
            detail = f" ({complaint})" if complaint else ""
            raise InputError(
                f"{path}: cannot be read as an image, the file is damaged or truncated{detail}; "
                "copy it again or leave it out"
            )
        raise InputError(f"{path}: cannot be read as an image (not a format OpenCV reads?)")
    return image, complaint


def load_image(path):
    """Read one calibration image as 2-D grey.

    Parameters
    ----------
    path : path-like
        Any format OpenCV reads; colour is converted to grey, 16-bit is kept. A JPEG's EXIF
        orientation is ignored (the tracker's frames are read in the sensor's pixel order).

    Returns
    -------
    ndarray of shape (height, width), uint8 or uint16

    Raises
    ------
    tracking.InputError
        No such file, one OpenCV cannot decode, or a damaged one (:func:`read_image`).
    """
    image, complaint = read_image(path)
    if complaint:
        raise InputError(f"{path}: damaged image file ({complaint}); copy it again or leave it out")
    return image


def check_image_size(shape, board, name="image"):
    """Refuse an image too small to show ``board``; ``name`` names it in the message."""
    height, width = shape[:2]
    if board.kind == "chessboard":
        squares = (board.size[0] + 1, board.size[1] + 1)
    else:
        squares = tuple(board.size)
    # either way round: the board may be photographed turned by 90 degrees
    need = sorted(_MIN_SQUARE_PX * n for n in squares)
    have = sorted((width, height))
    if have[0] < need[0] or have[1] < need[1]:
        raise InputError(
            f"{name}: {width}x{height} px is too small for a {board.describe()} (it needs at "
            f"least {need[1]}x{need[0]} px, {_MIN_SQUARE_PX} px a square)"
        )


def _grey8(image):
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        image = cv2.cvtColor(
            image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        )
    if image.ndim != 2:
        raise InputError(f"image: expected a 2-D grey or BGR colour image, got shape {image.shape}")
    if min(image.shape) < 8:
        raise InputError(
            f"image: {image.shape[1]}x{image.shape[0]} px is too small to find a board in "
            "(at least 8 px each way)"
        )
    if image.dtype == np.uint8:
        return np.ascontiguousarray(image)
    if not np.issubdtype(image.dtype, np.number):
        raise InputError(f"image: expected numeric pixels, got dtype {image.dtype}")
    # High-bit-depth frames: stretch robustly so the detector's thresholds see a full range.
    lo, hi = np.percentile(image, [0.5, 99.5])
    if not hi > lo:
        return np.zeros(image.shape, np.uint8)
    scaled = (image.astype(float) - lo) * (255.0 / (hi - lo))
    return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class BoardDetection:
    """Board corners found in one image.

    Attributes
    ----------
    corners : ndarray of shape (N, 2) [px]
        Sub-pixel corner positions.
    ids : ndarray of shape (N,), int
        Corner ids (row of :attr:`BoardSpec.object_points`).
    object_points : ndarray of shape (N, 3) [length]
        The same corners on the board plane.
    marker_ids : ndarray of shape (M,), int
        ChArUco only: ids of the ArUco markers found (empty for a chessboard).
    marker_corners : ndarray of shape (M, 4, 2) [px]
        ChArUco only: their four corners, clockwise.
    """

    corners: np.ndarray
    ids: np.ndarray
    object_points: np.ndarray
    marker_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    marker_corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 2)))

    @property
    def n_corners(self):
        """Number of corners found."""
        return len(self.ids)


def _corner_spacing(corners, size):
    """Smallest distance between neighbouring corners of a whole chessboard grid [px]."""
    grid = corners.reshape(size[1], size[0], 2)
    return float(
        min(
            np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
            np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
        )
    )


def _subpix_half_window(corners, size):
    # cornerSubPix is biased once its window reaches the edges of the neighbouring squares: on
    # OpenCV's left02.jpg (corner spacing 22 px) a half-window of 0.41, 0.46 and 0.50 spacings
    # leaves 0.35, 0.91 and 1.22 px reprojection rms where 0.15-0.35 spacings give 0.17 px.
    # Keep it at a third of the smallest spacing, within 3-11 px (11 is OpenCV's sample's).
    return int(np.clip(np.floor(_corner_spacing(corners, size) / 3), 3, 11))


def largest_subpix_half_window(spacing):
    """Largest ``cornerSubPix`` half-window allowed at a corner spacing of ``spacing`` px.

    Half the spacing, to the nearest pixel. Past it the window takes in the far edges of the
    neighbouring squares and the corner search slides toward the neighbouring corner: on
    OpenCV's photos a half-window of 30 px (1.0-1.4 spacings) gave fx = 423 +- 17 px against
    ~533 at 9.6 px rms, and 0.5 spacings already leaves 1.2 px rms on left02.jpg (see
    ``_subpix_half_window``). Half a spacing is the bound rather than the third the default
    takes because it is what OpenCV's own calibration sample uses on these photos (11 px at
    left02.jpg's 21.8 px), a setting the tests reproduce.
    """
    return int(np.floor(spacing / 2 + 0.5))


class SubpixWindowTooLarge(InputError):
    """An explicit ``cornerSubPix`` half-window larger than an image's corner spacing allows.

    Attributes
    ----------
    half : int
        The half-window given [px].
    spacing : float
        The image's smallest corner spacing [px].
    largest : int
        The largest half-window it allows (:func:`largest_subpix_half_window`) [px].
    """

    def __init__(self, half, spacing):
        self.half, self.spacing = half, spacing
        self.largest = largest_subpix_half_window(spacing)
        super().__init__(
            f"subpix window {half} px: more than half the smallest corner spacing "
            f"({spacing:.1f} px), so the corner search can slide onto the neighbouring corner; "
            f"give at most {self.largest} px, or none (a third of the spacing)"
        )


def detect_board(image, board, camera_matrix=None, distortion=None, subpix_half_window=None):
    """Find the board's corners in one image.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3)
        Grey (any integer or float depth) or BGR colour image.
    board : BoardSpec
        The target.
    camera_matrix, distortion : ndarray, optional
        ChArUco only: a known camera, which lets the detector interpolate corners through an
        approximate board pose rather than local homographies.
    subpix_half_window : int, optional
        Chessboard only: half-size of the ``cornerSubPix`` window [px]; by default a third of
        the smallest corner spacing, within 3-11 px (OpenCV's calibration sample uses 11). A
        window larger than half the spacing (:func:`largest_subpix_half_window`) raises
        :class:`SubpixWindowTooLarge`.

    Returns
    -------
    BoardDetection
        Empty (``n_corners == 0``) when the board is not found; a chessboard is found whole or
        not at all.
    """
    grey = _grey8(image)
    check_image_size(grey.shape, board)
    if board.kind == "chessboard":
        flags = (
            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        )
        found, corners = cv2.findChessboardCorners(grey, board.size, flags=flags)
        if not found or corners is None or len(corners) != board.n_corners:
            return BoardDetection(np.zeros((0, 2)), np.zeros(0, int), np.zeros((0, 3)))
        corners = corners.reshape(-1, 2).astype(np.float32)
        if subpix_half_window is None:
            half = _subpix_half_window(corners, board.size)
        else:
            half = int(subpix_half_window)
            if half < 1:
                raise InputError(f"subpix window: expected a half-size >= 1 px, got {half}")
            spacing = _corner_spacing(corners, board.size)
            if half > largest_subpix_half_window(spacing):
                raise SubpixWindowTooLarge(half, spacing)
        # cornerSubPix asserts an image of 2 * half + 5 px each way; refused here in one line
        # (the spacing bound above keeps an explicit window far below it)
        if 2 * half + 5 > min(grey.shape):
            raise InputError(
                f"subpix window {half} px: cornerSubPix needs an image of at least "
                f"{2 * half + 5} px each way, this one is {grey.shape[1]}x{grey.shape[0]}; "
                f"give at most {(min(grey.shape) - 5) // 2} px"
            )
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
        corners = cv2.cornerSubPix(
            grey, corners.reshape(-1, 1, 2), (half, half), (-1, -1), criteria
        )
        ids = np.arange(board.n_corners)
        return BoardDetection(corners.reshape(-1, 2).astype(float), ids, board.object_points)

    cv_board = board.opencv_board()
    charuco_params = cv2.aruco.CharucoParameters()
    if camera_matrix is not None:
        charuco_params.cameraMatrix = np.asarray(camera_matrix, dtype=float)
        charuco_params.distCoeffs = np.asarray(
            np.zeros(5) if distortion is None else distortion, dtype=float
        )
    detector = cv2.aruco.CharucoDetector(cv_board, charuco_params, cv2.aruco.DetectorParameters())
    ch_corners, ch_ids, m_corners, m_ids = detector.detectBoard(grey)
    marker_ids = np.zeros(0, int) if m_ids is None else np.asarray(m_ids).reshape(-1).astype(int)
    marker_corners = (
        np.zeros((0, 4, 2))
        if m_ids is None
        else np.asarray(m_corners, dtype=float).reshape(-1, 4, 2)
    )
    if ch_ids is None or len(ch_ids) == 0:
        return BoardDetection(
            np.zeros((0, 2)), np.zeros(0, int), np.zeros((0, 3)), marker_ids, marker_corners
        )
    ids = np.asarray(ch_ids).reshape(-1).astype(int)
    corners = np.asarray(ch_corners, dtype=float).reshape(-1, 2)
    return BoardDetection(corners, ids, board.object_points[ids], marker_ids, marker_corners)


def detect_markers(image, dictionary):
    """Find loose ArUco markers.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3)
        Grey or BGR colour image.
    dictionary : str
        Name of an OpenCV predefined dictionary, e.g. ``"DICT_6X6_250"``.

    Returns
    -------
    ids : ndarray of shape (M,), int
    corners : ndarray of shape (M, 4, 2) [px]
        The four corners of each marker, clockwise from its top-left.
    """
    if dictionary not in DICTIONARIES:
        raise InputError(
            f"dictionary: unknown name {dictionary!r}; known: {', '.join(sorted(DICTIONARIES))}"
        )
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(DICTIONARIES[dictionary]), cv2.aruco.DetectorParameters()
    )
    corners, ids, _ = detector.detectMarkers(_grey8(image))
    if ids is None:
        return np.zeros(0, int), np.zeros((0, 4, 2))
    return np.asarray(ids).reshape(-1).astype(int), np.asarray(corners, dtype=float).reshape(
        -1, 4, 2
    )


def _unusable_reason(detection, board):
    """Why a detection cannot take part in calibration, or None when it can."""
    if board.kind == "chessboard":
        return None if detection.n_corners else "no board found"
    if detection.n_corners == 0:
        if len(detection.marker_ids) == 0:
            return f"no {board.dictionary} markers found"
        if np.any(detection.marker_ids < board.size[0] * board.size[1] // 2):
            n = len(detection.marker_ids)
            return f"{n} markers but no ChArUco corners (wrong size or layout?)"
        return f"{len(detection.marker_ids)} markers, none of this board"
    if detection.n_corners < MIN_CHARUCO_CORNERS:
        return f"only {detection.n_corners} ChArUco corners (need {MIN_CHARUCO_CORNERS})"
    if board.opencv_board().checkCharucoCornersCollinear(detection.ids.astype(np.int32)):
        return f"the {detection.n_corners} ChArUco corners found lie on one line"
    return None


def board_pose(detection, camera_matrix, distortion):
    """Pose of a detected board through a known camera, and its reprojection error.

    Parameters
    ----------
    detection : BoardDetection
        At least 4 corners.
    camera_matrix : ndarray of shape (3, 3) [px]
    distortion : ndarray of shape (4,), (5,), ...

    Returns
    -------
    rvec, tvec : ndarray of shape (3,)
        ``x_cam = R(rvec) X_board + tvec`` [rad], [length].
    errors : ndarray of shape (N,)
        Reprojection error of each corner [px].
    """
    if detection.n_corners < 4:
        raise InputError(f"board pose: needs at least 4 corners, got {detection.n_corners}")
    matrix = np.asarray(camera_matrix, dtype=float)
    dist = np.asarray(distortion, dtype=float).reshape(-1)
    ok, rvec, tvec = cv2.solvePnP(detection.object_points, detection.corners, matrix, dist)
    if not ok:
        raise InputError("board pose: solvePnP found no pose")
    ok, rvec, tvec = cv2.solvePnP(
        detection.object_points,
        detection.corners,
        matrix,
        dist,
        rvec,
        tvec,
        True,
        cv2.SOLVEPNP_ITERATIVE,
    )
    proj, _ = cv2.projectPoints(detection.object_points, rvec, tvec, matrix, dist)
    errors = np.linalg.norm(proj.reshape(-1, 2) - detection.corners, axis=1)
    return rvec.reshape(3), tvec.reshape(3), errors
