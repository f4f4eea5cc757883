"""Rig calibration: synth wind-off footage of a perturbed rig, calibrated from the seed rig.

The footage is rendered through a "true" rig that differs from the seed rig as a real rig
differs from its drawing: the virtual camera turned by 1 deg and moved by ~5 mm, every mark
off by ~0.5 mm, zero readings of 0.2 / -0.15 deg and a pivot off by ~1 mm. ``calibrate rig``
starts from the seed rig and sees only training frames; the tracker then measures held-out
frames at other known angles with the calibrated rig.
"""

import dataclasses
import json
import tomllib

import cv2
import numpy as np
import pytest

from stabfit.cli import main
from synth._calibration_footage import write_calibration_footage
from synth._defects import defects_preset
from synth._output import resolve_rig
from tracking._calibrate_rig import calibrate_rig
from tracking._errors import InputError
from tracking._geometry import Mark, _rotation_from_rvec, _rvec_from_rotation, load_geometry
from tracking._known_angles import KnownAngles, load_known_angles
from tracking._rig_adjustment import _Model
from tracking._rig_fiducials import identify_fiducials_robust
from tracking._rig_result import rig_toml_with_geometry
from tracking._seed_rig import default_geometry, with_disc_marks
from tracking._track import track

TRAIN_DEG = [
    (0, 0), (-25, 0), (-10, 0), (10, 0), (25, 0), (0, -25), (0, -10), (0, 10), (0, 25),
    (20, 20), (20, -20), (-20, 20), (-20, -20),
]  # fmt: skip
HELD_OUT_DEG = [(5, -12), (-17, 8), (28, 14), (-8, -27), (12, 22), (-24, -6), (33, -3), (-3, 33)]


def _perturbed(seed_geometry, rng):
    cam = seed_geometry.camera
    axis = rng.normal(size=3)
    turn = _rotation_from_rvec(axis / np.linalg.norm(axis) * np.radians(1.0))
    rotation = turn @ cam.rotation
    centre = cam.position_T + rng.normal(size=3) * 0.01  # ~5 mm (ft)
    camera = cam.replace(rvec=_rvec_from_rotation(rotation), tvec=-rotation @ centre)
    # ~0.5 mm (0.0016 ft) each; every mark keeps its shape, normal and polarity
    marks = tuple(
        dataclasses.replace(m, position=m.position + rng.normal(size=3) * 0.0016 / np.sqrt(3))
        for m in seed_geometry.model_marks
    )
    return seed_geometry.replace(
        camera=camera,
        model_marks=marks,
        zero_alpha=np.radians(0.2),
        zero_beta=np.radians(-0.15),
        pivot=np.array([0.002, -0.001, 0.0015]),
    )


def write_rigs(root, rng):
    """``root/seed_rig.toml`` and ``root/truth_rig.toml`` (its geometry perturbed by ``rng``).

    Returns the truth geometry.
    """
    seed_text = resolve_rig(None).to_toml(header=("seed rig",))
    (root / "seed_rig.toml").write_text(seed_text, encoding="utf-8")
    truth = _perturbed(default_geometry(), rng)
    (root / "truth_rig.toml").write_text(rig_toml_with_geometry(seed_text, truth), "utf-8")
    return truth


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    rng = np.random.default_rng(20261212)
    root = tmp_path_factory.mktemp("calrig")
    truth = write_rigs(root, rng)
    # Film defects of a good film (grain, blur, vignetting, flicker, registration jitter,
    # dust) but an instantaneous shutter and no dropped/duplicated slots: the held frames
    # are rows of a motion file, and synth interpolates between rows during an exposure
    # (a wind-off model does not move).
    defects = defects_preset("default").replace(exposure=0.0, dropped=0.0, duplicated=0.0)
    write_calibration_footage(
        root / "cal",
        rig=root / "truth_rig.toml",
        n_views=1,
        wind_off_deg=TRAIN_DEG + HELD_OUT_DEG,
        defects=defects,
        seed=7,
    )
    lines = (root / "cal" / "wind_off" / "truth.csv").read_text().splitlines()
    head = [ln for ln in lines if ln.startswith(("#", "frame"))]
    rows = [ln for ln in lines if not ln.startswith(("#", "frame"))]
    (root / "train.csv").write_text("\n".join(head + rows[: len(TRAIN_DEG)]) + "\n")
    return {"root": root, "truth": truth, "seed": default_geometry()}


