"""Renderer: mark centres, the pixel-centre convention, motion blur, seeded defects."""

import cv2
import numpy as np
import pytest

from synth._defects import Defects, defects_preset
from synth._errors import InputError
from synth._render import Renderer, draw_spot, jitter_matrix
from synth._scene import Appearance, ModelShape, default_shape
from tracking._seed_rig import default_geometry

APPEARANCE = Appearance()


def centroid(image, start, radius, level, iterations=8):
    """Intensity-weighted centroid of (image - level) in a disc, re-centred iteratively."""
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    c = np.array(start, dtype=float)
    for _ in range(iterations):
        window = (xs - c[0]) ** 2 + (ys - c[1]) ** 2 <= radius**2
        w = (image - level) * window
        c = np.array([(w * xs).sum(), (w * ys).sum()]) / w.sum()
    return c


def test_pixel_centre_convention():
    # Pixel (i, j) is centred at x = i, y = j: a spot at (10, 20) is symmetric about pixel
    # (10, 20), one at (10.5, 20) is symmetric about the edge between columns 10 and 11.
    img = np.zeros((40, 40), np.float32)
    draw_spot(img, 0, 0, 10.0, 20.0, 3.0, 0.6, 1.0)
    np.testing.assert_allclose(img[20, 7], img[20, 13], atol=1e-6)
    np.testing.assert_allclose(img[17, 10], img[23, 10], atol=1e-6)
    assert img[20, 10] == img.max()
    img = np.zeros((40, 40), np.float32)
    draw_spot(img, 0, 0, 10.5, 20.0, 3.0, 0.6, 1.0)
    np.testing.assert_allclose(img[20, 10], img[20, 11], atol=1e-6)
    np.testing.assert_allclose(img[20, 8], img[20, 13], atol=1e-6)
    # An offset patch (pixel [0, 0] at (5, 15)) draws the same spot at the same place.
    patch = np.zeros((20, 20), np.float32)
    draw_spot(patch, 5, 15, 10.5, 20.0, 3.0, 0.6, 1.0)
    np.testing.assert_array_equal(patch, img[15:35, 5:25])


def test_spot_centroid_is_exact_for_any_subpixel_position():
    rng = np.random.default_rng(20)
    for _ in range(30):
        cx, cy = rng.uniform(15, 25, 2)
        radius = rng.uniform(1.5, 6.0)
        img = np.zeros((40, 40), np.float32)
        draw_spot(img, 0, 0, cx, cy, radius, 0.577, 1.0)
        ys, xs = np.mgrid[0:40, 0:40]
        c = np.array([(img * xs).sum(), (img * ys).sum()]) / img.sum()
        # Symmetric, smooth profile sampled at pixel centres: the aliasing error of the
        # centroid is ~1e-4 px (float32 sums add ~1e-6); 2e-3 px is 5x below the 0.01 target.
        np.testing.assert_allclose(c, [cx, cy], atol=2e-3)


@pytest.mark.parametrize("jitter", [False, True])
def test_noise_free_mark_centres_match_the_projection(jitter):
    rng = np.random.default_rng(21)
    geometry = default_geometry()
    renderer = Renderer(geometry, default_shape(), APPEARANCE, Defects(), bit_depth=16)
    sigma = np.sqrt(APPEARANCE.psf_sigma**2 + 1 / 12)
    worst = 0.0
    for _ in range(6):
        alpha, beta = rng.uniform(-0.7, 0.7, 2)
        affine = None
        if jitter:
            affine = jitter_matrix(640, 480, *rng.normal(0, 0.7, 2), rng.normal(0, 2e-3))
        image = renderer.quantise(renderer.render([alpha], [beta], affine)) / 65535.0
        # The truth, from the geometry alone (not from the renderer).
        truth = geometry.project_marks(alpha, beta)
        if affine is not None:
            truth = truth @ affine[:, :2].T + affine[:, 2]
        radii = geometry.camera.pixel_radius(
            geometry.mark_positions_T(alpha, beta), [m.radius for m in geometry.model_marks]
        )
        for c, r in zip(truth, radii, strict=True):
            start = c + rng.uniform(-0.5, 0.5, 2)
            found = centroid(image, start, r + 4 * sigma, APPEARANCE.mark_dark)
            worst = max(worst, float(np.max(np.abs(found - c))))
    # The requirement: rendered centres within 0.01 px of the projection (16-bit
    # quantisation and the window's reach into the surround's edge add < 0.003 px).
    assert worst <= 0.01


