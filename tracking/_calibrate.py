"""Camera intrinsics from photos of a chessboard or ChArUco board (OpenCV 5.x).

The pipeline is ``board -> detect_board(image) -> calibrate_points(...) -> CameraCalibration``;
:func:`calibrate_camera` chains them for a list of images. Detection uses OpenCV's
chessboard detector refined by ``cornerSubPix``, or its ChArUco board detector. The fit is
``cv2.calibrateCamera`` (OpenCV's pinhole model with ``k1 k2 p1 p2 k3``); ``k3`` is
kept only when the data demand it (BIC), images whose reprojection error is far above the
others are dropped and the fit repeated, and every dropped image keeps its reason.

Synthetic views of a board (for round trips and calibration footage) are synth's:
:func:`synth.render_board` and :func:`synth.calibration_poses`.

Pixel coordinates are ``(x, y) = (column, row)`` with the origin at the centre of the top-left
pixel (OpenCV's convention, docs/rig.md). Board lengths are in whatever unit the caller uses
(the rig's length unit); intrinsics do not depend on it.

Boards are :mod:`tracking._calibration_board`; finding them in a photo and the pose of a
board, :mod:`tracking._board_detect`; this module is the fit and its result.
"""

import dataclasses
import hashlib
import logging
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stabfit_common import toml_document, toml_table
from tracking._board_detect import (
    SubpixWindowTooLarge,
    _unusable_reason,
    check_image_size,
    detect_board,
    largest_subpix_half_window,
    read_image,
)
from tracking._calibration_board import BoardSpec
from tracking._errors import InputError

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class ViewResult:
    """One image that took part in the final fit.

    Attributes
    ----------
    name : str
        File name (or ``image[i]``).
    rms_px : float
        Root-mean-square reprojection error of its corners [px].
    n_points : int
        Corners used.
    rvec, tvec : ndarray of shape (3,)
        Board pose: ``x_cam = R(rvec) X_board + tvec`` [rad], [length].
    """

    name: str
    rms_px: float
    n_points: int
    rvec: np.ndarray
    tvec: np.ndarray


