"""Spot detection: sub-pixel centres by the spot-model fit, honest covariances, statuses."""

import numpy as np
import pytest
from scipy.special import erfc

from tracking._detect import (
    BAD_FIT,
    EDGE,
    FAR,
    NO_SPOT,
    OK,
    DetectOptions,
    find_candidates,
    fit_spots,
)

FULL = 255.0


def draw_mark(image, cx, cy, radius, blur, dot, surround, surround_ratio=2.2):
    """A light (or dark) disc on a disc-shaped surround, blurred edges (float levels 0..1)."""
    h, w = image.shape
    y, x = np.mgrid[0:h, 0:w]
    rho = np.hypot(x - cx, y - cy)
    for r, level in ((radius * surround_ratio, surround), (radius, dot)):
        a = 0.5 * erfc((rho - r) / (np.sqrt(2) * blur))
        image += a * (level - image)
    return image


def grain(image, rng, g):
    """The synth noise model: sigma = g sqrt((I + 0.05) / 1.05) at level I (full scale 1)."""
    return image + g * np.sqrt((np.clip(image, 0, None) + 0.05) / 1.05) * rng.normal(
        size=image.shape
    )


def to_u8(image):
    return np.clip(np.rint(image * FULL), 0, 255).astype(np.uint8)


def thresholded_centroid(image, cx, cy, half=8):
    """The pixel-locking baseline: centroid of the pixels above the mid level."""
    x0, y0 = int(round(cx)) - half, int(round(cy)) - half
    win = image[y0 : y0 + 2 * half + 1, x0 : x0 + 2 * half + 1].astype(float)
    mask = win > (win.max() + win.min()) / 2
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean() + x0, ys.mean() + y0])


def random_marks(seed, count):
    """Clean light marks (radius 3.5 px, edge blur 0.7 px) on a 40x40 px wall, one at a time.

    Each centre is random in [20, 21) px on both axes. Yields ``(rng, cx, cy, image)``, the
    generator passed on for what a test draws next.
    """
    rng = np.random.default_rng(seed)
    for _ in range(count):
        cx, cy = rng.uniform(20, 21, 2)
        yield rng, cx, cy, draw_mark(np.full((40, 40), 0.42), cx, cy, 3.5, 0.7, 0.92, 0.06)


def test_fit_beats_the_pixel_locking_floor_of_a_thresholded_centroid():
    fit_err, cen_err = [], []
    for _, cx, cy, img in random_marks(1, 60):
        im8 = to_u8(img)  # noise-free but quantised
        spots = fit_spots(im8, [[cx + 0.6, cy - 0.6]], [3.5], [1.0], FULL)
        assert spots.status[0] == OK
        fit_err.append(spots.centres[0] - (cx, cy))
        cen_err.append(thresholded_centroid(im8, cx, cy) - (cx, cy))
    fit_rms = np.sqrt(np.mean(np.square(fit_err)))
    cen_rms = np.sqrt(np.mean(np.square(cen_err)))
    # The thresholded centroid locks to the pixel grid at the few-hundredths level; the model
    # fit matches the rendered profile and is left with 8-bit quantisation only (~1e-3 px).
    assert cen_rms > 0.015
    assert fit_rms < 0.003
    assert fit_rms < cen_rms / 10


@pytest.mark.parametrize("polarity", [1.0, -1.0])
def test_reported_covariance_matches_the_scatter_under_grain(polarity):
    rng = np.random.default_rng(7)
    dot, surround = (0.92, 0.06) if polarity > 0 else (0.06, 0.92)
    errs, sds = [], []
    for _ in range(300):
        cx, cy = rng.uniform(24, 26, 2)
        img = draw_mark(np.full((50, 50), 0.42), cx, cy, 3.5, 0.7, dot, surround)
        im8 = to_u8(grain(img, rng, 0.015))
        pred = np.array([[cx, cy]]) + rng.normal(0, 1.0, 2)
        spots = fit_spots(im8, pred, [3.5], [polarity], FULL)
        assert spots.status[0] == OK
        errs.append(spots.centres[0] - (cx, cy))
        sds.append(np.sqrt(np.diag(spots.cov[0])))
    errs, sds = np.array(errs), np.array(sds)
    ratio = np.median(sds, axis=0) / np.sqrt(np.mean(errs**2, axis=0))
    # 300 draws: the RMS of the errors is known to ~ 1/sqrt(2 * 300) = 4 %; allow 20 %.
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    # and unbiased: mean error within 4 standard errors
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * errs.std(axis=0) / np.sqrt(len(errs)))


