"""Synth output folders and ``stabfit synth``: contents, reproducibility, exactness, bad input."""

import json
import tomllib

import cv2
import numpy as np
import pytest
import tifffile

import fitting
from stabfit.cli import main
from synth import motion_from_arrays, scenario
from synth._defects import Defects, defects_preset
from synth._errors import InputError
from synth._output import render
from synth._rigfile import load_synth_rig, seed_rig, seed_rig_toml
from tracking._geometry import load_geometry
from tracking._seed_rig import default_geometry


def read_truth(path):
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    header = lines[0].split(",")
    rows = [dict(zip(header, line.split(","), strict=True)) for line in lines[1:]]
    return header, rows


def frames_of(folder):
    return sorted((folder / "frames").iterdir())


def test_cli_writes_a_complete_folder(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["synth", "--out", str(out), "--duration", "0.2", "--seed", "3", "--quiet"])
    assert code == 0
    assert "wrote" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["frames", "meta.json", "rig.toml", "truth.csv"]
    header, rows = read_truth(out / "truth.csv")
    assert header[:6] == [
        "frame",
        "t_s",
        "alpha_rad",
        "beta_rad",
        "alpha_dot_rad_s",
        "beta_dot_rad_s",
    ]
    assert len(rows) == 50
    files = frames_of(out)
    written = [r for r in rows if r["frame"] != ""]
    assert len(files) == len(written) + sum(int(r["duplicated"]) for r in rows)
    # The truth is an angles.csv record (strictly increasing true times) ...
    record = fitting.load_record(out / "truth.csv")
    assert len(record) == 50 and record.t[1] == pytest.approx(0.004)
    # ... and the motion is Table 1's scenario, to the digit.
    np.testing.assert_array_equal(record.alpha, scenario("seed-table1-sim", duration=0.2).alpha)
    # rig.toml is readable by tracking and fitting and is the seed rig.
    assert load_geometry(out / "rig.toml") == default_geometry()
    assert fitting.load_rig(out / "rig.toml") == fitting.default_rig()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 3 and meta["defects"]["preset"] == "default"
    assert meta["motion"]["source"] == "seed-table1-sim"
    assert meta["counts"]["files"] == len(files)
    image = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    assert image.shape == (480, 640) and image.dtype == np.uint8


def test_same_seed_same_frames_other_seed_other_noise(tmp_path):
    motion = scenario("seed-table1-sim", duration=0.06)
    outs = []
    for name, seed in (("a", 11), ("b", 11), ("c", 12)):
        render(motion, tmp_path / name, defects="heavy", seed=seed)
        outs.append([p.read_bytes() for p in frames_of(tmp_path / name)])
    assert outs[0] == outs[1]
    assert (tmp_path / "a" / "truth.csv").read_text() == (tmp_path / "b" / "truth.csv").read_text()
    different = [x != y for x, y in zip(outs[0], outs[2], strict=False)]
    assert all(different)


def centroid(image, start, radius, level, iterations=8):
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    c = np.array(start, dtype=float)
    for _ in range(iterations):
        w = (image - level) * ((xs - c[0]) ** 2 + (ys - c[1]) ** 2 <= radius**2)
        c = np.array([(w * xs).sum(), (w * ys).sum()]) / w.sum()
    return c


def test_motion_file_is_rendered_exactly(tmp_path):
    rng = np.random.default_rng(40)
    t = np.arange(12) / 250.0
    alpha, beta = rng.uniform(-0.6, 0.6, 12), rng.uniform(-0.6, 0.6, 12)
    path = tmp_path / "m.csv"
    body = "".join(
        f"{a!r},{b!r},{c!r}\n"
        for a, b, c in zip(t.tolist(), alpha.tolist(), beta.tolist(), strict=True)
    )
    path.write_text("t_s,alpha_rad,beta_rad\n" + body)
    out = tmp_path / "run"
    args = ["synth", "--out", str(out), "--motion", str(path), "--defects", "none"]
    assert main([*args, "--bits", "16", "--quiet"]) == 0
    _, rows = read_truth(out / "truth.csv")
    assert [float(r["alpha_rad"]) for r in rows] == alpha.tolist()
    assert [float(r["beta_rad"]) for r in rows] == beta.tolist()
    assert [float(r["t_s"]) for r in rows] == t.tolist()
    files = frames_of(out)
    assert len(files) == 12
    # Every mark in every noise-free frame is centred on the projection of the truth through
    # the camera of the folder's own rig.toml, within the 0.01 px.
    geometry = load_geometry(out / "rig.toml")
    worst = 0.0
    for file, a, b in zip(files, alpha, beta, strict=True):
        image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED) / 65535.0
        truth = geometry.project_marks(a, b)
        radii = geometry.camera.pixel_radius(
            geometry.mark_positions_T(a, b), [m.radius for m in geometry.model_marks]
        )
        for c, r in zip(truth, radii, strict=True):
            found = centroid(image, c + rng.uniform(-0.5, 0.5, 2), r + 2.4, 0.06)
            worst = max(worst, float(np.max(np.abs(found - c))))
    assert worst <= 0.01


