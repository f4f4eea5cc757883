"""The tracking driver: frames in, alpha and beta (with sigma and a quality flag) out.

For every frame, in order:

1. *Predict* the pose from the last tracked frames (quadratic extrapolation in time of
   alpha and beta) and project the marks and fiducials through the camera, undoing the last
   frame's registration: these are the search windows.
2. *Detect* each mark by the spot-model fit of :mod:`tracking._detect` in its window.
3. *Register*: the similarity from the detected fiducials to their projections
   (:mod:`tracking._register`) removes the film jitter from the mark detections.
4. *Pose*: Gauss-Newton on (alpha, beta) through the camera model (:mod:`tracking._pose`),
   with sigma from the pose Jacobian and the detections' scatter.
5. When there is no prediction (first frame, after a loss) or the predicted windows do not
   give a pose, the whole frame is searched and the spots identified from the rig geometry
   (:mod:`tracking._identify`), then measured as in 2-4.

Quality flags (the ``quality`` column of angles.csv):

``ok``           every mark and (at least two) fiducials measured
``partial``      a pose from fewer marks (some lost or rejected as outliers)
``unregistered`` fewer than two fiducials found: jitter not removed (sigma does not
                 include it)
``lost``         no pose: too few marks found; angles empty
``unreadable``   the frame could not be decoded; angles empty
``duplicate``    the image repeats the previous frame exactly (a film or scanner fault: no
                 camera delivers two identical noisy frames); angles empty

Reported numbers are rounded to 1e-10 rad (angles) and 9 significant digits (sigmas), far
below their uncertainty, so that a run split across worker processes, whose Gauss-Newton
iterations start from other points, writes the same file as a single process.
"""

import logging
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from stabfit_common import boolean, checked_options, instance_of, positive, whole
from tracking._detect import _FLAT_U, OK, DetectOptions, find_candidates, fit_spots, mask_radius
from tracking._errors import InputError
from tracking._geometry import RigGeometry, load_geometry
from tracking._identify import PatternGrid, identify_fiducials, identify_marks
from tracking._pose import MarkProjector, solve_pose
from tracking._register import fit_registration, identity
from tracking._sources import open_source
from tracking._src_base import FrameSource

logger = logging.getLogger("tracking.track")

QUALITY_FLAGS = ("ok", "partial", "unregistered", "lost", "unreadable", "duplicate")
#: Flags of rows that carry angles.
TRACKED_FLAGS = ("ok", "partial", "unregistered")


@checked_options(
    InputError,
    detect=instance_of(DetectOptions),
    min_marks=whole(2),
    reject=positive(allow_inf=True),
    fiducial_gate=positive(),
    mark_gate=positive(),
    max_coast=whole(0),
    flag_repeats=boolean(),
)
@dataclass(frozen=True)
class TrackOptions:
    """Settings of the tracker.

    Parameters
    ----------
    detect : DetectOptions
        The spot fit.
    min_marks : int
        Fewest model marks for a pose.
    reject : float
        Standardised residual beyond which a mark is dropped from the pose.
    fiducial_gate : float
        Largest distance of a fiducial from its projection at acquisition [px].
    mark_gate : float
        Largest distance of a model mark from the best grid pose's projection at
        acquisition [px].
    max_coast : int
        After this many frames without a pose, the next frame is searched whole.
    flag_repeats : bool
        A frame identical to the one before is a repeated picture (the recorder showed a
        frame twice): flagged "duplicate" with empty angles. Real film never repeats a
        picture exactly (grain); switch this off for noise-free footage of a still model.
    """

    detect: DetectOptions = field(default_factory=DetectOptions)
    min_marks: int = 4
    reject: float = 5.0
    fiducial_gate: float = 15.0
    mark_gate: float = 9.0
    max_coast: int = 3
    flag_repeats: bool = True


