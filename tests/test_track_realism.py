"""Marks as the camera sees them: flat discs (foreshortened ellipses), other point-spread
functions, no surround. scikit-image is the independent oracle where one exists: ellipses
fitted to projected rims, marks drawn with skimage.draw / skimage.filters, registration
against skimage.transform.SimilarityTransform."""

import math
from dataclasses import replace

import numpy as np
import pytest
from skimage.draw import ellipse as draw_ellipse
from skimage.filters import gaussian
from skimage.measure import EllipseModel
from skimage.transform import SimilarityTransform, downscale_local_mean

from synth import scenario
from synth._defects import Defects
from synth._output import render
from synth._render import Renderer
from synth._rigfile import seed_rig
from synth._scene import Appearance
from tracking._detect import fit_spots
from tracking._geometry import DEFAULT_NORMAL, geometry_to_toml, load_geometry
from tracking._register import fit_registration
from tracking._seed_rig import default_geometry, with_disc_marks
from tracking._track import track

DISC_GEOMETRY = with_disc_marks(default_geometry())


def rim_points(geometry, k, alpha, beta, n=3000):
    """Points on the physical rim of model mark k, in T."""
    rot = geometry.body_to_tunnel(alpha, beta)
    mark = geometry.model_marks[k]
    centre = rot @ mark.position + geometry.pivot
    normal = rot @ mark.normal
    u = np.cross(normal, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return centre + mark.radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)


@pytest.mark.parametrize("angles_deg", [(0.0, 0.0), (15.0, -10.0), (28.0, 28.0), (-20.0, 25.0)])
def test_image_ellipse_matches_skimage_fit_of_the_projected_rim(angles_deg):
    alpha, beta = np.radians(angles_deg)
    centres, shapes, projected = DISC_GEOMETRY.mark_images(alpha, beta)
    for k in range(len(DISC_GEOMETRY.model_marks)):
        rim = DISC_GEOMETRY.camera.project(rim_points(DISC_GEOMETRY, k, alpha, beta))
        model = EllipseModel.from_estimate(rim)
        # a conic through 12 rim points against skimage's fit to 3000: the distorted rim is
        # an ellipse to ~1e-3 px, and both fits find its centre to ~1e-5 px
        np.testing.assert_allclose(centres[k], model.center, atol=5e-5)
        axes = np.sort(np.sqrt(np.linalg.eigvalsh(shapes[k])))
        np.testing.assert_allclose(axes, np.sort(model.axis_lengths), rtol=1e-4)
    offset = np.linalg.norm(centres - projected, axis=1)
    delta = math.degrees(math.hypot(alpha, beta))
    if delta > 30:
        # f r^2 sin(tilt) / z^2: 0.004-0.007 px at 30-40 deg for the seed rig's marks
        assert np.all((offset > 0.004) & (offset < 0.008)), offset
    if delta == 0:
        # the camera's few-mrad tilt and the distortion's curvature over the mark
        assert np.all(offset < 1e-3)


def test_beads_are_circles_on_their_projections():
    g = default_geometry()
    centres, shapes, projected = g.mark_images(0.3, -0.2)
    np.testing.assert_array_equal(centres, projected)
    radii = g.camera.pixel_radius(g.mark_positions_T(0.3, -0.2), [m.radius for m in g.model_marks])
    np.testing.assert_allclose(shapes, radii[:, None, None] ** 2 * np.eye(2))


def test_rig_normals_round_trip_and_old_files_take_the_default(tmp_path):
    marks = list(DISC_GEOMETRY.model_marks)
    marks[2] = replace(marks[2], normal=(0.0, 0.0, -2.0))  # normalised on the way in
    g = DISC_GEOMETRY.replace(model_marks=tuple(marks))
    path = tmp_path / "rig.toml"
    path.write_text(geometry_to_toml(g))
    back = load_geometry(path)
    assert back == g
    np.testing.assert_array_equal(back.model_marks[2].normal, [0.0, 0.0, -1.0])
    # a rig file written before marks had shapes and normals: flat discs facing downstream
    old = "\n".join(
        line for line in path.read_text().splitlines() if not line.startswith(("shape", "normal"))
    )
    path.write_text(old)
    legacy = load_geometry(path)
    assert all(m.shape == "disc" for m in legacy.model_marks)
    assert all(np.array_equal(m.normal, DEFAULT_NORMAL) for m in legacy.model_marks)


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ('shape = "sphere"', "shape: expected 'disc' or 'bead'"),
        ("normal = [0.0, 0.0, 0.0]", "normal: must be a non-zero vector"),
        ("normal = [1.0, 0.0]", "normal: expected a list of 3 numbers"),
    ],
)
def test_bad_mark_shape_or_normal_is_one_clear_line(tmp_path, entry, message):
    text = geometry_to_toml(DISC_GEOMETRY)
    key = entry.split(" =")[0]
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith(key + " ="))
    lines[first] = entry
    path = tmp_path / "rig.toml"
    path.write_text("\n".join(lines))
    from tracking._errors import InputError

    with pytest.raises(InputError, match=message.replace("[", r"\[")):
        load_geometry(path)


