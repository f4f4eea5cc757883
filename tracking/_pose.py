"""Pose: alpha and beta of a frame from its identified marks, through the camera model.

The model marks, carried by the gimbal at incidence ``(alpha, beta)``, project through the
rig's (virtual, mirrored, distorted) camera to ``P(alpha, beta)`` (``RigGeometry.
project_marks``). Gauss-Newton minimises the generalised reprojection error

    chi^2 = r^T C^-1 r,    r = m - P(alpha, beta),

of the registered detections ``m`` with their full covariance ``C`` (spot-fit scatter plus
the registration's uncertainty). The angles' covariance is ``(J^T C^-1 J)^-1`` with ``J`` the
pose Jacobian: the centroid scatter propagated through the geometry. A mark whose
standardised residual is far off (a detection on the wrong spot, a mark half hidden) is
dropped and the pose solved again.

:func:`angle_crb` is the Cramer-Rao bound of the angles for a stated pixel-noise model: the
best any unbiased tracker can do from the marks' pixels.
"""

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.special import erfc

from stabfit_common import key_caches


@dataclass(frozen=True, eq=False)
class Pose:
    """A solved pose.

    Attributes
    ----------
    alpha, beta : float [rad]
    cov : ndarray of shape (2, 2) [rad^2]
        Covariance of (alpha, beta).
    chi2 : float
        ``r^T C^-1 r`` at the solution.
    dof : int
        Degrees of freedom ``2 n_marks - 2``.
    used : ndarray of shape (M,) of bool
        Marks that entered the final solution.
    residuals : ndarray of shape (M, 2) [px]
        Detection minus reprojection (NaN for unused marks).
    success : bool
    message : str
    """

    alpha: float
    beta: float
    cov: np.ndarray
    chi2: float
    dof: int
    used: np.ndarray
    residuals: np.ndarray
    success: bool
    message: str

    @property
    def sigma(self):
        """Standard deviations (sigma_alpha, sigma_beta) [rad]."""
        return np.sqrt(np.diag(self.cov))