@dataclass(frozen=True, eq=False)
class TrackResult:
    """Per-frame results of a tracking run (N frames, M model marks, F fiducials).

    Attributes
    ----------
    index, frame : ndarray of shape (N,) of int
        Position in the source and the camera's frame number.
    t_s : ndarray of shape (N,) [s]
    alpha, beta, sigma_alpha, sigma_beta : ndarray of shape (N,) [rad]
        NaN on flagged rows.
    quality : ndarray of shape (N,) of str
        One of :data:`QUALITY_FLAGS`.
    n_marks : ndarray of shape (N,) of int
        Model marks in the pose.
    chi2 : ndarray of shape (N,)
        Reprojection chi-square per degree of freedom (about 1 when the sigmas are right).
    marks : ndarray of shape (N, M, 2) [px], float32
        Detected mark centres in the recorded frame (NaN where not found).
    used : ndarray of shape (N, M) of bool
        Marks that entered the pose (a detected mark left out was an outlier).
    fiducials : ndarray of shape (N, F, 2) [px], float32
        Detected fiducial centres.
    registration : ndarray of shape (N, 4)
        Similarity parameters (a, b, tx, ty) of each frame (identity where none).
    messages : tuple of str
        Why each flagged row is flagged ("" for tracked rows).
    source : str
        One line describing the source.
    """

    index: np.ndarray
    frame: np.ndarray
    t_s: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    sigma_alpha: np.ndarray
    sigma_beta: np.ndarray
    quality: np.ndarray
    n_marks: np.ndarray
    chi2: np.ndarray
    marks: np.ndarray
    used: np.ndarray
    fiducials: np.ndarray
    registration: np.ndarray
    messages: tuple
    source: str = ""

    def __len__(self):
        return len(self.index)

    @property
    def tracked(self):
        """Rows with angles, shape (N,) bool."""
        return np.isin(self.quality, TRACKED_FLAGS)

    def counts(self):
        """Number of rows of each quality flag."""
        return {q: int(np.sum(self.quality == q)) for q in QUALITY_FLAGS}

    def summary(self):
        """One line: frames tracked and flagged."""
        c = self.counts()
        n = len(self)
        tracked = int(self.tracked.sum())
        flags = ", ".join(f"{v} {k}" for k, v in c.items() if v and k != "ok")
        pct = 100.0 * tracked / n if n else 0.0
        return f"{tracked} of {n} frames tracked ({pct:.1f} %)" + (f"; {flags}" if flags else "")


class _Tracker:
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
        self._grid = None
        self.history = []  # (index, t, alpha, beta) of the last consecutive poses
        self.registration = identity(self.width, self.height)
        self.prev_image = None

    # -- prediction --------------------------------------------------------------------

    def _predict(self, index, t):
        if not self.history or index - self.history[-1][0] > self.opt.max_coast + 1:
            return None
        pts = self.history[-3:]
        ts = np.array([p[1] for p in pts])
        ab = np.array([[p[2], p[3]] for p in pts])
        if len(pts) == 1:
            return ab[0]
        # Lagrange extrapolation through the last (up to three) poses
        out = np.zeros(2)
        for i in range(len(pts)):
            w = 1.0
            for j in range(len(pts)):
                if j != i:
                    w *= (t - ts[j]) / (ts[i] - ts[j])
            out += w * ab[i]
        return out

    # -- measurement -------------------------------------------------------------------

    def _measure(self, image, alpha0, beta0, registration):
        """Spots at the poses' projections, registration, pose; returns a dict."""
        g = self.g
        shapes = None
        if self.discs:
            # the ellipses change with the pose by far less than the prediction's error
            # matters: taken at the prediction, they are the solution's to ~1e-5 px
            centres, mark_shapes, projected = g.mark_images(alpha0, beta0)
            offsets = centres - projected
            shapes = np.concatenate([mark_shapes, self.fid_shapes])
        else:
            centres = g.project_marks(alpha0, beta0)
            offsets = None
        marks_pred = registration.inverse_apply(centres)
        if self.f:
            fid_pred = registration.inverse_apply(self.nominal_fids)
            pred = np.vstack([marks_pred, fid_pred])
        else:
            pred = marks_pred
        # a foreshortened mark's window shrinks with its ellipse (mean radius), so that
        # along the minor axis it keeps clear of whatever surrounds the mark
        radii = self.radii if shapes is None else np.linalg.det(shapes) ** 0.25
        gradients = np.vstack([np.zeros((self.m, 2)), self.fid_gradients])
        spots = fit_spots(
            image,
            pred,
            radii,
            self.polarity,
            self.full,
            self.opt.detect,
            shapes=shapes,
            gradients=gradients,
        )
        m = self.m
        ok = spots.status == OK
        if self.f:
            fid = np.where(ok[m:, None], spots.centres[m:], np.nan)
            reg = fit_registration(fid, self.nominal_fids, spots.cov[m:], self.width, self.height)
        else:
            fid = np.zeros((0, 2))
            reg = identity(self.width, self.height)
        mk_ok = ok[:m]
        marks = np.full((m, 2), np.nan)
        if mk_ok.all():
            marks, cov = reg.apply(spots.centres[:m], spots.cov[:m])
        else:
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
            "marks": np.where(mk_ok[:, None], spots.centres[:m], np.nan),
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
            and np.array_equal(image[::23, ::17], prev[::23, ::17])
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


