"""Rig calibration: the virtual camera's pose, the zero angles and the mark geometry.

From wind-off frames of the model held at known incidences ``(alpha, beta)`` (a known-angles
CSV, e.g. synth's ``wind_off/truth.csv``) and a prior rig.toml:

1. **Camera pose from the fiducials.** Spots are found anywhere in a frame
   (:func:`tracking._detect.find_candidates`, :func:`tracking._detect.fit_spots`) and
   identified against the fiducials' projections through the prior pose by the similarity
   (rotation, scale, shift) that brings most of them within a few pixels (pairs of
   fiducial-spot correspondences are tried exhaustively). The identified fiducials are
   measured in every frame; their per-fiducial median (film jitter averages out), un-mirrored
   (``x -> width - 1 - x``), gives the pose by ``cv2.solvePnP`` from the prior pose and
   ``cv2.solvePnPRefineLM``.
2. **Zero angles.** With that pose and the prior marks, ``zero_alpha`` and ``zero_beta`` are
   fitted to the model marks of all the known-angle frames (the zero frame alone would do;
   more frames average the noise).
3. **Bundle adjustment** (``scipy.optimize.least_squares``, soft-L1 loss) over all the frames
   together: the camera pose (6), the pivot (3), the zero readings (2), every model mark in
   B (3 each) and a film-registration similarity per frame (4 each, as the tracker applies).
   Residuals are the registered fiducial and mark detections minus their projections, in
   units of the detection noise (estimated from the residuals and refitted once). Gauges:
   the frames' registrations average to the identity (so the camera is where the fiducials
   say, on average); the marks carry a Gaussian prior about their rig.toml positions (sigma
   ``mark_sigma``, default the mark's radius) -- needed because rotating every mark about
   y_B is exactly a change of ``zero_alpha`` (``Ry(theta) Ry(d) = Ry(theta + d)``), and
   harmless, since such pairs track identically. (The model's distance along the line of
   sight against the pattern's size is only weakly determined, for the same reason
   harmless; docs/calibration.md.) The registrations' mean is held at the identity within
   the sd of a mean of the frames' jitter (measured from their spread), and intrinsics
   given with a covariance are re-estimated with it as their prior.

Standard deviations of the parameters come from the Jacobian at the solution, ``(J^T J)^-1``
with the detections' noise scale re-estimated from their residuals (the priors' sds are
given; :func:`_covariance`). The report gives
per-frame and per-mark RMS residuals [px] before and after, and the known-angle errors of a
pose solved in each frame with the prior and with the calibrated geometry.
"""

import csv
import json
import logging
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from stabfit_common import replace_toml_tables
from tracking._camera import Camera
from tracking._detect import find_candidates, fit_spots
from tracking._errors import InputError
from tracking._geometry import (
    GEOMETRY_HEADER,
    RigGeometry,
    body_to_tunnel,
    geometry_to_toml,
    load_geometry,
)
from tracking._register import fit_registration

logger = logging.getLogger("tracking.calibrate_rig")

#: Fewest known-angle frames with marks found (the zero and two angles on each axis would
#: be the least that separates pivot, zeros and marks; four keeps some redundancy).
MIN_FRAMES = 4
#: Fewest identified fiducials for the camera pose (solvePnP needs four).
MIN_FIDUCIALS = 4
#: Fewest model marks found in a frame for it to enter the adjustment.
MIN_MARKS = 3


