"""``stabfit track``: angles.csv contract, overlays, and the catalogue of bad inputs."""

import shutil

import cv2
import numpy as np
import pytest

import fitting
from stabfit.cli import main
from synth import scenario
from synth._output import render


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    render(scenario("seed-table1-sim", duration=0.24), out, defects="default", seed=2)
    return out


def test_track_writes_angles_csv_and_overlays(footage, tmp_path, capsys):
    out = tmp_path / "angles.csv"
    ov = tmp_path / "ov"
    argv = ["track", str(footage), "--rig", str(footage / "rig.toml"), "--out", str(out)]
    argv += ["--overlay", str(ov), "--overlay-frames", "0,5,17", "--quiet"]
    assert main(argv) == 0
    assert "frames tracked" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    header = next(line for line in lines if not line.startswith("#"))
    assert header == "frame,t_s,alpha_rad,beta_rad,sigma_alpha_rad,sigma_beta_rad,quality"
    record = fitting.load_record(out)
    n_files = len(list((footage / "frames").iterdir()))
    assert len(record) == n_files
    assert set(record.quality) <= {"ok", "partial", "unregistered", "duplicate"}
    # the release is at alpha = beta = 28 deg
    assert np.degrees(record.alpha[0]) == pytest.approx(28.0, abs=0.01)
    assert sorted(p.name for p in ov.iterdir()) == [
        "overlay_000000.png",
        "overlay_000005.png",
        "overlay_000017.png",
    ]
    img = cv2.imread(str(ov / "overlay_000005.png"))
    assert img.shape == (960, 1280, 3)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    # the output exists now: refused without --force, replaced with it
    assert main(argv) == 2
    assert "already exists" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0


def _rig_without_geometry(tmp, footage):
    rig = tmp / "phys.toml"
    rig.write_text('[units]\nsystem = "imperial"\n[flow]\nspeed = 50.0\n')
    return str(footage), str(rig)


def _missing_path(tmp, footage):
    return str(tmp / "nowhere"), str(footage / "rig.toml")


def _empty_folder(tmp, footage):
    (tmp / "empty").mkdir()
    return str(tmp / "empty"), str(footage / "rig.toml")


def _mixed_sizes(tmp, footage):
    d = tmp / "mixed"
    shutil.copytree(footage / "frames", d)
    first = sorted(d.iterdir())[0]
    cv2.imwrite(str(first), np.zeros((100, 120), np.uint8) + 7)
    return str(d), str(footage / "rig.toml")


def _wrong_camera_size(tmp, footage):
    d = tmp / "small"
    d.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(d / f"f{i}.png"), rng.integers(0, 255, (48, 64), dtype=np.uint8))
    return str(d), str(footage / "rig.toml")


def _too_few_marks(tmp, footage):
    text = (footage / "rig.toml").read_text()
    head, _, rest = text.partition("[[marks.model]]")
    blocks = rest.split("[[marks.model]]")
    # keep two model marks and the fiducials
    tail = blocks[-1][blocks[-1].find("[[marks.fiducial]]") :]
    keep = "[[marks.model]]" + blocks[0] + "[[marks.model]]" + blocks[1].split("[[")[0] + tail
    rig = tmp / "two.toml"
    rig.write_text(head + keep)
    return str(footage), str(rig)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (_missing_path, "no such file or folder"),
        (_empty_folder, "folder holds no frames"),
        (_mixed_sizes, "every frame must have one size"),
        (_rig_without_geometry, "missing table [camera]"),
        (_wrong_camera_size, "frames are 64x48 px but the rig's camera is 640x480 px"),
        (_too_few_marks, "2 model marks; a pose needs at least 3"),
    ],
)
def test_bad_input_one_line_nothing_written(footage, tmp_path, capsys, make, message):
    source, rig = make(tmp_path, footage)
    out = tmp_path / "angles.csv"
    ov = tmp_path / "ov"
    argv = ["track", source, "--rig", rig, "--out", str(out), "--overlay", str(ov), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("stabfit track: error: "), err
    assert message in err, err
    assert not out.exists() and not ov.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_bad_workers_and_overlay_frames(footage, tmp_path, capsys):
    out = tmp_path / "a.csv"
    base = ["track", str(footage), "--rig", str(footage / "rig.toml"), "--out", str(out)]
    base.append("--quiet")
    assert main([*base, "--workers", "0"]) == 2
    assert "--workers: expected a positive integer, got 0" in capsys.readouterr().err
    assert main([*base, "--overlay", str(tmp_path / "o"), "--overlay-frames", "3,x"]) == 2
    assert "--overlay-frames: expected frame numbers" in capsys.readouterr().err
    assert main([*base, "--overlay", str(tmp_path / "o"), "--overlay-frames", "9999"]) == 2
    assert "frame 9999 is not in the film" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "o").exists()


def test_default_overlays_spread_over_the_run(footage, tmp_path):
    out, ov = tmp_path / "a.csv", tmp_path / "ov"
    argv = ["track", str(footage), "--rig", str(footage / "rig.toml"), "--out", str(out)]
    assert main([*argv, "--overlay", str(ov), "--quiet", "--workers", "1"]) == 0
    record = fitting.load_record(out)
    names = sorted(p.name for p in ov.iterdir())
    # 8 frames spread from the first to the last, plus any flagged ones
    assert names[0] == "overlay_000000.png"
    assert names[-1] == f"overlay_{int(record.frame[-1]):06d}.png"
    flagged = record.frame[record.quality != "ok"]
    assert len(names) == len(
        {*np.linspace(0, len(record) - 1, 8).round().astype(int), *flagged.tolist()}
    )


def test_noise_free_still_film_with_keep_repeats(tmp_path):
    # noise-free footage of a held model repeats every picture exactly: by default those are
    # flagged as repeated frames; --keep-repeats tracks them
    film = tmp_path / "still"
    render(scenario("still", duration=0.04), film, defects="none")
    flagged = tmp_path / "flagged.csv"
    kept = tmp_path / "kept.csv"
    rig = str(film / "rig.toml")
    assert main(["track", str(film), "--rig", rig, "--out", str(flagged), "--quiet"]) == 0
    assert main(["track", str(film), "--rig", rig, "--out", str(kept), "--quiet",
                 "--keep-repeats"]) == 0  # fmt: skip
    rows = [line for line in flagged.read_text().splitlines() if not line.startswith("#")]
    assert [r.split(",")[-1] for r in rows[2:]] == ["duplicate"] * 9
    b = fitting.load_record(kept)
    assert len(b) == 10 and set(b.quality) == {"ok"}
    # noise-free tracking is good to ~1e-4 deg (docs/tracking.md); 1e-5 rad = 6e-4 deg
    assert np.all(np.abs(b.alpha) < 1e-5) and np.all(np.abs(b.beta) < 1e-5)