class ArraySource(FrameSource):
    """Frames held in memory, shape (N, H, W), as a frame source.

    Parameters
    ----------
    frames : ndarray of shape (N, H, W), uint8 or uint16
    frame_rate : float
        [frames/s]; frame i is at time i / frame_rate.
    bit_depth : int, optional
        Significant bits (8 for uint8, 16 for uint16 unless given).
    """

    kind = "memory"

    def __init__(self, frames, frame_rate, bit_depth=None):
        frames = np.asarray(frames)
        if frames.ndim != 3 or frames.dtype not in (np.uint8, np.uint16) or len(frames) == 0:
            raise InputError(
                "frames: expected a non-empty uint8 or uint16 array of shape (N, H, W), got "
                f"{frames.dtype} of shape {frames.shape}"
            )
        n = len(frames)
        self._frames = frames
        self._setup(
            "<memory>",
            width=frames.shape[2],
            height=frames.shape[1],
            bit_depth=bit_depth or (8 if frames.dtype == np.uint8 else 16),
            frame_numbers=np.arange(n),
            times=np.arange(n) / float(frame_rate),
            frame_rate=frame_rate,
            time_source="frame_rate argument",
            header={},
        )

    def _decode(self, index):
        return self._frames[index]


def _open(source, frame_rate):
    if isinstance(source, FrameSource):
        return source, False
    if isinstance(source, np.ndarray):
        return ArraySource(source, frame_rate), True
    return open_source(source, frame_rate=frame_rate), True


def _geometry(rig):
    if isinstance(rig, RigGeometry):
        return rig
    return load_geometry(rig)


def _check(source, geometry):
    cam = geometry.camera
    if (source.width, source.height) != (cam.width, cam.height):
        raise InputError(
            f"{source.path}: frames are {source.width}x{source.height} px but the rig's camera"
            f" is {cam.width}x{cam.height} px; use the rig of this film"
        )
    if len(geometry.model_marks) < 3:
        raise InputError(
            f"rig: {len(geometry.model_marks)} model marks; a pose needs at least 3 "
            "(add [[marks.model]] tables)"
        )


#: Frames tracked (and discarded) before a worker's range, so that its first frames are
#: measured in the windows a single pass would have used.
WARM_UP = 8


#: Frames, spread over the tracked range, in which the fiducials' background is measured
GRADIENT_FRAMES = 64
#: chi-square (2 dof, p = 0.001) above which a fiducial's mean gradient is held fixed
_GRADIENT_CHI2 = 13.8


