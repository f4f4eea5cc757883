"""Tracking synth footage of the Table-1 motion: accuracy, honest sigma, the Cramer-Rao bound,
flagged faults, and --workers identity. Footage is rendered inside the tests."""

import csv
import json
import shutil

import numpy as np
import pytest

from synth import scenario
from synth._output import render
from tracking._geometry import load_geometry
from tracking._pose import angle_crb, spot_information
from tracking._sources import open_source
from tracking._track import (
    TRACKED_FLAGS,
    WARM_UP,
    TrackOptions,
    _run_range,
    fiducial_gradients,
    track,
)


def make_footage(path, defects, seconds, seed):
    render(scenario("seed-table1-sim", duration=seconds), path, defects=defects, seed=seed)
    return path


def truth_of(folder):
    """Truth angles by file index (the folder's frame number)."""
    with open(folder / "truth.csv") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    return {
        int(r["frame"]): (float(r["alpha_rad"]), float(r["beta_rad"])) for r in rows if r["frame"]
    }


def errors(result, truth):
    ref = np.array([truth.get(int(k), (np.nan, np.nan)) for k in result.frame])
    return result.alpha - ref[:, 0], result.beta - ref[:, 1], ref


def synth_crb(folder, geometry, angles):
    """RMS Cramer-Rao bound of (alpha, beta) [rad] over the frames, for synth's noise model.

    The marks and fiducials are blurred discs (radius from the camera, edge blur
    sqrt(psf^2 + 1/12 + defocus^2)) of contrast (mark_light - mark_dark) on the dark surround,
    dimmed by the vignetting at their place; the grain has standard deviation
    grain sqrt((I + 0.05) / 1.05) at level I, plus 8-bit quantisation. The jitter similarity
    is a nuisance. Motion blur is left out, which makes the bound (if anything) lower.
    """
    meta = json.loads((folder / "meta.json").read_text())
    ap, de = meta["appearance"], meta["defects"]
    full = 255.0
    blur = np.sqrt(ap["psf_sigma"] ** 2 + 1 / 12 + de["defocus"] ** 2)
    cam = geometry.camera
    cx, cy = (cam.width - 1) / 2, (cam.height - 1) / 2

    def info(px, radii):
        r2 = ((px[:, 0] - cx) ** 2 + (px[:, 1] - cy) ** 2) / (cx**2 + cy**2)
        vig = 1 - de["vignetting"] * r2
        out = []
        for k in range(len(px)):
            b = ap["mark_dark"] * full * vig[k]
            a = (ap["mark_light"] - ap["mark_dark"]) * full * vig[k]
            sd = full * de["grain"] * np.sqrt((b / full + 0.05) / 1.05)
            out.append(spot_information(radii[k], blur, a, b, sd, full, 0.05))
        return np.array(out)

    fid_r = cam.pixel_radius(geometry.fiducials_T, [m.radius for m in geometry.fiducials])
    fid_info = info(geometry.project_fiducials(), fid_r)
    var = []
    for alpha, beta in angles:
        pts = geometry.mark_positions_T(alpha, beta)
        radii = cam.pixel_radius(pts, [m.radius for m in geometry.model_marks])
        crb = angle_crb(geometry, alpha, beta, info(cam.project(pts), radii), fid_info)
        var.append(np.diag(crb))
    return np.sqrt(np.mean(var, axis=0))


def check_accuracy(folder, result, limit_deg):
    truth = truth_of(folder)
    ea, eb, ref = errors(result, truth)
    ok = result.tracked & np.isfinite(ref[:, 0])
    rms = np.sqrt([np.mean(ea[ok] ** 2), np.mean(eb[ok] ** 2)])
    assert np.all(np.degrees(rms) <= limit_deg), np.degrees(rms)
    return rms, ok, ref


@pytest.fixture(scope="module")
def default_footage(tmp_path_factory):
    # 0.6 s from the 40 deg release: the fastest part of the motion (most motion blur)
    return make_footage(tmp_path_factory.mktemp("trk") / "default", "default", 0.6, seed=3)


@pytest.fixture(scope="module")
def default_result(default_footage):
    geometry = load_geometry(default_footage / "rig.toml")
    return track(default_footage, geometry), geometry


