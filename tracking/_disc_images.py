"""Image ellipses of flat discs: where a painted mark's outline falls in the recorded frame.

A flat disc seen obliquely images as an ellipse whose centre is not the projection of the
disc's centre. :func:`disc_images` projects points of each disc's physical rim through the
full camera model (mirror, distortion) and fits a conic through them (numba).
"""

import numba
import numpy as np

from stabfit_common import key_caches
from tracking._small_linalg import solve_into

_RIM_POINTS = 12  # rim points per disc for the image ellipse (a conic through them)


@numba.njit(cache=True)
def _project_point(p, rc, tc, intr, dist, mirror_w, out):
    """OpenCV's pinhole + k1 k2 p1 p2 k3 k4 k5 k6 projection of one point (and the flip)."""
    x0 = rc[0, 0] * p[0] + rc[0, 1] * p[1] + rc[0, 2] * p[2] + tc[0]
    y0 = rc[1, 0] * p[0] + rc[1, 1] * p[1] + rc[1, 2] * p[2] + tc[1]
    z0 = rc[2, 0] * p[0] + rc[2, 1] * p[1] + rc[2, 2] * p[2] + tc[2]
    x = x0 / z0
    y = y0 / z0
    r2 = x * x + y * y
    k1, k2, p1, p2 = dist[0], dist[1], dist[2], dist[3]
    k3, k4, k5, k6 = dist[4], dist[5], dist[6], dist[7]
    radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    u = intr[0] * xd + intr[2]
    if mirror_w >= 0.0:
        u = mirror_w - u
    out[0] = u
    out[1] = intr[1] * yd + intr[3]


@numba.njit(cache=True)
def _conic_kernel(centres, rims, rc, tc, intr, dist, mirror_w, out_c, out_s, out_p):
    """Project disc centres and rims; least-squares conic through each rim (see disc_images)."""
    k_n, p_n = rims.shape[0], rims.shape[1]
    pix = np.empty(2)
    nrm = np.empty((5, 5))
    rhs = np.empty((5, 1))
    coef = np.empty((5, 1))
    row = np.empty(5)
    for k in range(k_n):
        _project_point(centres[k], rc, tc, intr, dist, mirror_w, pix)
        cx, cy = pix[0], pix[1]
        out_p[k, 0], out_p[k, 1] = cx, cy
        for i in range(5):
            rhs[i, 0] = 0.0
            for j in range(5):
                nrm[i, j] = 0.0
        for q in range(p_n):
            _project_point(rims[k, q], rc, tc, intr, dist, mirror_w, pix)
            x = pix[0] - cx
            y = pix[1] - cy
            row[0], row[1], row[2], row[3], row[4] = x * x, x * y, y * y, x, y
            for i in range(5):
                rhs[i, 0] += row[i]
                for j in range(5):
                    nrm[i, j] += row[i] * row[j]
        solve_into(nrm, rhs, coef)  # not np.linalg.solve: see tracking._small_linalg
        a, b, c, d, e = coef[0, 0], coef[1, 0], coef[2, 0], coef[3, 0], coef[4, 0]
        det = a * c - 0.25 * b * b
        # Q^-1 for Q = [[a, b/2], [b/2, c]]
        i00, i01, i11 = c / det, -0.5 * b / det, a / det
        x0 = -0.5 * (i00 * d + i01 * e)
        y0 = -0.5 * (i01 * d + i11 * e)
        kappa = 1.0 + 0.25 * (d * (i00 * d + i01 * e) + e * (i01 * d + i11 * e))
        out_c[k, 0], out_c[k, 1] = cx + x0, cy + y0
        out_s[k, 0, 0], out_s[k, 0, 1] = kappa * i00, kappa * i01
        out_s[k, 1, 0], out_s[k, 1, 1] = kappa * i01, kappa * i11


def rim_offsets(normals, radii):
    """Offsets from each disc's centre to ``_RIM_POINTS`` points of its rim, (K, P, 3)."""
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n, u)
    phi = 2 * np.pi * np.arange(_RIM_POINTS) / _RIM_POINTS
    return r[:, None, None] * (
        np.cos(phi)[None, :, None] * u[:, None, :] + np.sin(phi)[None, :, None] * v[:, None, :]
    )