@dataclass(frozen=True)
class RejectedImage:
    """An image left out of the fit, with the reason."""

    name: str
    reason: str


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """Result of a camera-intrinsics calibration.

    Attributes
    ----------
    image_size : tuple of (int, int)
        ``(width, height)`` [px].
    matrix : ndarray of shape (3, 3)
        OpenCV camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    distortion : ndarray of shape (5,)
        ``k1 k2 p1 p2 k3``.
    std_matrix : ndarray of shape (3, 3)
        Standard deviation of each entry of ``matrix`` [px]; 0 where an entry is fixed.
        With a fixed aspect ratio ``std fx = aspect * std fy`` (the two move together).
    std_distortion : ndarray of shape (5,)
        Standard deviation of each distortion coefficient; 0 for a fixed one.
    rms_px : float
        Reprojection error over every corner of the images kept, ``sqrt(mean |e|^2)`` [px]
        (OpenCV's ``avg_reprojection_error``).
    mean_error_px : float
        Mean length of the reprojection error vectors [px].
    views : tuple of ViewResult
        Images used in the final fit, in input order.
    rejected : tuple of RejectedImage
        Images left out (no board, too few corners, outlier), in input order.
    board : BoardSpec or None
        The target, when known.
    fixed : tuple of str
        Parameters held fixed: any of ``aspect_ratio``, ``tangential``, ``k3``.
    k3_delta_bic : float or None
        ``BIC(k3 free) - BIC(k3 fixed)`` of the final images when ``k3`` was chosen
        automatically (negative: the data demand ``k3``); None otherwise.
    mirrored : bool
        Whether the images were flipped left-right before detection (a mirrored rig's virtual
        camera, docs/rig.md).
    covariance : ndarray of shape (9, 9) or None
        Covariance of ``fx fy cx cy k1 k2 p1 p2 k3`` (:data:`INTRINSICS`), 0 rows for fixed
        parameters; what ``calibrate rig --camera`` carries into the rig's sigmas.
    """

    image_size: tuple
    matrix: np.ndarray
    distortion: np.ndarray
    std_matrix: np.ndarray
    std_distortion: np.ndarray
    rms_px: float
    mean_error_px: float
    views: tuple
    rejected: tuple
    board: BoardSpec | None
    fixed: tuple
    k3_delta_bic: float | None = None
    mirrored: bool = False
    covariance: np.ndarray | None = None

    @property
    def n_images(self):
        """Images used in the final fit."""
        return len(self.views)

    def report(self):
        """Plain-text summary, several lines."""
        k, s = self.matrix, self.std_matrix
        lines = [
            f"camera {self.image_size[0]}x{self.image_size[1]} px from {self.n_images} of "
            f"{self.n_images + len(self.rejected)} images"
            + (f" ({self.board.describe()})" if self.board else ""),
            f"  fx = {k[0, 0]:.3f} +- {s[0, 0]:.3f} px   fy = {k[1, 1]:.3f} +- {s[1, 1]:.3f} px",
            f"  cx = {k[0, 2]:.3f} +- {s[0, 2]:.3f} px   cy = {k[1, 2]:.3f} +- {s[1, 2]:.3f} px",
            "  k1 k2 p1 p2 k3 = "
            + "  ".join(
                f"{v:.6g} +- {e:.2g}"
                for v, e in zip(self.distortion, self.std_distortion, strict=True)
            ),
            f"  fixed: {', '.join(self.fixed) or 'nothing'}"
            + (
                f" (k3: delta BIC {self.k3_delta_bic:+.1f})"
                if self.k3_delta_bic is not None
                else ""
            ),
            f"  reprojection error: rms {self.rms_px:.4f} px, mean {self.mean_error_px:.4f} px",
        ]
        lines += [f"  {v.name}: rms {v.rms_px:.4f} px, {v.n_points} corners" for v in self.views]
        lines += [f"  {r.name}: rejected, {r.reason}" for r in self.rejected]
        return "\n".join(lines)

    def to_dict(self):
        """JSON-safe dictionary: the ``[camera]`` keys plus ``calibration``."""
        calibration = {}
        if self.board is not None:
            calibration.update(self.board.to_dict())
        calibration.update(
            rms_px=float(self.rms_px),
            mean_error_px=float(self.mean_error_px),
            images_used=self.n_images,
            images_rejected=len(self.rejected),
            fixed=list(self.fixed),
        )
        if self.k3_delta_bic is not None:
            calibration["k3_delta_bic"] = float(self.k3_delta_bic)
        calibration.update(
            std_matrix=self.std_matrix.tolist(),
            std_distortion=self.std_distortion.tolist(),
        )
        if self.covariance is not None and np.all(np.isfinite(self.covariance)):
            calibration.update(
                covariance_order=list(INTRINSICS), covariance=self.covariance.tolist()
            )
        calibration.update(
            images_mirrored=bool(self.mirrored),
            opencv=cv2.__version__,
            images=[{"file": v.name, "rms_px": v.rms_px, "points": v.n_points} for v in self.views],
            rejected=[{"file": r.name, "reason": r.reason} for r in self.rejected],
        )
        return {
            "width": int(self.image_size[0]),
            "height": int(self.image_size[1]),
            "matrix": self.matrix.tolist(),
            "distortion": self.distortion.tolist(),
            "calibration": calibration,
        }

    def to_toml(self):
        """The ``[camera]`` table of docs/rig.md plus a ``[camera.calibration]`` sub-table.

        Only the intrinsic keys are written; ``frame_rate``, ``mirrored``, ``rvec`` and
        ``tvec`` belong to the rig and come from ``stabfit calibrate rig``.
        """
        d = self.to_dict()
        cal = d.pop("calibration")
        images, rejected = cal.pop("images"), cal.pop("rejected")
        header = [
            f"Camera intrinsics from `stabfit calibrate camera` (OpenCV {cv2.__version__}), "
            f"{self.n_images} of {self.n_images + len(self.rejected)} images.",
            "Copy the [camera] keys into rig.toml; frame_rate, mirrored, rvec and tvec come "
            "from the rig",
            "(`stabfit calibrate rig`). Pixel (x, y) = (column, row), origin at the centre of "
            "the top-left pixel.",
        ]
        unknown = [k for k in ("std_matrix", "std_distortion") if not np.all(np.isfinite(cal[k]))]
        for key in unknown:
            del cal[key]  # TOML holds no inf: an unknown sigma is left out, and said so
        if unknown:
            header.append(f"{' and '.join(unknown)} left out: these views do not pin them.")
        tables = [("camera", toml_table(d)), ("camera.calibration", toml_table(cal))]
        for table, rows in (("images", images), ("rejected", rejected)):
            if rows:
                tables.append((f"camera.calibration.{table}", [toml_table(r) for r in rows]))
        return toml_document(tables, header)