def test_ray_traced_disc_matches_a_brute_force_ray_cast():
    # Renderer coverage against an independent binary ray cast at 1/32 px through the
    # camera's exact inverse distortion (no PSF, no surround)
    rig = seed_rig()
    ren = Renderer(
        DISC_GEOMETRY, rig.shape, Appearance(surround_ratio=0.0, psf_sigma=0.0), Defects()
    )
    alpha, beta = np.radians([25.0, -20.0])
    rot = DISC_GEOMETRY.body_to_tunnel(alpha, beta)
    cam = DISC_GEOMETRY.camera
    k = 0
    mark = DISC_GEOMETRY.model_marks[k]
    frame = np.zeros((cam.height, cam.width), np.float32)
    centre_T = rot @ mark.position + DISC_GEOMETRY.pivot
    normal_T = rot @ mark.normal
    ren._draw_discs(
        frame, centre_T[None, None], normal_T[None, None], np.array([mark.radius]), [True], None
    )
    cover = frame / Appearance().mark_light
    cx, cy = np.round(cam.project(centre_T)).astype(int)
    h = 1 / 32
    sub = (np.arange(32) + 0.5) * h - 0.5
    xs = (np.arange(cx - 6, cx + 7)[:, None] + sub).ravel()
    ys = (np.arange(cy - 6, cy + 7)[:, None] + sub).ravel()
    gx, gy = np.meshgrid(xs, ys)
    rays = np.column_stack(
        [cam.normalized(np.column_stack([gx.ravel(), gy.ravel()])), np.ones(gx.size)]
    )
    c_cam, n_cam = cam.to_camera(centre_T), cam.rotation @ normal_T
    hit = rays * ((n_cam @ c_cam) / (rays @ n_cam))[:, None]
    inside = (np.linalg.norm(hit - c_cam, axis=1) <= mark.radius).reshape(gx.shape)
    brute = inside.reshape(13, 32, 13, 32).mean(axis=(1, 3))
    mine = cover[cy - 6 : cy + 7, cx - 6 : cx + 7]
    # a binary 1/32 px cast is itself uncertain by ~1/32 of a rim pixel
    assert np.max(np.abs(mine - brute)) < 0.03
    assert abs(mine.sum() - brute.sum()) < 0.01 * brute.sum()


def skimage_ellipse_spot(rng, centre, axes, angle, blur, up=8, size=31):
    """A light ellipse on a dark surround: skimage.draw on an up-sampled grid, Gaussian PSF
    (skimage.filters.gaussian), integrated over pixels (downscale_local_mean)."""
    big = np.zeros((size * up, size * up))
    # pixel (i, j) is centred at x = i: up-sampled coordinate = (x + 0.5) up - 0.5
    rr, cc = draw_ellipse(
        (centre[1] + 0.5) * up - 0.5,
        (centre[0] + 0.5) * up - 0.5,
        axes[1] * up,
        axes[0] * up,
        shape=big.shape,
        rotation=angle,
    )
    big[rr, cc] = 1.0
    big = gaussian(big, blur * up)
    return downscale_local_mean(big, (up, up))