def test_dropped_and_duplicated_frames_are_flagged(tmp_path):
    motion = scenario("seed-table1-sim", duration=0.16)
    summary = render(
        motion, tmp_path / "run", defects=Defects(dropped=0.25, duplicated=0.25), seed=4
    )
    _, rows = read_truth(tmp_path / "run" / "truth.csv")
    files = frames_of(tmp_path / "run")
    assert summary.dropped > 0 and summary.duplicated > 0
    # one file per slot that was not dropped, named by the slot number (a camera's frame
    # numbering: a dropped slot is a gap); a duplicated slot repeats the last picture
    assert len(files) == len(rows) - summary.dropped
    by_number = {int(f.stem.split("_")[-1]): f for f in files}
    last = None
    for k, row in enumerate(rows):
        if row["dropped"] == "1":
            assert row["frame"] == "" and k not in by_number
            continue
        assert int(row["frame"]) == k
        if row["duplicated"] == "1":
            assert by_number[k].read_bytes() == by_number[last].read_bytes()
        last = k


def test_tiff_frames_are_uncompressed_16_bit(tmp_path):
    motion = scenario("still", duration=0.02)
    render(motion, tmp_path / "run", defects="none", image_format="tiff", bit_depth=16)
    files = frames_of(tmp_path / "run")
    assert [f.suffix for f in files] == [".tif"] * 5
    with tifffile.TiffFile(files[0]) as tif:
        page = tif.pages[0]
        assert page.compression == 1 and page.dtype == np.uint16 and page.shape == (480, 640)


def test_seed_rig_toml_round_trip(tmp_path):
    text = seed_rig_toml()
    path = tmp_path / "seed.toml"
    path.write_text(text)
    rig = load_synth_rig(path)
    seed = seed_rig()
    assert rig.geometry == seed.geometry and rig.shape == seed.shape
    assert rig.physics == fitting.default_rig()
    assert "[shape]" in text and tomllib.loads(text)["camera"]["mirrored"] is True


# The seed rig through a 1.75x longer lens: the model no longer fits the frame at 0.5 rad.
TELEPHOTO = (
    seed_rig_toml()
    .replace("[[800.0, 0.0, 322.4], [0.0, 800.0,", "[[1400.0, 0.0, 322.4], [0.0, 1400.0,")
    .encode()
)