def fiducial_gradients(source, geometry, options, lo, hi):
    """The background's gradient around each fiducial, measured over the frames lo..hi-1.

    A fiducial is static on the wall, and so is the wall's shading around it. A gradient
    across its window that one frame's noise hides (so that the spot fit leaves it out)
    still pulls the centre the same way in every frame (0.002-0.004 px for 0.05-0.1 grey
    levels per pixel), and the registration turns that into a bias of every angle. The
    gradient is measured once, in up to :data:`GRADIENT_FRAMES` frames spread over the
    range (each fit with its gradient free; their mean), and held fixed in every frame's
    fit. A fiducial whose mean gradient is not significant over those frames (chi-square,
    p = 0.001) keeps none, so a flat surround adds no error, and neither does one whose
    fits agree in every frame (noise-free footage: averaging gains nothing there), and
    neither does one whose blurred rim reaches the window's edge (soft optics: with no
    background beyond the rim in the window, a gradient cannot be told from the tail of a
    profile that is not the model's). Every worker of a split run is given the same
    gradients.

    Returns
    -------
    ndarray of shape (F, 2) [grey levels / px]
    """
    full = float(2 ** min(source.bit_depth, 16) - 1)
    tracker = _Tracker(geometry, options, full)
    f = tracker.f
    out = np.zeros((f, 2))
    if f == 0 or hi <= lo:
        return out
    picks = np.unique(np.linspace(lo, hi - 1, min(GRADIENT_FRAMES, hi - lo)).round().astype(int))
    found = []
    for k in picks:
        frame = source.read(int(k))
        if not frame.ok:
            continue
        spots = fit_spots(
            frame.image,
            tracker.nominal_fids,
            np.linalg.det(tracker.fid_shapes) ** 0.25,
            tracker.polarity[tracker.m :],
            full,
            options.detect,
            shapes=tracker.fid_shapes,
            fit_gradients=True,
        )
        # the blurred rim's reach: beyond it the window holds background only
        reach = spots.radius + _FLAT_U * np.sqrt(2.0) * spots.blur
        found.append(np.where(spots.ok[:, None], np.column_stack([spots.gradients, reach]), np.nan))
    if len(found) < 4:
        return out
    g = np.array(found)  # (frames, F, 3)
    window = mask_radius(np.linalg.det(tracker.fid_shapes) ** 0.25)
    for i in range(f):
        col = g[np.isfinite(g[:, i, 0]), i]
        if len(col) < 4 or np.median(col[:, 2]) >= window[i]:
            continue  # the blur fills the window: a gradient is not told from the profile's tail
        col = col[:, :2]
        mean = col.mean(axis=0)
        se = col.std(axis=0, ddof=1) / np.sqrt(len(col))
        if np.any(se <= 1e-9 * (np.abs(mean) + 1e-12)):
            continue  # the same in every frame (noise-free): a frame's own fit sees it all
        if np.sum((mean / se) ** 2) > _GRADIENT_CHI2:
            out[i] = mean
    return out


def _run_range(source, geometry, options, lo, hi, progress=None, warm_up=0, fid_gradients=None):
    """Track frames lo..hi-1 of an open source; returns the per-frame columns.

    ``warm_up`` frames before ``lo`` are tracked first and not reported: a spot whose centre
    lies within the noise of a half pixel has two self-consistent windows, and which one a
    fit settles in depends on where the search came from; after a few tracked frames the
    searches come from where a single pass's would. ``fid_gradients``: the film's
    :func:`fiducial_gradients` (measured over lo..hi-1 when not given).
    """
    full = float(2 ** min(source.bit_depth, 16) - 1)
    if fid_gradients is None:
        fid_gradients = fiducial_gradients(source, geometry, options, lo, hi)
    tracker = _Tracker(geometry, options, full, fid_gradients)
    first = max(lo - warm_up, 0)
    if first > 0:
        tracker.prev_image = source.read(first - 1).image
    for k in range(first, lo):
        tracker.step(source.read(k))
    m, f = tracker.m, tracker.f
    n = hi - lo
    out = {
        "index": np.arange(lo, hi),
        "frame": np.zeros(n, np.int64),
        "t_s": np.zeros(n),
        "alpha": np.full(n, np.nan),
        "beta": np.full(n, np.nan),
        "sigma_alpha": np.full(n, np.nan),
        "sigma_beta": np.full(n, np.nan),
        "quality": np.empty(n, dtype=object),
        "n_marks": np.zeros(n, np.int64),
        "chi2": np.full(n, np.nan),
        "marks": np.full((n, m, 2), np.nan, np.float32),
        "used": np.zeros((n, m), bool),
        "fiducials": np.full((n, f, 2), np.nan, np.float32),
        "registration": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        "messages": [""] * n,
    }
    for k in range(n):
        frame = source.read(lo + k)
        quality, message, meas = tracker.step(frame)
        out["frame"][k] = frame.number
        out["t_s"][k] = frame.time_s
        out["quality"][k] = quality
        out["messages"][k] = message
        if meas is not None:
            out["marks"][k] = meas["marks"]
            out["fiducials"][k] = meas["fiducials"]
            out["registration"][k] = meas["registration"].params
        if quality in TRACKED_FLAGS:
            pose = meas["pose"]
            sa, sb = pose.sigma
            out["alpha"][k] = round(pose.alpha, 10)
            out["beta"][k] = round(pose.beta, 10)
            out["sigma_alpha"][k] = float(f"{sa:.9g}")
            out["sigma_beta"][k] = float(f"{sb:.9g}")
            out["n_marks"][k] = int(pose.used.sum())
            out["used"][k] = pose.used
            out["chi2"][k] = pose.chi2 / pose.dof if pose.dof else np.nan
        if progress is not None:
            progress(1)
    return out


