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
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from contextlib import closing
from dataclasses import dataclass, field, replace
from itertools import chain

import numpy as np

from stabfit_common import (
    QUALITY_FLAGS,
    TRACKED_FLAGS,
    boolean,
    checked_options,
    ignore_interrupts,
    instance_of,
    positive,
    starting_workers,
    stop_pool,
    whole,
)
from tracking._detect import DetectOptions
from tracking._errors import InputError
from tracking._geometry import RigGeometry, load_geometry
from tracking._read_ahead import read_ahead, share_cores
from tracking._rig_view import check_view
from tracking._sources import open_source
from tracking._src_array import ArraySource
from tracking._src_base import FrameSource
from tracking._tracker import Tracker, fiducial_gradients

logger = logging.getLogger("tracking.track")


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


def _open(source, frame_rate, rate_source):
    if isinstance(source, FrameSource):
        return source, False
    if isinstance(source, np.ndarray):
        return ArraySource(source, frame_rate, time_source=rate_source), True
    return open_source(source, frame_rate=frame_rate, rate_source=rate_source), True


def _geometry(rig):
    if not isinstance(rig, RigGeometry):
        return load_geometry(rig)  # checked there, naming the file
    try:
        check_view(rig)
    except InputError as exc:
        raise InputError(f"rig: {exc}") from None
    return rig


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


def _run_range(
    source, geometry, options, lo, hi, progress=None, warm_up=0, fid_gradients=None, frames=None
):
    """Track frames lo..hi-1 of an open source; returns the per-frame columns.

    ``warm_up`` frames before ``lo`` are tracked first and not reported: a spot whose centre
    lies within the noise of a half pixel has two self-consistent windows, and which one a
    fit settles in depends on where the search came from; after a few tracked frames the
    searches come from where a single pass's would. ``fid_gradients``: the film's
    :func:`fiducial_gradients` (measured over lo..hi-1 when not given). ``frames``: frames
    already read (index -> Frame, as :func:`fiducial_gradients` keeps them), taken (and
    dropped) instead of reading them again.
    """
    frames = {} if frames is None else frames
    full = source.full_scale
    if fid_gradients is None:
        fid_gradients = fiducial_gradients(source, geometry, options, lo, hi)
    tracker = Tracker(geometry, options, full, fid_gradients)
    first = max(lo - warm_up, 0)
    # every frame to decode, in the order they are tracked, read ahead while one is tracked
    kept = frozenset(frames)
    wanted = chain(range(max(first - 1, 0), lo), (i for i in range(lo, hi) if i not in kept))
    with closing(read_ahead(source, wanted)) as reads:
        return _track_range(tracker, reads, lo, hi, first, progress, frames)


def _track_range(tracker, reads, lo, hi, first, progress, frames):
    """:func:`_run_range`'s pass over the frames: from ``frames``, else the next of ``reads``."""
    if first > 0:
        tracker.prev_image = next(reads).image
    for _ in range(first, lo):
        tracker.step(next(reads))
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
        frame = frames.pop(lo + k, None)
        if frame is None:
            frame = next(reads)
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


#: Seconds a tracking worker gets to exit after SIGTERM before it is killed.
STOP_GRACE = 2.0


def _worker_start(processes):
    """Initializer of a tracking worker: SIGINT left to the parent, the cores shared."""
    ignore_interrupts()
    share_cores(processes)