def run_cli(args, capsys):
    code = main(["synth", *args, "--quiet"])
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize(
    ("extra", "files", "message"),
    [
        (["--motion", "{tmp}/missing.csv"], {}, "motion file not found"),
        (["--motion", "{tmp}/bin.csv"], {"bin.csv": b"\xff\xfe\x00\x81"}, "not a text CSV file"),
        (
            ["--motion", "{tmp}/m.csv"],
            {"m.csv": b"t_s,alpha_rad,beta_rad\n0,0,0\n0.004,0,0\n0.002,0,0\n"},
            "line 4: time 0.002 s does not increase (previous 0.004 s)",
        ),
        (
            ["--motion", "{tmp}/m.csv", "--rig", "{tmp}/tele.toml"],
            {"m.csv": b"t_s,alpha_rad,beta_rad\n0,0,0\n0.004,0.5,0\n", "tele.toml": TELEPHOTO},
            "at t = 0.004 s (sample 1, alpha = 28.65 deg, beta = 0.00 deg) mark 'fin_bottom_tip'"
            " would be at",
        ),
        (["--scenario", "seed-table2"], {}, "unknown scenario 'seed-table2'"),
        (["--effect", "coulomb_frictions=1"], {}, "unknown effect 'coulomb_frictions'"),
        (["--effect", "coulomb_friction_pitch=-1"], {}, "a magnitude must be >= 0, got -1.0"),
        (["--defect", "grain=-0.01"], {}, "defect 'grain': magnitude must be finite and >= 0"),
        (["--defect", "grian=0.01"], {}, "unknown defect 'grian'"),
        (["--defect", "grain=lots"], {}, "--defect 'grain=lots': 'lots' is not a number"),
        (
            ["--motion", "{tmp}/m.csv", "--effect", "axis_misalignment"],
            {"m.csv": b"t_s,alpha_rad,beta_rad\n0,0,0\n0.004,0,0\n"},
            "--effect applies to a simulated --scenario",
        ),
        (["--rig", "{tmp}/rig.toml"], {"rig.toml": b"[units]\nsystem = 'imperial'\n"}, "missing"),
        (["--duration", "-1"], {}, "duration: expected a positive finite number"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, extra, files, message):
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    out = tmp_path / "out"
    args = ["--out", str(out), *[a.format(tmp=tmp_path) for a in extra]]
    code, err = run_cli(args, capsys)
    assert code == 2
    assert err.startswith("stabfit synth: error: ") and "\n" not in err
    assert message in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


def test_existing_output_is_not_replaced_without_force(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    code, err = run_cli(["--out", str(out), "--scenario", "still", "--duration", "0.02"], capsys)
    assert code == 2 and "already exists; pass --force" in err
    code, _ = run_cli(
        ["--out", str(out), "--scenario", "still", "--duration", "0.02", "--force"], capsys
    )
    assert code == 0 and len(frames_of(out)) == 5


def test_render_api_checks():
    motion = motion_from_arrays([0.0, 0.004], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(InputError, match="format: expected one of"):
        render(motion, "/nonexistent/x", image_format="jpg")
    with pytest.raises(InputError, match="seed: expected a non-negative integer"):
        render(motion, "/nonexistent/x", seed=-1)
    with pytest.raises(InputError, match="defect 'exposure': 0.01 s is longer than the frame"):
        render(motion, "/nonexistent/x", defects={"exposure": 0.01})


def test_tracker_reads_the_footage_back(tmp_path):
    # Contract check across packages: the tracker, given only the folder and its rig.toml,
    # recovers the truth of default-defect footage.
    from tracking._track import track

    out = tmp_path / "run"
    # Default defects without the frame drops, so that files and camera slots correspond.
    defects = defects_preset("default").replace(dropped=0.0, duplicated=0.0)
    render(scenario("seed-table1-sim", duration=0.2), out, defects=defects, seed=8)
    result = track(out, out / "rig.toml")
    truth = fitting.load_record(out / "truth.csv")
    assert len(result.alpha) == len(truth) == 50
    err = np.concatenate([result.alpha - truth.alpha, result.beta - truth.beta])
    # The tracker's own figure on this footage is ~0.001 deg per axis; 0.005 deg RMS leaves
    # room for other seeds while still catching a convention mismatch (a sign, a flip, a
    # half-pixel shift each cost > 0.01 deg).
    assert np.degrees(np.sqrt(np.nanmean(err**2))) < 0.005


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["shape"].pop("fin_chord"), "[shape]: missing key 'fin_chord'"),
        (lambda d: d["shape"].update(fin_cord=0.2), "[shape]: unknown key 'fin_cord'"),
        (lambda d: d["shape"].update(nose_x=-1.0), "need base_x < shoulder_x < nose_x"),
        (lambda d: d["shape"].update(fin_span_yaw=0.05), "fin_span_yaw: must exceed the body"),
        (lambda d: d["flow"].pop("speed"), "missing key 'speed' in [flow]"),
        (lambda d: d["camera"].pop("rvec"), "[camera]: missing key 'rvec'"),
    ],
)
def test_bad_synth_rig(edit, message):
    data = tomllib.loads(seed_rig_toml())
    edit(data)
    with pytest.raises(InputError) as info:
        load_synth_rig(data)
    assert message in str(info.value) and "\n" not in str(info.value)