@numba.njit(cache=True)
def _gn_kernel(
    marks_b,
    idx,
    target,
    chol,
    rc,
    tc,
    intr,
    dist,
    mirror_w,
    pivot,
    za,
    zb,
    alpha,
    beta,
    max_iter,
    tol,
    info,
    r,
):
    """Gauss-Newton on (alpha, beta) with OpenCV's pinhole + (k1 k2 p1 p2 k3 k4 k5 k6) model.

    ``intr`` = (fx, fy, cx, cy); ``mirror_w`` = width - 1 for a mirrored camera, else -1.
    ``chol``: the lower Cholesky factor ``L`` of the residuals' covariance ``C = L L^T``;
    ``L^-1`` whitens (forward substitution). Fills ``info`` (2x2, whitened J^T J) and ``r``
    (residuals) of the last evaluation; returns (alpha, beta, converged, chi2), chi2 the
    whitened residuals' sum of squares ``r^T C^-1 r`` of that evaluation.
    """
    n = idx.shape[0]
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    k1, k2, p1, p2 = dist[0], dist[1], dist[2], dist[3]
    k3, k4, k5, k6 = dist[4], dist[5], dist[6], dist[7]
    jac = np.empty((2 * n, 2))
    jw = np.empty((2 * n, 2))
    rw = np.empty(2 * n)
    rot = np.empty((3, 3, 3))
    for _ in range(max_iter):
        theta = alpha + za
        psi = -(beta + zb)
        ct, st = math.cos(theta), math.sin(theta)
        cp, sp = math.cos(psi), math.sin(psi)
        # R_TB = Rz(psi) Ry(theta), d R / d alpha, d R / d beta (= -d R / d psi)
        rot[0, 0, 0], rot[0, 0, 1], rot[0, 0, 2] = cp * ct, -sp, cp * st
        rot[0, 1, 0], rot[0, 1, 1], rot[0, 1, 2] = sp * ct, cp, sp * st
        rot[0, 2, 0], rot[0, 2, 1], rot[0, 2, 2] = -st, 0.0, ct
        rot[1, 0, 0], rot[1, 0, 1], rot[1, 0, 2] = -cp * st, 0.0, cp * ct
        rot[1, 1, 0], rot[1, 1, 1], rot[1, 1, 2] = -sp * st, 0.0, sp * ct
        rot[1, 2, 0], rot[1, 2, 1], rot[1, 2, 2] = -ct, 0.0, -st
        rot[2, 0, 0], rot[2, 0, 1], rot[2, 0, 2] = sp * ct, cp, sp * st
        rot[2, 1, 0], rot[2, 1, 1], rot[2, 1, 2] = -cp * ct, sp, -cp * st
        rot[2, 2, 0], rot[2, 2, 1], rot[2, 2, 2] = 0.0, 0.0, 0.0
        for q in range(n):
            pb = marks_b[idx[q]]
            xc = np.empty((3, 3))  # rows: camera-frame point, its d/d alpha, d/d beta
            for k in range(3):
                v0 = rot[k, 0, 0] * pb[0] + rot[k, 0, 1] * pb[1] + rot[k, 0, 2] * pb[2]
                v1 = rot[k, 1, 0] * pb[0] + rot[k, 1, 1] * pb[1] + rot[k, 1, 2] * pb[2]
                v2 = rot[k, 2, 0] * pb[0] + rot[k, 2, 1] * pb[1] + rot[k, 2, 2] * pb[2]
                if k == 0:
                    v0 += pivot[0]
                    v1 += pivot[1]
                    v2 += pivot[2]
                for i in range(3):
                    xc[k, i] = rc[i, 0] * v0 + rc[i, 1] * v1 + rc[i, 2] * v2
                    if k == 0:
                        xc[k, i] += tc[i]
            z = xc[0, 2]
            x = xc[0, 0] / z
            y = xc[0, 1] / z
            r2 = x * x + y * y
            num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
            radial = num / den
            d_num = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            d_den = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
            d_rad = (d_num * den - num * d_den) / (den * den)  # d radial / d r^2
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            dxd_dx = radial + 2.0 * x * x * d_rad + 2.0 * p1 * y + 6.0 * p2 * x
            dxd_dy = 2.0 * x * y * d_rad + 2.0 * p1 * x + 2.0 * p2 * y
            dyd_dx = 2.0 * x * y * d_rad + 2.0 * p1 * x + 2.0 * p2 * y
            dyd_dy = radial + 2.0 * y * y * d_rad + 6.0 * p1 * y + 2.0 * p2 * x
            u = fx * xd + cx
            v = fy * yd + cy
            sign = 1.0
            if mirror_w >= 0.0:
                u = mirror_w - u
                sign = -1.0
            r[2 * q] = target[2 * q] - u
            r[2 * q + 1] = target[2 * q + 1] - v
            for k in range(2):
                dz = xc[k + 1, 2]
                dx = (xc[k + 1, 0] - x * dz) / z
                dy = (xc[k + 1, 1] - y * dz) / z
                jac[2 * q, k] = sign * fx * (dxd_dx * dx + dxd_dy * dy)
                jac[2 * q + 1, k] = fy * (dyd_dx * dx + dyd_dy * dy)
        m2 = 2 * n
        for i in range(m2):  # jw = L^-1 jac, rw = L^-1 r
            a0 = jac[i, 0]
            a1 = jac[i, 1]
            b0 = r[i]
            for j in range(i):
                a0 -= chol[i, j] * jw[j, 0]
                a1 -= chol[i, j] * jw[j, 1]
                b0 -= chol[i, j] * rw[j]
            jw[i, 0] = a0 / chol[i, i]
            jw[i, 1] = a1 / chol[i, i]
            rw[i] = b0 / chol[i, i]
        i00 = 0.0
        i01 = 0.0
        i11 = 0.0
        g0 = 0.0
        g1 = 0.0
        chi2 = 0.0
        for i in range(m2):
            i00 += jw[i, 0] * jw[i, 0]
            i01 += jw[i, 0] * jw[i, 1]
            i11 += jw[i, 1] * jw[i, 1]
            g0 += jw[i, 0] * rw[i]
            g1 += jw[i, 1] * rw[i]
            chi2 += rw[i] * rw[i]
        info[0, 0], info[0, 1], info[1, 0], info[1, 1] = i00, i01, i01, i11
        det = i00 * i11 - i01 * i01
        if not det > 0.0:
            return alpha, beta, False, chi2
        d_alpha = (i11 * g0 - i01 * g1) / det
        d_beta = (i00 * g1 - i01 * g0) / det
        alpha += d_alpha
        beta += d_beta
        if abs(d_alpha) < tol and abs(d_beta) < tol:
            return alpha, beta, True, chi2
    return alpha, beta, False, chi2