def _in_workers(tasks, workers, progress):
    """Each task's columns (``_worker``), computed by ``workers`` spawned processes.

    A Ctrl-C reaches the whole process group: the workers ignore it and this process, when
    it stops, ends them (they write nothing) before it raises on.
    """
    pool = None
    try:
        with starting_workers():
            pool = ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_start,
                initargs=(workers,),
            )
            futures = [pool.submit(_worker, task) for task in tasks]
        parts = []
        for (*_, a, b, _), future in zip(tasks, futures, strict=True):
            parts.append(future.result())
            if progress is not None:
                progress(b - a)
    except BaseException:
        if pool is not None:
            stop_pool(pool, STOP_GRACE)
            # the last reference: its queues' semaphores are released now, or the resource
            # tracker warns of them ("leaked semaphore objects") after an interrupted exit
            pool = None
        raise
    pool.shutdown()
    return parts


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
        a rig whose camera cannot see or measure its marks (checked before the source is
        opened), or frames whose size is not the rig camera's.
    """
    geometry = _geometry(rig)
    options = options or TrackOptions()
    rate_source = "frame_rate argument"
    if frame_rate is None:
        frame_rate, rate_source = geometry.camera.frame_rate, "rig's [camera] frame_rate"
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: expected a positive integer, got {workers!r}")
    src, owned = _open(source, frame_rate, rate_source)
    try:
        _check(src, geometry)
        _check_codec(src)
        n_all = src.n_frames
        stop = n_all if stop is None else min(int(stop), n_all)
        start = max(int(start), 0)
        if stop <= start:
            raise InputError(f"frames {start}..{stop}: empty range; the source has {n_all}")
        summary = src.summary()
        reopenable = not isinstance(src, ArraySource)
        single = workers == 1 or not reopenable or stop - start < 2 * workers
        # one process: the gradient pass's frames are kept for the tracking pass
        kept = {} if single else None
        grads = fiducial_gradients(src, geometry, options, start, stop, keep=kept)
        if single:
            cols = _run_range(
                src, geometry, options, start, stop, progress, fid_gradients=grads, frames=kept
            )
            kept.clear()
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
            parts = _in_workers(tasks, workers, progress)
            cols = {
                k: (
                    sum((p[k] for p in parts), [])
                    if k == "messages"
                    else np.concatenate([p[k] for p in parts])
                )
                for k in parts[0]
            }
        cols["quality"] = cols["quality"].astype(str)
        _check_mirror(src, geometry, options, cols["quality"], start)
        _check_polarity(src, geometry, options, cols["quality"], start)
        _check_sigma(src.path, cols)
    finally:
        if owned:
            src.close()
    cols["messages"] = tuple(cols["messages"])
    return TrackResult(**cols, source=summary)


#: Order of the differences whose scatter gives an angle's frame-to-frame noise: white noise
#: grows by sqrt(C(2k, k)) in them (30x at k = 6), a motion sampled many times a period
#: shrinks as (omega dt)^k (the seed film's: 1e-7 rad against 6e-4 rad of its noise).
SCATTER_ORDER = 6
#: Fewest such differences for the scatter to be worth comparing (the MAD of ~60 loses
#: some 15 % of precision, under the margin below).
SCATTER_MIN = 60
#: Scatter over the median sigma above which the sigmas are said to be too small. On one
#: seed film re-delivered 70 ways it tracked the truth's RMS error over sigma: 1.1 / 0.8 as
#: rendered, 2.2 after a Gaussian smoothing, 3.4 / 2.9 as mp4v video, 22 after an
#: auto-levels stretch that clips (truth: 1.05 / 0.94, 2.3, 3.2, 26).
SCATTER_WARN = 1.5


def _even_runs(t, x):
    """Runs (index arrays) of consecutive measured samples of ``x`` evenly spaced in ``t``.

    A lost, duplicate or dropped frame, or a gap in the numbering, ends a run.
    """
    ok = np.isfinite(x)
    both = ok[1:] & ok[:-1]
    if not both.any():
        return []
    dt = np.diff(t)
    step = float(np.median(dt[both]))
    link = both & (np.abs(dt - step) <= 0.01 * step)
    return [r for r in np.split(np.arange(len(x)), np.flatnonzero(~link) + 1) if ok[r[0]]]


def _scatter(x, runs, k=SCATTER_ORDER):
    """Robust frame-to-frame noise [rad] of ``x``: the k-th differences' MAD over sqrt(C(2k,k)).

    Over the ``runs`` of :func:`_even_runs`. Also returns the count of differences; NaN and
    0 when no run is longer than k.
    """
    d = [np.diff(x[r], k) for r in runs if len(r) > k]
    if not d:
        return np.nan, 0
    d = np.concatenate(d)
    mad = 1.4826 * float(np.median(np.abs(d - np.median(d))))
    return mad / math.sqrt(math.comb(2 * k, k)), len(d)


def _check_sigma(path, cols):
    """Warn when an angle's frame-to-frame scatter is well above the tracker's sigma.

    The sigma is the spot fits' propagated pixel noise, modelled as independent pixels of
    a variance that follows the level. A film processed after capture (smoothing, a tone
    curve, clipped levels, an inter-frame codec) breaks that model; the scatter of its
    angles from frame to frame does not depend on it. A scatter that differs between the
    orders 4 and 8 holds motion as well as noise, and is not compared.
    """
    for axis in ("alpha", "beta"):
        x, sigma = cols[axis], cols[f"sigma_{axis}"]
        runs = _even_runs(cols["t_s"], x)
        scatter, n = _scatter(x, runs)
        if n < SCATTER_MIN or not np.isfinite(sigma).any():
            continue
        low, high = (_scatter(x, runs, SCATTER_ORDER + k)[0] for k in (-2, 2))
        if not abs(low / high - 1.0) < 0.3:
            continue
        ratio = scatter / float(np.nanmedian(sigma))
        if ratio > SCATTER_WARN:
            logger.warning(
                "%s: %s's frame-to-frame scatter is %.1fx its median sigma: the film's noise "
                "is not what the tracker models (smoothing, a tone curve, clipped levels or "
                "compression after capture?), and its sigmas are too small by about that",
                path,
                axis,
                ratio,
            )


def _check_codec(src):
    """Warn, once for the film (not in each worker), of a video whose codec hides errors.

    An inter-frame codec predicts each frame from its neighbours: errors carried that way do
    not show in one frame's residuals, which the sigma comes from.
    """
    if getattr(src, "inter_frame", False):
        logger.warning(
            "%s: %s is an inter-frame codec: each frame is predicted from its neighbours, "
            "and errors carried that way do not show in one frame's residuals, so the "
            "tracker's sigma can be several times too small (3x measured on MPEG-4 "
            "Part 2); for sigma you can trust, give the frames, MJPG or lossless video",
            src.path,
            src.header["fourcc"],
        )


def _check_polarity(src, geometry, options, quality, start):
    """Refuse a film none of whose frames is solved when its marks show the other polarity.

    A negative film (or a rig whose marks' ``polarity`` is the other way) finds no mark:
    the first :data:`MIRROR_CHECK_FRAMES` readable frames are tracked again with every
    mark's polarity swapped, and a film solved in most of them that way is refused saying
    so (it ended "no frame could be tracked", as any film without its marks does).
    """
    if np.isin(quality, TRACKED_FLAGS).any():
        return
    readable = np.flatnonzero(quality != "unreadable")
    if len(readable) < MIRROR_CHECK_FRAMES:
        return
    swap = {"light": "dark", "dark": "light"}
    other = geometry.replace(
        model_marks=tuple(replace(m, polarity=swap[m.polarity]) for m in geometry.model_marks),
        fiducials=tuple(replace(m, polarity=swap[m.polarity]) for m in geometry.fiducials),
    )
    lo, hi, theirs = _tried(src, other, options, start + int(readable[0]))
    solved = int(np.isin(theirs, TRACKED_FLAGS).sum())
    if solved >= 0.75 * (hi - lo):
        raise InputError(
            f"{src.path}: no mark is found as the rig draws them, but with every mark's "
            f"polarity the other way {solved} of frames {lo}..{hi - 1} are solved: a "
            "negative film? invert the film, or swap polarity in the rig's marks"
        )


#: Share of a film's solved frames that, when partial, has it tried with the rig's mirror the
#: other way (a film saved without the mirror's flip finds the marks of the model's mirror
#: image: every frame partial, beta's sign reversed, a small sigma).
MIRROR_CHECK_SHARE = 0.5
#: Frames tried with the mirror the other way.
MIRROR_CHECK_FRAMES = 8


def _tried(src, other, options, lo):
    """Frames lo .. lo + MIRROR_CHECK_FRAMES - 1 tracked again through ``other``.

    Returns (lo, hi, their quality flags) for the frames lo .. hi - 1 the source has.
    """
    hi = min(lo + MIRROR_CHECK_FRAMES, src.n_frames)
    return lo, hi, _run_range(src, other, options, lo, hi)["quality"].astype(str)


def _check_mirror(src, geometry, options, quality, start):
    """Refuse a film whose images are mirrored against the rig's ``[camera] mirrored``.

    Only a film whose poses are mostly partial is tried: the first
    :data:`MIRROR_CHECK_FRAMES` of its solved frames are tracked again with the camera's
    mirror the other way. When that finds every mark in most of them, and in more than
    twice as many as the rig as given, the film is the mirror image of what the rig says.
    """
    solved = np.isin(quality, TRACKED_FLAGS)
    if solved.sum() < MIRROR_CHECK_FRAMES or (quality == "partial").sum() < (
        MIRROR_CHECK_SHARE * solved.sum()
    ):
        return
    cam = geometry.camera
    other = geometry.replace(camera=cam.replace(mirrored=not cam.mirrored))
    lo, hi, tried = _tried(src, other, options, start + int(np.flatnonzero(solved)[0]))
    theirs = int((tried == "ok").sum())
    mine = int((quality[lo - start : hi - start] == "ok").sum())
    if theirs >= 0.75 * (hi - lo) and theirs > 2 * mine:
        raise InputError(
            f"{src.path}: the film is the mirror image of what the rig says: with [camera] "
            f"mirrored = {str(not cam.mirrored).lower()} every mark is found in {theirs} of "
            f"frames {lo}..{hi - 1}, as given in {mine} (most frames partial, beta's sign "
            "reversed); set mirrored in the rig to match the film, or flip the film"
        )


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