def _worker(args):
    path, frame_rate, geometry, options, lo, hi, fid_gradients = args
    with open_source(path, frame_rate=frame_rate) as source:
        return _run_range(
            source, geometry, options, lo, hi, warm_up=WARM_UP, fid_gradients=fid_gradients
        )


def track(
    source,
    rig,
    *,
    options=None,
    frame_rate=None,
    workers=1,
    progress=None,
    start=0,
    stop=None,
):
    """Track a film: alpha, beta, their sigmas and a quality flag for every frame.

    Parameters
    ----------
    source : path-like, FrameSource or ndarray of shape (N, H, W)
        A folder of frames, a synth output folder, a video, ``.cine`` or ``.mraw`` file
        (opened with :func:`tracking.open_source`), an open source, or frames in memory.
    rig : RigGeometry or path-like
        The rig geometry (a rig.toml path is read with :func:`tracking.load_geometry`).
    options : TrackOptions, optional
    frame_rate : float, optional
        [frames/s] for sources without timing; defaults to the rig's ``[camera]
        frame_rate``.
    workers : int
        Processes to split the frames across (each opens the source itself; needs a path
        source). The results are identical to a single-process run.
    progress : callable, optional
        Called with the number of frames just finished (for a progress bar).
    start, stop : int, optional
        Track only frames ``start .. stop - 1`` of the source.

    Returns
    -------
    TrackResult
        Nothing is written; the caller writes angles.csv.

    Raises
    ------
    tracking.InputError
        Bad source (missing path, empty folder, mixed frame sizes), a rig without geometry,
        or frames whose size is not the rig camera's.
    """
    geometry = _geometry(rig)
    options = options or TrackOptions()
    if frame_rate is None:
        frame_rate = geometry.camera.frame_rate
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: expected a positive integer, got {workers!r}")
    src, owned = _open(source, frame_rate)
    try:
        _check(src, geometry)
        n_all = src.n_frames
        stop = n_all if stop is None else min(int(stop), n_all)
        start = max(int(start), 0)
        if stop <= start:
            raise InputError(f"frames {start}..{stop}: empty range; the source has {n_all}")
        summary = src.summary()
        reopenable = not isinstance(src, ArraySource)
        grads = fiducial_gradients(src, geometry, options, start, stop)
        if workers == 1 or not reopenable or stop - start < 2 * workers:
            cols = _run_range(src, geometry, options, start, stop, progress, fid_gradients=grads)
        else:
            path, rate = src.path, src.frame_rate
            # one or two chunks per worker: each chunk starts with a whole-frame search and
            # each process with its imports (~1 s), so splitting pays off on long films
            n_chunks = workers * (2 if stop - start > 2000 * workers else 1)
            edges = np.linspace(start, stop, n_chunks + 1).round().astype(int)
            tasks = [
                (path, rate, geometry, options, int(a), int(b), grads)
                for a, b in zip(edges[:-1], edges[1:], strict=True)
                if b > a
            ]
            ctx = multiprocessing.get_context("spawn")
            parts = []
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                for (*_, a, b, _), part in zip(tasks, pool.map(_worker, tasks), strict=True):
                    parts.append(part)
                    if progress is not None:
                        progress(b - a)
            cols = {
                k: (
                    sum((p[k] for p in parts), [])
                    if k == "messages"
                    else np.concatenate([p[k] for p in parts])
                )
                for k in parts[0]
            }
    finally:
        if owned:
            src.close()
    cols["quality"] = cols["quality"].astype(str)
    cols["messages"] = tuple(cols["messages"])
    return TrackResult(**cols, source=summary)


def default_overlay_rows(result, n=8):
    """Rows worth looking at: ``n`` spread over the run plus the first ``n`` flagged ones.

    Parameters
    ----------
    result : TrackResult
    n : int

    Returns
    -------
    list of int
        Rows of ``result``, sorted.
    """
    count = len(result)
    pick = set(np.linspace(0, count - 1, min(n, count)).round().astype(int).tolist())
    pick.update(int(i) for i in np.flatnonzero(result.quality != "ok")[:n])
    return sorted(pick)


__all__ = [
    "QUALITY_FLAGS",
    "TRACKED_FLAGS",
    "ArraySource",
    "TrackOptions",
    "TrackResult",
    "default_overlay_rows",
    "track",
]
