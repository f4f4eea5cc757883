"""Registration: the per-frame similarity transform that removes film jitter.

Film moves in the gate and the scanner: every frame is shifted, rotated and (slightly) scaled
as a whole. The tunnel fiducials do not move, so the similarity that maps their detected
positions back onto their projections through the rig's camera,

    p_nominal = [[a, -b], [b, a]] (p_recorded - c) + c + (tx, ty),

with ``c`` the image centre, undoes the jitter for every point of the frame; it is fitted by
weighted least squares and applied to the model-mark detections before the pose. The
uncertainty of the transform is carried into the corrected marks (it is common to all of
them, so their covariance is a full matrix).
"""

import math
from dataclasses import dataclass

import numba
import numpy as np

from stabfit_common import key_caches
from tracking._small_linalg import inverse

#: Parameters of the identity transform (a, b, tx, ty).
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True, eq=False)
class Registration:
    """A similarity transform of recorded pixels to jitter-free pixels.

    Attributes
    ----------
    params : ndarray of shape (4,)
        ``(a, b, tx, ty)``: ``a = k cos(phi)``, ``b = k sin(phi)`` for scale ``k`` and
        rotation ``phi`` [rad]; shift [px].
    cov : ndarray of shape (4, 4)
        Covariance of ``params`` (zeros when nothing was fitted).
    centre : ndarray of shape (2,) [px]
        Centre ``c`` of the rotation and scale.
    n_used : int
        Fiducials used (0: identity, 1: shift only, >= 2: full similarity).
    rms : float
        RMS residual of the fiducials after the fit [px] (NaN if not over-determined).
    """

    params: np.ndarray
    cov: np.ndarray
    centre: np.ndarray
    n_used: int
    rms: float

    @property
    def rotation(self):
        """Rotation angle [rad]."""
        return float(np.arctan2(self.params[1], self.params[0]))

    @property
    def scale(self):
        """Scale factor."""
        return float(np.hypot(self.params[0], self.params[1]))

    @property
    def shift(self):
        """Shift (tx, ty) [px]."""
        return self.params[2:].copy()

    def apply(self, points, cov=None):
        """Map recorded pixels to jitter-free pixels, with their covariance.

        Parameters
        ----------
        points : ndarray of shape (K, 2) [px]
        cov : ndarray of shape (K, 2, 2) [px^2], optional
            Covariance of each point.

        Returns
        -------
        mapped : ndarray of shape (K, 2) [px]
        mapped_cov : ndarray of shape (2K, 2K) [px^2], only if ``cov`` is given
            Full covariance of the mapped points (x0, y0, x1, y1, ...), transform
            uncertainty included.
        """
        a, b, tx, ty = self.params
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        k = len(pts)
        mapped = np.empty((k, 2))
        cx, cy = self.centre
        if cov is None:
            _map_kernel(pts, a, b, tx, ty, cx, cy, mapped)
            return mapped
        full = np.empty((2 * k, 2 * k))
        _map_cov_kernel(
            pts,
            np.ascontiguousarray(cov, dtype=float).reshape(k, 2, 2),
            a,
            b,
            tx,
            ty,
            cx,
            cy,
            np.ascontiguousarray(self.cov, dtype=float),
            self.n_used > 0,
            mapped,
            full,
        )
        return mapped, full

    def inverse_apply(self, points):
        """Map jitter-free pixels to where they are recorded, shape (K, 2) [px]."""
        a, b, tx, ty = self.params
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        out = np.empty_like(pts)
        _inverse_kernel(pts, a, b, tx, ty, self.centre[0], self.centre[1], out)
        return out


# The maps point by point, compiled: the same operations in the same order as on the
# arrays' columns (a handful of small-array operations cost more than the arithmetic).
# The results go into arrays the caller made: an array returned by a kernel is boxed
# through numba's unpickling of its type, a dictionary look-up per array and call.
@numba.njit(cache=True)
def _map_kernel(points, a, b, tx, ty, cx, cy, mapped):
    """:meth:`Registration.apply` of points (K, 2), into ``mapped`` (K, 2)."""
    for i in range(points.shape[0]):
        r0 = points[i, 0] - cx
        r1 = points[i, 1] - cy
        mapped[i, 0] = a * r0 - b * r1 + cx + tx
        mapped[i, 1] = b * r0 + a * r1 + cy + ty