# ---------------------------------------------------------------- known angles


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
        Missing file, missing column, a cell that is not a number, a repeated frame, no rows.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: known-angles file not found; give an existing CSV") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the known-angles CSV ({exc})") from None
    # (file line number, text) of every line that is not blank or a comment: an error names
    # the line of the file, comments and blank lines counted
    numbered = [
        (n, ln)
        for n, ln in enumerate(text.splitlines(), start=1)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not numbered:
        raise InputError(f"{path}: no header row; expected columns alpha_rad, beta_rad")
    lines = [ln for _, ln in numbered]
    reader = csv.DictReader(lines)
    columns = [c.strip() for c in (reader.fieldnames or [])]
    reader.fieldnames = columns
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
    for i, row in enumerate(reader):
        where = f"{path} line {numbered[reader.line_num - 1][0]}"
        values = {}
        for axis, (key, factor) in scale.items():
            v = _cell(row, key, where)
            values[axis] = None if v is None else v * factor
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


# ---------------------------------------------------------------- spots and fiducials


def _spots(image, radii, polarity, full_scale):
    """Every spot of the frame that fits a blurred disc, per polarity; (K, 2) centres."""
    out = []
    for sign in sorted(set(polarity.tolist())):
        r = float(np.median(radii[polarity == sign]))
        cand = find_candidates(image, r, sign, full_scale, max_candidates=60)
        if len(cand):
            spots = fit_spots(
                image, cand, np.full(len(cand), r), np.full(len(cand), sign), full_scale
            )
            out.append(spots.centres[spots.ok])
    if not out:
        return np.zeros((0, 2))
    cands = np.vstack(out)
    keep = np.ones(len(cands), bool)
    for i in range(len(cands)):
        if keep[i]:
            keep[i + 1 :][np.linalg.norm(cands[i + 1 :] - cands[i], axis=1) < 1.0] = False
    return cands[keep]


def _similarity(src, dst):
    """Least-squares similarity z -> s z + t (complex form) mapping src onto dst."""
    zs = src[:, 0] + 1j * src[:, 1]
    zd = dst[:, 0] + 1j * dst[:, 1]
    ms, md = zs.mean(), zd.mean()
    den = np.sum(np.abs(zs - ms) ** 2)
    s = np.sum(np.conj(zs - ms) * (zd - md)) / den if den > 0 else 1.0
    return s, md - s * ms


def identify_fiducials_robust(candidates, predicted, gate=3.0, max_rotation=0.2, max_scale=0.2):
    """Assign spots to fiducials under an unknown small similarity of the whole pattern.

    Every similarity defined by two fiducial-spot correspondences (within ``max_rotation``
    [rad] and a scale within ``1 +- max_scale``) is scored by the number of fiducials it
    brings within ``gate`` of a spot (ties: the smaller summed distance); the best one
    assigns each fiducial its nearest spot within the gate, and is refitted to them.

    Parameters
    ----------
    candidates : ndarray of shape (K, 2) [px]
        Spots found in the frame.
    predicted : ndarray of shape (F, 2) [px]
        Fiducial projections through the prior camera pose.
    gate : float [px]

    Returns
    -------
    assigned : ndarray of shape (F, 2) [px]
        The spot of each fiducial (NaN where none).
    """
    f = len(predicted)
    out = np.full((f, 2), np.nan)
    k = len(candidates)
    if k < 2 or f < 2:
        return out
    zp = predicted[:, 0] + 1j * predicted[:, 1]
    zc = candidates[:, 0] + 1j * candidates[:, 1]
    best = (-1, np.inf, None)
    ii, jj = np.triu_indices(f, 1)
    aa, bb = np.nonzero(~np.eye(k, dtype=bool))
    for i, j in zip(ii, jj, strict=True):
        s = (zc[bb] - zc[aa]) / (zp[j] - zp[i])  # (H,)
        ok = (np.abs(np.angle(s)) < max_rotation) & (np.abs(np.abs(s) - 1) < max_scale)
        if not ok.any():
            continue
        s, a = s[ok], aa[ok]
        t = zc[a] - s * zp[i]
        mapped = s[:, None] * zp[None, :] + t[:, None]  # (H, F)
        d = np.abs(mapped[:, :, None] - zc[None, None, :]).min(axis=2)  # (H, F)
        inside = d < gate
        count = inside.sum(axis=1)
        cost = np.where(inside, d, gate).sum(axis=1)
        h = np.lexsort((cost, -count))[0]
        if (count[h], -cost[h]) > (best[0], -best[1]):
            best = (int(count[h]), float(cost[h]), (s[h], t[h]))
    if best[2] is None or best[0] < 2:
        return out
    s, t = best[2]
    for _ in range(2):
        mapped = s * zp + t
        d = np.abs(mapped[:, None] - zc[None, :])
        out[:] = np.nan
        taken = set()
        for fi in np.argsort(d.min(axis=1), kind="stable"):
            c = int(np.argmin(d[fi]))
            if d[fi, c] < gate and c not in taken:
                out[fi] = candidates[c]
                taken.add(c)
        got = np.all(np.isfinite(out), axis=1)
        if got.sum() >= 2:
            s, t = _similarity(predicted[got], out[got])
    return out


def _unmirror(camera, pixels):
    px = np.array(pixels, dtype=float)
    if camera.mirrored:
        px[..., 0] = (camera.width - 1) - px[..., 0]
    return px


def camera_pose_from_fiducials(camera, fiducials_T, pixels):
    """The virtual camera's pose from fiducial detections (solvePnP and solvePnPRefineLM).

    Parameters
    ----------
    camera : Camera
        Intrinsics, mirror flag and the prior pose (the starting point).
    fiducials_T : ndarray of shape (F, 3) [length]
        Fiducial centres in the tunnel frame.
    pixels : ndarray of shape (F, 2) [px]
        Their recorded pixel positions (NaN rows are left out).

    Returns
    -------
    Camera
        ``camera`` with ``rvec`` and ``tvec`` replaced.
    rms : float [px]
        Reprojection RMS of the fiducials.
    """
    ok = np.all(np.isfinite(pixels), axis=1)
    if ok.sum() < MIN_FIDUCIALS:
        raise InputError(
            f"fiducials: {int(ok.sum())} identified, the camera pose needs at least "
            f"{MIN_FIDUCIALS}; check the rig's [[marks.fiducial]] and the frames"
        )
    obj = np.ascontiguousarray(fiducials_T[ok], dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(_unmirror(camera, pixels[ok]), dtype=np.float64).reshape(-1, 1, 2)
    rvec = camera.rvec.reshape(3, 1).copy()
    tvec = camera.tvec.reshape(3, 1).copy()
    found, rvec, tvec = cv2.solvePnP(
        obj, img, camera.matrix, camera.distortion, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE
    )
    if not found:
        raise InputError("fiducials: solvePnP found no camera pose; check the fiducial positions")
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(
        obj, img, camera.matrix, camera.distortion, rvec, tvec, criteria=criteria
    )
    posed = camera.replace(rvec=rvec.ravel(), tvec=tvec.ravel())
    res = posed.project(fiducials_T[ok]) - pixels[ok]
    return posed, float(np.sqrt(np.mean(np.sum(res**2, axis=1))))


# ---------------------------------------------------------------- the adjustment model


class _Model:
    """Parameter vector <-> geometry, and the residuals of the adjustment.

    ``intrinsics_basis`` (9, R): the intrinsics are ``k0 + basis @ u`` with ``u`` ~ N(0, I)
    a priori (the camera file's covariance is ``basis @ basis.T``); R = 0 holds them exact.
    """

    def __init__(
        self, geometry, alpha, beta, marks, fids, mark_prior, mark_sigma, intrinsics_basis=None
    ):
        self.g = geometry
        self.cam = geometry.camera
        self.alpha, self.beta = np.asarray(alpha), np.asarray(beta)
        self.marks, self.fids = marks, fids  # (N, M, 2), (N, F, 2) recorded, NaN missing
        self.n, self.m = marks.shape[:2]
        self.f = fids.shape[1]
        self.fid_T = geometry.fiducials_T
        self.prior = mark_prior  # (M, 3)
        self.mark_sigma = mark_sigma  # (M,)
        self.centre = np.array([(self.cam.width - 1) / 2, (self.cam.height - 1) / 2])
        self.mark_ok = np.all(np.isfinite(marks), axis=2)
        self.fid_ok = np.all(np.isfinite(fids), axis=2)
        self.lever = 0.5 * math.hypot(self.cam.width, self.cam.height)
        self.sigma_px = 0.05
        # sd of the frames' mean registration (px at the lever arm): a tight gauge at first,
        # then the film jitter's sd / sqrt(N) measured from the registrations themselves
        self.gauge_sd = np.full(4, 1e-4)
        self.k0 = _intrinsics_vector(self.cam)
        self.basis = np.zeros((9, 0)) if intrinsics_basis is None else intrinsics_basis
        self.r = self.basis.shape[1]

    # layout: rvec 3, tvec 3, pivot 3, zeros 2, marks 3M, registrations 4N, intrinsics R
    def pack(self, geometry, reg=None):
        cam = geometry.camera
        reg = np.zeros((self.n, 4)) if reg is None else reg
        return np.concatenate(
            [
                cam.rvec,
                cam.tvec,
                geometry.pivot,
                [geometry.zero_alpha, geometry.zero_beta],
                geometry.marks_B.ravel(),
                reg.ravel(),
                np.zeros(self.r),
            ]
        )

    def unpack(self, x):
        m = self.m
        rvec, tvec, pivot = x[0:3], x[3:6], x[6:9]
        za, zb = x[9], x[10]
        marks = x[11 : 11 + 3 * m].reshape(m, 3)
        reg = x[11 + 3 * m : 11 + 3 * m + 4 * self.n].reshape(self.n, 4)
        return rvec, tvec, pivot, za, zb, marks, reg

    def intrinsics(self, x):
        """``fx fy cx cy k1 k2 p1 p2 k3`` of a parameter vector."""
        return self.k0 + self.basis @ x[len(x) - self.r :] if self.r else self.k0

    def camera(self, x):
        rvec, tvec = self.unpack(x)[:2]
        cam = _with_intrinsics(self.cam, self.intrinsics(x)) if self.r else self.cam
        return cam.replace(rvec=np.array(rvec), tvec=np.array(tvec))

    def geometry(self, x):
        _, _, pivot, za, zb, marks, _ = self.unpack(x)
        cam = self.camera(x)
        # the marks keep everything but their position (shape, normal, polarity, radius)
        new_marks = tuple(
            replace(mk, position=p) for mk, p in zip(self.g.model_marks, marks, strict=True)
        )
        return self.g.replace(
            camera=cam, model_marks=new_marks, pivot=pivot, zero_alpha=za, zero_beta=zb
        )

    def _project(self, rvec, tvec, points, k=None):
        cam = self.cam
        if k is None:
            matrix, distortion = cam.matrix, cam.distortion
        else:
            matrix, distortion = _matrix_and_distortion(cam, k)
        img, _ = cv2.projectPoints(points.reshape(-1, 3), rvec, tvec, matrix, distortion)
        img = img.reshape(-1, 2)
        if cam.mirrored:
            img[:, 0] = (cam.width - 1) - img[:, 0]
        return img

    def _register(self, reg, points):
        """Apply per-frame similarities (da, b, tx, ty) to points (N, K, 2)."""
        a = 1.0 + reg[:, 0, None]
        b = reg[:, 1, None]
        rel = points - self.centre
        out = np.empty_like(rel)
        out[..., 0] = a * rel[..., 0] - b * rel[..., 1] + reg[:, 2, None]
        out[..., 1] = b * rel[..., 0] + a * rel[..., 1] + reg[:, 3, None]
        return out + self.centre

    def predicted(self, x):
        """Projected marks (N, M, 2) and fiducials (F, 2) of a parameter vector."""
        rvec, tvec, pivot, za, zb, marks, _ = self.unpack(x)
        rot = body_to_tunnel(self.alpha + za, self.beta + zb, self.g.gimbal_order)  # (N,3,3)
        pts = np.einsum("nij,mj->nmi", rot, marks) + pivot
        k = self.intrinsics(x) if self.r else None
        mk = self._project(rvec, tvec, pts, k).reshape(self.n, self.m, 2)
        fd = self._project(rvec, tvec, self.fid_T, k) if self.f else np.zeros((0, 2))
        return mk, fd

    def pixel_residuals(self, x):
        """Registered detections minus projections: marks (N, M, 2), fiducials (N, F, 2)."""
        reg = self.unpack(x)[6]
        mk, fd = self.predicted(x)
        rm = self._register(reg, np.nan_to_num(self.marks)) - mk
        rf = self._register(reg, np.nan_to_num(self.fids)) - fd[None]
        rm[~self.mark_ok] = 0.0
        rf[~self.fid_ok] = 0.0
        return rm, rf

    def residuals(self, x):
        rm, rf = self.pixel_residuals(x)
        _, _, _, _, _, marks, reg = self.unpack(x)
        prior = ((marks - self.prior) / self.mark_sigma[:, None]).ravel()
        # gauge: the frames' registrations average to the identity (in px at the lever arm)
        # within the jitter's own sd / sqrt(N): the film's mean offset is not known better
        gauge = self.registration_mean(reg) / self.gauge_sd
        return np.concatenate(
            [
                rm[self.mark_ok].ravel() / self.sigma_px,
                rf[self.fid_ok].ravel() / self.sigma_px,
                prior,
                gauge,
                x[len(x) - self.r :] if self.r else np.zeros(0),  # the intrinsics' prior
            ]
        )

    def registration_mean(self, reg):
        """Mean of the frames' registrations, in px at the lever arm, shape (4,)."""
        return reg.mean(axis=0) * np.array([self.lever, self.lever, 1.0, 1.0])

    def jitter_sd_of_mean(self, x):
        """Spread of the frames' registrations / sqrt(N), in px at the lever arm, shape (4,)."""
        reg = self.unpack(x)[6] * np.array([self.lever, self.lever, 1.0, 1.0])
        if self.n < 3:
            return np.full(4, 1e-4)
        return np.maximum(reg.std(axis=0, ddof=1) / math.sqrt(self.n), 1e-4)

    def names(self):
        out = ["rvec[0]", "rvec[1]", "rvec[2]", "tvec[0]", "tvec[1]", "tvec[2]"]
        out += ["pivot[0]", "pivot[1]", "pivot[2]", "zero_alpha", "zero_beta"]
        for mk in self.g.model_marks:
            out += [f"{mk.name}[{k}]" for k in range(3)]
        return out


def _solve_angles(geometry, registered, alpha0, beta0):
    """Least-squares (alpha, beta) of one frame's registered marks (M, 2); NaN rows skipped."""
    ok = np.all(np.isfinite(registered), axis=1)
    if ok.sum() < MIN_MARKS:
        return np.nan, np.nan

    def fun(ab):
        return (geometry.project_marks(ab[0], ab[1])[ok] - registered[ok]).ravel()

    sol = least_squares(fun, [alpha0, beta0], method="lm", xtol=1e-14, ftol=1e-14)
    return float(sol.x[0]), float(sol.x[1])


# ---------------------------------------------------------------- result


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """Outcome of :func:`calibrate_rig`.

    Attributes
    ----------
    geometry : RigGeometry
        The calibrated geometry.
    prior : RigGeometry
        The geometry it started from (intrinsics replaced when a camera file was given).
    frames : ndarray of shape (N,) of int
        Frame numbers used.
    alpha, beta : ndarray of shape (N,) [rad]
        Their known incidences.
    frame_rms_px : ndarray of shape (N,) [px]
        RMS residual of the registered model marks of each frame, after.
    frame_rms_prior_px : ndarray of shape (N,) [px]
        The same through the prior geometry (camera pose from the fiducials).
    mark_rms_px : dict
        Mark name -> RMS residual over the frames, after [px].
    fiducial_rms_px : float
        RMS residual of the registered fiducials, after [px].
    pnp_rms_px : float
        Fiducial reprojection RMS of the solvePnP pose [px].
    angle_error_prior, angle_error : ndarray of shape (N, 2) [rad]
        Pose solved from each frame's marks minus the known (alpha, beta), with the prior
        and with the calibrated geometry (in-sample: these frames were fitted).
    parameters : dict
        Name -> {"prior", "value", "std"} for the camera pose, pivot, zeros and marks
        [rad, length], and the intrinsics ``fx`` ... ``k3`` [px, 1] when they were
        re-estimated.
    sigma_px : float
        Detection noise the residuals were scaled by (estimated from them) [px].
    n_outliers : int
        Detections standardised beyond 5 sigma after the fit (down-weighted by the loss).
    success : bool
    message : str
    cost : float
        Final value of the robust cost.
    """

    geometry: RigGeometry
    prior: RigGeometry
    frames: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    frame_rms_px: np.ndarray
    frame_rms_prior_px: np.ndarray
    mark_rms_px: dict
    fiducial_rms_px: float
    pnp_rms_px: float
    angle_error_prior: np.ndarray
    angle_error: np.ndarray
    parameters: dict
    sigma_px: float
    n_outliers: int
    success: bool
    message: str
    cost: float
    rejected: tuple = field(default=())

    def report(self):
        """A plain-text residual report."""
        d = 180.0 / math.pi

        def rms(x):
            x = x[np.isfinite(x)]
            return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")

        g, p = self.geometry, self.prior
        lines = [
            f"calibrate rig: {len(self.frames)} known-angle frames, "
            f"{'converged' if self.success else 'NOT converged'} ({self.message})",
            f"  camera pose from fiducials (solvePnP): rms {self.pnp_rms_px:.4f} px",
            f"  detection noise sigma {self.sigma_px:.4f} px; outliers (> 5 sigma) "
            f"{self.n_outliers}",
            f"  mark residual rms: prior {rms(self.frame_rms_prior_px):.4f} px -> "
            f"calibrated {rms(self.frame_rms_px):.4f} px; fiducials {self.fiducial_rms_px:.4f} px",
            f"  known-angle error rms [deg] (in-sample): prior alpha "
            f"{rms(self.angle_error_prior[:, 0]) * d:.5f} beta "
            f"{rms(self.angle_error_prior[:, 1]) * d:.5f} -> calibrated alpha "
            f"{rms(self.angle_error[:, 0]) * d:.5f} beta {rms(self.angle_error[:, 1]) * d:.5f}",
            f"  zero_alpha {g.zero_alpha * d:+.5f} deg (prior {p.zero_alpha * d:+.5f}, "
            f"std {self.parameters['zero_alpha']['std'] * d:.5f})",
            f"  zero_beta  {g.zero_beta * d:+.5f} deg (prior {p.zero_beta * d:+.5f}, "
            f"std {self.parameters['zero_beta']['std'] * d:.5f})",
            "  pivot " + _vec(g.pivot) + " (prior " + _vec(p.pivot) + ")",
            "  camera rvec " + _vec(g.camera.rvec) + " (prior " + _vec(p.camera.rvec) + ")",
            "  camera tvec " + _vec(g.camera.tvec) + " (prior " + _vec(p.camera.tvec) + ")",
            "  per mark: rms px, moved by [length] (std of each coordinate)",
        ]
        for mk, mp in zip(g.model_marks, p.model_marks, strict=True):
            stds = [self.parameters[f"{mk.name}[{k}]"]["std"] for k in range(3)]
            lines.append(
                f"    {mk.name:<20s} {self.mark_rms_px[mk.name]:.4f} px  moved "
                f"{np.linalg.norm(mk.position - mp.position):.3g}  (std "
                + ", ".join(f"{s:.2g}" for s in stds)
                + ")"
            )
        lines.append("  per frame: alpha, beta [deg], rms px prior -> calibrated")
        for i, fr in enumerate(self.frames):
            lines.append(
                f"    frame {int(fr):>6d} {self.alpha[i] * d:+8.3f} {self.beta[i] * d:+8.3f}  "
                f"{self.frame_rms_prior_px[i]:.4f} -> {self.frame_rms_px[i]:.4f}"
            )
        for fr, why in self.rejected:
            lines.append(f"    frame {fr}: left out ({why})")
        return "\n".join(lines)

    def to_dict(self):
        """JSON-safe summary (angles in rad, lengths in the rig's unit)."""
        return {
            "schema": "stabfit.calibrate_rig/1",
            "success": bool(self.success),
            "message": self.message,
            "cost": float(self.cost),
            "n_frames": len(self.frames),
            "sigma_px": float(self.sigma_px),
            "n_outliers": int(self.n_outliers),
            "pnp_rms_px": float(self.pnp_rms_px),
            "fiducial_rms_px": float(self.fiducial_rms_px),
            "mark_rms_px": {k: _num(v) for k, v in self.mark_rms_px.items()},
            "frames": [
                {
                    "frame": int(fr),
                    "alpha_rad": float(self.alpha[i]),
                    "beta_rad": float(self.beta[i]),
                    "rms_px": _num(self.frame_rms_px[i]),
                    "rms_prior_px": _num(self.frame_rms_prior_px[i]),
                    "angle_error_rad": [_num(v) for v in self.angle_error[i]],
                    "angle_error_prior_rad": [_num(v) for v in self.angle_error_prior[i]],
                }
                for i, fr in enumerate(self.frames)
            ],
            "rejected": [{"frame": int(fr), "reason": why} for fr, why in self.rejected],
            "parameters": {
                k: {kk: _num(vv) for kk, vv in v.items()} for k, v in self.parameters.items()
            },
            "geometry": self.geometry.to_dict(),
        }


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _vec(v):
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


# ---------------------------------------------------------------- the driver


def _read_frames(source, known, geometry):
    from tracking._sources import open_source
    from tracking._src_base import FrameSource

    owned = not isinstance(source, FrameSource)
    src = open_source(source, frame_rate=geometry.camera.frame_rate) if owned else source
    try:
        cam = geometry.camera
        if (src.width, src.height) != (cam.width, cam.height):
            raise InputError(
                f"{src.path}: frames are {src.width}x{src.height} px but the rig's camera is "
                f"{cam.width}x{cam.height} px; use the rig (or --camera) of these frames"
            )
        if known.frame is None:
            if len(known) > src.n_frames:
                raise InputError(
                    f"{known.path}: {len(known)} rows but {src.path} has {src.n_frames} frames;"
                    " add a frame column"
                )
            indices = np.arange(len(known))
        else:
            lookup = {int(n): i for i, n in enumerate(src.frame_numbers)}
            missing = [int(f) for f in known.frame if int(f) not in lookup]
            if missing:
                raise InputError(
                    f"{known.path}: frame {missing[0]} is not in {src.path} "
                    f"(its frames are {int(src.frame_numbers[0])}..{int(src.frame_numbers[-1])})"
                )
            indices = np.array([lookup[int(f)] for f in known.frame])
        images, numbers, unreadable = [], [], []
        for i in indices:
            frame = src.read(int(i))
            if frame.ok:
                images.append(frame.image)
            else:
                images.append(None)
                unreadable.append((int(frame.number), frame.error or "unreadable frame"))
            numbers.append(int(frame.number))
        full = float(2 ** min(src.bit_depth, 16) - 1)
    finally:
        if owned:
            src.close()
    return images, np.array(numbers), full, unreadable


def calibrate_rig(
    source,
    rig,
    known,
    *,
    camera=None,
    mark_sigma=None,
    fiducial_gate=3.0,
    mark_gate=10.0,
    intrinsics_covariance=None,
):
    """Calibrate the rig geometry from wind-off frames at known incidences.

    Parameters
    ----------
    source : path-like or FrameSource
        The frames (anything :func:`tracking.open_source` opens).
    rig : path-like, dict or RigGeometry
        The prior geometry (camera intrinsics and a rough pose, marks, fiducials, gimbal).
    known : KnownAngles or path-like
        Known incidences of the frames (:func:`load_known_angles`).
    camera : Camera or path-like, optional
        Intrinsics to use instead of the rig's (a ``stabfit calibrate camera`` file: its
        width, height, matrix and distortion). With their uncertainty (the file's
        ``[camera.calibration] covariance``, else its standard deviations) they are
        re-estimated in the adjustment with it as their prior: the written geometry carries
        the adjusted intrinsics, and every reported std includes their uncertainty.
    mark_sigma : float, optional
        Prior standard deviation of each model-mark coordinate about its rig position
        [length]; default the mark's radius.
    fiducial_gate : float
        Largest distance of a fiducial from the similarity-mapped prior projection [px].
    mark_gate : float
        Largest distance of a spot from a mark's predicted position [px].
    intrinsics_covariance : ndarray of shape (9, 9), optional
        Covariance of the intrinsics ``fx fy cx cy k1 k2 p1 p2 k3`` [px, px, px, px, 1, 1,
        1, 1, 1] (default: read from the ``camera`` file; zeros hold the intrinsics exact).

    Returns
    -------
    RigCalibration

    Raises
    ------
    InputError
        Unreadable inputs, too few fiducials or frames with marks, frames of another size.
    """
    geometry = rig if isinstance(rig, RigGeometry) else load_geometry(rig)
    if camera is not None:
        geometry = geometry.replace(camera=_intrinsics(geometry.camera, camera))
        if intrinsics_covariance is None and not isinstance(camera, Camera):
            intrinsics_covariance = _intrinsics_covariance(camera)
    if not isinstance(known, KnownAngles):
        known = load_known_angles(known)
    if len(geometry.fiducials) < MIN_FIDUCIALS:
        raise InputError(
            f"rig: {len(geometry.fiducials)} [[marks.fiducial]] entries; the camera pose needs "
            f"at least {MIN_FIDUCIALS} tunnel fiducials"
        )
    images, numbers, full, rejected = _read_frames(source, known, geometry)
    if all(im is None for im in images):
        raise InputError(f"{source}: none of the {len(images)} known-angle frames can be read")
    cam0 = geometry.camera
    m, f = len(geometry.model_marks), len(geometry.fiducials)
    fid_r = cam0.pixel_radius(geometry.fiducials_T, [mk.radius for mk in geometry.fiducials])
    mk_r = cam0.pixel_radius(
        geometry.mark_positions_T(0.0, 0.0), [mk.radius for mk in geometry.model_marks]
    )
    fid_pol = np.array([1.0 if mk.polarity == "light" else -1.0 for mk in geometry.fiducials])
    mk_pol = np.array([1.0 if mk.polarity == "light" else -1.0 for mk in geometry.model_marks])
    radii = np.concatenate([mk_r, fid_r])
    pol = np.concatenate([mk_pol, fid_pol])

    # 1. fiducials: identify in the first frame where enough are found, measure in all
    nominal = geometry.project_fiducials()
    spots = [None if im is None else _spots(im, radii, pol, full) for im in images]
    ident = None
    for sp in spots:
        if sp is None:
            continue
        assigned = identify_fiducials_robust(sp, nominal, fiducial_gate)
        if np.all(np.isfinite(assigned), axis=1).sum() >= MIN_FIDUCIALS:
            ident = assigned
            break
    if ident is None:
        raise InputError(
            f"{source}: fewer than {MIN_FIDUCIALS} of the rig's {f} fiducials found in any "
            "known-angle frame; check the rig's camera pose and [[marks.fiducial]]"
        )
    fids = np.full((len(images), f, 2), np.nan)
    got = np.all(np.isfinite(ident), axis=1)
    for n, im in enumerate(images):
        if im is None:
            continue
        fs = fit_spots(im, np.where(got[:, None], ident, np.nan), fid_r, fid_pol, full)
        fids[n] = fs.centres
    median = np.full((f, 2), np.nan)
    n_read = sum(im is not None for im in images)
    for k in range(f):
        seen = np.all(np.isfinite(fids[:, k]), axis=1)
        if seen.any():  # the median over frames averages the film jitter out
            median[k] = np.median(fids[seen, k], axis=0)
            # a fixed mark stays put up to the film jitter; a detection elsewhere (a model
            # mark passing the spot of a fiducial that is not on the film) is not it
            far = np.linalg.norm(fids[:, k] - median[k], axis=1) > fiducial_gate
            fids[far, k] = np.nan
        if np.all(np.isfinite(fids[:, k]), axis=1).sum() < 0.5 * n_read:
            fids[:, k] = np.nan  # seen in too few frames to be a tunnel fiducial
            median[k] = np.nan
    camera_pnp, pnp_rms = camera_pose_from_fiducials(cam0, geometry.fiducials_T, median)
    posed = geometry.replace(camera=camera_pnp)
    logger.info("camera pose from %d fiducials: rms %.4f px", int(got.sum()), pnp_rms)

    # 2. model marks at the known angles, registered by the frame's fiducials
    marks = np.full((len(images), m, 2), np.nan)
    nominal = posed.project_fiducials()
    for n, im in enumerate(images):
        if im is None:
            continue
        reg = fit_registration(
            fids[n], nominal, np.tile(np.eye(2) * 1e-4, (f, 1, 1)), cam0.width, cam0.height
        )
        pred = reg.inverse_apply(posed.project_marks(known.alpha[n], known.beta[n]))
        cand = spots[n]
        start = np.full((m, 2), np.nan)
        if len(cand):
            d = np.linalg.norm(pred[:, None, :] - cand[None, :, :], axis=2)
            for j in range(m):
                c = int(np.argmin(d[j]))
                if d[j, c] < mark_gate:
                    start[j] = cand[c]
        start = np.where(np.isfinite(start), start, pred)
        ms = fit_spots(im, start, mk_r, mk_pol, full)
        marks[n] = ms.centres
    usable = np.array(
        [im is not None and np.all(np.isfinite(marks[n]), axis=1).sum() >= MIN_MARKS
         for n, im in enumerate(images)]
    )  # fmt: skip
    for n in np.flatnonzero(~usable):
        if images[n] is not None:
            rejected.append((int(numbers[n]), f"fewer than {MIN_MARKS} model marks found"))
    if usable.sum() < MIN_FRAMES:
        raise InputError(
            f"{source}: model marks found in {int(usable.sum())} known-angle frames, "
            f"calibration needs at least {MIN_FRAMES}; check the frames and the angles CSV"
        )
    if len({(a, b) for a, b in zip(known.alpha[usable], known.beta[usable], strict=True)}) < 3:
        raise InputError(
            f"{known.path}: fewer than 3 distinct (alpha, beta) among the usable frames; "
            "the pivot and the mark geometry need frames at several angles"
        )
    numbers = numbers[usable]
    alpha, beta = known.alpha[usable], known.beta[usable]
    marks, fids = marks[usable], fids[usable]

    sigma_marks = np.array(
        [mk.radius if mark_sigma is None else float(mark_sigma) for mk in geometry.model_marks]
    )
    model = _Model(
        posed, alpha, beta, marks, fids, posed.marks_B.copy(), sigma_marks,
        _intrinsics_basis(intrinsics_covariance),
    )  # fmt: skip
    x_prior = model.pack(posed)

    # 3. zero readings alone, then the whole adjustment (twice: the noise scale is refitted)
    def zero_fun(z):
        x = x_prior.copy()
        x[9:11] = z
        rm, _ = model.pixel_residuals(x)
        return rm[model.mark_ok].ravel()

    z = least_squares(zero_fun, x_prior[9:11], method="lm").x
    x0 = x_prior.copy()
    x0[9:11] = z
    # a dense Jacobian and the exact trust-region solver: some 100 unknowns, and the
    # intrinsics' and the camera's columns are dense anyway; the sparse (lsmr) solver took
    # ten times the iterations and twice the time to a less converged optimum
    sol = None
    for _ in range(2):
        sol = least_squares(
            model.residuals,
            x0,
            tr_solver="exact",
            loss="soft_l1",
            f_scale=_F_SCALE,
            x_scale="jac",
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            max_nfev=2000,
        )
        x0 = sol.x
        rm, rf = model.pixel_residuals(sol.x)
        res = np.concatenate([rm[model.mark_ok].ravel(), rf[model.fid_ok].ravel()])
        mad = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        model.sigma_px = max(mad, 1e-3)
        model.gauge_sd = model.jitter_sd_of_mean(sol.x)
    sol = least_squares(
        model.residuals, x0, tr_solver="exact", loss="soft_l1", f_scale=_F_SCALE,
        x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=2000,
    )  # fmt: skip
    x = sol.x
    calibrated = model.geometry(x)

    # standard deviations from the Jacobian (registrations are nuisance parameters); the
    # intrinsics are parameters with their camera file's prior, so their uncertainty is in
    # the covariance once (not again through an inflated noise scale)
    jac = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    try:
        cov = _covariance(model, jac, sol.fun)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        cov, std = None, np.full(len(x), np.nan)
    names = model.names()
    parameters = {
        name: {"prior": float(x_prior[i]), "value": float(x[i]), "std": float(std[i])}
        for i, name in enumerate(names)
    }
    if model.r:
        from tracking._calibrate import INTRINSICS

        k = model.intrinsics(x)
        u = slice(len(x) - model.r, len(x))
        k_cov = model.basis @ cov[u, u] @ model.basis.T if cov is not None else None
        for j, name in enumerate(INTRINSICS):
            sd = math.sqrt(max(float(k_cov[j, j]), 0.0)) if k_cov is not None else math.nan
            parameters[name] = {"prior": float(model.k0[j]), "value": float(k[j]), "std": sd}

    rm, rf = model.pixel_residuals(x)
    rm_prior, _ = model.pixel_residuals(x_prior)
    d2 = np.where(model.mark_ok, np.sum(rm**2, axis=2), np.nan)
    d2_prior = np.where(model.mark_ok, np.sum(rm_prior**2, axis=2), np.nan)
    frame_rms = np.sqrt(np.nanmean(d2, axis=1))
    frame_rms_prior = np.sqrt(np.nanmean(d2_prior, axis=1))
    mark_rms = {
        mk.name: float(np.sqrt(np.mean(d2[model.mark_ok[:, j], j])))
        if model.mark_ok[:, j].any()
        else float("nan")
        for j, mk in enumerate(geometry.model_marks)
    }
    fid_rms = float(np.sqrt(np.mean(np.sum(rf[model.fid_ok] ** 2, axis=1))))
    res_all = np.concatenate([rm[model.mark_ok].ravel(), rf[model.fid_ok].ravel()])
    n_out = int(np.sum(np.abs(res_all) > 5 * model.sigma_px))

    reg = model.unpack(x)[6]
    registered = model._register(reg, marks)
    err, err_prior = np.full((len(alpha), 2), np.nan), np.full((len(alpha), 2), np.nan)
    reg_prior = np.zeros_like(reg)
    registered_prior = model._register(reg_prior, marks)
    for n in range(len(alpha)):
        a, b = _solve_angles(calibrated, registered[n], alpha[n], beta[n])
        err[n] = (a - alpha[n], b - beta[n])
        a, b = _solve_angles(posed, registered_prior[n], alpha[n], beta[n])
        err_prior[n] = (a - alpha[n], b - beta[n])
    return RigCalibration(
        geometry=calibrated,
        prior=posed.replace(camera=cam0),
        frames=numbers,
        alpha=alpha,
        beta=beta,
        frame_rms_px=frame_rms,
        frame_rms_prior_px=frame_rms_prior,
        mark_rms_px=mark_rms,
        fiducial_rms_px=fid_rms,
        pnp_rms_px=pnp_rms,
        angle_error_prior=err_prior,
        angle_error=err,
        parameters=parameters,
        sigma_px=model.sigma_px,
        n_outliers=n_out,
        success=bool(sol.success),
        message=str(sol.message),
        cost=float(sol.cost),
        rejected=tuple(rejected),
    )


#: Huber-like soft_l1 scale of the adjustment, in units of the detection sigma.
_F_SCALE = 3.0


def _covariance(model, jac, fun):
    """Gauss-Newton covariance of the adjustment, the detection noise re-estimated once.

    ``jac`` is least_squares' robust-scaled Jacobian, ``fun`` the residuals (the detections'
    first, in units of ``model.sigma_px``, then the priors and the gauge). Only the
    detections' scale is re-estimated: ``s^2`` = the sum of their squared working residuals
    (scaled like the Jacobian's rows, ``(1 + (r / f_scale)^2)^-3/4`` for soft_l1, so a
    down-weighted outlier counts as little as it weighs) over their degrees of freedom,
    ``n - trace(H)`` of their rows of the hat matrix. The priors' and the gauge's sds are
    given, not estimated: scaling them by ``s^2`` as well (the textbook ``s^2 (J^T J)^-1``
    over all rows) made the prior-dominated sigmas (``zero_alpha``, the marks) too large
    by ``s`` (1.2-1.4 here, the detections' MAD under their RMS).
    """
    n_pix = 2 * int(model.mark_ok.sum() + model.fid_ok.sum())
    work = (np.asarray(fun) * (1.0 + (np.asarray(fun) / _F_SCALE) ** 2) ** -0.75)[:n_pix]
    scaled = np.array(jac, dtype=float)
    for _ in range(2):  # the hat matrix depends a little on s^2 itself
        cov = np.linalg.pinv(scaled.T @ scaled)
        pix = scaled[:n_pix]
        dof = max(n_pix - float(np.sum((pix @ cov) * pix)), 1.0)
        scaled[:n_pix] = jac[:n_pix] / math.sqrt(float(np.sum(work**2)) / dof)
    return np.linalg.pinv(scaled.T @ scaled)


def _intrinsics_vector(camera):
    """``fx fy cx cy k1 k2 p1 p2 k3`` of a camera (the order of ``calibrate camera``).

    A 4-coefficient distortion has k3 = 0; coefficients past k3 are not among them.
    """
    k = camera.matrix
    dist = np.zeros(5)
    given = np.ravel(camera.distortion)[:5]
    dist[: len(given)] = given
    return np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2], *dist])


