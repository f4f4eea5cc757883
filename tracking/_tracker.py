"""One pass over a film's frames: predict, detect, register and solve, frame by frame.

:class:`Tracker` is the per-frame state machine :func:`tracking.track` drives over a range
of frames; :func:`fiducial_gradients` measures, once for the whole film, the background
gradient around each fiducial that every frame's spot fit then holds fixed.
"""

from contextlib import closing

import numpy as np

from tracking._detect import (
    OK,
    ellipse_metrics,
    find_candidates,
    fit_prepared,
    fit_spots,
    mask_radius,
)
from tracking._identify import PatternGrid, identify_fiducials, identify_marks
from tracking._pose import MarkProjector, solve_pose
from tracking._read_ahead import read_ahead
from tracking._register import fit_registration, identity
from tracking._spot_fit import CHI2_2DOF, FLAT_U


class Tracker:
    """The per-frame state machine of one pass over a range of frames."""

    def __init__(self, geometry, options, full_scale, fid_gradients=None):
        self.g = geometry
        self.opt = options
        self.full = float(full_scale)
        cam = geometry.camera
        self.width, self.height = cam.width, cam.height
        self.m = len(geometry.model_marks)
        self.f = len(geometry.fiducials)
        zero_T = geometry.mark_positions_T(0.0, 0.0)
        radii = cam.pixel_radius(zero_T, [mk.radius for mk in geometry.model_marks])
        if self.f:
            fid_r = cam.pixel_radius(geometry.fiducials_T, [mk.radius for mk in geometry.fiducials])
        else:
            fid_r = np.zeros(0)
        self.radii = np.concatenate([radii, fid_r])
        pol = [1.0 if mk.polarity == "light" else -1.0 for mk in geometry.model_marks]
        pol += [1.0 if mk.polarity == "light" else -1.0 for mk in geometry.fiducials]
        self.polarity = np.array(pol)
        # flat-disc marks: the pose predicts each mark's image ellipse; the spot fit takes
        # its shape and the pose its centre (not the projection of the disc's centre)
        self.discs = any(mk.shape == "disc" for mk in geometry.model_marks + geometry.fiducials)
        if self.f:
            fid_centres, self.fid_shapes, _ = geometry.fiducial_images()
            self.nominal_fids = fid_centres if self.discs else geometry.project_fiducials()
        else:
            self.nominal_fids = np.zeros((0, 2))
            self.fid_shapes = np.zeros((0, 2, 2))
        self.fid_gradients = np.zeros((self.f, 2))
        if fid_gradients is not None:
            self.fid_gradients = np.asarray(fid_gradients, dtype=float).reshape(self.f, 2)
        self.project = MarkProjector(geometry)
        # what the spot fit of every frame is given and no frame changes, in the kernel's form
        k = self.m + self.f
        self._polarity = np.ascontiguousarray(self.polarity, dtype=np.float64)
        grads = np.vstack([np.zeros((self.m, 2)), self.fid_gradients])
        self._gradients = np.ascontiguousarray(np.nan_to_num(grads.reshape(k, 2)))
        if self.discs:
            self._fid_q = ellipse_metrics(self.fid_shapes)
            self._fid_radii = np.linalg.det(self.fid_shapes) ** 0.25
        else:
            self._radii = np.ascontiguousarray(self.radii, dtype=np.float64)
            self._qs = np.tile([1.0, 0.0, 1.0], (k, 1))
        self._grid = None
        self.history = []  # (index, t, alpha, beta) of the last consecutive poses
        self.registration = identity(self.width, self.height)
        self.prev_image = None

    # -- prediction --------------------------------------------------------------------

    def _predict(self, index, t):
        if not self.history or index - self.history[-1][0] > self.opt.max_coast + 1:
            return None
        pts = self.history[-3:]
        if len(pts) == 1:
            return np.array([pts[0][2], pts[0][3]])
        # Lagrange extrapolation through the last (up to three) poses (in scalars: the same
        # products and sums as on arrays of two)
        out_a = 0.0
        out_b = 0.0
        for i in range(len(pts)):
            w = 1.0
            for j in range(len(pts)):
                if j != i:
                    w *= (t - pts[j][1]) / (pts[i][1] - pts[j][1])
            out_a += w * pts[i][2]
            out_b += w * pts[i][3]
        return np.array([out_a, out_b])

    # -- measurement -------------------------------------------------------------------

    def _measure(self, image, alpha0, beta0, registration):
        """Spots at the poses' projections, registration, pose; returns a dict."""
        g = self.g
        m = self.m
        if self.discs:
            # the ellipses change with the pose by far less than the prediction's error
            # matters: taken at the prediction, they are the solution's to ~1e-5 px
            centres, mark_shapes, projected = g.mark_images(alpha0, beta0)
            offsets = centres - projected
            # a foreshortened mark's window shrinks with its ellipse (mean radius), so that
            # along the minor axis it keeps clear of whatever surrounds the mark
            radii = np.concatenate([np.linalg.det(mark_shapes) ** 0.25, self._fid_radii])
            qs = np.concatenate([ellipse_metrics(mark_shapes), self._fid_q])
        else:
            # compiled for the usual camera: equal to the geometry's to rounding, and only
            # the pixels the windows are centred on (rounded) depend on it
            centres = self.project.pixels(alpha0, beta0)
            offsets = None
            radii = self._radii
            qs = self._qs
        # the marks and the fiducials through the last registration's inverse at once
        if self.f:
            pred = registration.inverse_apply(np.concatenate([centres, self.nominal_fids]))
        else:
            pred = registration.inverse_apply(centres)
        spots = fit_prepared(
            image,
            pred,
            radii,
            self._polarity,
            qs,
            self._gradients,
            False,
            self.discs,
            self.full,
            self.opt.detect,
        )
        ok = spots.status == OK
        # (the fit's centres are NaN where it failed)
        if self.f:
            fid = spots.centres[m:]
            reg = fit_registration(fid, self.nominal_fids, spots.cov[m:], self.width, self.height)
        else:
            fid = np.zeros((0, 2))
            reg = identity(self.width, self.height)
        mk_ok = ok[:m]
        if mk_ok.all():
            marks, cov = reg.apply(spots.centres[:m], spots.cov[:m])
        else:
            marks = np.full((m, 2), np.nan)
            cov = np.eye(2 * m)
            if mk_ok.any():
                mapped, mcov = reg.apply(spots.centres[:m][mk_ok], spots.cov[:m][mk_ok])
                marks[mk_ok] = mapped
                idx = np.flatnonzero(np.repeat(mk_ok, 2))
                cov[idx[:, None], idx[None, :]] = mcov
        if offsets is not None:
            # the pose projects the discs' centres: move each ellipse centre onto it
            marks = marks - offsets
        pose = solve_pose(
            self.project,
            marks,
            cov,
            alpha0,
            beta0,
            min_marks=self.opt.min_marks,
            reject=self.opt.reject,
        )
        return {
            "pose": pose,
            "registration": reg,
            "marks": spots.centres[:m],
            "fiducials": fid,
            "status": spots.status,
        }

    def _acquire(self, image):
        """Search the whole frame, identify the spots, and measure; dict or None."""
        if self._grid is None:
            self._grid = PatternGrid(self.g)
        m = self.m
        found = []
        for sign in sorted(set(self.polarity.tolist())):
            pick = self.polarity == sign
            r = float(np.median(self.radii[pick]))
            cand = find_candidates(image, r, sign, self.full)
            if len(cand):
                spots = fit_spots(
                    image, cand, np.full(len(cand), r), np.full(len(cand), sign), self.full
                )
                good = spots.ok
                found.append((sign, spots.centres[good], spots.cov[good]))
        if not found:
            return None
        cands = np.vstack([c for _, c, _ in found])
        covs = np.concatenate([v for _, _, v in found])
        if len(cands) == 0:
            return None
        # de-duplicate spots found twice (two candidates converging on one spot)
        keep = np.ones(len(cands), bool)
        for i in range(len(cands)):
            if keep[i]:
                close = np.linalg.norm(cands[i + 1 :] - cands[i], axis=1) < 1.0
                keep[i + 1 :][close] = False
        cands, covs = cands[keep], covs[keep]
        reg = identity(self.width, self.height)
        taken = np.zeros(len(cands), bool)
        if self.f:
            fids, taken = identify_fiducials(cands, self.nominal_fids, self.opt.fiducial_gate)
            fid_cov = np.tile(np.eye(2) * 1e-4, (self.f, 1, 1))
            for k in range(self.f):
                if np.all(np.isfinite(fids[k])):
                    fid_cov[k] = covs[np.flatnonzero(np.all(cands == fids[k], axis=1))[0]]
            reg = fit_registration(fids, self.nominal_fids, fid_cov, self.width, self.height)
        rest = reg.apply(cands[~taken])
        alpha, beta, assigned, _ = identify_marks(self._grid, rest, self.opt.mark_gate)
        if np.sum(np.all(np.isfinite(assigned), axis=1)) < self.opt.min_marks:
            return None
        first = solve_pose(
            self.project,
            assigned,
            np.eye(2 * m) * 0.01,
            alpha,
            beta,
            min_marks=self.opt.min_marks,
            reject=1e9,
        )
        if not first.success:
            return None
        return self._measure(image, first.alpha, first.beta, reg)

    # -- one frame ---------------------------------------------------------------------

    def step(self, frame):
        """Track one frame; returns (quality, message, measurement dict or None)."""
        if not frame.ok:
            return "unreadable", frame.error or "unreadable frame", None
        image = frame.image
        prev = self.prev_image
        # a sparse sample first: a full comparison only for frames that might repeat
        if (
            self.opt.flag_repeats
            and prev is not None
            and prev.shape == image.shape
            and (image[::23, ::17] == prev[::23, ::17]).all()
            and np.array_equal(image, prev)
        ):
            self.prev_image = image
            return "duplicate", f"frame {frame.number} repeats the previous image", None
        self.prev_image = image
        pred = self._predict(frame.index, frame.time_s)
        meas = None
        if pred is not None:
            meas = self._measure(image, pred[0], pred[1], self.registration)
            if not meas["pose"].success:
                meas = None
        if meas is None:
            meas = self._acquire(image)
        if meas is None or not meas["pose"].success:
            message = "marks not found" if meas is None else meas["pose"].message
            return "lost", message, meas
        pose = meas["pose"]
        self.registration = meas["registration"]
        if self.history and frame.index - self.history[-1][0] > self.opt.max_coast + 1:
            self.history = []
        self.history = [*self.history[-2:], (frame.index, frame.time_s, pose.alpha, pose.beta)]
        if self.f and meas["registration"].n_used < 2:
            return "unregistered", "fewer than two fiducials found", meas
        if pose.used.sum() < self.m:
            return "partial", f"{int(pose.used.sum())} of {self.m} marks", meas
        return "ok", "", meas