def _fit(object_points, image_points, image_size, flags):
    """One calibrateCamera run; returns a dict or raises InputError."""
    matrix0 = np.eye(3)  # fx/fy = 1 is the aspect ratio kept by CALIB_FIX_ASPECT_RATIO
    try:
        rms, matrix, dist, rvecs, tvecs = cv2.calibrateCamera(
            [p.astype(np.float32) for p in object_points],
            [p.astype(np.float32).reshape(-1, 1, 2) for p in image_points],
            tuple(int(n) for n in image_size),
            matrix0,
            np.zeros(5),
            flags=flags,
            criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12),
        )
    except cv2.error as exc:
        message = str(exc).strip().splitlines()[-1].strip()
        raise InputError(
            f"calibration failed ({message}); the views may be too few or too alike"
        ) from None
    dist = np.asarray(dist, dtype=float).reshape(-1)[:5]
    rvecs = [np.asarray(r, dtype=float).reshape(3) for r in rvecs]
    tvecs = [np.asarray(t, dtype=float).reshape(3) for t in tvecs]
    errors = []
    for obj, img, rvec, tvec in zip(object_points, image_points, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(obj.astype(float), rvec, tvec, matrix, dist)
        errors.append(np.linalg.norm(proj.reshape(-1, 2) - img.reshape(-1, 2), axis=1))
    if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(dist))):
        raise InputError("calibration failed: non-finite intrinsics; the views may be too alike")
    return {
        "rms": float(rms),
        "matrix": np.asarray(matrix, dtype=float),
        "dist": dist,
        "rvecs": rvecs,
        "tvecs": tvecs,
        "errors": errors,
    }


#: Order of the intrinsics in :attr:`CameraCalibration.covariance`.
INTRINSICS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def _intrinsic_std(fit, object_points, flags):
    """Standard deviations of ``fx fy cx cy k1 k2 p1 p2 k3`` (0 where fixed)."""
    cov = _intrinsic_covariance(fit, object_points, flags)
    with np.errstate(invalid="ignore"):
        return dict(zip(INTRINSICS, np.sqrt(np.diag(cov)), strict=True))


