"""Calibration footage through a rig's camera: boards in many poses and wind-off frames.

- Boards: a chessboard and a ChArUco board, each rendered in many poses through the rig's
  virtual camera (its intrinsics and distortion, anti-aliased, by
  ``synth.render_board``) and, for a mirrored rig, flipped left-right as the
  mirror records it; their true poses (board -> virtual camera) are written alongside.
- Wind-off frames: the model held still at known (alpha, beta), rendered exactly as the
  footage of a run (``synth.render``), for the zero angles and the rig's pose.

Board sizes are in the rig's length unit (ft for the seed rig).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from synth._errors import InputError
from synth._motion import motion_from_arrays
from synth._output import render, resolve_defects, resolve_rig

#: The boards of the calibration footage (seed-rig units, ft): a 9 x 6 inner-corner
#: chessboard of 0.05 ft squares, and a 5 x 7 ChArUco board (DICT_6X6_250) of 0.08 ft
#: squares with 0.04 ft markers.
CHESSBOARD = {"kind": "chessboard", "size": (9, 6), "square": 0.05}
CHARUCO = {
    "kind": "charuco",
    "size": (5, 7),
    "square": 0.08,
    "marker": 0.04,
    "dictionary": "DICT_6X6_250",
}

# Pose spreads: a ChArUco board's markers must show their cells at > 2 px, so it fills more
# of the frame and is aimed nearer the centre than a chessboard.
_POSE_OPTIONS = {
    "chessboard": {},
    "charuco": {"max_tilt": 0.5, "fill": (0.6, 0.9), "spread": 0.4},
}

#: Wind-off angles [deg]: zero, each axis alone, and the four diagonals.
WIND_OFF_DEG = (
    [(0.0, 0.0)]
    + [(a, 0.0) for a in (-30.0, -20.0, -10.0, 10.0, 20.0, 30.0)]
    + [(0.0, b) for b in (-30.0, -20.0, -10.0, 10.0, 20.0, 30.0)]
    + [(20.0, 20.0), (20.0, -20.0), (-20.0, 20.0), (-20.0, -20.0)]
)


@dataclass(frozen=True)
class BoardView:
    """One rendered board image and its truth.

    Attributes
    ----------
    image : ndarray of shape (height, width), uint8
        As recorded (flipped left-right when the rig is mirrored).
    rvec, tvec : ndarray of shape (3,)
        Board pose in the virtual camera: ``x_cam = R(rvec) X_board + tvec``.
    """

    image: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray


def _board_spec(spec):
    from tracking import BoardSpec

    if isinstance(spec, BoardSpec):
        return spec
    spec = dict(spec)
    kind = spec.pop("kind")
    if kind == "chessboard":
        return BoardSpec.chessboard(*spec["size"], spec["square"])
    return BoardSpec.charuco(*spec["size"], spec["square"], spec["marker"], spec["dictionary"])


def board_views(camera, board=None, n_views=20, seed=0, blur_px=0.7, noise=1.5):
    """Render a calibration board in many poses through a camera.

    Parameters
    ----------
    camera : tracking Camera
        The rig's (virtual) camera.
    board : dict or tracking._calibrate.BoardSpec, optional
        :data:`CHESSBOARD` (default) or :data:`CHARUCO`, or any board spec.
    n_views : int
        Number of poses (spread over the image, tilted up to 0.6 rad; a ChArUco board up
        to 0.5 rad, filling 60-90 % of the width, nearer the centre).
    seed : int
        Seed of the poses and the noise.
    blur_px, noise : float
        Optical blur [px] and Gaussian noise [grey levels].

    Returns
    -------
    list of BoardView
    """
    from synth._board import calibration_poses, render_board

    if not isinstance(n_views, int) or n_views < 1:
        raise InputError(f"n_views: expected a positive integer, got {n_views!r}")
    spec = _board_spec(CHESSBOARD if board is None else board)
    rng = np.random.default_rng(seed)
    size = (camera.width, camera.height)
    options = _POSE_OPTIONS[spec.kind]
    poses = calibration_poses(spec, camera.matrix, camera.distortion, size, n_views, rng, **options)
    views = []
    for rvec, tvec in poses:
        image = render_board(
            spec, camera.matrix, camera.distortion, rvec, tvec, size,
            blur_px=blur_px, noise=noise, rng=rng,
        )  # fmt: skip
        if camera.mirrored:
            image = np.ascontiguousarray(image[:, ::-1])
        views.append(BoardView(image, np.asarray(rvec, float), np.asarray(tvec, float)))
    return views


def write_calibration_footage(
    out,
    *,
    rig=None,
    n_views=20,
    wind_off_deg=WIND_OFF_DEG,
    seed=0,
    defects="none",
    force=False,
):
    """Write calibration footage for a rig to a folder.

    Layout: ``chessboard/view_NNN.png``, ``charuco/view_NNN.png``, ``board_poses.csv``
    (board, file, rvec, tvec in the virtual camera), ``wind_off/`` (a synth footage folder:
    ``frames/``, ``truth.csv`` with the known angles, ``rig.toml``, ``meta.json``),
    ``rig.toml`` and ``meta.json``.

    Parameters
    ----------
    out : path-like
        Output folder (must not exist unless ``force``).
    rig : path-like, dict or SynthRig, optional
        Default: the seed rig.
    n_views : int
        Poses per board.
    wind_off_deg : sequence of (alpha, beta)
        Wind-off angles [deg].
    seed : int
    defects : str, dict or Defects
        Film defects of the wind-off frames (default none); the model is held still, so
        motion blur, lost and repeated frames are left out whatever is asked.
    force : bool

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    from stabfit_common import atomic_directory, check_writable

    synth_rig = resolve_rig(rig)
    camera = synth_rig.geometry.camera
    angles = np.radians(np.asarray(wind_off_deg, dtype=float).reshape(-1, 2))
    if len(angles) < 2:
        raise InputError("wind_off_deg: give at least two (alpha, beta) pairs")
    out = Path(out)
    check_writable(out, force)
    with atomic_directory(out, force) as tmp:
        rows = ["board,file,rx,ry,rz,tx,ty,tz"]
        boards = {}
        for k, (name, spec) in enumerate((("chessboard", CHESSBOARD), ("charuco", CHARUCO))):
            folder = tmp / name
            folder.mkdir()
            views = board_views(camera, spec, n_views, seed=seed + 1000 * (k + 1))
            for i, view in enumerate(views):
                file = f"{name}/view_{i:03d}.png"
                if not cv2.imwrite(str(tmp / file), view.image):
                    raise OSError(f"{tmp / file}: cannot write the image")
                values = [*view.rvec.tolist(), *view.tvec.tolist()]
                rows.append(",".join([name, file, *(repr(float(v)) for v in values)]))
            boards[name] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in spec.items()}
        (tmp / "board_poses.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
        t = np.arange(len(angles)) / camera.frame_rate
        zero = np.zeros(len(angles))
        motion = motion_from_arrays(t, angles[:, 0], angles[:, 1], zero, zero, "wind-off")
        # the model is held at each angle: no motion blur between the held angles, and every
        # known angle is on film (no lost or repeated frames)
        held = resolve_defects(defects).replace(exposure=0.0, dropped=0.0, duplicated=0.0)
        render(motion, tmp / "wind_off", rig=synth_rig, defects=held, seed=seed)
        (tmp / "rig.toml").write_text(
            synth_rig.to_toml(header=("Rig of this calibration footage.",)), encoding="utf-8"
        )
        meta = {
            "schema": "stabfit.synth.calibration/1",
            "seed": int(seed),
            "rig": synth_rig.source,
            "boards": boards,
            "views_per_board": int(n_views),
            "board_images": "virtual-camera renders, flipped left-right when mirrored",
            "pose_convention": "x_cam = R(rvec) X_board + tvec, virtual camera frame",
            "wind_off_deg": np.degrees(angles).tolist(),
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return out