@numba.njit(cache=True)
def _map_cov_kernel(points, cov, a, b, tx, ty, cx, cy, pcov, fitted, mapped, full):
    """:meth:`Registration.apply` with the points' covariance, into ``mapped`` and ``full``.

    ``full`` (2K, 2K) [px^2]: each point's covariance ``cov[k]`` (2x2) turned by the
    similarity, ``R C R^T``, on the diagonal; with ``fitted`` the transform's own
    uncertainty ``G pcov G^T`` added (``G`` the design matrix of :func:`_design`). The
    products are summed in index order, as numpy's ``@`` does in exact arithmetic (BLAS
    may fuse and reorder, so the two agree to rounding).
    """
    _map_kernel(points, a, b, tx, ty, cx, cy, mapped)
    k = points.shape[0]
    n = 2 * k
    for i in range(n):
        for j in range(n):
            full[i, j] = 0.0
    rot = np.empty((2, 2))
    rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1] = a, -b, b, a
    for p in range(k):
        for i in range(2):
            # (R C)[i, :], then (R C R^T)[i, j]
            t0 = rot[i, 0] * cov[p, 0, 0] + rot[i, 1] * cov[p, 1, 0]
            t1 = rot[i, 0] * cov[p, 0, 1] + rot[i, 1] * cov[p, 1, 1]
            for j in range(2):
                full[2 * p + i, 2 * p + j] = t0 * rot[j, 0] + t1 * rot[j, 1]
    if not fitted:
        return
    g = np.zeros((n, 4))
    for p in range(k):
        r0 = points[p, 0] - cx
        r1 = points[p, 1] - cy
        g[2 * p, 0] = r0
        g[2 * p, 1] = -r1
        g[2 * p, 2] = 1.0
        g[2 * p + 1, 0] = r1
        g[2 * p + 1, 1] = r0
        g[2 * p + 1, 3] = 1.0
    gp = np.zeros((n, 4))
    for i in range(n):
        for c in range(4):
            acc = 0.0
            for e in range(4):
                acc += g[i, e] * pcov[e, c]
            gp[i, c] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for c in range(4):
                acc += gp[i, c] * g[j, c]
            full[i, j] += acc


@numba.njit(cache=True, error_model="numpy")
def _inverse_kernel(points, a, b, tx, ty, cx, cy, out):
    """:meth:`Registration.inverse_apply` of points (K, 2), into ``out`` (K, 2)."""
    k = points.shape[0]
    det = a * a + b * b
    for i in range(k):
        r0 = points[i, 0] - cx - tx
        r1 = points[i, 1] - cy - ty
        out[i, 0] = (a * r0 + b * r1) / det + cx
        out[i, 1] = (-b * r0 + a * r1) / det + cy


def frame_centre(width, height):
    """The centre [px] of a ``width`` x ``height`` frame, about which registrations turn."""
    return np.array([(width - 1) / 2, (height - 1) / 2])


def identity(width, height):
    """The identity registration of a ``width`` x ``height`` frame."""
    return Registration(
        params=IDENTITY.copy(),
        cov=np.zeros((4, 4)),
        centre=frame_centre(width, height),
        n_used=0,
        rms=float("nan"),
    )


def _design(rel):
    """Derivative of mapped points by (a, b, tx, ty) at centred points rel (K, 2): (2K, 4)."""
    k = len(rel)
    g = np.zeros((2 * k, 4))
    g[0::2, 0] = rel[:, 0]
    g[0::2, 1] = -rel[:, 1]
    g[0::2, 2] = 1.0
    g[1::2, 0] = rel[:, 1]
    g[1::2, 1] = rel[:, 0]
    g[1::2, 3] = 1.0
    return g