def test_result_does_not_depend_on_the_exact_prediction():
    # The window is centred on an integer pixel found from the prediction, so predictions
    # that lead to the same pixel give bit-identical centres (what makes --workers exact).
    rng = np.random.default_rng(3)
    img = draw_mark(np.full((40, 40), 0.42), 19.37, 20.81, 3.5, 0.7, 0.92, 0.06)
    im8 = to_u8(grain(img, rng, 0.015))
    fits = [
        fit_spots(im8, [[19.37 + dx, 20.81 + dy]], [3.5], [1.0], FULL).centres[0]
        for dx, dy in [(0, 0), (1.5, -1.2), (-2.0, 0.4), (0.3, 2.1)]
    ]
    for f in fits[1:]:
        assert np.array_equal(f, fits[0])


def test_dust_on_a_mark_is_downweighted():
    shifts_robust, shifts_plain = [], []
    for rng, cx, cy, img in random_marks(11, 30):
        # a dark speck of radius 1.2 px on the mark's edge
        ang = rng.uniform(0, 2 * np.pi)
        sx, sy = cx + 3.5 * np.cos(ang), cy + 3.5 * np.sin(ang)
        speck = draw_mark(np.zeros((40, 40)), sx, sy, 1.2, 0.6, 1.0, 0.0, surround_ratio=1.0)
        img = img * (1 - 0.7 * speck)
        im8 = to_u8(grain(img, rng, 0.015))
        robust = fit_spots(im8, [[cx, cy]], [3.5], [1.0], FULL)
        plain = fit_spots(im8, [[cx, cy]], [3.5], [1.0], FULL, DetectOptions(outlier=1e9))
        shifts_robust.append(np.hypot(*(robust.centres[0] - (cx, cy))))
        shifts_plain.append(np.hypot(*(plain.centres[0] - (cx, cy))))
    # the speck pulls a plain least-squares fit by ~0.15 px; the robust passes leave ~0.02 px
    # (measured 0.021 vs 0.155 for this seed): require a factor 3
    assert np.median(shifts_robust) < np.median(shifts_plain) / 3


def test_statuses_edge_no_spot_and_far():
    rng = np.random.default_rng(5)
    img = draw_mark(np.full((60, 60), 0.42), 30.2, 29.7, 3.5, 0.7, 0.92, 0.06)
    im8 = to_u8(grain(img, rng, 0.015))
    spots = fit_spots(
        im8,
        [[30.0, 30.0], [2.0, 30.0], [30.0, 55.0], [36.0, 30.0]],
        [3.5, 3.5, 3.5, 3.5],
        [1.0, 1.0, 1.0, -1.0],
        FULL,
        DetectOptions(max_shift=1.0),
    )
    assert spots.status[0] == OK
    assert spots.status[1] == EDGE  # the window leaves the frame
    assert spots.status[2] == EDGE
    # a dark mark looked for on a light one: nothing of that polarity there (the fit may
    # also wander off and fail outright: any of these is "not found")
    assert spots.status[3] in (NO_SPOT, FAR, BAD_FIT)
    assert np.all(np.isnan(spots.centres[1:]))
    # a prediction 5 px off with max_shift of one radius: found, but too far
    far = fit_spots(im8, [[33.0, 32.0]], [3.5], [1.0], FULL, DetectOptions(max_shift=0.5))
    assert far.status[0] == FAR


def test_flat_noise_has_no_spot():
    rng = np.random.default_rng(2)
    im8 = to_u8(grain(np.full((40, 40), 0.3), rng, 0.015))
    spots = fit_spots(im8, [[20.0, 20.0]], [3.5], [1.0], FULL)
    assert spots.status[0] != OK