def _intrinsic_covariance(fit, object_points, flags):
    """Covariance (9, 9) of ``fx fy cx cy k1 k2 p1 p2 k3`` (0 rows where fixed, inf if unknown).

    From the Gauss-Newton information of the whole problem (intrinsics and every view's pose),
    the poses eliminated by a Schur complement and the residual variance estimated from the
    fit. OpenCV's own ``stdDeviationsIntrinsics`` come from its damped normal matrix and are
    far too small for a parameter the data barely touch (``k3`` behind a long lens).
    """
    matrix, dist = fit["matrix"], fit["dist"]
    aspect = matrix[0, 0] / matrix[1, 1]
    # Columns of projectPoints' Jacobian: rvec 0-2, tvec 3-5, fx fy 6-7, cx cy 8-9, dist 10-14.
    if not flags & cv2.CALIB_FIX_ASPECT_RATIO:
        free = ["fx", "fy", "cx", "cy", "k1", "k2"]
    else:
        free = ["fy", "cx", "cy", "k1", "k2"]
    if not flags & cv2.CALIB_ZERO_TANGENT_DIST:
        free += ["p1", "p2"]
    if not flags & cv2.CALIB_FIX_K3:
        free.append("k3")
    column = {"fx": 6, "fy": 7, "cx": 8, "cy": 9, "k1": 10, "k2": 11, "p1": 12, "p2": 13, "k3": 14}
    n_int = len(free)
    schur = np.zeros((n_int, n_int))
    ssr, n_res = 0.0, 0
    for obj, rvec, tvec, err in zip(
        object_points, fit["rvecs"], fit["tvecs"], fit["errors"], strict=True
    ):
        _, jac = cv2.projectPoints(obj.astype(float), rvec, tvec, matrix, dist)
        j_int = jac[:, [column[name] for name in free]]
        if flags & cv2.CALIB_FIX_ASPECT_RATIO:
            j_int[:, 0] = aspect * jac[:, column["fx"]] + jac[:, column["fy"]]
        j_ext = jac[:, :6]
        w = j_int.T @ j_ext
        schur += j_int.T @ j_int - w @ np.linalg.solve(j_ext.T @ j_ext, w.T)
        ssr += float(np.sum(err**2))
        n_res += 2 * len(err)
    dof = n_res - n_int - 6 * len(object_points)
    sigma2 = ssr / max(dof, 1)
    scale = np.sqrt(np.diag(schur))
    with np.errstate(divide="ignore", invalid="ignore"):
        normalised = schur / np.outer(scale, scale)
        try:
            cov = np.linalg.inv(normalised) / np.outer(scale, scale) * sigma2
            var = np.diag(cov)
        except np.linalg.LinAlgError:
            var = np.full(n_int, np.inf)
    ok = np.isfinite(var) & (var >= 0)
    if not ok.all():
        cov = np.diag(np.where(ok, var, np.inf))
    # the free intrinsics' block in the full list; a fixed aspect ratio moves fx with fy
    index = [INTRINSICS.index(name) for name in free]
    full = np.zeros((len(INTRINSICS), len(INTRINSICS)))
    full[np.ix_(index, index)] = cov
    if flags & cv2.CALIB_FIX_ASPECT_RATIO:
        full[0, :] = aspect * full[1, :]
        full[:, 0] = aspect * full[:, 1]
    return full


def _bic(fit, n_params):
    residuals = np.concatenate(fit["errors"])
    n = 2 * len(residuals)  # x and y residual per corner
    ssr = float(np.sum(residuals**2))
    return n * np.log(ssr / n) + n_params * np.log(n)


def _fit_k3(object_points, image_points, image_size, flags, k3):
    """Fit with k3 free, fixed, or chosen by BIC; returns (fit, k3_fixed, delta_bic)."""
    if k3 == "free":
        return _fit(object_points, image_points, image_size, flags), False, None
    fixed = _fit(object_points, image_points, image_size, flags | cv2.CALIB_FIX_K3)
    if k3 == "fixed":
        return fixed, True, None
    try:
        free = _fit(object_points, image_points, image_size, flags)
    except InputError:
        return fixed, True, None
    # A long lens leaves k3 ill-conditioned: it barely lowers the residual but soaks up
    # variance (and extrapolates wildly past the imaged field), so keep it only when the BIC
    # says the data need it. The parameter count differs by one; the rest cancels.
    delta = _bic(free, 1) - _bic(fixed, 0)
    return (free, False, delta) if delta < 0 else (fixed, True, delta)