class MarkProjector:
    """``RigGeometry.project_marks(alpha, beta, jacobian=True)``, faster for one pose.

    The per-frame pose needs the marks' pixels and their derivatives a few times a frame;
    the general (vectorised) rotation code of the geometry costs more than the projection
    itself for one pose, so the gimbal rotation of the "yaw-pitch" order is evaluated here
    with scalars. The result equals the geometry's (checked in the tests); other gimbal
    orders use the geometry directly.

    Parameters
    ----------
    geometry : RigGeometry
    """

    def __init__(self, geometry):
        self.geometry = geometry
        self._fast = geometry.gimbal_order == "yaw-pitch"
        self._marks = np.ascontiguousarray(geometry.marks_B, dtype=float)
        self._pivot = np.ascontiguousarray(geometry.pivot, dtype=float)
        cam = geometry.camera
        k = cam.matrix
        # the compiled Gauss-Newton covers OpenCV's model up to the rational k4..k6 terms
        # (cv2.projectPoints ignores the skew k[0, 1] too); thin-prism and tilt terms go the
        # general way
        self.compiled = self._fast and len(cam.distortion) <= 8
        self._every = None  # pixels(): every mark, a zero target, unit weights (first call)
        if self.compiled:
            self._rc = np.ascontiguousarray(cam.rotation, dtype=float)
            self._tc = np.ascontiguousarray(cam.tvec, dtype=float)
            self._intr = np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2]])
            self._dist = np.zeros(8)
            self._dist[: len(cam.distortion)] = cam.distortion
            self._mirror_w = float(cam.width - 1) if cam.mirrored else -1.0

    def pixels(self, alpha, beta):
        """Pixels (M, 2) [px] of the marks (``RigGeometry.project_marks``; the tracker's windows).

        Compiled: one evaluation of the Gauss-Newton kernel against a zero target with unit
        weights, whose residuals are the pixels negated (exactly), instead of a kernel of
        its own (~1.5 s of cold compile); equal to the geometry's to rounding.
        """
        if not self.compiled:
            return self.geometry.project_marks(alpha, beta)
        g = self.geometry
        m = len(self._marks)
        if self._every is None:
            self._every = np.arange(m)
            self._zeros = np.zeros(2 * m)
            self._unit = np.eye(2 * m)
        r = np.empty(2 * m)
        _gn_kernel(
            self._marks, self._every, self._zeros, self._unit, self._rc, self._tc,
            self._intr, self._dist, self._mirror_w, self._pivot, float(g.zero_alpha),
            float(g.zero_beta), float(alpha), float(beta), 1, 0.0, np.empty((2, 2)), r,
        )  # fmt: skip
        return -r.reshape(m, 2)

    def __call__(self, alpha, beta):
        """Pixels (M, 2) [px] and derivatives (M, 2, 2) [px/rad] of the marks."""
        g = self.geometry
        if not self._fast:
            return g.project_marks(alpha, beta, jacobian=True)
        theta = alpha + g.zero_alpha
        psi = -(beta + g.zero_beta)
        ct, st = math.cos(theta), math.sin(theta)
        cp, sp = math.cos(psi), math.sin(psi)
        # R_TB = Rz(psi) Ry(theta) and its derivatives by theta and by psi
        # rows: R_TB = Rz(psi) Ry(theta), d R / d theta, -d R / d psi (= d R / d beta)
        mats = np.array(
            [
                [[cp * ct, -sp, cp * st], [sp * ct, cp, sp * st], [-st, 0.0, ct]],
                [[-cp * st, 0.0, cp * ct], [-sp * st, 0.0, sp * ct], [-ct, 0.0, -st]],
                [[sp * ct, cp, sp * st], [-cp * ct, sp, -cp * st], [0.0, 0.0, 0.0]],
            ]
        )
        moved = self._marks @ mats.reshape(9, 3).T  # (M, 9): R p, dR/dalpha p, dR/dbeta p
        pts = moved[:, :3] + self._pivot
        pix, d_points, _ = g.camera.project_with_jacobian(pts)
        d_x = moved[:, 3:].reshape(-1, 2, 3).transpose(0, 2, 1)  # (M, 3, 2)
        return pix, d_points @ d_x


