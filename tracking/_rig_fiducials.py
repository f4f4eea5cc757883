"""Rig calibration, step 1: the fiducials identified in a frame and the camera pose from them.

Spots are found anywhere in a frame and identified against the fiducials' projections through
the prior pose by the similarity (rotation, scale, shift) that brings most of them within a
few pixels; the pose then comes from ``cv2.solvePnP`` on the un-mirrored pixels.
"""

import cv2
import numpy as np

from tracking._detect import find_candidates, fit_spots
from tracking._errors import InputError

#: Fewest identified fiducials for the camera pose (solvePnP needs four).
MIN_FIDUCIALS = 4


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