#: Frames, the first of the tracked range, in which the fiducials' background is measured
GRADIENT_FRAMES = 64
#: At most this many bytes of those frames' images are kept for the tracking pass that
#: follows (so that it does not decode them a second time); beyond it they are read again
KEEP_BYTES = 32 * 2**20


def fiducial_gradients(source, geometry, options, lo, hi, keep=None):
    """The background's gradient around each fiducial, measured over the frames lo..hi-1.

    A fiducial is static on the wall, and so is the wall's shading around it. A gradient
    across its window that one frame's noise hides (so that the spot fit leaves it out)
    still pulls the centre the same way in every frame (0.002-0.004 px for 0.05-0.1 grey
    levels per pixel), and the registration turns that into a bias of every angle. The
    gradient is measured once, in the first :data:`GRADIENT_FRAMES` frames of the range
    (read in order: a compressed video is not made to seek; the wall does not move, and
    the grain is new in every frame), each fit with its gradient free, and their mean is
    held fixed in every frame's fit. A fiducial whose mean gradient is not significant
    over those frames (chi-square, p = 0.001) keeps none, so a flat surround adds no
    error; nor does one whose fits agree in every frame (noise-free footage: averaging
    gains nothing there), nor one whose blurred rim reaches the window's edge (soft
    optics: with no background beyond the rim in the window, a gradient cannot be told
    from the tail of a profile that is not the model's). Every worker of a split run is
    given the same gradients.

    ``keep``: a dict that receives the frames read (index -> Frame), as many as fit in
    :data:`KEEP_BYTES`, for the tracking pass to take instead of reading them again.

    Returns
    -------
    ndarray of shape (F, 2) [grey levels / px]
    """
    full = source.full_scale
    tracker = Tracker(geometry, options, full)
    f = tracker.f
    out = np.zeros((f, 2))
    if f == 0 or hi <= lo:
        return out
    picks = range(lo, min(lo + GRADIENT_FRAMES, hi))
    radii = np.linalg.det(tracker.fid_shapes) ** 0.25
    found = []
    kept_bytes = 0
    with closing(read_ahead(source, picks)) as reads:
        for frame in reads:
            if keep is not None:
                # a flagged frame (no image) is kept too: read again, it would be decoded
                # and warned about a second time
                size = 0 if frame.image is None else frame.image.nbytes
                if kept_bytes + size <= KEEP_BYTES:
                    keep[frame.index] = frame
                    kept_bytes += size
            if not frame.ok:
                continue
            spots = fit_spots(
                frame.image,
                tracker.nominal_fids,
                radii,
                tracker.polarity[tracker.m :],
                full,
                options.detect,
                shapes=tracker.fid_shapes,
                fit_gradients=True,
            )
            # the blurred rim's reach: beyond it the window holds background only
            reach = spots.radius + FLAT_U * np.sqrt(2.0) * spots.blur
            found.append(
                np.where(spots.ok[:, None], np.column_stack([spots.gradients, reach]), np.nan)
            )
    if len(found) < 4:
        return out
    g = np.array(found)  # (frames, F, 3)
    window = mask_radius(radii)
    for i in range(f):
        col = g[np.isfinite(g[:, i, 0]), i]
        if len(col) < 4 or np.median(col[:, 2]) >= window[i]:
            continue  # the blur fills the window: a gradient is not told from the profile's tail
        col = col[:, :2]
        mean = col.mean(axis=0)
        se = col.std(axis=0, ddof=1) / np.sqrt(len(col))
        if np.any(se <= 1e-9 * (np.abs(mean) + 1e-12)):
            continue  # the same in every frame (noise-free): a frame's own fit sees it all
        if np.sum((mean / se) ** 2) > CHI2_2DOF:
            out[i] = mean
    return out