def _matrix_and_distortion(camera, v):
    """Camera matrix and distortion with ``fx fy cx cy k1 k2 p1 p2 k3`` from ``v``.

    Any further distortion coefficients of ``camera`` (k4 ...) are kept as they are.
    """
    matrix = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
    given = np.ravel(camera.distortion)
    dist = np.concatenate([np.asarray(v[4:9], dtype=float), given[5:]])
    return matrix, dist


def _with_intrinsics(camera, v):
    matrix, dist = _matrix_and_distortion(camera, v)
    return camera.replace(matrix=matrix, distortion=dist)


def _intrinsics_basis(covariance):
    """``B`` (9, R) with ``B @ B.T`` the intrinsics' covariance, or None when it is zero.

    From the eigenvectors of the covariance: a fixed intrinsic (sd 0) and a direction the
    covariance does not have (``fx`` moving with ``fy`` at a fixed aspect ratio) add no
    parameter; every other one is re-estimated with its camera-file prior.
    """
    if covariance is None:
        return None
    cov = 0.5 * (np.asarray(covariance, float) + np.asarray(covariance, float).T)
    values, vectors = np.linalg.eigh(cov)
    keep = values > 1e-12 * max(float(values.max()), 0.0)
    if not keep.any() or not values.max() > 0:
        return None
    return vectors[:, keep] * np.sqrt(values[keep])