def calibrate_points(
    object_points,
    image_points,
    image_size,
    *,
    names=None,
    board=None,
    fix_aspect_ratio=False,
    zero_tangent=False,
    k3="auto",
    outlier_factor=3.0,
    outlier_floor_px=1.5,
    min_images=4,
    rejected=(),
    mirrored=False,
):
    """Calibrate from corner correspondences already found.

    Parameters
    ----------
    object_points : sequence of ndarray of shape (N_i, 3)
        Board-plane corner positions of each view [length], ``z = 0``.
    image_points : sequence of ndarray of shape (N_i, 2)
        Their image positions [px].
    image_size : tuple of (int, int)
        ``(width, height)`` [px].
    names : sequence of str, optional
        View names for reports (default ``image[i]``).
    board : BoardSpec, optional
        Recorded in the result.
    fix_aspect_ratio : bool
        Hold ``fx / fy = 1`` (OpenCV's ``CALIB_FIX_ASPECT_RATIO``).
    zero_tangent : bool
        Hold ``p1 = p2 = 0``.
    k3 : {"auto", "free", "fixed"}
        ``auto`` keeps ``k3`` only when it lowers the BIC (a long lens leaves it
        ill-conditioned); ``fixed`` holds ``k3 = 0``.
    outlier_factor, outlier_floor_px : float
        A view whose RMS error exceeds both ``outlier_factor`` times the median view RMS and
        ``outlier_floor_px`` [px] is dropped and the fit repeated, worst first
        (``outlier_factor=np.inf`` keeps every view).
    min_images : int
        Fewest views the final fit may use.
    rejected : sequence of RejectedImage
        Views already left out (by detection), carried into the result.
    mirrored : bool
        Recorded in the result (the caller flipped the images).

    Returns
    -------
    CameraCalibration
    """
    if k3 not in ("auto", "free", "fixed"):
        raise InputError(f"k3: expected 'auto', 'free' or 'fixed', got {k3!r}")
    if not outlier_factor > 1:  # np.inf turns rejection off
        raise InputError(f"outlier factor: expected a number > 1, got {outlier_factor!r}")
    if not (np.isfinite(outlier_floor_px) and outlier_floor_px >= 0):
        raise InputError(f"outlier floor: expected a number >= 0 px, got {outlier_floor_px!r}")
    if int(min_images) < 2:
        raise InputError(f"min images: expected at least 2, got {min_images!r}")
    min_images = int(min_images)
    object_points = [np.asarray(p, dtype=float).reshape(-1, 3) for p in object_points]
    image_points = [np.asarray(p, dtype=float).reshape(-1, 2) for p in image_points]
    if len(object_points) != len(image_points):
        raise InputError("calibration: object_points and image_points differ in length")
    names = [f"image[{i}]" for i in range(len(image_points))] if names is None else list(names)
    rejected = list(rejected)
    if len(image_points) < min_images:
        detail = "; ".join(f"{r.name}: {r.reason}" for r in rejected[:5])
        more = f" (and {len(rejected) - 5} more)" if len(rejected) > 5 else ""
        raise InputError(
            f"too few usable images: {len(image_points)} of "
            f"{len(image_points) + len(rejected)} (need {min_images})"
            + (f"; {detail}{more}" if detail else "")
        )

    flags = 0
    fixed = []
    if fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
        fixed.append("aspect_ratio")
    if zero_tangent:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
        fixed.append("tangential")

    keep = list(range(len(image_points)))
    dropped = {}
    while True:
        fit, k3_fixed, delta_bic = _fit_k3(
            [object_points[i] for i in keep], [image_points[i] for i in keep], image_size, flags, k3
        )
        view_rms = np.array([np.sqrt(np.mean(e**2)) for e in fit["errors"]])
        median = float(np.median(view_rms))
        worst = int(np.argmax(view_rms))
        if view_rms[worst] <= max(outlier_factor * median, outlier_floor_px):
            break
        name = names[keep[worst]]
        if len(keep) <= min_images:
            raise InputError(
                f"{name}: reprojection rms {view_rms[worst]:.2f} px is an outlier "
                f"(> {outlier_factor:g} x median {median:.2f} px) but dropping it leaves "
                f"{len(keep) - 1} images (need {min_images}); add images or lower --min-images"
            )
        dropped[keep[worst]] = (
            f"outlier: reprojection rms {view_rms[worst]:.2f} px > {outlier_factor:g} x median "
            f"{median:.2f} px"
        )
        logger.info("dropping %s: %s", name, dropped[keep[worst]])
        del keep[worst]

    matrix = fit["matrix"]
    flags_used = flags | (cv2.CALIB_FIX_K3 if k3_fixed else 0)
    covariance = _intrinsic_covariance(fit, [object_points[i] for i in keep], flags_used)
    std = dict(zip(INTRINSICS, np.sqrt(np.diag(covariance)), strict=True))
    std_matrix = np.zeros((3, 3))
    std_matrix[0, 0], std_matrix[1, 1] = std["fx"], std["fy"]
    std_matrix[0, 2], std_matrix[1, 2] = std["cx"], std["cy"]
    std_distortion = np.array([std[n] for n in ("k1", "k2", "p1", "p2", "k3")])
    if k3_fixed:
        fixed.append("k3")

    focal_rel = std_matrix[1, 1] / matrix[1, 1]
    if not np.isfinite(focal_rel) or focal_rel > 0.05:
        raise InputError(
            f"calibration: the focal length is not determined by these {len(keep)} views "
            f"(std {100 * focal_rel:.0f} %); add views with the board tilted 20-45 degrees"
        )

    all_errors = np.concatenate(fit["errors"])
    views = tuple(
        ViewResult(
            names[i],
            float(np.sqrt(np.mean(e**2))),
            len(e),
            fit["rvecs"][j],
            fit["tvecs"][j],
        )
        for j, (i, e) in enumerate(zip(keep, fit["errors"], strict=True))
    )
    rejected += [RejectedImage(names[i], reason) for i, reason in sorted(dropped.items())]
    return CameraCalibration(
        image_size=(int(image_size[0]), int(image_size[1])),
        matrix=matrix,
        distortion=fit["dist"],
        std_matrix=std_matrix,
        std_distortion=std_distortion,
        rms_px=float(np.sqrt(np.mean(all_errors**2))),
        mean_error_px=float(np.mean(all_errors)),
        views=views,
        rejected=tuple(rejected),
        board=board,
        fixed=tuple(fixed),
        k3_delta_bic=None if delta_bic is None else float(delta_bic),
        mirrored=bool(mirrored),
        covariance=covariance,
    )


