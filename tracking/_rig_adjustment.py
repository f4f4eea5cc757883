"""Rig calibration, steps 2 and 3: the bundle adjustment's model and its covariance.

:class:`_Model` packs the parameters (camera pose, pivot, zeros, marks, per-frame
registrations, optionally the intrinsics) into one vector and gives the residuals in units of
the detection noise, with their priors; :func:`_covariance` the Gauss-Newton covariance at
the solution; :func:`_solve_angles` the pose of one frame with a given geometry.
"""

import math
from dataclasses import replace

import cv2
import numpy as np
from scipy.optimize import least_squares

from tracking._geometry import (
    body_to_tunnel,
)
from tracking._register import frame_centre
from tracking._rig_intrinsics import _intrinsics_vector, _matrix_and_distortion, _with_intrinsics

#: Fewest model marks found in a frame for it to enter the adjustment.
MIN_MARKS = 3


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
        self.centre = frame_centre(self.cam.width, self.cam.height)  # the registrations'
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
        cov = _inverse(scaled.T @ scaled)
        pix = scaled[:n_pix]
        dof = max(n_pix - float(np.sum((pix @ cov) * pix)), 1.0)
        scaled[:n_pix] = jac[:n_pix] / math.sqrt(float(np.sum(work**2)) / dof)
    return _inverse(scaled.T @ scaled)


#: Smallest eigenvalue of the adjustment's scaled normal matrix, relative to its largest,
#: that still determines a direction. A symmetric eigensolver's eigenvalues are exact to
#: about n eps of the largest, 2e-14 for the ~100 unknowns of a rig: at 1e-12 the
#: direction's variance is still right to 2 %; below, its inverse is rounding noise.
#: (The seed rig's footage, marks' sd their radius: 7e-10; a --mark-sigma of 10 cm: 4e-13.)
DETERMINED = 1e-12


class Undetermined(np.linalg.LinAlgError):
    """A combination of the adjustment's unknowns that the frames and priors do not fix.

    ``loadings``: the unknowns' weights in it (a unit vector, each unknown scaled by the
    square root of its diagonal: comparable across units).
    """

    def __init__(self, loadings):
        super().__init__("the adjustment leaves a combination of its unknowns undetermined")
        self.loadings = loadings


def _inverse(normal):
    """The inverse of a normal matrix, with each unknown scaled to unit diagonal first.

    The unknowns come in unlike units (rad, m, px, the intrinsics' prior components): an
    inverse cut relative to the largest eigenvalue of the unscaled matrix (``pinv``)
    dropped a direction that a loose prior alone pins (``zero_alpha`` and the marks under
    a ``--mark-sigma`` of metres) and gave it zero variance. Scaled, a direction whose
    eigenvalue is under :data:`DETERMINED` of the largest is undetermined: raises
    :class:`Undetermined`, not a variance.
    """
    d = np.sqrt(np.clip(np.diag(normal), 0.0, None))
    d[d == 0] = 1.0
    values, vectors = np.linalg.eigh(normal / np.outer(d, d))
    small = values <= DETERMINED * float(values.max())
    if small.any():
        raise Undetermined(vectors[:, int(np.argmin(values))])
    return (vectors / values) @ vectors.T / np.outer(d, d)