def test_spot_fit_on_skimage_ellipses_with_a_gaussian_psf_is_unbiased_with_honest_sigma():
    rng = np.random.default_rng(16)
    dark, light = 15.0, 235.0
    errors, sigmas = [], []
    for _ in range(120):
        centre = np.array([15.0, 15.0]) + rng.uniform(-0.5, 0.5, 2)
        axes = (3.4, 3.4 * rng.uniform(0.75, 0.95))
        angle = rng.uniform(0, np.pi)
        clean = dark + (light - dark) * skimage_ellipse_spot(rng, centre, axes, angle, 0.6)
        # film grain: standard deviation growing with the level, as the tracker assumes
        # (4 grey levels at full scale); a level-independent noise is not film's
        sd = 4.0 * np.sqrt((clean / 255 + 0.05) / 1.05)
        noisy = clean + sd * rng.standard_normal(clean.shape)
        img = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
        # ellipse matrix of skimage's ellipse: rows are (x, y); skimage's rotation turns
        # the row axis (r_radius) towards the column axis
        c, s = math.cos(angle), math.sin(angle)
        ex, ey = np.array([c, -s]), np.array([s, c])  # directions of the x and y semi-axes
        shape = axes[0] ** 2 * np.outer(ex, ex) + axes[1] ** 2 * np.outer(ey, ey)
        spots = fit_spots(img, [centre + 0.4], [3.4], [1.0], 255.0, shapes=[shape])
        assert spots.ok[0]
        errors.append(spots.centres[0] - centre)
        sigmas.append(np.sqrt(np.diag(spots.cov[0])))
    errors, sigmas = np.array(errors), np.array(sigmas)
    rms = np.sqrt(np.mean(errors**2, axis=0))
    # unbiased: the mean error within 3 standard errors of zero (120 repeats)
    assert np.all(np.abs(errors.mean(axis=0)) < 3 * rms / math.sqrt(len(errors)))
    # honest sigma: the RMS of 120 errors scatters by ~7 %; [0.8, 1.25] is the band
    ratio = np.median(sigmas, axis=0) / rms
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_registration_matches_skimage_similarity_transform():
    rng = np.random.default_rng(5)
    g = default_geometry()
    nominal = g.project_fiducials()
    w, h = g.camera.width, g.camera.height
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    rot, shift = 3e-3, np.array([0.4, -0.3])
    c, s = math.cos(rot), math.sin(rot)
    detected = (nominal - centre) @ np.array([[c, -s], [s, c]]).T + centre + shift
    detected += rng.normal(0, 0.01, detected.shape)
    reg = fit_registration(detected, nominal, np.tile(np.eye(2) * 1e-4, (len(nominal), 1, 1)), w, h)
    oracle = SimilarityTransform.from_estimate(detected, nominal)
    probe = np.array([[100.0, 80.0], [500.0, 400.0], [320.0, 240.0]])
    # equal weights both ways: the same least-squares similarity to rounding
    np.testing.assert_allclose(reg.apply(probe), oracle(probe), atol=1e-9)


def disc_footage(tmp_path, defects, seconds, seed, appearance=None):
    rig = seed_rig()
    rig = replace(rig, geometry=with_disc_marks(rig.geometry))
    render(
        scenario("seed-table1-sim", duration=seconds),
        tmp_path,
        rig=rig,
        defects=defects,
        seed=seed,
        appearance=appearance,
    )
    return tmp_path


def tracking_errors(folder):
    import csv

    with open(folder / "truth.csv") as f:
        rows = [r for r in csv.DictReader(x for x in f if not x.startswith("#")) if r["frame"]]
    truth = {int(r["frame"]): (float(r["alpha_rad"]), float(r["beta_rad"])) for r in rows}
    result = track(folder, load_geometry(folder / "rig.toml"))
    ref = np.array([truth[int(k)] for k in result.frame])
    ok = result.tracked
    return result, result.alpha[ok] - ref[ok, 0], result.beta[ok] - ref[ok, 1], ref[ok]


@pytest.mark.slow
def test_foreshortened_disc_footage_has_no_angle_proportional_bias(tmp_path):
    # noise-free footage from the 40 deg release, the largest incidences of the run
    result, ea, eb, ref = tracking_errors(disc_footage(tmp_path / "f", "none", 0.3, 1))
    assert result.tracked.all()
    # before the mark model: under-read by 8.6e-5 of the angle (0.0024 deg at 28 deg)
    slope_a = np.polyfit(ref[:, 0], ea, 1)[0]
    slope_b = np.polyfit(ref[:, 1], eb, 1)[0]
    assert abs(slope_a) < 2e-5 and abs(slope_b) < 2e-5, (slope_a, slope_b)
    # the irregular floor (sub-pixel rendering and profile mismatch): measured ~0.0002 deg
    assert np.degrees(np.max(np.abs(np.concatenate([ea, eb])))) < 0.001


@pytest.mark.slow
def test_foreshortened_disc_footage_sigma_is_honest(tmp_path):
    folder = disc_footage(tmp_path / "f", "default", 0.5, 3, Appearance(surround_ratio=3.0))
    result, ea, eb, _ = tracking_errors(folder)
    assert result.tracked.mean() >= 0.98
    rms = np.sqrt([np.mean(ea**2), np.mean(eb**2)])
    assert np.all(np.degrees(rms) < 0.003), np.degrees(rms)
    ok = result.tracked
    ratio = np.array([np.median(result.sigma_alpha[ok]), np.median(result.sigma_beta[ok])]) / rms
    # ~120 frames: the RMS scatters by ~7 %, so the per-condition band [0.7, 1.4]
    # (measured 0.97, 1.26 on this short film; 1.03, 1.07 over 1.5 s in the benchmark)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