def _held_out_errors_deg(rig, root):
    result = track(root / "cal" / "wind_off", rig)
    k = len(TRAIN_DEG)
    known = np.radians(np.array(HELD_OUT_DEG, float))
    err = np.column_stack([result.alpha[k:] - known[:, 0], result.beta[k:] - known[:, 1]])
    return np.degrees(err), result.quality[k:]


@pytest.fixture(scope="module")
def calibration(footage):
    root = footage["root"]
    return calibrate_rig(root / "cal" / "wind_off", root / "seed_rig.toml", root / "train.csv")


def test_calibrated_rig_tracks_held_out_frames_within_001_deg(footage, calibration):
    root = footage["root"]
    assert calibration.success
    assert len(calibration.frames) == len(TRAIN_DEG)
    err, quality = _held_out_errors_deg(calibration.geometry, root)
    # The must-show: <= 0.01 deg on held-out known-angle frames. (The film grain alone puts
    # ~0.001 deg of noise on each frame; the truth rig's own error is printed below.)
    assert np.all(quality == "ok"), quality
    assert np.nanmax(np.abs(err)) <= 0.01, err
    # The seed (uncalibrated) rig is far off: the zeros alone are 0.2 deg.
    err_seed, _ = _held_out_errors_deg(footage["seed"], root)
    assert np.nanmax(np.abs(err_seed)) > 0.15, err_seed
    assert np.nanmax(np.abs(err_seed)) > 20 * np.nanmax(np.abs(err))
    # The truth rig on the same frames: calibrated is within 2x of the noise floor + 1 mdeg.
    err_truth, _ = _held_out_errors_deg(footage["truth"], root)
    assert np.sqrt(np.mean(err**2)) <= 2 * np.sqrt(np.mean(err_truth**2)) + 0.001


def test_calibrated_geometry_matches_the_truth(footage, calibration):
    truth, g = footage["truth"], calibration.geometry
    # Camera from the fiducials: the position to 0.5 mm (0.0016 ft) and the orientation to
    # 0.01 deg (the fiducials are measured to ~0.02 px at ~800 px focal length over 5 frames
    # of jitter; 0.01 deg is ~0.14 px at the image edge).
    assert np.linalg.norm(g.camera.position_T - truth.camera.position_T) < 0.0016
    turn = _rvec_from_rotation(g.camera.rotation @ truth.camera.rotation.T)
    assert np.degrees(np.linalg.norm(turn)) < 0.01
    # zero_beta is fixed by the frames; within 4 of its reported sigmas of the truth.
    std = calibration.parameters["zero_beta"]["std"]
    assert abs(g.zero_beta - truth.zero_beta) <= 4 * std + 1e-6
    assert std < np.radians(0.01)
    # zero_alpha trades exactly against a rotation of all marks about y_B, and the model's
    # distance along the line of sight against the pattern's size (docs/calibration.md), so
    # compare what the tracker sees: the marks' projections at every known angle relative to
    # the fiducials' (the tracker registers each frame onto the fiducials; the calibrated
    # camera sits where the training frames' mean film jitter, ~0.15 px / sqrt(13), put
    # it), to 0.03 px (the prior's are off by ~1.5 px; fit residuals ~0.006 px per frame).
    shift = np.mean(g.project_fiducials() - truth.project_fiducials(), axis=0)
    a = np.radians(np.array(TRAIN_DEG + HELD_OUT_DEG, float))
    for alpha, beta in a:
        d = g.project_marks(alpha, beta) - truth.project_marks(alpha, beta) - shift
        assert np.max(np.linalg.norm(d, axis=1)) < 0.03
    # Mark, pivot and camera-position errors lie within 4 reported sigmas (per coordinate).
    for j, name in enumerate(truth.mark_names):
        for k in range(3):
            err = g.marks_B[j, k] - truth.marks_B[j, k]
            assert abs(err) <= 4 * calibration.parameters[f"{name}[{k}]"]["std"], (name, k)
    for k in range(3):
        err = g.pivot[k] - truth.pivot[k]
        assert abs(err) <= 4 * calibration.parameters[f"pivot[{k}]"]["std"], k
    # The residual report: per-frame rms fell from pixels to hundredths of a pixel.
    assert np.median(calibration.frame_rms_prior_px) > 0.5
    assert np.max(calibration.frame_rms_px) < 0.05
    assert set(calibration.mark_rms_px) == set(truth.mark_names)
    assert np.sqrt(np.mean(calibration.angle_error**2)) < np.radians(0.005)
    text = calibration.report()
    assert "zero_beta" in text and "base_top" in text and "converged" in text