def _gauss_newton(project, marks, chol, used, alpha, beta, max_iter, tol):
    """Iterate on the used marks; returns (alpha, beta, info, r, chi2, converged).

    ``chol``: the lower Cholesky factor of the used marks' covariance.
    """
    if project.compiled:
        g = project.geometry
        idx = used.nonzero()[0]
        target = np.ascontiguousarray(marks[idx].reshape(-1))
        info = np.empty((2, 2))
        r = np.empty(2 * len(idx))
        alpha, beta, converged, chi2 = _gn_kernel(
            project._marks,
            idx,
            target,
            chol,
            project._rc,
            project._tc,
            project._intr,
            project._dist,
            project._mirror_w,
            project._pivot,
            float(g.zero_alpha),
            float(g.zero_beta),
            float(alpha),
            float(beta),
            int(max_iter),
            float(tol),
            info,
            r,
        )
        if not converged:
            return alpha, beta, None, r, chi2, False
        return alpha, beta, info, r, chi2, True
    weight_root = np.linalg.inv(chol)  # whitening: W^(1/2) with C^-1 = W^T W
    every = bool(used.all())
    idx = np.flatnonzero(used)
    target = (marks if every else marks[idx]).reshape(-1)
    converged = False
    info = None
    r = None
    for _ in range(max_iter):
        pix, jac = project(alpha, beta)
        if not every:
            pix, jac = pix[idx], jac[idx]
        r = target - pix.reshape(-1)
        jw = weight_root @ jac.reshape(-1, 2)
        rw = weight_root @ r
        info = jw.T @ jw
        g = jw.T @ rw
        det = info[0, 0] * info[1, 1] - info[0, 1] * info[1, 0]
        if not det > 0:
            return alpha, beta, None, r, np.nan, False
        d_alpha = (info[1, 1] * g[0] - info[0, 1] * g[1]) / det
        d_beta = (info[0, 0] * g[1] - info[1, 0] * g[0]) / det
        alpha += d_alpha
        beta += d_beta
        if abs(d_alpha) < tol and abs(d_beta) < tol:
            converged = True
            break
    # info and r are those of the last evaluation, one step (< tol) before the solution
    rw = weight_root @ r
    return alpha, beta, info, r, float(rw @ rw), converged