def test_default_defects_accuracy_sigma_and_crb(default_footage, default_result):
    result, geometry = default_result
    rms, ok, ref = check_accuracy(default_footage, result, 0.02)
    # >= 99 % of the rows tracked (a duplicated film frame is flagged, a dropped one has no row)
    assert result.tracked.mean() >= 0.99, result.summary()
    # honest sigma: the median reported sigma within a factor 1.5 of the RMS error
    ratio = np.array([np.median(result.sigma_alpha[ok]), np.median(result.sigma_beta[ok])]) / rms
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    # the error is within 1.5x of the Cramer-Rao bound, and not far below it: the RMS of
    # ~150 frames scatters by ~6 %, and the computed bound is a few % high (750 frames give
    # 0.97, 0.94; it averages the spot information over sub-pixel positions and treats the
    # jitter as a similarity): 0.7 is 4 standard errors below that (measured 1.04, 0.82)
    crb = synth_crb(default_footage, geometry, ref[ok][::5])
    assert np.all((rms / crb < 1.5) & (rms / crb > 0.7)), rms / crb


def test_rows_carry_the_frame_numbers_times_and_flags(default_footage, default_result):
    result, _ = default_result
    files = sorted((default_footage / "frames").iterdir())
    assert len(result) == len(files)
    # frames are numbered by camera slot: a dropped slot is a gap in numbers and in time
    np.testing.assert_array_equal(result.frame, [int(f.stem.split("_")[-1]) for f in files])
    np.testing.assert_allclose(result.t_s, result.frame / 250.0)
    with open(default_footage / "truth.csv") as f:
        rows = [r for r in csv.DictReader(x for x in f if not x.startswith("#")) if r["frame"]]
    truth_t = {int(r["frame"]): float(r["t_s"]) for r in rows}
    np.testing.assert_allclose(result.t_s, [truth_t[k] for k in result.frame], atol=1e-12)
    flagged = ~result.tracked
    assert np.all(np.isnan(result.alpha[flagged])) and np.all(np.isnan(result.sigma_beta[flagged]))
    assert np.all(np.isfinite(result.alpha[~flagged]))
    assert np.all(result.chi2[~flagged] < 10)


def test_noise_free_footage(tmp_path):
    folder = make_footage(tmp_path / "none", "none", 0.4, seed=1)
    result = track(folder, load_geometry(folder / "rig.toml"))
    assert result.tracked.all()
    check_accuracy(folder, result, 0.005)


def test_duplicated_frames_are_flagged(tmp_path):
    folder = make_footage(tmp_path / "dup", {"duplicated": 0.2, "grain": 0.015}, 0.2, seed=5)
    result = track(folder, load_geometry(folder / "rig.toml"))
    dup = result.quality == "duplicate"
    assert 3 <= dup.sum() <= 20
    # the file after each duplicated one repeats it exactly
    assert np.all(result.tracked | dup)
    check_accuracy(folder, result, 0.02)