def test_motion_blur_averages_the_sub_exposures():
    geometry = default_geometry()
    # A wide surround keeps the smeared surround's edge out of the centroid window.
    wide = Appearance(surround_ratio=4.0)
    renderer = Renderer(geometry, default_shape(), wide, Defects(exposure=1e-3))
    alphas = np.linspace(0.10, 0.13, 9)  # a fast pitch: marks move ~5 px over the shutter
    betas = np.full(9, -0.2)
    image = renderer.render(alphas, betas)
    sigma = np.sqrt(APPEARANCE.psf_sigma**2 + 1 / 12)
    pairs = zip(alphas, betas, strict=True)
    centres = np.mean([renderer.mark_pixels(a, b)[0] for a, b in pairs], axis=0)
    c0, r0 = renderer.mark_pixels(alphas[0], betas[0])
    c1, _ = renderer.mark_pixels(alphas[-1], betas[-1])
    base = geometry.mark_names.index("base_top")
    travel = np.linalg.norm(c1[base] - c0[base])
    assert travel > 3.0
    found = centroid(image, centres[base], r0[base] + 4 * sigma + travel / 2, wide.mark_dark)
    # The blurred spot is the mean of its sub-exposure spots: its centroid is the mean of
    # their centres (sums of float32 levels: ~1e-4 px; 0.005 px leaves room).
    np.testing.assert_allclose(found, centres[base], atol=0.005)


def test_sub_exposure_count_follows_the_mark_speed():
    renderer = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects(exposure=1e-3))
    assert renderer.sub_exposures(0.1, 0.1, 0.1, 0.1) == 1
    n = renderer.sub_exposures(0.1, 0.1, 0.12, 0.1)
    c0, _ = renderer.mark_pixels(0.1, 0.1)
    c1, _ = renderer.mark_pixels(0.12, 0.1)
    travel = np.max(np.linalg.norm(c1 - c0, axis=1))
    assert n == int(np.ceil(travel / 0.5))
    still = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects())
    assert still.sub_exposures(0.1, 0.1, 0.3, 0.1) == 1


def render_defected(seed, defects):
    rng = np.random.default_rng(seed)
    renderer = Renderer(default_geometry(), default_shape(), APPEARANCE, defects)
    images = []
    for k in range(3):
        jit = renderer.draw_jitter(rng)
        affine = jitter_matrix(640, 480, *jit)
        frame = renderer.render(np.linspace(0.2, 0.21, 3) + 0.01 * k, [0.1, 0.1, 0.1], affine)
        images.append(renderer.degrade(frame, rng)[0])
    return np.stack(images)


def test_same_seed_same_frames_other_seed_other_noise():
    heavy = defects_preset("heavy")
    a, b, c = render_defected(5, heavy), render_defected(5, heavy), render_defected(6, heavy)
    np.testing.assert_array_equal(a, b)
    assert np.mean(a != c) > 0.5  # grain alone changes most pixels


def test_grain_is_signal_dependent():
    rng = np.random.default_rng(22)
    renderer = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects(grain=0.05), 16)
    flat = np.empty((480, 640), np.float32)
    flat[:, :320], flat[:, 320:] = 0.1, 0.8
    out = renderer.degrade(flat.copy(), rng)[0] / 65535.0
    dark, light = out[:, :320].std(), out[:, 320:].std()
    # sigma(I) = 0.05 sqrt((I + 0.05) / 1.05): 0.0189 and 0.0445; 307 200 samples give the
    # standard deviations to 0.3 %, so 2 % tolerances are generous.
    np.testing.assert_allclose(dark, 0.05 * np.sqrt(0.15 / 1.05), rtol=0.02)
    np.testing.assert_allclose(light, 0.05 * np.sqrt(0.85 / 1.05), rtol=0.02)


def test_vignetting_and_flicker():
    rng = np.random.default_rng(23)
    flat = np.full((480, 640), 0.5, np.float32)
    r = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects(vignetting=0.3), 16)
    out = r.degrade(flat.copy(), rng)[0] / 65535.0
    # Corner = 1 - 0.3 of the centre, to the 16-bit rounding (1e-5).
    assert out[0, 0] == pytest.approx(0.5 * 0.7, abs=2e-5)
    assert out[240, 320] == pytest.approx(0.5, abs=2e-5)
    f = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects(flicker=0.05), 16)
    gains = [f.degrade(flat.copy(), rng)[1] for _ in range(400)]
    # 400 draws: the sample sd of N(1, 0.05) is within 15 % of 0.05 with > 99.9 % probability.
    assert np.std(gains) == pytest.approx(0.05, rel=0.15)


def test_defects_change_the_frame_where_expected():
    rng = np.random.default_rng(24)
    base = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects())
    ideal = base.render([0.1], [0.1])
    for name, value in [("dust", 20.0), ("scratches", 5.0), ("defocus", 1.5)]:
        r = Renderer(default_geometry(), default_shape(), APPEARANCE, Defects(**{name: value}))
        out = r.degrade(ideal.copy(), rng)[0].astype(float)
        assert np.abs(out - base.quantise(ideal.copy())).max() > 10, name