@numba.njit(cache=True)
def _similarity_wls(d, target, inv):
    """Weighted least squares of target = S(d): (params, covariance, residual sum of squares).

    ``d``, ``target``: centred points (n, 2); ``inv``: inverse covariances (n, 2, 2).
    """
    n = d.shape[0]
    info = np.zeros((4, 4))
    rhs = np.zeros(4)
    g = np.zeros((2, 4))
    wg = np.empty((2, 4))
    # written out, not with @, += and np.linalg.inv on arrays: those compile numba's BLAS
    # and LAPACK wrappers with their shape checks and messages (seconds of first-run compile)
    for k in range(n):
        g[0, 0], g[0, 1], g[0, 2], g[0, 3] = d[k, 0], -d[k, 1], 1.0, 0.0
        g[1, 0], g[1, 1], g[1, 2], g[1, 3] = d[k, 1], d[k, 0], 0.0, 1.0
        for r in range(2):
            for j in range(4):
                wg[r, j] = inv[k, r, 0] * g[0, j] + inv[k, r, 1] * g[1, j]
        for i in range(4):
            for j in range(4):
                info[i, j] += g[0, i] * wg[0, j] + g[1, i] * wg[1, j]
            rhs[i] += wg[0, i] * target[k, 0] + wg[1, i] * target[k, 1]
    cov = inverse(info)
    params = np.zeros(4)
    for i in range(4):
        for j in range(4):
            params[i] += cov[i, j] * rhs[j]
    rss = 0.0
    for k in range(n):
        rx = target[k, 0] - (params[0] * d[k, 0] - params[1] * d[k, 1] + params[2])
        ry = target[k, 1] - (params[1] * d[k, 0] + params[0] * d[k, 1] + params[3])
        rss += rx * rx + ry * ry
    return params, cov, rss


@numba.njit(cache=True)
def _register_kernel(detected, nominal, cov, cx, cy, params, pcov):
    """:func:`fit_registration`'s arithmetic: returns (rss, fiducials used).

    The same operations in the same order as on arrays (the centred points, the 2x2 inverse
    covariances in closed form, then :func:`_similarity_wls`), in one compiled call. The
    caller's ``params`` (4,) and ``pcov`` (4, 4), the identity's (:data:`IDENTITY`, zeros)
    on entry, receive the fit's.
    """
    f = detected.shape[0]
    use = np.zeros(f, np.bool_)
    n = 0
    for i in range(f):
        if math.isfinite(detected[i, 0]) and math.isfinite(detected[i, 1]):
            use[i] = True
            n += 1
    if n == 0:
        return 0.0, 0
    d = np.empty((n, 2))
    target = np.empty((n, 2))
    inv = np.empty((n, 2, 2))
    k = 0
    for i in range(f):
        if not use[i]:
            continue
        d[k, 0] = detected[i, 0] - cx
        d[k, 1] = detected[i, 1] - cy
        target[k, 0] = nominal[i, 0] - cx
        target[k, 1] = nominal[i, 1] - cy
        c00, c01, c10, c11 = cov[i, 0, 0], cov[i, 0, 1], cov[i, 1, 0], cov[i, 1, 1]
        det = c00 * c11 - c01 * c10
        inv[k, 0, 0] = c11 / det
        inv[k, 1, 1] = c00 / det
        inv[k, 0, 1] = -c01 / det
        inv[k, 1, 0] = -c10 / det
        if n == 1:
            # shift only: the one fiducial moves onto its projection; its covariance is
            # the shift's
            params[2] = target[0, 0] - d[0, 0]
            params[3] = target[0, 1] - d[0, 1]
            pcov[2, 2], pcov[2, 3], pcov[3, 2], pcov[3, 3] = c00, c01, c10, c11
            return 0.0, 1
        k += 1
    fitted, fitted_cov, rss = _similarity_wls(d, target, inv)
    for i in range(4):
        params[i] = fitted[i]
        for j in range(4):
            pcov[i, j] = fitted_cov[i, j]
    return rss, n


def fit_registration(detected, nominal, cov, width, height):
    """Fit the similarity that maps detected fiducials onto their nominal projections.

    Parameters
    ----------
    detected : ndarray of shape (F, 2) [px]
        Detected fiducial centres in the recorded frame; NaN rows are ignored.
    nominal : ndarray of shape (F, 2) [px]
        Where the rig's camera projects the fiducials.
    cov : ndarray of shape (F, 2, 2) [px^2]
        Covariance of each detected centre.
    width, height : int
        Frame size [px] (the transform is centred on the frame).

    Returns
    -------
    Registration
        Identity when no fiducial is usable, a shift for one, a full similarity for two or
        more.
    """
    centre = frame_centre(width, height)
    params = IDENTITY.copy()
    pcov = np.zeros((4, 4))
    rss, n = _register_kernel(
        np.ascontiguousarray(detected, dtype=float),
        np.ascontiguousarray(nominal, dtype=float),
        np.ascontiguousarray(cov, dtype=float),
        float(centre[0]),
        float(centre[1]),
        params,
        pcov,
    )
    rms = float(np.sqrt(rss / max(2 * n - 4, 1))) if n > 2 else float("nan")
    return Registration(params, pcov, centre, int(n), rms)


# the cached kernels above recompile when any module they are made from changes
key_caches(globals(), "tracking._small_linalg")
