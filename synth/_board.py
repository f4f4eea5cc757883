"""Synthetic views of a calibration board through a known camera.

:func:`render_board` draws an anti-aliased view of a chessboard or ChArUco board
(``tracking.BoardSpec``) through a pinhole camera with OpenCV distortion, and
:func:`calibration_poses` proposes a spread of board poses that keep it in view: the
round-trip tests of ``tracking.calibrate_camera`` and synth's calibration footage use them.
Pixel coordinates are ``(x, y) = (column, row)``, origin at the centre of the top-left pixel.
"""

import cv2
import numpy as np

from synth._errors import InputError


def _distort_normalized(x, y, dist):
    k1, k2, p1, p2, k3 = (list(dist) + [0.0] * 5)[:5]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def _undistort_normalized(xd, yd, dist, iterations=40):
    """Invert the k1 k2 p1 p2 k3 model by fixed-point iteration; returns (x, y, residual)."""
    x, y = xd.copy(), yd.copy()
    k1, k2, p1, p2, k3 = (list(dist) + [0.0] * 5)[:5]
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xd - dx) / radial
        y = (yd - dy) / radial
    fx, fy = _distort_normalized(x, y, dist)
    return x, y, np.hypot(fx - xd, fy - yd)


def _square_wave_mean(u, h, period_half):
    """Mean of the square wave +1 on [0, s), -1 on [s, 2s) ... over [u - h, u + h]."""
    s = period_half

    def integral(v):  # a triangle wave: the running integral of the square wave
        m = np.mod(v, 2 * s)
        return np.where(m < s, m, 2 * s - m)

    return (integral(u + h) - integral(u - h)) / (2 * h)


def _interval_mean(u, h, lo, hi):
    """Fraction of [u - h, u + h] inside [lo, hi]."""
    return np.clip(np.minimum(u + h, hi) - np.maximum(u - h, lo), 0, None) / (2 * h)