@numba.njit(cache=True, error_model="numpy")
def _residual_scores(r, c, n, z):
    """Standardised residual of each mark, ``sqrt(v_k^T B_k^-1 v_k / 2)``, into ``z`` (n,).

    ``v_k = r[2k:2k+2]`` are the residual pairs and ``B_k`` the 2x2 diagonal blocks of ``c``
    (2n, 2n); the quadratic form in closed form, ``(d x^2 - (b + c) x y + a y^2) / (a d -
    b c)``.
    """
    for k in range(n):
        a = c[2 * k, 2 * k]
        b = c[2 * k, 2 * k + 1]
        cc = c[2 * k + 1, 2 * k]
        d = c[2 * k + 1, 2 * k + 1]
        x = r[2 * k]
        y = r[2 * k + 1]
        z[k] = math.sqrt((d * x * x - (b + cc) * x * y + a * y * y) / (a * d - b * cc) / 2.0)


def solve_pose(
    geometry,
    marks,
    cov,
    alpha0,
    beta0,
    *,
    min_marks=3,
    reject=5.0,
    max_iter=12,
    tol=1e-12,
):
    """Alpha and beta from registered mark detections.

    Parameters
    ----------
    geometry : RigGeometry or MarkProjector
    marks : ndarray of shape (M, 2) [px]
        Registered (jitter-free) detections of the model marks, in rig order; NaN rows are
        missing marks.
    cov : ndarray of shape (2M, 2M) [px^2]
        Their joint covariance (rows of missing marks are ignored).
    alpha0, beta0 : float [rad]
        Starting angles (a prediction or an acquisition estimate).
    min_marks : int
        Fewest marks for a pose.
    reject : float
        A mark whose residual, standardised by its covariance, exceeds this is dropped
        (one at a time, worst first) while at least ``min_marks`` remain.
    max_iter : int
    tol : float
        Convergence threshold on the angle step [rad].

    Returns
    -------
    Pose
    """
    project = geometry if isinstance(geometry, MarkProjector) else MarkProjector(geometry)
    marks = np.asarray(marks, dtype=float)
    m = len(marks)
    used = np.isfinite(marks).all(axis=1)

    def fail(message):
        return Pose(
            float("nan"),
            float("nan"),
            np.full((2, 2), np.nan),
            float("nan"),
            0,
            np.zeros(m, bool),
            np.full((m, 2), np.nan),
            False,
            message,
        )

    while True:
        n = int(used.sum())
        if n < min_marks:
            return fail(f"{n} usable marks; a pose needs {min_marks}")
        if n == m:
            c = cov
        else:
            sel = np.repeat(used, 2)
            c = cov[sel][:, sel]
        try:
            chol = np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            return fail("mark covariance not positive definite")
        alpha, beta, info, r, chi2, conv = _gauss_newton(
            project, marks, chol, used, alpha0, beta0, max_iter, tol
        )
        if info is None or not conv or not (math.isfinite(alpha) and math.isfinite(beta)):
            return fail("Gauss-Newton did not converge")
        # standardised residual of each mark (its own 2x2 block)
        per = r.reshape(-1, 2)
        z = np.empty(n)
        _residual_scores(r, c, n, z)
        worst = int(z.argmax())
        if z[worst] > reject and n > min_marks:
            used = used.copy()
            used[np.flatnonzero(used)[worst]] = False
            alpha0, beta0 = alpha, beta
            continue
        if n == m:
            residuals = per  # r is this pass's own array
        else:
            residuals = np.full((m, 2), np.nan)
            residuals[used] = per
        # the 2x2 inverse in closed form (det > 0: Gauss-Newton converged on it)
        i00, i01, i10, i11 = info.ravel().tolist()
        det = i00 * i11 - i01 * i10
        return Pose(
            alpha=float(alpha),
            beta=float(beta),
            cov=np.array([[i11 / det, -i01 / det], [-i10 / det, i00 / det]]),
            chi2=float(chi2),
            dof=2 * n - 2,
            used=used,
            residuals=residuals,
            success=True,
            message="converged",
        )