def test_find_candidates_finds_every_mark_and_nothing_else():
    rng = np.random.default_rng(4)
    img = np.full((120, 160), 0.42)
    truth = np.array([[30.3, 40.6], [80.8, 30.1], [120.5, 90.4], [60.2, 100.7]])
    for cx, cy in truth:
        draw_mark(img, cx, cy, 3.5, 0.7, 0.92, 0.06)
    im8 = to_u8(grain(img, rng, 0.015))
    cand = find_candidates(im8, 3.5, 1.0, FULL)
    assert len(cand) == len(truth)
    d = np.linalg.norm(cand[:, None] - truth[None], axis=2).min(axis=0)
    assert np.all(d < 1.0)  # integer-pixel candidates


def _bare_mark_on_a_shaded_wall(cx, cy, radius, gradient, size=40, sub=8):
    """A light disc painted straight on a wall whose level changes across the frame.

    Drawn independently of the spot model: the disc is rasterised by ``skimage.draw.disk``
    on an 8x finer grid over a linear wall, blurred by ``skimage.filters.gaussian`` (0.7 px)
    and averaged back to pixels (``skimage.transform.downscale_local_mean``). Returns the
    image and the centre of the disc as drawn (``skimage.measure.regionprops`` of the
    rasterised disc: the fine grid's staircase moves it by a few thousandths of a pixel).
    """
    from skimage.draw import disk
    from skimage.filters import gaussian
    from skimage.measure import regionprops
    from skimage.transform import downscale_local_mean

    n = size * sub
    fine_x = (np.arange(n) + 0.5) / sub - 0.5
    wall = 0.42 + gradient[0] * fine_x[None, :] + gradient[1] * fine_x[:, None]
    mask = np.zeros(wall.shape, np.uint8)
    rr, cc = disk(((cy + 0.5) * sub - 0.5, (cx + 0.5) * sub - 0.5), radius * sub, shape=wall.shape)
    mask[rr, cc] = 1
    wall[mask == 1] = 0.92
    fy, fx = regionprops(mask)[0].centroid
    drawn = np.array([(fx + 0.5) / sub - 0.5, (fy + 0.5) / sub - 0.5])
    return downscale_local_mean(gaussian(wall, 0.7 * sub), (sub, sub)), drawn


def test_a_static_mark_on_a_shaded_wall_is_unbiased_with_its_gradient_held():
    # A wall gradient of 0.08 grey levels a pixel (8-bit) across a bare mark: one frame's
    # grain (0.015 of full scale, ~2.5 levels) hides it, so a plain fit leaves it out and
    # its centre is pulled the same way in every frame. Measured over many frames and held
    # fixed, the gradient leaves the centre unbiased.
    rng = np.random.default_rng(5)
    gradient = np.array([0.08, -0.06]) / FULL  # [full scale / px]
    cx, cy, radius = 20.3, 19.6, 4.0
    ideal, drawn = _bare_mark_on_a_shaded_wall(cx, cy, radius, gradient)
    shapes = [np.eye(2) * radius**2]
    plain, held, measured = [], [], []
    for _ in range(500):
        im8 = to_u8(grain(ideal, rng, 0.015))
        args = (im8, [[cx, cy]], [radius], [1.0], FULL)
        plain.append(fit_spots(*args, shapes=shapes).centres[0] - drawn)
        held.append(fit_spots(*args, shapes=shapes, gradients=[gradient * FULL]).centres[0] - drawn)
        measured.append(fit_spots(*args, shapes=shapes, fit_gradients=True).gradients[0])
    plain, held, measured = np.array(plain), np.array(held), np.array(measured)

    def z(errors):  # the mean error in standard errors of the mean
        return np.abs(errors.mean(axis=0)) / (errors.std(axis=0) / np.sqrt(len(errors)))

    # 500 draws: the mean is known to ~0.0004 px; the plain fit's pull (~0.003 px) is many
    # standard errors, the held fit's within the 4 of chance (and within 0.001 px).
    assert np.max(z(plain)) > 4, plain.mean(axis=0)
    assert np.all(z(held) < 4), held.mean(axis=0)
    assert np.all(np.abs(held.mean(axis=0)) < 1e-3)
    # the gradient measured frame by frame averages to the wall's
    assert np.all(z(measured - gradient * FULL) < 4), measured.mean(axis=0)
    # and holding it costs no precision: the same scatter as the plain fit's (within 10 %)
    assert np.all(held.std(axis=0) < 1.1 * plain.std(axis=0))
