"""Overlays: frames annotated with what the tracker saw and concluded.

Each overlay is the recorded frame (grey, contrast-stretched to 8 bits) with

- a green circle (radius ~ the mark) at every detected model mark that entered the pose, an
  orange one at a detected mark the pose left out as an outlier, and a cyan one at every
  detected fiducial;
- a red cross at every model mark reprojected from the solved (alpha, beta) through the
  camera and the frame's registration, so a cross off its circle is a bad fit;
- a text line with the frame number, alpha and beta [deg] with their sigmas, and the
  quality flag.
"""

import cv2
import numpy as np

from tracking._register import Registration, identity

_GREEN, _CYAN, _RED, _YELLOW = (60, 220, 60), (230, 200, 40), (40, 40, 255), (40, 220, 255)
_ORANGE = (0, 140, 255)
_SHIFT = 4
_SCALE = 1 << _SHIFT


def _to_bgr(image):
    img = np.asarray(image)
    if img.dtype != np.uint8:
        lo, hi = np.percentile(img, (0.5, 99.5))
        img = np.clip((img.astype(float) - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255)
        img = img.astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def _circle(img, centre, radius, colour):
    c = tuple(int(round(v * _SCALE)) for v in centre)
    cv2.circle(img, c, int(round(radius * _SCALE)), colour, 1, cv2.LINE_AA, _SHIFT)


def _cross(img, centre, size, colour):
    x, y = centre
    for dx, dy in ((size, 0), (0, size)):
        p0 = (int(round((x - dx) * _SCALE)), int(round((y - dy) * _SCALE)))
        p1 = (int(round((x + dx) * _SCALE)), int(round((y + dy) * _SCALE)))
        cv2.line(img, p0, p1, colour, 1, cv2.LINE_AA, _SHIFT)


def draw_overlay(image, geometry, result, row, scale=2):
    """One annotated frame.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        The recorded frame.
    geometry : RigGeometry
    result : TrackResult
    row : int
        Row of ``result`` that belongs to ``image``.
    scale : int
        Enlargement of the output (the marks are a few pixels across).

    Returns
    -------
    ndarray of shape (scale H, scale W, 3), uint8
        BGR image.
    """
    big = cv2.resize(_to_bgr(image), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

    # pixel centres: recorded (x, y) is at scale * (x + 0.5) - 0.5 in the enlarged image
    def up(p):
        return scale * (np.asarray(p, dtype=float) + 0.5) - 0.5

    cam = geometry.camera
    mark_r = cam.pixel_radius(
        geometry.mark_positions_T(0.0, 0.0), [m.radius for m in geometry.model_marks]
    )
    for k, c in enumerate(result.marks[row]):
        if np.all(np.isfinite(c)):
            colour = _GREEN if result.used[row, k] or not result.tracked[row] else _ORANGE
            _circle(big, up(c), scale * mark_r[k] + 2, colour)
    if len(geometry.fiducials):
        fid_r = cam.pixel_radius(geometry.fiducials_T, [m.radius for m in geometry.fiducials])
        for k, c in enumerate(result.fiducials[row]):
            if np.all(np.isfinite(c)):
                _circle(big, up(c), scale * fid_r[k] + 2, _CYAN)
    alpha, beta = result.alpha[row], result.beta[row]
    if np.isfinite(alpha) and np.isfinite(beta):
        base = identity(cam.width, cam.height)
        reg = Registration(result.registration[row], np.zeros((4, 4)), base.centre, 1, np.nan)
        recorded = reg.inverse_apply(geometry.project_marks(alpha, beta))
        for c in recorded:
            _cross(big, up(c), 2.5 * scale, _RED)
        text = (
            f"frame {int(result.frame[row])}  alpha {np.degrees(alpha):+.4f}"
            f" +- {np.degrees(result.sigma_alpha[row]):.4f} deg  beta {np.degrees(beta):+.4f}"
            f" +- {np.degrees(result.sigma_beta[row]):.4f} deg  [{result.quality[row]}]"
        )
    else:
        text = f"frame {int(result.frame[row])}  no angles  [{result.quality[row]}]"
    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    cv2.rectangle(big, (0, 0), (w + 16, h + 16), (0, 0, 0), -1)
    cv2.putText(big, text, (8, h + 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _YELLOW, 1, cv2.LINE_AA)
    return big


def write_overlays(source, geometry, result, rows, folder, scale=2):
    """Write annotated PNGs of chosen rows into a folder.

    Parameters
    ----------
    source : FrameSource
        The source the result was tracked from (frames are read again).
    geometry : RigGeometry
    result : TrackResult
    rows : iterable of int
        Rows of ``result`` (source index - first tracked index).
    folder : pathlib.Path
        An existing folder; files are named ``overlay_<frame number>.png``.
    scale : int

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    written = []
    for row in rows:
        frame = source.read(int(result.index[row]))
        if frame.ok:
            img = draw_overlay(frame.image, geometry, result, row, scale)
        else:
            blank = np.zeros((geometry.camera.height, geometry.camera.width), np.uint8)
            img = draw_overlay(blank, geometry, result, row, scale)
        path = folder / f"overlay_{int(result.frame[row]):06d}.png"
        if not cv2.imwrite(str(path), img):
            raise OSError(f"{path}: cannot write the overlay image")
        written.append(path)
    return written
