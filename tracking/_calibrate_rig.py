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
given; :func:`tracking._rig_adjustment._covariance`). The report gives
per-frame and per-mark RMS residuals [px] before and after, and the known-angle errors of a
pose solved in each frame with the prior and with the calibrated geometry.

The steps live in their own modules: :mod:`tracking._known_angles` (the CSV),
:mod:`tracking._rig_fiducials` (step 1), :mod:`tracking._rig_adjustment` (steps 2 and 3),
:mod:`tracking._rig_intrinsics` (a camera file's intrinsics as a prior) and
:mod:`tracking._rig_result` (the result and its outputs); this module is the driver.
"""

import logging
import math

import numpy as np
from scipy.optimize import least_squares

from tracking._camera import Camera
from tracking._detect import fit_spots
from tracking._errors import InputError
from tracking._geometry import (
    RigGeometry,
    load_geometry,
)
from tracking._known_angles import KnownAngles, load_known_angles
from tracking._register import fit_registration
from tracking._rig_adjustment import (
    _F_SCALE,
    MIN_MARKS,
    Undetermined,
    _covariance,
    _Model,
    _solve_angles,
)
from tracking._rig_fiducials import (
    MIN_FIDUCIALS,
    _spots,
    camera_pose_from_fiducials,
    identify_fiducials_robust,
)
from tracking._rig_intrinsics import _intrinsics, _intrinsics_basis, _intrinsics_covariance
from tracking._rig_result import RigCalibration

logger = logging.getLogger("tracking.calibrate_rig")


#: Fewest known-angle frames with marks found (the zero and two angles on each axis would
#: be the least that separates pivot, zeros and marks; four keeps some redundancy).
MIN_FRAMES = 4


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
        full = src.full_scale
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
            + ("" if camera is None else f", and that {camera} is this film's camera")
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
    fiducials_left_out = []
    for mk, found, measured in zip(geometry.fiducials, got, np.isfinite(median[:, 0]),
                                   strict=True):  # fmt: skip
        if not found:
            fiducials_left_out.append(
                (mk.name, f"not within {fiducial_gate:g} px of where the rig puts it")
            )
        elif not measured:
            fiducials_left_out.append((mk.name, "found in fewer than half the frames"))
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
    _check_marks_found(source, known, usable, np.array([im is not None for im in images]))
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
    names = model.names()
    try:
        cov = _covariance(model, jac, sol.fun)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except Undetermined as exc:
        raise InputError(_undetermined(source, exc.loadings, names, mark_sigma)) from None
    except np.linalg.LinAlgError:
        cov, std = None, np.full(len(x), np.nan)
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

    return RigCalibration(
        geometry=calibrated,
        prior=posed.replace(camera=cam0),
        frames=numbers,
        alpha=alpha,
        beta=beta,
        pnp_rms_px=pnp_rms,
        parameters=parameters,
        sigma_px=model.sigma_px,
        success=bool(sol.success),
        message=str(sol.message),
        cost=float(sol.cost),
        rejected=tuple(rejected),
        fiducials_left_out=tuple(fiducials_left_out),
        **_residual_report(model, x, x_prior, marks, calibrated, posed, geometry.model_marks),
    )


def _check_marks_found(source, known, usable, read):
    """Refuse frames whose marks are mostly not where the rig puts them at their angles.

    Marks missed in a few frames are a film's (a glint, a mark out of view); missed in most
    of the readable frames, or in every frame away from one axis's zero while the angles
    file moves both axes, they are the rig's or the angles': a mirrored camera declared
    unmirrored, beta's sign the other way, degrees for radians. The frames left would then
    fit a geometry that holds only at the angles they happen to share.
    """
    n_read, n_used = int(read.sum()), int(usable.sum())
    moved = [np.unique(a[read]).size > 1 for a in (known.alpha, known.beta)]
    kept = [np.unique(a[usable]).size > 1 for a in (known.alpha, known.beta)]
    lost_axis = [name for name, m, k in zip(("alpha", "beta"), moved, kept, strict=True)
                 if m and not k]  # fmt: skip
    if n_used * 2 >= n_read and not lost_axis:
        return
    if lost_axis:
        at = float(getattr(known, lost_axis[0])[usable][0]) + 0.0  # not "-0"
        what = f"only in the frames at {lost_axis[0]} = {at:g} rad"
    else:
        what = f"in only {n_used} of the {n_read} readable known-angle frames"
    raise InputError(
        f"{source}: the model marks are where the rig puts them {what}; check the rig's "
        "[camera] mirrored, the sign of beta and the angles' unit (radians) in "
        f"{known.path}"
    )


def _undetermined(source, loadings, names, mark_sigma):
    """The refusal of an adjustment that leaves a combination of unknowns free.

    Names the unknowns that carry it (weight over 0.1 of the unit vector; registrations and
    intrinsics, which have no names, by their group) and, when model marks are among them,
    the prior that alone would have held them.
    """
    weights = np.abs(loadings)
    carried = []
    for i in np.argsort(-weights):
        if weights[i] < 0.1:
            break
        label = names[i] if i < len(names) else "the frames' registrations or the intrinsics"
        if label not in carried:
            carried.append(label)
    marks = any("[" in n and not n.startswith(("rvec", "tvec", "pivot")) for n in carried)
    prior = "" if mark_sigma is None else f" (--mark-sigma {mark_sigma:g})"
    hint = (
        f"only the marks' prior{prior} holds them, too loosely; give the model marks' "
        "measured uncertainty (default: each mark's radius)"
        if marks
        else "check that the frames span several alpha and beta"
    )
    return f"{source}: the frames do not determine {', '.join(carried[:4])}: {hint}"


def _angle_errors(geometry, registered, alpha, beta):
    """Angles solved through ``geometry`` from each frame's registered marks, less the known.

    Returns
    -------
    ndarray of shape (N, 2) [rad]
        (alpha, beta) errors of each frame; NaN where too few marks were found.
    """
    err = np.full((len(alpha), 2), np.nan)
    for n in range(len(alpha)):
        a, b = _solve_angles(geometry, registered[n], alpha[n], beta[n])
        err[n] = (a - alpha[n], b - beta[n])
    return err


def _residual_report(model, x, x_prior, marks, calibrated, posed, model_marks):
    """The residual figures of the adjustment at its solution and at the prior.

    Parameters
    ----------
    model : _Model
    x, x_prior : ndarray
        The solution and the prior, packed.
    marks : ndarray of shape (N, M, 2) [px]
        The model marks found in each frame.
    calibrated, posed : RigGeometry
        The calibrated geometry and the prior posed on the fiducials.
    model_marks : sequence
        The rig's model marks (their names label ``mark_rms_px``).

    Returns
    -------
    dict
        :class:`RigCalibration`'s ``frame_rms_px``, ``frame_rms_prior_px``, ``mark_rms_px``,
        ``fiducial_rms_px``, ``n_outliers``, ``angle_error`` and ``angle_error_prior`` (the
        prior's with its registrations at zero).
    """
    rm, rf = model.pixel_residuals(x)
    rm_prior, _ = model.pixel_residuals(x_prior)
    d2, d2_prior = (np.where(model.mark_ok, np.sum(r**2, axis=2), np.nan) for r in (rm, rm_prior))
    mark_rms = {
        mk.name: float(np.sqrt(np.mean(d2[model.mark_ok[:, j], j])))
        if model.mark_ok[:, j].any()
        else float("nan")
        for j, mk in enumerate(model_marks)
    }
    res_all = np.concatenate([rm[model.mark_ok].ravel(), rf[model.fid_ok].ravel()])
    reg = model.unpack(x)[6]
    alpha, beta = model.alpha, model.beta
    return {
        "frame_rms_px": np.sqrt(np.nanmean(d2, axis=1)),
        "frame_rms_prior_px": np.sqrt(np.nanmean(d2_prior, axis=1)),
        "mark_rms_px": mark_rms,
        "fiducial_rms_px": float(np.sqrt(np.mean(np.sum(rf[model.fid_ok] ** 2, axis=1)))),
        "n_outliers": int(np.sum(np.abs(res_all) > 5 * model.sigma_px)),
        "angle_error": _angle_errors(calibrated, model._register(reg, marks), alpha, beta),
        "angle_error_prior": _angle_errors(
            posed, model._register(np.zeros_like(reg), marks), alpha, beta
        ),
    }


__all__ = ["calibrate_rig"]