def test_calibrated_marks_keep_their_shape_and_normal(footage, calibration):
    """Calibration moves the marks and nothing else of them: the seed's beads stay beads
    (end to end), and flat discs with tilted normals keep shape, normal, radius and
    polarity through the adjustment's geometry (the path calibrate_rig writes them by)."""
    for mk, seed in zip(calibration.geometry.model_marks, footage["seed"].model_marks, strict=True):
        assert (mk.name, mk.shape, mk.radius, mk.polarity) == (
            seed.name, seed.shape, seed.radius, seed.polarity,
        )  # fmt: skip
        np.testing.assert_array_equal(mk.normal, seed.normal)
    rng = np.random.default_rng(3)
    discs = with_disc_marks(footage["seed"])
    discs = discs.replace(
        model_marks=tuple(
            dataclasses.replace(m, normal=rng.normal(size=3), polarity=("light", "dark")[i % 2])
            for i, m in enumerate(discs.model_marks)
        )
    )
    n, m, f = 4, len(discs.model_marks), len(discs.fiducials)
    model = _Model(
        discs, np.zeros(n), np.zeros(n), np.zeros((n, m, 2)), np.zeros((n, f, 2)),
        discs.marks_B, np.full(m, 1e-3),
    )  # fmt: skip
    x = model.pack(discs)
    x[11 : 11 + 3 * m] += 1e-3  # every mark moved
    moved = model.geometry(x)
    for mk, before in zip(moved.model_marks, discs.model_marks, strict=True):
        assert (mk.shape, mk.radius, mk.polarity) == ("disc", before.radius, before.polarity)
        # Mark normalises its normal again on the way through: equal to the last bit or so
        np.testing.assert_allclose(mk.normal, before.normal, rtol=0, atol=1e-15)
        np.testing.assert_allclose(mk.position, before.position + 1e-3, rtol=0, atol=1e-15)