#: What a decoder says of a file whose data end early (libjpeg's "Premature end of JPEG
#: file", "Corrupt JPEG data: premature end of data segment"; libpng's "Read Error"): its
#: missing part is filled with grey. Its other warnings (bytes between markers, which some
#: cameras write) leave the pixels whole.
_DAMAGED = re.compile(r"premature end|read error|truncat", re.IGNORECASE)

# Why a repeated view is refused, in every message that refuses one: the fit would count its
# corners twice, as if they were independent measurements, and every standard deviation would
# come out too small by sqrt 2.
_TWICE = "a view counted twice makes every sigma too small by sqrt 2; give each image once"


def _refuse_repeated_files(images, names):
    """Refuse an image file given twice: by one path, two spellings or two identical copies."""
    by_inode, by_digest = {}, {}
    for name, image in zip(names, images, strict=True):
        if not isinstance(image, str | Path):
            continue
        path = Path(image)
        if not path.is_file():
            continue  # read_image says so, in order
        stat = path.stat()
        # (device, inode) is the file itself: the same path twice, a "./" or "../" spelling, a
        # symbolic or a hard link all land on it
        key = (stat.st_dev, stat.st_ino)
        if key in by_inode:
            other = by_inode[key]
            how = "given twice" if name == other else f"the same file as {other}"
            raise InputError(f"{name}: {how}; {_TWICE}")
        by_inode[key] = name
        digest = hashlib.sha256()
        with path.open("rb") as f:
            for chunk in iter(lambda f=f: f.read(1 << 20), b""):
                digest.update(chunk)
        digest = digest.digest()
        if digest in by_digest:
            raise InputError(
                f"{name}: the same contents as {by_digest[digest]} (identical bytes); {_TWICE}"
            )
        by_digest[digest] = name