def test_bad_renderer_settings():
    with pytest.raises(InputError, match="bit depth: expected 8 or 16"):
        Renderer(default_geometry(), default_shape(), bit_depth=12)
    with pytest.raises(InputError, match="defect 'grain': magnitude must be finite and >= 0"):
        Defects(grain=-0.1)
    with pytest.raises(InputError, match="unknown defect 'grian'"):
        Defects().replace(grian=0.1)
    with pytest.raises(InputError, match="defect 'dropped': probability must be <= 0.5"):
        Defects(dropped=0.7)
    with pytest.raises(InputError, match="unknown defects preset 'light'"):
        defects_preset("light")
    with pytest.raises(InputError, match=r"\[shape\] fin_chord: must be positive"):
        ModelShape(0.1, -0.3, 0.2, 0.3, -0.3, -0.1, 0.3, 0.4, 0.01)


def test_silhouette_edges_sit_on_the_geometry():
    from synth._render import AA_INSET, SCALE, SHIFT, inset_polygon

    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    np.testing.assert_allclose(inset_polygon(square, 0.7), square * 0.86 + 0.7, atol=1e-12)
    np.testing.assert_allclose(
        inset_polygon(square[::-1], 0.7), (square * 0.86 + 0.7)[::-1], atol=1e-12
    )
    sliver = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.5], [0.0, 0.5]])
    np.testing.assert_array_equal(inset_polygon(sliver, 0.7), sliver)  # too thin: unchanged
    rng = np.random.default_rng(25)
    offsets = []
    for _ in range(40):
        angles = np.sort(rng.uniform(0, 2 * np.pi, 7))
        r, c = rng.uniform(5, 20), rng.uniform(25, 35, 2)
        pts = np.column_stack([c[0] + r * np.cos(angles), c[1] + 0.7 * r * np.sin(angles)])
        x, y = pts[:, 0], pts[:, 1]
        area = 0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        perimeter = np.sum(np.hypot(*(np.roll(pts, -1, axis=0) - pts).T))
        img = np.zeros((60, 60), np.uint8)
        fixed = np.round(inset_polygon(pts, AA_INSET) * SCALE).astype(np.int32)
        cv2.fillConvexPoly(img, fixed, 255, lineType=cv2.LINE_AA, shift=SHIFT)
        offsets.append((img.sum() / 255.0 - area) / perimeter)
    # Mean edge offset (coverage error per unit length): OpenCV alone is +0.7 px; inset,
    # within 0.1 px (measured -0.04 +- 0.02).
    assert abs(np.mean(offsets)) < 0.1 and np.std(offsets) < 0.05


@pytest.mark.parametrize("psf_sigma", [0.35, 0.5, 1.5])
def test_pixel_binned_psf_equals_blurring_every_sub_pixel_then_averaging(psf_sigma):
    # the renderer evaluates the Gaussian and the pixel's box as one separable kernel at the
    # pixel centres; OpenCV's blur of the whole sub-pixel grid, then the mean over each
    # pixel, is the same sum (to rounding)
    ren = Renderer(default_geometry(), default_shape(), Appearance(psf_sigma=psf_sigma))
    rng = np.random.default_rng(3)
    sub = Appearance().supersample
    cover = np.zeros((20 * sub, 18 * sub))
    cover[30:130, 20:120] = rng.random((100, 100))
    ref = ren._apply_psf(cover).reshape(20, sub, 18, sub).mean(axis=(1, 3))
    np.testing.assert_allclose(ren._psf_pixels(cover), ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("settings", "expected"),
    [
        ({"psf_blur": 0.5}, "unknown setting 'psf_blur'; the settings are background, "),
        ({"body": True}, "body=True; expected a finite number >= 0"),
        ({"fin": -0.1}, "fin=-0.1; expected a finite number >= 0"),
        (
            {"surround_ratio": 1.2},
            "surround_ratio=1.2; expected 0 (no surround) or a number >= 1.5",
        ),
        ({"psf": "airy"}, "psf='airy'; expected one of 'gaussian', 'defocus'"),
        ({"supersample": 17}, "supersample=17; expected a whole number 2..16"),
        ({"supersample": 4.0}, "supersample=4.0; expected a whole number 2..16"),
    ],
)
def test_appearance_refuses_a_bad_setting_in_one_line(settings, expected):
    from synth import InputError

    with pytest.raises(InputError) as caught:
        Appearance(**settings)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"Appearance: {expected}"), message
    assert Appearance(surround_ratio=0.0, supersample=16).supersample == 16  # edges accepted