def _intrinsics_covariance(source):
    """Covariance (9, 9) of a camera file's intrinsics, or None when it gives none.

    ``[camera.calibration] covariance`` (written by ``stabfit calibrate camera``), else the
    squares of its ``std_matrix`` / ``std_distortion`` on the diagonal.
    """
    from tracking._calibrate import INTRINSICS

    try:
        table = tomllib.loads(Path(source).read_text(encoding="utf-8"))["camera"]["calibration"]
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    try:
        if table.get("covariance_order") == list(INTRINSICS):
            cov = np.array(table["covariance"], dtype=float)
        else:
            s, sd = np.array(table["std_matrix"], float), np.array(table["std_distortion"], float)
            cov = np.diag(np.concatenate([[s[0, 0], s[1, 1], s[0, 2], s[1, 2]], sd[:5]]) ** 2)
    except (KeyError, TypeError, ValueError, IndexError):
        raise InputError(
            f"{source}: [camera.calibration] covariance or std_matrix/std_distortion are "
            "malformed; give a `stabfit calibrate camera` output"
        ) from None
    if cov.shape != (9, 9) or not np.all(np.isfinite(cov)):
        raise InputError(
            f"{source}: [camera.calibration] covariance must be a finite 9x9 matrix "
            f"({', '.join(INTRINSICS)})"
        )
    return cov