def test_faults_in_a_folder_become_flagged_rows(tmp_path):
    folder = make_footage(tmp_path / "f", "default", 0.2, seed=7)
    frames = folder / "frames"
    files = sorted(frames.iterdir())
    data = files[10].read_bytes()
    files[10].write_bytes(data[: len(data) // 3])  # truncated
    files[20].write_bytes(b"this is not an image")  # not an image
    # a frame without marks: the first frame's background, marks painted over
    import cv2

    img = cv2.imread(str(files[30]), cv2.IMREAD_GRAYSCALE)
    rng = np.random.default_rng(0)
    blank = np.clip(rng.normal(100, 3, img.shape), 0, 255).astype(np.uint8)
    cv2.imwrite(str(files[30]), blank)
    for k in range(38, 44):  # six frames without marks: the model moves on meanwhile
        cv2.imwrite(str(files[k]), np.clip(blank.astype(int) + k, 0, 255).astype(np.uint8))
    result = track(folder, load_geometry(folder / "rig.toml"))
    assert result.quality[10] == "unreadable" and result.quality[20] == "unreadable"
    assert result.quality[30] == "lost"
    assert np.all(result.quality[38:44] == "lost")
    assert result.quality[44] in TRACKED_FLAGS  # re-acquired by the whole-frame search
    assert "not a PNG" in result.messages[20] or "PNG" in result.messages[20]
    others = np.setdiff1d(np.arange(len(result)), [10, 20, 30, *range(38, 44)])
    assert np.all(np.isin(result.quality[others], TRACKED_FLAGS + ("duplicate",)))
    # tracking recovers right after the blank frame
    assert result.quality[31] in TRACKED_FLAGS
    check_accuracy(folder, result, 0.02)


def test_heavy_defects_complete_with_flags(tmp_path):
    folder = make_footage(tmp_path / "heavy", "heavy", 0.4, seed=11)
    result = track(folder, load_geometry(folder / "rig.toml"))
    assert len(result) == len(list((folder / "frames").iterdir()))
    assert result.tracked.mean() > 0.9
    truth = truth_of(folder)
    ea, eb, _ = errors(result, truth)
    ok = result.tracked & np.isfinite(ea)
    # heavy film (grain x2.7, blur x2, jitter x3): still a tenth of a degree
    assert np.degrees(np.sqrt(np.mean(ea[ok] ** 2))) < 0.1
    assert np.all(np.isnan(result.alpha[~result.tracked]))


def test_split_ranges_give_identical_results(default_footage, default_result):
    # What --workers does, without the processes: contiguous ranges tracked independently
    # (each starting with a whole-frame search and a warm-up) and concatenated.
    # Every range is given the film's fiducial gradients, measured once (as track() does).
    result, geometry = default_result
    with open_source(default_footage) as src:
        n = src.n_frames
        grads = fiducial_gradients(src, geometry, TrackOptions(), 0, n)
        edges = [*range(0, n, 15), n]
        parts = [
            _run_range(src, geometry, TrackOptions(), a, b, warm_up=WARM_UP, fid_gradients=grads)
            for a, b in zip(edges[:-1], edges[1:], strict=True)
        ]
    for name in ("alpha", "beta", "sigma_alpha", "sigma_beta", "quality"):
        joined = np.concatenate([p[name] for p in parts])
        np.testing.assert_array_equal(
            joined.astype(getattr(result, name).dtype), getattr(result, name), err_msg=name
        )


@pytest.mark.slow
def test_workers_give_identical_results(default_footage, default_result):
    result, geometry = default_result
    split = track(default_footage, geometry, workers=2)
    for name in ("frame", "t_s", "alpha", "beta", "sigma_alpha", "sigma_beta", "quality"):
        np.testing.assert_array_equal(getattr(split, name), getattr(result, name), err_msg=name)


@pytest.mark.slow
def test_full_table1_run(tmp_path):
    # The whole 3 s release (750 frames) with default defects: the figures.
    folder = make_footage(tmp_path / "full", "default", 3.0, seed=1)
    geometry = load_geometry(folder / "rig.toml")
    result = track(folder, geometry)
    rms, ok, ref = check_accuracy(folder, result, 0.02)
    assert result.tracked.mean() >= 0.99
    sig = np.array([np.median(result.sigma_alpha[ok]), np.median(result.sigma_beta[ok])])
    assert np.all((sig / rms > 1 / 1.5) & (sig / rms < 1.5))
    crb = synth_crb(folder, geometry, ref[ok][::10])
    assert np.all(rms / crb < 1.5)
    print(
        f"\nfull run: rms {np.degrees(rms)} deg, tracked {result.tracked.mean():.4f}, "
        f"sigma/rms {sig / rms}, rms/crb {rms / crb}, {result.summary()}"
    )
    shutil.rmtree(folder)


def test_registration_removes_the_film_jitter(tmp_path):
    defects = {"grain": 0.015, "defocus": 0.4, "jitter_shift": 0.5, "jitter_rotation": 1e-3}
    folder = make_footage(tmp_path / "jit", defects, 0.2, seed=8)
    geometry = load_geometry(folder / "rig.toml")
    with_fids = track(folder, geometry)
    rms, _, _ = check_accuracy(folder, with_fids, 0.005)
    # the fitted similarity undoes the rendered jitter: rotation -phi (to ~1e-5 rad, the
    # fiducials' 0.005 px scatter over ~300 px lever arms)
    with open(folder / "truth.csv") as f:
        rows = [r for r in csv.DictReader(x for x in f if not x.startswith("#")) if r["frame"]]
    phi = np.array([float(r["jitter_rotation_rad"]) for r in rows])
    reg = with_fids.registration
    np.testing.assert_allclose(np.arctan2(reg[:, 1], reg[:, 0]), -phi, atol=3e-5)
    # the same footage tracked as if the rig had no fiducials: the jitter stays in the angles
    without = track(folder, geometry.replace(fiducials=()))
    ea, eb, _ = errors(without, truth_of(folder))
    ok = without.tracked
    assert np.degrees(np.sqrt(np.mean(ea[ok] ** 2))) > 5 * np.degrees(rms[0])
