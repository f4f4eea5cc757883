"""Detection: sub-pixel centres of circular marks by a least-squares fit of a spot model.

The spot model
--------------
A mark is imaged as a filled disc blurred by the optics, the pixel aperture, defocus and
motion; its profile is modelled as

    I(x, y) = b + a * erfc((rho - R) / (sqrt(2) s)) / 2,    rho = |(x, y) - (cx, cy)|,

with six parameters: centre ``(cx, cy)`` [px], amplitude ``a`` (positive for a light mark,
negative for a dark one) and background ``b`` [grey levels], radius ``R`` and edge blur
``s`` [px]. Fitting the whole profile (rather than thresholding and taking a centroid) uses
every pixel of the edge, so the centre reaches the localisation limit
``(sigma_n / C) sqrt(2 s / (sqrt(pi) R))`` instead of stalling at the 0.02-0.04 px
pixel-locking floor of a thresholded centroid.

Noise model and weights
-----------------------
Film grain and photon noise grow with the level: the variance of a pixel is taken
proportional to ``level / full_scale + noise_floor``. The pixels are weighted by the inverse
of that shape (from the model at the start of each pass), so the fit is the maximum-likelihood
one; the overall noise scale is estimated from the weighted residuals, and the centre's
covariance is ``scale^2 (J^T W J)^-1``. When a pixel is far off the first fit, robust passes
follow (Huber, then Tukey biweight on the median-absolute-deviation scale of the residuals),
so a dust speck or a scratch across the mark pulls the centre little.

Windows
-------
Only a small disc of pixels around each mark is read: radius ``1.6 R0 + 0.2`` [px] for a
mark of nominal image radius ``R0``. The mark must therefore have a uniform surround of at
least 1.9 radii (rig.md asks for 2.5). The disc is centred on an *integer* pixel found by
iterated local centroids from the predicted position, so the fitted centre depends only on
the image and not on the exact prediction: tracking a frame after its predecessor or
re-acquiring it from scratch gives the same numbers, which makes ``--workers`` runs identical.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from stabfit_common import checked_options, non_negative, positive, whole
from tracking._errors import InputError
from tracking._spot_fit import BAD_FIT, CLUTTER, EDGE, FAR, NO_SPOT, OK, fit_spots_kernel

STATUS_NAMES = {
    OK: "ok",
    EDGE: "too close to the frame edge",
    NO_SPOT: "no spot of the expected polarity",
    BAD_FIT: "spot fit failed or implausible",
    FAR: "found too far from its prediction",
    CLUTTER: "rim partly hidden or crossed by an edge (clutter)",
}


@checked_options(
    InputError,
    noise_floor=positive(),
    min_snr=non_negative(),
    max_shift=positive(),
    huber=positive(),
    tukey=positive(),
    outlier=positive(allow_inf=True),
    max_iter=whole(1),
)
@dataclass(frozen=True)
class DetectOptions:
    """Settings of the spot fit.

    Parameters
    ----------
    noise_floor : float
        Pixel-noise variance shape ``level / full_scale + noise_floor`` (relative units).
    min_snr : float
        Smallest accepted amplitude, in units of the fitted pixel-noise scale.
    max_shift : float
        Largest accepted distance of a fitted centre from its prediction, in nominal radii.
    huber : float
        Huber threshold of the first robust pass, in residual-scale units.
    tukey : float
        Tukey-biweight threshold of the two further robust passes (pixels beyond it get no
        weight), in residual-scale units.
    outlier : float
        A pixel this many residual-scale units off the first fit calls for the robust passes.
    max_iter : int
        Levenberg-Marquardt iterations per pass.
    """

    noise_floor: float = 0.05
    min_snr: float = 8.0
    max_shift: float = 2.0
    huber: float = 2.0
    tukey: float = 4.685
    outlier: float = 5.0
    max_iter: int = 20


def mask_radius(radius):
    """Radius of the disc of pixels read around a mark of nominal image radius [px]."""
    return 1.6 * np.asarray(radius, dtype=float) + 0.2


@dataclass(frozen=True, eq=False)
class Spots:
    """Fitted spots.

    Attributes
    ----------
    centres : ndarray of shape (K, 2) [px]
        Fitted centres (x, y), NaN where the fit failed.
    cov : ndarray of shape (K, 2, 2) [px^2]
        Covariance of each centre from the fit (noise scale from the residuals).
    amplitude, background : ndarray of shape (K,) [grey levels]
    radius, blur : ndarray of shape (K,) [px]
        Fitted disc radius ``R`` and edge blur ``s``.
    noise : ndarray of shape (K,) [grey levels]
        Pixel-noise standard deviation at the background level, from the residuals.
    rim_misfit : ndarray of shape (K,)
        RMS residual over the rim's pixels, in units of the noise and the 1 % profile
        allowance combined (about 1 for a clean spot; large when clutter crosses the rim).
    status : ndarray of shape (K,) of int
        0 ok; see :data:`STATUS_NAMES`.
    gradients : ndarray of shape (K, 2) [grey levels / px]
        The background's gradient (x, y) outside the rim in each fit: held fixed, fitted
        (``fit_gradients``), or 0.
    """

    centres: np.ndarray
    cov: np.ndarray
    amplitude: np.ndarray
    background: np.ndarray
    radius: np.ndarray
    blur: np.ndarray
    noise: np.ndarray
    status: np.ndarray
    rim_misfit: np.ndarray = None
    gradients: np.ndarray = None

    @property
    def ok(self):
        """Whether each spot was found, shape (K,) bool."""
        return self.status == OK


def ellipse_metrics(shapes):
    """Unit-determinant quadratic forms ``Q`` (q00, q01, q11) of ellipse matrices.

    Parameters
    ----------
    shapes : array_like of shape (K, 2, 2) [px^2]
        Ellipse matrices ``S`` (outline ``v^T S^-1 v = 1``).

    Returns
    -------
    ndarray of shape (K, 3)
        ``Q = S^-1 sqrt(det S)``: ``sqrt(v^T Q v)`` is the distance in units of the
        ellipse's mean radius ``(det S)^(1/4)``, 1 x that on the outline.
    """
    s = np.asarray(shapes, dtype=float).reshape(-1, 2, 2)
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    root = np.sqrt(np.maximum(det, 1e-300))
    return np.column_stack([s[:, 1, 1] / root, -s[:, 0, 1] / root, s[:, 0, 0] / root])


def fit_spots(
    image,
    predicted,
    radii,
    polarity,
    full_scale,
    options=None,
    shapes=None,
    gradients=None,
    fit_gradients=False,
):
    """Fit the spot model to marks near their predicted positions.

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8 or uint16
        Grey frame.
    predicted : array_like of shape (K, 2) [px]
        Predicted centres (x, y); a fit starts within about one radius of the true centre.
    radii : array_like of shape (K,) [px]
        Nominal image radii of the marks (they set the window, not the fit).
    polarity : array_like of shape (K,)
        +1 for light marks, -1 for dark ones.
    full_scale : float
        Largest grey level of the film (255, 1023, 4095, 65535).
    options : DetectOptions, optional
    shapes : array_like of shape (K, 2, 2) [px^2], optional
        Predicted image ellipses of the marks (``RigGeometry.mark_images``): the spot model
        is then the blurred ellipse of that orientation and axis ratio (its size, centre
        and blur still fitted), and a spot whose rim the model does not describe (an edge
        across it, part of it hidden) is rejected as clutter. Default: circles, no clutter
        test (a search for marks whose shapes are not yet known).
    gradients : array_like of shape (K, 2) [grey levels / px], optional
        The background's gradient (x, y) across each window outside the rim, held fixed in
        the fit (the wall's shading around a static fiducial, measured over many frames).
        Default 0; NaN rows count as 0.
    fit_gradients : bool
        Fit the gradient in every spot (to measure it; no harmonic refit then).

    Returns
    -------
    Spots
    """
    opt = options or DetectOptions()
    pred = np.ascontiguousarray(predicted, dtype=np.float64).reshape(-1, 2)
    k = len(pred)
    if shapes is None:
        qs = np.tile([1.0, 0.0, 1.0], (k, 1))
    else:
        qs = np.ascontiguousarray(ellipse_metrics(shapes))
    grads = np.zeros((k, 2))
    if gradients is not None:
        grads = np.nan_to_num(np.asarray(gradients, dtype=np.float64).reshape(k, 2))
    return fit_prepared(
        image,
        pred,
        np.ascontiguousarray(radii, dtype=np.float64),
        np.ascontiguousarray(polarity, dtype=np.float64),
        qs,
        np.ascontiguousarray(grads),
        fit_gradients,
        shapes is not None,
        full_scale,
        opt,
    )


def fit_prepared(image, pred, radii, polarity, qs, grads, fit_gradients, check_rim, full, opt):
    """:func:`fit_spots` on arguments already in the kernel's form.

    ``pred`` (K, 2), ``radii``, ``polarity`` (K,), ``qs`` (K, 3: :func:`ellipse_metrics`, or
    (1, 0, 1) for circles) and ``grads`` (K, 2, no NaN) are C-contiguous float64 arrays;
    ``check_rim`` is whether shapes were given; ``opt`` a :class:`DetectOptions`. The
    tracker calls this once a frame with the arrays that do not change kept from frame to
    frame.
    """
    k = len(pred)
    out = np.empty((k, 11))
    cov = np.empty((k, 2, 2))
    pred_safe = np.where(np.isfinite(pred), pred, -1e6)
    fit_spots_kernel(
        image,
        pred_safe,
        radii,
        polarity,
        qs,
        grads,
        bool(fit_gradients),
        bool(check_rim),
        float(full),
        float(opt.noise_floor),
        float(opt.min_snr),
        float(opt.max_shift),
        float(opt.huber),
        float(opt.tukey),
        float(opt.outlier),
        int(opt.max_iter),
        out,
        cov,
    )
    status = out[:, 7].astype(np.int64)
    bad = status != OK
    centres = out[:, :2].copy()
    centres[bad] = np.nan
    return Spots(
        centres=centres,
        cov=cov,
        amplitude=out[:, 2],
        background=out[:, 3],
        radius=out[:, 4],
        blur=out[:, 5],
        noise=out[:, 6],
        rim_misfit=out[:, 8],
        status=status,
        gradients=out[:, 9:11].copy(),
    )


def find_candidates(image, radius, polarity, full_scale, max_candidates=200):
    """Candidate mark centres anywhere in a frame (for acquisition after a loss).

    A band-pass (difference of Gaussians matched to the mark radius) responds to discs of
    about that radius; its local maxima above a threshold set from the frame's own noise
    (median absolute deviation of the response) are candidates.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        Grey frame.
    radius : float
        Typical mark radius in the image [px].
    polarity : {+1, -1}
        Light (+1) or dark (-1) marks.
    full_scale : float
        Largest grey level.
    max_candidates : int
        At most this many, strongest first.

    Returns
    -------
    ndarray of shape (N, 2) [px]
        Integer-pixel candidate centres (x, y), strongest response first.
    """
    img = image.astype(np.float32) * np.float32(polarity / full_scale)
    s1 = max(0.55 * radius, 0.8)
    s2 = 1.6 * radius
    band = cv2.GaussianBlur(img, (0, 0), s1) - cv2.GaussianBlur(img, (0, 0), s2)
    size = int(2 * round(radius) + 1)
    peaks = band == cv2.dilate(band, np.ones((size, size), np.uint8))
    mad = float(np.median(np.abs(band - np.median(band))))
    threshold = max(12.0 * 1.4826 * mad, 0.03)
    ys, xs = np.nonzero(peaks & (band > threshold))
    if len(xs) == 0:
        return np.zeros((0, 2))
    strength = band[ys, xs]
    order = np.argsort(-strength, kind="stable")[:max_candidates]
    return np.column_stack([xs[order], ys[order]]).astype(float)