def _intrinsics(camera, source):
    """``camera`` with the intrinsics (size, matrix, distortion) of a camera file or Camera."""
    if isinstance(source, Camera):
        keys = {k: getattr(source, k) for k in ("width", "height", "matrix", "distortion")}
        return camera.replace(**keys)
    path = Path(source)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(
            f"{path}: camera file not found; give a `calibrate camera` output"
        ) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: cannot read the camera file ({exc})") from None
    table = data.get("camera")
    if not isinstance(table, dict):
        raise InputError(f"{path}: no [camera] table; give a `stabfit calibrate camera` output")
    for key in ("width", "height", "matrix", "distortion"):
        if key not in table:
            raise InputError(f"{path}: [camera] has no {key!r}; give a `calibrate camera` output")
    try:
        return camera.replace(**{k: table[k] for k in ("width", "height", "matrix", "distortion")})
    except InputError as exc:
        raise InputError(f"{path}: [{exc}".replace("[camera ", "[camera] ", 1)) from None


# ---------------------------------------------------------------- rig.toml output

_GEOMETRY_TABLES = ("camera", "gimbal", "marks")


def rig_toml_with_geometry(text, geometry, note=()):
    """A rig.toml's text with its geometry tables replaced and every other table kept.

    Parameters
    ----------
    text : str
        The original rig.toml.
    geometry : RigGeometry
        The new geometry (written by :func:`tracking.geometry_to_toml`).
    note : sequence of str
        Comment lines put before the geometry.

    Returns
    -------
    str
        The physics tables (and any others, such as synth's ``[shape]``) with the user's
        comments, the old ``[camera]`` (with ``[camera.calibration]``), ``[gimbal]`` and
        ``[[marks.*]]`` tables replaced by the new geometry.
    """
    out = replace_toml_tables(
        text,
        _GEOMETRY_TABLES,
        geometry_to_toml(geometry),
        drop_comments=("# " + GEOMETRY_HEADER,),
        note=note,
    )
    if load_geometry(tomllib.loads(out)) != geometry:
        raise RuntimeError("rig.toml rewrite does not read back to the calibrated geometry")
    return out


def report_json(calibration):
    """The JSON report of a calibration as text."""
    return json.dumps(calibration.to_dict(), indent=2) + "\n"


__all__ = [
    "KnownAngles",
    "RigCalibration",
    "calibrate_rig",
    "camera_pose_from_fiducials",
    "identify_fiducials_robust",
    "load_known_angles",
    "report_json",
    "rig_toml_with_geometry",
]