def test_cli_writes_the_full_rig_and_a_report(footage, tmp_path, capsys):
    root = footage["root"]
    out = tmp_path / "rig_calibrated.toml"
    args = ["calibrate", "rig", "--rig", str(root / "seed_rig.toml")]
    args += ["--frames", str(root / "cal" / "wind_off"), "--angles", str(root / "train.csv")]
    assert main([*args, "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    old = tomllib.loads((root / "seed_rig.toml").read_text())
    new = tomllib.loads(out.read_text())
    for table in ("units", "flow", "model", "shape"):
        assert new[table] == old[table]
    geometry = load_geometry(out)
    assert geometry.fiducials == footage["seed"].fiducials
    report = json.loads((tmp_path / "rig_calibrated.report.json").read_text())
    assert report["schema"] == "stabfit.calibrate_rig/1" and report["success"]
    assert len(report["frames"]) == len(TRAIN_DEG)
    assert report["parameters"]["zero_beta"]["std"] > 0
    # The same result as the API (same frames, same prior).
    err, _ = _held_out_errors_deg(geometry, root)
    assert np.nanmax(np.abs(err)) <= 0.01
    # An existing output is kept without --force.
    before = out.read_text()
    assert main([*args, "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert out.read_text() == before


def test_cli_with_intrinsics_file_and_a_fiducial_never_seen(footage, tmp_path):
    # Intrinsics from a camera file replace the rig's (here the truth with a 0.1 % focal
    # error, well inside what `calibrate camera` gives); the prior rig has a sixth fiducial
    # that the film does not show (painted over, say): the pose comes from the other five.
    root, seed = footage["root"], footage["seed"]
    camera = tmp_path / "camera.toml"
    cam = footage["truth"].camera
    k = cam.matrix.copy()
    k[0, 0] *= 1.001
    k[1, 1] *= 1.001
    text = f"[camera]\nwidth = 640\nheight = 480\nmatrix = {k.tolist()}\n"
    text += f"distortion = {cam.distortion.tolist()}\n"
    camera.write_text(text)
    hidden = seed.replace(fiducials=(*seed.fiducials, Mark("fid_hidden", (0.9, 0.3, 0.25), 0.012)))
    prior = tmp_path / "prior.toml"
    prior.write_text(rig_toml_with_geometry((root / "seed_rig.toml").read_text(), hidden))
    out = tmp_path / "rig.toml"
    code = main(
        ["calibrate", "rig", "--rig", str(prior),
         "--frames", str(root / "cal" / "wind_off"), "--angles", str(root / "train.csv"),
         "--camera", str(camera), "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    g = load_geometry(out)
    np.testing.assert_allclose(g.camera.matrix, k)
    assert [f.name for f in g.fiducials][-1] == "fid_hidden"
    # The adjustment absorbs a small focal error in the pose and the marks; the held-out
    # frames still meet the must-show.
    # (Tracked without it: the tracker would take a model mark passing its spot for it.)
    err, _ = _held_out_errors_deg(g.replace(fiducials=g.fiducials[:-1]), root)
    assert np.nanmax(np.abs(err)) <= 0.01
    # the fiducial left out is said, with why: its position goes to the output unchecked
    report = json.loads(out.with_name("rig.report.json").read_text())
    assert [f["name"] for f in report["fiducials_left_out"]] == ["fid_hidden"]
    # the frames' path is user data: a newline in it is escaped in the output's comment
    # (written raw, it ended the comment and the output did not parse)
    odd = tmp_path / "wind\noff = 3"
    odd.symlink_to(root / "cal" / "wind_off", target_is_directory=True)
    out2 = tmp_path / "rig2.toml"
    code = main(
        ["calibrate", "rig", "--rig", str(prior), "--frames", str(odd),
         "--angles", str(root / "train.csv"), "--out", str(out2)]
    )  # fmt: skip
    assert code == 0
    assert "wind\\noff = 3" in out2.read_text()
    assert load_geometry(out2).fiducials == g.fiducials


def test_identify_fiducials_under_rotation_shift_and_distractors():
    rng = np.random.default_rng(3)
    predicted = np.array([[60.0, 40.0], [580.0, 40.0], [580.0, 440.0], [60.0, 440.0], [320, 30]])
    phi, scale, shift = 0.017, 1.01, np.array([9.0, -6.0])
    rot = scale * np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    centre = np.array([319.5, 239.5])
    true = (predicted - centre) @ rot.T + centre + shift + rng.normal(size=(5, 2)) * 0.05
    distractors = rng.uniform([0, 0], [640, 480], size=(12, 2))
    cands = np.vstack([distractors[:6], true[[2, 0, 4, 1, 3]], distractors[6:]])
    got = identify_fiducials_robust(cands, predicted)
    np.testing.assert_array_equal(got, true)
    # a missing fiducial stays NaN; the others are still found
    got = identify_fiducials_robust(np.vstack([distractors, true[1:]]), predicted)
    assert np.all(np.isnan(got[0])) and np.array_equal(got[1:], true[1:])


def test_known_angles_in_degrees_and_skipped_rows(tmp_path):
    path = tmp_path / "k.csv"
    path.write_text("# comment\nframe,alpha_deg,beta_deg\n3,10,-5\n,1,1\n7,,2\n9,0,0\n")
    known = load_known_angles(path)
    assert isinstance(known, KnownAngles)
    np.testing.assert_array_equal(known.frame, [3, 9])
    np.testing.assert_allclose(known.alpha, np.radians([10, 0]))
    np.testing.assert_allclose(known.beta, np.radians([-5, 0]))


def test_known_angles_errors_name_the_line_of_the_file(tmp_path):
    """Comment and blank lines count: the bad cell of the 6th line is reported as line 6."""
    path = tmp_path / "k.csv"
    path.write_text("# source\n# rig\nframe,alpha_rad,beta_rad\n\n3,0.1,0\n4,zero,0\n")
    with pytest.raises(InputError, match=r"k\.csv line 6: column 'alpha_rad' holds 'zero'"):
        load_known_angles(path)


def _write_png(path, image):
    assert cv2.imwrite(str(path), image)


def _bad_cases(root, tmp):
    seed = str(root / "seed_rig.toml")
    frames = str(root / "cal" / "wind_off")
    train = str(root / "train.csv")
    cases = {}

    def csv(name, text):
        p = tmp / name
        p.write_text(text)
        return str(p)

    def with_angles(name, text):
        """The arguments with a known-angles CSV of ``text``."""
        return ["--rig", seed, "--frames", frames, "--angles", csv(name, text)]

    cases["missing column"] = (
        with_angles("a.csv", "frame,alpha_rad\n0,0\n"),
        "no column beta_rad or beta_deg",
    )
    cases["not a number"] = (
        with_angles("b.csv", "frame,alpha_rad,beta_rad\n0,zero,0\n"),
        "column 'alpha_rad' holds 'zero', expected a number",
    )
    cases["frame not in source"] = (
        with_angles("c.csv", "frame,alpha_rad,beta_rad\n0,0,0\n99,0,0\n"),
        "frame 99 is not in",
    )  # fmt: skip
    cases["too few frames"] = (
        with_angles("d.csv", "frame,alpha_deg,beta_deg\n0,0,0\n1,-25,0\n2,-10,0\n"),
        "calibration needs at least 4",
    )  # fmt: skip
    cases["repeated frame"] = (
        with_angles("e.csv", "frame,alpha_rad,beta_rad\n0,0,0\n0,0,0\n"),
        "frame 0 appears twice",
    )  # fmt: skip
    cases["missing angles file"] = (
        ["--rig", seed, "--frames", frames, "--angles", str(tmp / "nope.csv")],
        "known-angles file not found",
    )
    cases["no default angles"] = (
        ["--rig", seed, "--frames", str(root / "cal" / "chessboard")],
        "--angles: give the known-angles CSV",
    )
    data = tomllib.loads((root / "seed_rig.toml").read_text())
    no_fid = tmp / "nofid.toml"
    text = (root / "seed_rig.toml").read_text()
    no_fid.write_text(
        text.split("[[marks.fiducial]]")[0] + "\n[shape]\n" + text.split("[shape]")[1]
    )
    assert "shape" in data
    cases["rig without fiducials"] = (
        ["--rig", str(no_fid), "--frames", frames, "--angles", train],
        "the camera pose needs at least 4 tunnel fiducials",
    )
    blank = tmp / "blank"
    blank.mkdir()
    rng = np.random.default_rng(11)
    for i in range(5):
        _write_png(blank / f"frame_{i:06d}.png", rng.integers(20, 24, (480, 640), np.uint8))
    cases["no fiducials in any frame"] = (
        ["--rig", seed, "--frames", str(blank),
         "--angles", csv("f.csv", "frame,alpha_rad,beta_rad\n0,0,0\n1,0,0.1\n2,0.1,0\n")],
        "fiducials found in any known-angle frame",
    )  # fmt: skip
    small = tmp / "small"
    small.mkdir()
    for i in range(5):
        _write_png(small / f"frame_{i:06d}.png", np.zeros((240, 320), np.uint8))
    cases["wrong frame size"] = (
        ["--rig", seed, "--frames", str(small), "--angles", train],
        "frames are 320x240 px but the rig's camera is 640x480 px",
    )
    garbage = tmp / "garbage"
    garbage.mkdir()
    for i in range(5):
        (garbage / f"frame_{i:06d}.png").write_bytes(b"not an image")
    cases["unreadable frames"] = (
        ["--rig", seed, "--frames", str(garbage), "--angles", train],
        "readable image",
    )
    cases["camera file without [camera]"] = (
        ["--rig", seed, "--frames", frames, "--angles", train,
         "--camera", csv("cam.toml", "[lens]\nf = 1\n")],
        "no [camera] table",
    )  # fmt: skip
    cases["missing rig"] = (
        ["--rig", str(tmp / "none.toml"), "--frames", frames, "--angles", train],
        "rig file not found",
    )
    cases["bad mark sigma"] = (
        ["--rig", seed, "--frames", frames, "--angles", train, "--mark-sigma", "-1"],
        "--mark-sigma -1: expected a positive length",
    )
    train_rows = [ln for ln in (root / "train.csv").read_text().splitlines()
                  if not ln.startswith("#")]  # fmt: skip
    head = train_rows[0].split(",")
    ia, ib = head.index("alpha_rad"), head.index("beta_rad")

    def rewritten(name, change):
        """The training angles with each row's (alpha, beta) [rad] changed by ``change``."""
        rows = [train_rows[0]]
        for line in train_rows[1:]:
            cells = line.split(",")
            cells[ia], cells[ib] = (
                repr(float(v)) for v in change(float(cells[ia]), float(cells[ib]))
            )
            rows.append(",".join(cells))
        return csv(name, "\n".join(rows) + "\n")

    cases["degrees in a _rad column"] = (
        ["--rig", seed, "--frames", frames,
         "--angles", rewritten("deg.csv", lambda a, b: (np.degrees(a), np.degrees(b)))],
        "holds -25, beyond half a turn (3.14159 rad); degrees in a _rad column?",
    )  # fmt: skip
    # beta's sign the other way, or a mirror the rig does not declare: the marks are where
    # the rig puts them only at beta = 0 (it calibrated on those frames and wrote the rig)
    cases["beta's sign the other way"] = (
        ["--rig", seed, "--frames", frames,
         "--angles", rewritten("flip.csv", lambda a, b: (a, -b))],
        "the model marks are where the rig puts them only in the frames at beta = 0 rad; "
        "check the rig's [camera] mirrored",
    )  # fmt: skip
    unmirrored = tmp / "unmirrored.toml"
    unmirrored.write_text(text.replace("mirrored = true", "mirrored = false"))
    assert unmirrored.read_text() != text
    cases["a mirror the rig does not declare"] = (
        ["--rig", str(unmirrored), "--frames", frames, "--angles", train],
        "check the rig's [camera] mirrored",
    )
    negative = tmp / "negative_variance.toml"
    cov = np.diag([0.5, 0.5, 0.4, 0.4, 1e-6, 1e-5, 1e-8, 1e-8, 0.0])
    cov[0, 0] = -1.0
    cam = default_geometry().camera
    negative.write_text(
        f"[camera]\nwidth = 640\nheight = 480\nmatrix = {cam.matrix.tolist()}\n"
        f"distortion = {cam.distortion.tolist()}\n\n[camera.calibration]\n"
        'covariance_order = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]\n'
        f"covariance = {cov.tolist()}\n"
    )
    cases["a covariance with a negative variance"] = (
        ["--rig", seed, "--frames", frames, "--angles", train, "--camera", str(negative)],
        "[camera.calibration] covariance is not a covariance",
    )
    # a prior of 1 m on marks some cm from the pivot: zero_alpha and the marks' turn about
    # the pitch axis are held by it alone, so loosely that their variance is rounding noise
    # (pinv gave it zero: zero_alpha +-7e-5 deg, 160 sigma from the truth)
    cases["a mark prior of a metre"] = (
        ["--rig", seed, "--frames", frames, "--angles", train, "--mark-sigma", "1"],
        "the frames do not determine zero_alpha",
    )
    return cases


def test_bad_input_catalogue(footage, tmp_path, capsys):
    root = footage["root"]
    cases = _bad_cases(root, tmp_path)
    for name, (args, message) in cases.items():
        out = tmp_path / f"out_{len(name)}.toml"
        code = main(["calibrate", "rig", *args, "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2, name
        assert message in err, (name, err)
        assert len(err.strip().splitlines()) == 1, (name, err)
        assert not out.exists(), name
        assert not out.with_name(out.stem + ".report.json").exists(), name
    # no --out at all
    assert main(["calibrate", "rig", "--rig", "r.toml", "--frames", "f"]) == 2
    assert "--out: required" in capsys.readouterr().err
    # an output folder that does not exist
    code = main(
        ["calibrate", "rig", "--rig", str(root / "seed_rig.toml"),
         "--frames", str(root / "cal" / "wind_off"), "--angles", str(root / "train.csv"),
         "--out", str(tmp_path / "no" / "rig.toml")]
    )  # fmt: skip
    assert code == 2 and "does not exist" in capsys.readouterr().err


def test_api_rejects_a_rig_without_enough_fiducials(footage):
    seed = footage["seed"]
    rig = seed.replace(fiducials=seed.fiducials[:3])
    known = KnownAngles(None, np.zeros(4), np.zeros(4))
    with pytest.raises(InputError, match="needs at least 4 tunnel fiducials"):
        calibrate_rig(footage["root"] / "cal" / "wind_off", rig, known)


@pytest.mark.slow
def test_chain_from_chessboard_views_to_held_out_angles(footage, tmp_path, capsys):
    # The whole calibration on synth footage: `calibrate camera` on mirrored chessboard
    # views rendered through the true virtual camera, then `calibrate rig --camera` on the
    # training frames, then the tracker on the held-out frames.
    from synth._calibration_footage import CHESSBOARD, board_views

    truth, root = footage["truth"], footage["root"]
    boards = tmp_path / "chessboard"
    boards.mkdir()
    for i, view in enumerate(board_views(truth.camera, CHESSBOARD, n_views=16, seed=5)):
        _write_png(boards / f"view_{i:03d}.png", view.image)
    camera = tmp_path / "camera.toml"
    code = main(
        ["calibrate", "camera", str(boards), "--chessboard", "9x6", "--square", "0.05",
         "--mirrored", "--out", str(camera)]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    k = np.array(tomllib.loads(camera.read_text())["camera"]["matrix"])
    # The must-show's first half: intrinsics within 0.5 % of the truth.
    for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(k[i, j] - truth.camera.matrix[i, j]) <= 0.005 * truth.camera.matrix[i, j]
    out = tmp_path / "rig.toml"
    code = main(
        ["calibrate", "rig", "--rig", str(root / "seed_rig.toml"),
         "--frames", str(root / "cal" / "wind_off"), "--angles", str(root / "train.csv"),
         "--camera", str(camera), "--out", str(out)]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    err, quality = _held_out_errors_deg(load_geometry(out), root)
    assert np.all(quality == "ok")
    assert np.nanmax(np.abs(err)) <= 0.01, err


def test_intrinsics_uncertainty_enters_the_rig_sigmas(footage, tmp_path):
    """Intrinsics off by a draw from their covariance: without it the pose is many sigmas
    off, with it (read from the camera file) every pose and zero error is within 3.5 sigma.

    The covariance is of the size `calibrate camera` reports for 12 chessboard views
    (0.5 px on fx fy cx cy, 1e-3 on k1 k2, 1e-4 on p1 p2, k3 fixed); the benchmark
    benchmarks/calibration_sigma.py checks the RMS of |error|/sigma over 20 seeds.
    """
    root, truth = footage["root"], footage["truth"]
    sd = np.array([0.5, 0.5, 0.5, 0.5, 1e-3, 1e-3, 1e-4, 1e-4, 0.0])
    cov = np.diag(sd**2)
    cov[0, 1] = cov[1, 0] = 0.9 * 0.25  # fx and fy move together
    delta = np.random.default_rng(31).multivariate_normal(np.zeros(9), cov)
    cam = truth.camera
    k = cam.matrix.copy()
    k[0, 0], k[1, 1], k[0, 2], k[1, 2] = np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2]]) + delta[:4]
    dist = np.asarray(cam.distortion, float) + delta[4:]
    camera = tmp_path / "camera.toml"
    camera.write_text(
        f"[camera]\nwidth = 640\nheight = 480\nmatrix = {k.tolist()}\n"
        f"distortion = {dist.tolist()}\n\n[camera.calibration]\n"
        'covariance_order = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]\n'
        f"covariance = {cov.tolist()}\n"
    )
    args = (root / "cal" / "wind_off", root / "seed_rig.toml", root / "train.csv")
    exact = calibrate_rig(*args, camera=camera, intrinsics_covariance=np.zeros((9, 9)))
    honest = calibrate_rig(*args, camera=camera)
    names = ["zero_alpha", "zero_beta", *(f"{v}[{i}]" for v in ("rvec", "tvec") for i in range(3))]
    value = {"zero_alpha": truth.zero_alpha, "zero_beta": truth.zero_beta}
    value.update({f"rvec[{i}]": cam.rvec[i] for i in range(3)})
    value.update({f"tvec[{i}]": cam.tvec[i] for i in range(3)})

    def z(cal):
        return np.array([(cal.parameters[n]["value"] - value[n]) / cal.parameters[n]["std"]
                         for n in names])  # fmt: skip

    assert np.max(np.abs(z(exact))) > 10, z(exact)  # the intrinsics' error is not noise
    assert np.max(np.abs(z(honest))) < 3.5, z(honest)
    # the intrinsics are re-estimated with the file's values and covariance as their prior:
    # reported with that prior, and known no worse than it (the frames only add information;
    # 10 % for the residual-variance factor s^2 of a fit of some 1000 residuals)
    for j, name in enumerate(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")):
        prior = [k[0, 0], k[1, 1], k[0, 2], k[1, 2], *dist][j]
        assert honest.parameters[name]["prior"] == pytest.approx(prior, rel=1e-12)
        assert 0 < honest.parameters[name]["std"] <= 1.1 * sd[j], name
    assert honest.parameters["k3"]["std"] == 0  # fixed in the file: stays fixed
    assert "fx" not in exact.parameters


def test_reestimated_intrinsics_keep_the_cameras_other_distortion_terms():
    """Only fx fy cx cy k1 k2 p1 p2 k3 are adjusted: a rational model's k4.. stay, and a
    4-term distortion reads as k3 = 0."""
    from tracking._rig_intrinsics import _intrinsics_vector, _with_intrinsics

    cam = default_geometry().camera
    for dist, k3 in (
        ([0.1, 0.01, 1e-4, -1e-4], 0.0),
        ([0.1, 0.01, 0, 0, 0.002, 0.2, 0.3, 0.4], 0.002),
    ):
        c = cam.replace(distortion=np.array(dist))
        v = _intrinsics_vector(c)
        assert len(v) == 9 and v[8] == k3
        v[4] += 1e-3
        out = np.asarray(_with_intrinsics(c, v).distortion)
        np.testing.assert_array_equal(out[:5], v[4:])
        np.testing.assert_array_equal(out[5:], dist[5:])


def test_the_intrinsics_prior_keeps_every_intrinsic_with_a_variance():
    # px^2 beside the distortion's unitless squares: every intrinsic with a variance is
    # re-estimated (a cut on the covariance's own eigenvalues held p1 and p2, variance
    # 9e-10 against fx's 1e4, fixed at the camera file's values)
    from tracking._rig_intrinsics import _intrinsics_basis

    sd = np.array([100.0, 100.0, 10.0, 10.0, 0.01, 0.05, 3e-5, 3e-5, 0.0])
    corr = np.eye(9)
    corr[0, 1] = corr[1, 0] = 0.9  # fx with fy
    corr[3, 6] = corr[6, 3] = -0.5  # cy with p1
    cov = corr * np.outer(sd, sd)
    basis = _intrinsics_basis(cov)
    assert basis.shape == (9, 8)  # k3 (sd 0) is held
    # compared in units of each pair's sds (k3's row, sd 0, must stay exactly zero)
    unit = np.where(sd > 0, sd, 1.0)
    np.testing.assert_allclose((basis @ basis.T) / np.outer(unit, unit),
                               cov / np.outer(unit, unit), rtol=0, atol=1e-12)  # fmt: skip


def test_a_camera_file_without_uncertainties_holds_the_intrinsics_exact(tmp_path):
    # docs/calibration.md step 7: a [camera.calibration] table with neither a covariance nor
    # standard deviations (it was refused as malformed)
    from tracking._rig_intrinsics import _intrinsics_covariance

    cam = default_geometry().camera
    camera = tmp_path / "camera.toml"
    camera.write_text(
        f"[camera]\nwidth = 640\nheight = 480\nmatrix = {cam.matrix.tolist()}\n"
        f"distortion = {cam.distortion.tolist()}\n\n[camera.calibration]\nrms_px = 0.2\n"
    )
    assert _intrinsics_covariance(camera) is None