def calibrate_camera(
    images, board, *, names=None, mirrored=False, subpix_half_window=None, **options
):
    """Detect the board in each image and calibrate the camera.

    Parameters
    ----------
    images : sequence of path-like or ndarray
        Calibration images, all the same size: file paths (read with
        :func:`~tracking._board_detect.read_image`, which ignores a JPEG's EXIF orientation as
        the tracker does) or arrays of shape (H, W) or (H, W, 3). A file given twice (by any
        path, or as two copies of the same bytes) and an image with the same pixels as one
        already used are refused: counted twice, every sigma would be too small by sqrt 2. A
        damaged file (the decoder complained, e.g. a truncated JPEG) is rejected with the
        decoder's words.
    board : BoardSpec
        The target.
    names : sequence of str, optional
        Image names for reports (default: the file names given, or ``image[i]``).
    mirrored : bool
        Flip each image left-right before detection, so that the intrinsics describe a
        mirrored rig's virtual camera (docs/rig.md); flipping gives the virtual camera whether
        the photos were taken directly or through the mirror.
    subpix_half_window : int, optional
        Passed to :func:`detect_board`. One larger than half the corner spacing of any image
        is refused, naming the largest every image allows.
    **options
        Passed to :func:`calibrate_points` (``fix_aspect_ratio``, ``zero_tangent``, ``k3``,
        ``outlier_factor``, ``outlier_floor_px``, ``min_images``).

    Returns
    -------
    CameraCalibration
    """
    if not isinstance(board, BoardSpec):
        raise InputError(f"board: expected a BoardSpec, got {type(board).__name__}")
    images = list(images)
    if not images:
        raise InputError("calibrate: no images given")
    if names is None:
        names = [
            str(im) if isinstance(im, str | Path) else f"image[{i}]" for i, im in enumerate(images)
        ]
    names = [str(n) for n in names]
    if len(names) != len(images):
        raise InputError(f"calibrate: {len(names)} names for {len(images)} images")
    _refuse_repeated_files(images, names)  # before the slow part
    size = None
    first = None
    object_points, image_points, used, rejected = [], [], [], []
    pixels_of = {}  # digest of each used view's pixels -> its name
    too_large = []  # (spacing, name) of each image the given subpix window is too large for
    n_found = 0
    for name, image in zip(names, images, strict=True):
        complaint = ""
        if isinstance(image, str | Path):
            image, complaint = read_image(image)
        image = np.asarray(image)
        if image.ndim not in (2, 3):
            raise InputError(
                f"{name}: expected a 2-D grey or colour image, got shape {image.shape}"
            )
        if _DAMAGED.search(complaint):
            # decoded, but the data ended early: a truncated JPEG's missing rows are filled
            # with grey, and its corners are not the photo's
            logger.info("%s: damaged (%s)", name, complaint)
            rejected.append(RejectedImage(name, f"damaged file ({complaint})"))
            continue
        if complaint:  # e.g. "extraneous bytes before marker": some cameras write them
            logger.info("%s: the decoder said: %s", name, complaint)
        check_image_size(image.shape, board, name)
        this = (image.shape[1], image.shape[0])
        if size is None:
            size, first = this, name
        elif this != size:
            raise InputError(
                f"{name}: image size {this[0]}x{this[1]} differs from {first} "
                f"({size[0]}x{size[1]}); calibrate one camera at one resolution"
            )
        if mirrored:
            image = image[:, ::-1]
        try:
            detection = detect_board(image, board, subpix_half_window=subpix_half_window)
        except SubpixWindowTooLarge as exc:
            # go on: the message names the largest window every image allows, in one run
            too_large.append((exc.spacing, name))
            n_found += 1
            continue
        reason = _unusable_reason(detection, board)
        if reason is not None:
            logger.info("%s: %s", name, reason)
            rejected.append(RejectedImage(name, reason))
            continue
        n_found += 1
        digest = hashlib.sha256(
            f"{image.shape} {image.dtype}".encode() + np.ascontiguousarray(image).tobytes()
        ).digest()
        if digest in pixels_of:
            raise InputError(f"{name}: the same pixels as {pixels_of[digest]}; {_TWICE}")
        pixels_of[digest] = name
        logger.info("%s: %d corners", name, detection.n_corners)
        object_points.append(detection.object_points)
        image_points.append(detection.corners)
        used.append(name)
    if too_large:
        spacing, name = min(too_large)
        raise InputError(
            f"--subpix-window {int(subpix_half_window)}: more than half the corner spacing in "
            f"{len(too_large)} of the {n_found} images with the board (smallest {spacing:.1f} "
            f"px, in {name}), so the corner search can slide onto the neighbouring corner; "
            f"give at most {largest_subpix_half_window(spacing)}, or leave it out (a third of "
            "each image's spacing)"
        )
    if not used:
        hint = (
            "COLSxROWS counts inner corners, e.g. 9x6 for a 10x7-square board"
            if board.kind == "chessboard"
            else "check SXxSY (squares), the dictionary and --legacy-pattern"
        )
        first_reasons = sorted({r.reason for r in rejected})
        raise InputError(
            f"no board found in any of the {len(images)} images ({board.describe()}: "
            f"{'; '.join(first_reasons[:2])}); {hint}"
        )
    calibration = calibrate_points(
        object_points,
        image_points,
        size,
        names=used,
        board=board,
        rejected=rejected,
        mirrored=mirrored,
        **options,
    )
    order = {name: n for n, name in enumerate(names)}
    rejected = tuple(sorted(calibration.rejected, key=lambda r: order[r.name]))
    return dataclasses.replace(calibration, rejected=rejected)