def disc_images(camera, centres_T, normals_T, radii, is_disc, rims_T=None):
    """Image ellipses of flat discs (or beads) seen through a camera.

    A disc of radius ``r``, centre ``C`` and unit normal ``n`` projects through a pinhole to
    an exact ellipse, whose centre is not the projection of ``C``: it is the image of the
    disc point ``P* = C - (r^2 / C_z) (e_z - n_z n)`` (camera frame, optical axis ``z``; the
    pole of the line where the disc's plane meets the focal plane ``z = 0``), ``~ f r^2
    sin(tilt) / C_z^2`` from the projection of ``C`` (0.004-0.007 px for the seed rig's
    marks at 30-40 deg of tilt). Through the lens distortion the image is an ellipse only to
    ~1e-3 px, and what a spot fit calls its centre is the centre of the ellipse that best
    fits the distorted rim: that is what is returned, from a least-squares conic through 12
    rim points projected with the full camera model (exact for an undistorted image; within
    1e-5 px of a geometric fit to 3000 rim points for the seed rig). A bead is imaged as a
    circle of radius ``f r / C_z`` centred on the projection of ``C``.

    Parameters
    ----------
    camera : Camera
    centres_T, normals_T : array_like of shape (K, 3)
        Disc centres [length] and unit normals in the tunnel frame.
    radii : array_like of shape (K,) [length]
    is_disc : array_like of shape (K,) of bool
        False for beads.
    rims_T : ndarray of shape (K, P, 3), optional
        Rim points in T (:func:`rim_offsets` added to the centres), if already at hand.

    Returns
    -------
    centres : ndarray of shape (K, 2) [px]
        Ellipse centres in the recorded image.
    shapes : ndarray of shape (K, 2, 2) [px^2]
        Ellipse matrices ``S`` (outline ``v^T S^-1 v = 1`` about the centre).
    projected : ndarray of shape (K, 2) [px]
        Projections of the disc centres.
    """
    c_T = np.ascontiguousarray(centres_T, dtype=float).reshape(-1, 3)
    k = len(c_T)
    if k == 0:
        return np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2))
    r = np.asarray(radii, dtype=float).reshape(-1)
    if rims_T is None:
        rims_T = c_T[:, None, :] + rim_offsets(normals_T, r)
    centres = np.empty((k, 2))
    shapes = np.empty((k, 2, 2))
    projected = np.empty((k, 2))
    if len(camera.distortion) <= 8:
        dist = np.zeros(8)
        dist[: len(camera.distortion)] = camera.distortion
        m = camera.matrix
        _conic_kernel(
            c_T,
            np.ascontiguousarray(rims_T, dtype=float),
            np.ascontiguousarray(camera.rotation),
            np.ascontiguousarray(camera.tvec, dtype=float),
            np.array([m[0, 0], m[1, 1], m[0, 2], m[1, 2]]),
            dist,
            float(camera.width - 1) if camera.mirrored else -1.0,
            centres,
            shapes,
            projected,
        )
    else:
        # thin-prism or tilt terms: OpenCV's projection, the same conic fit in numpy
        px = camera.project(np.concatenate([c_T, np.asarray(rims_T).reshape(-1, 3)]))
        projected[:] = px[:k]
        rim = px[k:].reshape(k, -1, 2) - projected[:, None, :]
        x, y = rim[..., 0], rim[..., 1]
        design = np.stack([x * x, x * y, y * y, x, y], axis=-1)
        coef = np.linalg.solve(
            np.einsum("kpi,kpj->kij", design, design), design.sum(axis=1)[..., None]
        )[..., 0]
        a, b, c, d, e = coef.T
        q_inv = np.linalg.inv(np.stack([np.stack([a, b / 2], -1), np.stack([b / 2, c], -1)], -2))
        lin = np.stack([d, e], -1)
        centres[:] = projected - 0.5 * np.einsum("kij,kj->ki", q_inv, lin)
        kappa = 1.0 + 0.25 * np.einsum("ki,kij,kj->k", lin, q_inv, lin)
        shapes[:] = kappa[:, None, None] * q_inv
    bead = ~np.asarray(is_disc, dtype=bool).reshape(-1)
    if bead.any():
        depth = camera.to_camera(c_T[bead])[:, 2]
        rad = camera.focal_length * r[bead] / depth
        centres[bead] = projected[bead]
        shapes[bead] = rad[:, None, None] ** 2 * np.eye(2)
    return centres, shapes, projected


# ---------------------------------------------------------------- reading and writing

# the cached kernels above recompile when any module they are made from changes
key_caches(globals(), "tracking._small_linalg")