def spot_information(radius, blur, amplitude, background, noise_sd, full_scale, noise_floor):
    """Fisher information of a spot's centre for the blurred-disc model and level noise.

    The expected image of a spot is ``b + a erfc((rho - R)/(sqrt(2) s)) / 2``; pixel noise has
    variance ``noise_sd^2 (level / full_scale + noise_floor) / (b / full_scale +
    noise_floor)`` (so ``noise_sd`` is the standard deviation at the background level) plus
    the quantisation variance 1/12. The information is ``sum (d I / d c)^2 / var`` over the
    pixels, for a nuisance-free centre; it is isotropic, so one number per spot.

    Parameters
    ----------
    radius, blur : float [px]
        Disc radius ``R`` and edge blur ``s``.
    amplitude, background : float [grey levels]
    noise_sd : float [grey levels]
        Noise standard deviation at the background level.
    full_scale : float
        Largest grey level.
    noise_floor : float
        As in :class:`tracking._detect.DetectOptions`.

    Returns
    -------
    float
        Information per axis [1/px^2] (the variance bound of each coordinate is its inverse).
    """
    reach = radius + 6 * blur + 2
    step = 0.25  # the sum over the pixel grid, averaged over sub-pixel centre positions
    grid = np.arange(-reach, reach + step / 2, step)
    x, y = np.meshgrid(grid, grid)
    rho = np.hypot(x, y)
    u = (rho - radius) / (math.sqrt(2) * blur)
    level = background + amplitude * 0.5 * erfc(u)
    dmdu = -amplitude * np.exp(-(u**2)) / math.sqrt(math.pi)
    with np.errstate(invalid="ignore", divide="ignore"):
        dx = np.where(rho > 0, dmdu * (-x / rho) / (math.sqrt(2) * blur), 0.0)
    shape0 = background / full_scale + noise_floor
    var = noise_sd**2 * (np.maximum(level, 0) / full_scale + noise_floor) / shape0 + 1.0 / 12.0
    return float(np.sum(dx**2 / var) * step**2)


def angle_crb(geometry, alpha, beta, mark_info, fiducial_info=None):
    """Cramer-Rao bound of (alpha, beta) from the marks and the fiducials.

    The unknowns are the angles and the four similarity parameters of the frame's jitter
    (nuisance when the rig has fiducials, none otherwise); each mark or fiducial centre
    carries isotropic information ``info`` [1/px^2] (from :func:`spot_information`).

    Parameters
    ----------
    geometry : RigGeometry
    alpha, beta : float [rad]
    mark_info : array_like of shape (M,) [1/px^2]
    fiducial_info : array_like of shape (F,) [1/px^2], optional
        Without it (or for a rig without fiducials) the jitter is taken as known.

    Returns
    -------
    ndarray of shape (2, 2) [rad^2]
        The bound on the covariance of (alpha, beta).
    """
    from tracking._register import _design, frame_centre

    pix, jac = geometry.project_marks(alpha, beta, jacobian=True)
    mark_info = np.broadcast_to(np.asarray(mark_info, float), (len(pix),))
    centre = frame_centre(geometry.camera.width, geometry.camera.height)
    if fiducial_info is None or len(geometry.fiducials) == 0:
        j = jac.reshape(-1, 2)
        w = np.repeat(mark_info, 2)
        return np.linalg.inv(j.T @ (w[:, None] * j))
    fid = geometry.project_fiducials()
    fid_info = np.broadcast_to(np.asarray(fiducial_info, float), (len(fid),))
    # recorded = S^-1(P): to first order around the identity, recorded = P - G(P) d,
    # so the jitter parameters enter with the design matrix of the registration.
    j_marks = np.hstack([jac.reshape(-1, 2), -_design(pix - centre)])
    j_fids = np.hstack([np.zeros((2 * len(fid), 2)), -_design(fid - centre)])
    j = np.vstack([j_marks, j_fids])
    w = np.concatenate([np.repeat(mark_info, 2), np.repeat(fid_info, 2)])
    full = np.linalg.inv(j.T @ (w[:, None] * j))
    return full[:2, :2]


# the cached kernels above recompile when any module they are made from changes
key_caches(globals())