def render_board(
    board,
    camera_matrix,
    distortion,
    rvec,
    tvec,
    image_size,
    *,
    black=20,
    white=230,
    background=110,
    margin=1.0,
    blur_px=0.0,
    noise=0.0,
    rng=None,
):
    """Render an anti-aliased grey image of a board through a known camera.

    Each pixel is traced back through the distortion model to the board plane and the pattern
    is averaged over the pixel's footprint there, so edges (and hence corners) sit where the
    camera model puts them.

    Parameters
    ----------
    board : BoardSpec
        Chessboard (drawn analytically) or ChArUco (OpenCV's board image, resampled).
    camera_matrix : ndarray of shape (3, 3) [px]
    distortion : ndarray of shape (5,)
        ``k1 k2 p1 p2 k3``.
    rvec, tvec : array_like of shape (3,)
        Board pose, ``x_cam = R(rvec) X_board + tvec`` [rad], [board length unit].
    image_size : tuple of (int, int)
        ``(width, height)`` [px].
    black, white, background : float
        Grey levels of dark squares, the white paper and the scene behind the board.
    margin : float
        White paper around the squares [squares].
    blur_px : float
        Gaussian blur sigma applied after rendering [px] (optics).
    noise : float
        Gaussian noise sigma [grey levels]; needs ``rng``.
    rng : numpy.random.Generator, optional

    Returns
    -------
    ndarray of shape (height, width), uint8
    """
    width, height = int(image_size[0]), int(image_size[1])
    matrix = np.asarray(camera_matrix, dtype=float)
    dist = np.asarray(distortion, dtype=float).reshape(-1)
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    xd = (u - matrix[0, 2] - matrix[0, 1] * (v - matrix[1, 2]) / matrix[1, 1]) / matrix[0, 0]
    yd = (v - matrix[1, 2]) / matrix[1, 1]
    x, y, residual = _undistort_normalized(xd, yd, dist)
    rot, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))
    homography = np.column_stack([rot[:, 0], rot[:, 1], np.asarray(tvec, dtype=float).reshape(3)])
    inverse = np.linalg.inv(homography)
    w = inverse[2, 0] * x + inverse[2, 1] * y + inverse[2, 2]
    bx = (inverse[0, 0] * x + inverse[0, 1] * y + inverse[0, 2]) / w
    by = (inverse[1, 0] * x + inverse[1, 1] * y + inverse[1, 2]) / w
    # Rays that leave the distortion model's invertible region, or hit the plane behind the
    # camera, see the background.
    depth_ok = (rot[2, 0] * bx + rot[2, 1] * by + tvec[2]) > 0
    valid = depth_ok & (residual < 1e-9) & np.isfinite(bx) & np.isfinite(by)
    bx = np.where(valid, bx, -1e6)
    by = np.where(valid, by, -1e6)
    # Pixel footprint on the board: half-widths along the board axes.
    gxu, gxv = np.gradient(bx, axis=1), np.gradient(bx, axis=0)
    gyu, gyv = np.gradient(by, axis=1), np.gradient(by, axis=0)
    tiny = 1e-6 * board.square
    hx = np.clip(0.5 * (np.abs(gxu) + np.abs(gxv)), tiny, board.square)
    hy = np.clip(0.5 * (np.abs(gyu) + np.abs(gyv)), tiny, board.square)
    x0, y0, x1, y1 = board.extent
    pad = margin * board.square
    paper = _interval_mean(bx, hx, x0 - pad, x1 + pad) * _interval_mean(by, hy, y0 - pad, y1 + pad)
    paper = np.where(valid, paper, 0.0)
    squares = _interval_mean(bx, hx, x0, x1) * _interval_mean(by, hy, y0, y1)
    if board.kind == "chessboard":
        # +1 on the dark squares: the square left of and above corner 0 is dark.
        checker = _square_wave_mean(bx + board.square, hx, board.square) * _square_wave_mean(
            by + board.square, hy, board.square
        )
        pattern = 0.5 * (white + black) + 0.5 * (white - black) * -checker
        pattern = squares * pattern + (1 - squares) * white
    else:
        pattern = _charuco_pattern(board, bx, by, hx, hy, black, white)
    image = paper * pattern + (1 - paper) * background
    if blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_px)
    if noise > 0:
        if rng is None:
            raise InputError("render_board: noise needs a numpy.random.Generator rng")
        image = image + rng.normal(0.0, noise, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _charuco_pattern(board, bx, by, hx, hy, black, white):
    # The squares are drawn analytically, exactly as for a chessboard, so the corners are where
    # the camera model puts them; the markers, well inside the white squares, are sampled from
    # OpenCV's own board picture, pre-blurred to the median pixel footprint against aliasing.
    s = board.square
    x0, y0, x1, y1 = board.extent
    checker = _square_wave_mean(bx + s, hx, s) * _square_wave_mean(by + s, hy, s)
    pattern = 0.5 * (white + black) - 0.5 * (white - black) * checker
    on_board = (bx >= x0) & (bx <= x1) & (by >= y0) & (by <= y1)
    if np.any(on_board):
        footprint = float(np.median(0.5 * (hx[on_board] + hy[on_board])))
        cells = board.aruco_dictionary().markerSize + 2
        # Whole texels per square, so OpenCV's picture has its squares exactly on the grid.
        per_square = max(8.0 * cells * s / board.marker, s / footprint)
        per_square = int(np.ceil(min(per_square, 4000.0 / max(board.size))))
        size = (board.size[0] * per_square, board.size[1] * per_square)
        texture = board.opencv_board().generateImage(size, marginSize=0, borderBits=1)
        texture = black + (white - black) * (texture.astype(np.float32) / 255.0)
        sigma = footprint * per_square / s / 1.5
        if sigma > 0.5:
            texture = cv2.GaussianBlur(texture, (0, 0), sigma)
        scale = per_square / s
        sampled = cv2.remap(
            texture,
            (bx * scale - 0.5).astype(np.float32),
            (by * scale - 0.5).astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=white,
        )
        # Marker zone: a marker plus a third of its white surround, inside a white square.
        reach = 0.5 * board.marker + (s - board.marker) / 6
        in_zone = (np.abs(np.mod(bx, s) - 0.5 * s) < reach) & (
            np.abs(np.mod(by, s) - 0.5 * s) < reach
        )
        white_square = (np.floor(bx / s) + np.floor(by / s)) % 2 == 1
        pattern = np.where(in_zone & white_square & on_board, sampled, pattern)
    squares = _interval_mean(bx, hx, x0, x1) * _interval_mean(by, hy, y0, y1)
    return squares * pattern + (1 - squares) * white


def calibration_poses(
    board,
    camera_matrix,
    distortion,
    image_size,
    n,
    rng,
    *,
    max_tilt=0.6,
    fill=(0.3, 0.6),
    spread=1.0,
):
    """Board poses that keep the whole board (with a one-square margin) in view.

    Tilts are spread over ``[-max_tilt, max_tilt]`` about both board axes and the roll over a
    full turn. Pose ``k`` aims the board's centre at cell ``k mod 9`` of a 3 x 3 grid over the
    image (cells in a random order, jittered), so a set of poses reaches the corners, where
    distortion is largest; the board (with its margin) spans a random fraction ``fill`` of the
    image width, less when it must shrink to fit.

    Parameters
    ----------
    board : BoardSpec
    camera_matrix : ndarray of shape (3, 3) [px]
    distortion : ndarray of shape (5,)
    image_size : tuple of (int, int)
        ``(width, height)`` [px].
    n : int
        Number of poses.
    rng : numpy.random.Generator
    max_tilt : float
        Largest tilt of the board about its own axes [rad].
    fill : tuple of (float, float)
        Range of the board's width over the image width (before shrinking to fit).
    spread : float
        Scales the aim points' offsets from the image centre: 1 spans the 3 x 3 grid, 0 aims
        every view at the centre (for a board too big to sit near a corner).

    Returns
    -------
    list of (rvec, tvec)
        Each an ndarray of shape (3,): ``x_cam = R(rvec) X_board + tvec``.
    """
    matrix = np.asarray(camera_matrix, dtype=float)
    dist = np.asarray(distortion, dtype=float).reshape(-1)
    width, height = image_size
    x0, y0, x1, y1 = board.extent
    pad = board.square
    outline = np.array(
        [[x, y, 0.0] for x in np.linspace(x0 - pad, x1 + pad, 9) for y in (y0 - pad, y1 + pad)]
        + [[x, y, 0.0] for y in np.linspace(y0 - pad, y1 + pad, 9) for x in (x0 - pad, x1 + pad)]
    )
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    board_width = x1 - x0 + 2 * pad
    cells = [(i, j) for i in range(3) for j in range(3)]
    order = rng.permutation(9)
    poses = []
    for k in range(int(n)):
        i, j = cells[order[k % 9]]
        span = rng.uniform(*fill)
        for _ in range(400):
            target = np.array(
                [
                    (0.5 + spread * (0.32 * (i - 1) + rng.uniform(-0.08, 0.08))) * width,
                    (0.5 + spread * (0.32 * (j - 1) + rng.uniform(-0.08, 0.08))) * height,
                ]
            )
            ray = cv2.undistortPoints(target.reshape(1, 1, 2), matrix, dist).reshape(2)
            tilt = rng.uniform(-max_tilt, max_tilt, 2)
            roll = rng.uniform(-np.pi, np.pi)
            rot = (
                cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]
                @ cv2.Rodrigues(np.array([tilt[0], 0.0, 0.0]))[0]
                @ cv2.Rodrigues(np.array([0.0, tilt[1], 0.0]))[0]
            )
            depth = matrix[0, 0] * board_width / (span * width)
            tvec = np.array([ray[0], ray[1], 1.0]) * depth - rot @ centre
            rvec = cv2.Rodrigues(rot)[0].reshape(3)
            if np.all((outline @ rot.T + tvec)[:, 2] > 0):
                proj = cv2.projectPoints(outline, rvec, tvec, matrix, dist)[0].reshape(-1, 2)
                inside = (proj > 2) & (proj < np.array([width, height]) - 3)
                if np.all(inside):
                    poses.append((rvec, tvec))
                    break
            span *= 0.98  # shrink until it fits
        else:
            raise InputError(
                "calibration_poses: could not fit the board in view; use a smaller board"
            )
    return poses