@pytest.mark.slow
@pytest.mark.parametrize(
    "appearance",
    [
        Appearance(surround_ratio=0.0),  # painted straight on the model, fins and wall
        Appearance(psf="defocus", psf_radius=1.2),  # a defocus disc, not a Gaussian
    ],
    ids=["no-surround", "defocus-disc"],
)
def test_clutter_and_other_optics_are_tracked_without_bias(tmp_path, appearance):
    folder = disc_footage(tmp_path / "f", "default", 0.3, 7, appearance)
    result, ea, eb, _ = tracking_errors(folder)
    # >= 98 % tracked (the limit); RMS within 0.0035 deg: the Cramer-Rao bound of
    # the bare marks' lower contrast is ~0.0024 deg (benchmarks/track_realism.py), and the
    # RMS of 75 frames scatters by ~8 % (the 0.003 is checked on longer films there)
    assert result.tracked.mean() >= 0.98, result.summary()
    rms = np.sqrt([np.mean(ea**2), np.mean(eb**2)])
    assert np.all(np.degrees(rms) <= 0.0035), np.degrees(rms)
    # bias: the mean error of ~75 frames is known to RMS / sqrt(75) ~ 0.0003 deg; 3 of
    # those standard errors (the issue asks <= 0.0003 deg over longer films: the benchmark)
    bias = np.abs([ea.mean(), eb.mean()])
    assert np.all(bias < 3 * rms / np.sqrt(len(ea))), np.degrees(bias)
    ok = result.tracked
    ratio = np.array([np.median(result.sigma_alpha[ok]), np.median(result.sigma_beta[ok])]) / rms
    # 75 frames: the RMS scatters by ~8 %; the band [0.7, 1.4]
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


def test_synth_command_line_draws_flat_discs_with_other_optics(tmp_path, capsys):
    from stabfit.cli import main

    out = tmp_path / "film"
    argv = ["synth", "--out", str(out), "--duration", "0.02", "--quiet", "--marks", "disc"]
    assert main([*argv, "--psf", "defocus", "--psf-radius", "1.2", "--surround", "0"]) == 0
    geometry = load_geometry(out / "rig.toml")
    assert all(m.shape == "disc" for m in geometry.model_marks + geometry.fiducials)
    import json

    meta = json.loads((out / "meta.json").read_text())
    assert meta["appearance"]["psf"] == "defocus" and meta["appearance"]["surround_ratio"] == 0
    capsys.readouterr()
    # bead marks take the Gaussian only: one line naming the fix, nothing written
    bad = tmp_path / "bad"
    assert main(["synth", "--out", str(bad), "--duration", "0.02", "--psf", "defocus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--marks disc" in err[0]
    assert not bad.exists()


def test_detector_finds_elliptical_marks_and_fits_their_regionprops_centroids():
    # several foreshortened marks (skimage.draw ellipses, Gaussian PSF, pixel integration)
    # on one frame: find_candidates must find each, and the spot fit must land on the
    # centroid skimage.measure.regionprops takes of the drawn (up-sampled) ellipse
    from skimage.measure import label, regionprops

    from tracking._detect import find_candidates

    rng = np.random.default_rng(21)
    up, size = 8, 96
    big = np.zeros((size * up, size * up))
    truth = []
    for cx, cy in ((20.3, 22.6), (70.8, 25.1), (24.4, 72.2), (68.1, 69.7)):
        axes = (3.5, 3.5 * rng.uniform(0.7, 0.95))
        angle = rng.uniform(0, np.pi)
        rr, cc = draw_ellipse(
            (cy + 0.5) * up - 0.5,
            (cx + 0.5) * up - 0.5,
            axes[1] * up,
            axes[0] * up,
            shape=big.shape,
            rotation=angle,
        )
        big[rr, cc] = 1.0
    for region in regionprops(label(big > 0.5)):
        r, c = region.centroid
        truth.append(((c + 0.5) / up - 0.5, (r + 0.5) / up - 0.5))
    truth = np.array(sorted(truth, key=lambda p: (round(p[1] / 40), p[0])))
    clean = 15 + 220 * downscale_local_mean(gaussian(big, 0.6 * up), (up, up))
    sd = 4.0 * np.sqrt((clean / 255 + 0.05) / 1.05)
    img = np.clip(np.round(clean + sd * rng.standard_normal(clean.shape)), 0, 255)
    img = img.astype(np.uint8)
    found = find_candidates(img, 3.2, 1, 255.0)
    assert len(found) == 4  # each mark once, nothing else
    order = [int(np.argmin(np.linalg.norm(truth - f, axis=1))) for f in found]
    assert sorted(order) == [0, 1, 2, 3]
    spots = fit_spots(img, truth + 0.3, np.full(4, 3.2), np.ones(4), 255.0)
    assert spots.ok.all()
    # a circle fitted to an ellipse is still centred on it (both centrally symmetric), and
    # the drawn (pixelated) ellipse's centroid is the centre of the image drawn from it:
    # grain of 4 levels leaves ~0.01 px, so 0.05 px is 5 of those
    assert np.max(np.abs(spots.centres - truth)) < 0.05
