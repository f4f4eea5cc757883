"""Identification: which detected spot is which model mark or fiducial.

While tracking, identity comes from continuity: each mark is searched for only where the
predicted pose projects it, so a detection is that mark or nothing. After a loss (and at the
first frame) the whole frame is searched (:func:`tracking._detect.find_candidates`) and the
spots are identified from the rig geometry:

- fiducials are fixed in the tunnel: the candidate nearest to each fiducial's projection,
  within a gate a little larger than any film jitter, is that fiducial;
- model marks move together with the two angles: the pattern ``P(alpha, beta)`` projected
  on a grid of angles over the rig's range is matched to the remaining candidates (each
  mark to its nearest candidate, the squared distance clipped at a gate so missing marks and
  stray spots cost a bounded amount); the best grid pose gives the assignment, which
  tolerates missing marks and extra spots.
"""

import numpy as np
from scipy.spatial import cKDTree


class PatternGrid:
    """The model marks projected on a grid of angles, for acquisition.

    Parameters
    ----------
    geometry : RigGeometry
    limit : float
        Half-range of the grid in alpha and in beta [rad] (default 50 deg).
    step : float
        Grid spacing [rad] (default 1.5 deg).
    """

    def __init__(self, geometry, limit=0.8727, step=0.0262):
        self.geometry = geometry
        n = int(np.ceil(limit / step))
        axis = np.arange(-n, n + 1) * step
        a, b = np.meshgrid(axis, axis, indexing="ij")
        self.alpha = a.ravel()
        self.beta = b.ravel()
        pts = geometry.mark_positions_T(self.alpha, self.beta)  # (G, M, 3)
        g, m, _ = pts.shape
        depth = geometry.camera.to_camera(pts)[..., 2]
        pix = geometry.camera.project_many(pts.reshape(-1, 3)).reshape(g, m, 2)
        # poses that put a mark behind the camera are not poses of this rig
        pix[(depth <= 0).any(axis=1)] = np.nan
        self.pixels = pix


def identify_fiducials(candidates, nominal, gate):
    """Assign candidates to fiducials by proximity to their projections.

    Parameters
    ----------
    candidates : ndarray of shape (N, 2) [px]
    nominal : ndarray of shape (F, 2) [px]
        Fiducial projections.
    gate : float [px]
        Largest accepted distance.

    Returns
    -------
    fiducials : ndarray of shape (F, 2) [px]
        Assigned candidate (NaN where none).
    taken : ndarray of shape (N,) of bool
        Candidates used.
    """
    out = np.full((len(nominal), 2), np.nan)
    taken = np.zeros(len(candidates), bool)
    if len(candidates) == 0 or len(nominal) == 0:
        return out, taken
    d = np.linalg.norm(nominal[:, None, :] - candidates[None, :, :], axis=2)
    for f in np.argsort(d.min(axis=1), kind="stable"):
        order = np.argsort(d[f], kind="stable")
        for c in order:
            if d[f, c] > gate:
                break
            if not taken[c]:
                out[f] = candidates[c]
                taken[c] = True
                break
    return out, taken


def identify_marks(grid, candidates, gate):
    """Match the model-mark pattern to candidate spots over a grid of poses.

    Parameters
    ----------
    grid : PatternGrid
    candidates : ndarray of shape (N, 2) [px]
        Spots not taken by the fiducials.
    gate : float [px]
        Distance beyond which a mark counts as missing.

    Returns
    -------
    alpha, beta : float [rad]
        The best grid pose.
    marks : ndarray of shape (M, 2) [px]
        Candidate nearest to each mark's projection at that pose, within ``gate`` and used
        at most once (NaN otherwise).
    cost : float [px^2]
    """
    g, m, _ = grid.pixels.shape
    marks = np.full((m, 2), np.nan)
    if len(candidates) == 0:
        return float("nan"), float("nan"), marks, float("inf")
    tree = cKDTree(candidates)
    flat = grid.pixels.reshape(-1, 2)
    ok = np.all(np.isfinite(flat), axis=1)
    dist = np.full(len(flat), np.inf)
    dist[ok], _ = tree.query(flat[ok], distance_upper_bound=gate)
    cost = np.minimum(dist, gate).reshape(g, m) ** 2
    total = cost.sum(axis=1)
    total[~np.all(ok.reshape(g, m), axis=1)] = np.inf
    best = int(np.argmin(total))
    pix = grid.pixels[best]
    d = np.linalg.norm(pix[:, None, :] - candidates[None, :, :], axis=2)
    taken = np.zeros(len(candidates), bool)
    for k in np.argsort(d.min(axis=1), kind="stable"):
        c = int(np.argmin(np.where(taken, np.inf, d[k])))
        if d[k, c] <= gate and not taken[c]:
            marks[k] = candidates[c]
            taken[c] = True
    return float(grid.alpha[best]), float(grid.beta[best]), marks, float(total[best])
