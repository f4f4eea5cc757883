"""``stabfit track`` on films with faults in their source: where the frame rate came from,
FFmpeg's complaints about a damaged video, and frame entries that are no image file."""

import os
import re
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from test_sources import write_cine

from stabfit._pipeline import input_files
from stabfit.cli import main
from synth import scenario
from synth._output import render
from tracking import list_frames, open_source

#: FFmpeg's own log lines ("[mjpeg @ 0x55f5...] overread 8"), not tracking's WARNING lines
FFMPEG_LINE = re.compile(r"^\[[\w,]+ @ 0x[0-9a-f]+\]", re.MULTILINE)


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    """Seven frames (28 ms at the synth rig's 250 frames/s): enough to track, quick to make."""
    out = tmp_path_factory.mktemp("faults") / "run"
    render(scenario("seed-table1-sim", duration=0.028), out, defects="default", seed=2)
    return out


def _frame_files(footage):
    return sorted((footage / "frames").iterdir())


def write_video(footage, path, fps=25.0):
    """The footage as an MJPG AVI whose container claims ``fps`` (a playback rate)."""
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (640, 480), isColor=False
    )
    assert writer.isOpened()
    for f in _frame_files(footage):
        writer.write(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    writer.release()
    return path


def _header(csv):
    return csv.read_text().splitlines()[0]


def _rows(csv):
    """angles.csv's columns (fitting.load_record wants ten samples; these films are shorter)."""
    lines = [line for line in csv.read_text().splitlines() if not line.startswith("#")]
    names, *rows = [line.split(",") for line in lines]
    columns = dict(zip(names, zip(*rows, strict=True), strict=True))
    numbers = {k: np.array([float(v) if v else np.nan for v in c]) for k, c in columns.items()
               if k != "quality"}  # fmt: skip
    return {**numbers, "quality": list(columns["quality"])}


# ---- where the frame rate came from ----------------------------------------------------------


def _folder(tmp, footage):
    return footage / "frames"


def _synth_folder(tmp, footage):
    return footage


def _video(tmp, footage):
    return write_video(footage, tmp / "clip.avi")  # its container says 25 frames/s


@pytest.mark.parametrize("make", [_folder, _synth_folder, _video])
@pytest.mark.parametrize(
    "option, rate, named",
    [
        ([], 250.0, "from the rig's [camera] frame_rate"),
        (["--frame-rate", "500"], 500.0, "from the --frame-rate option"),
    ],
)
def test_track_header_names_where_the_frame_rate_came_from(footage, tmp_path, make, option,
                                                           rate, named):  # fmt: skip
    out = tmp_path / "angles.csv"
    argv = ["track", str(make(tmp_path, footage)), "--rig", str(footage / "rig.toml")]
    assert main([*argv, "--out", str(out), "--quiet", *option]) == 0
    header = _header(out)
    assert header.endswith(f" {rate:g} frames/s {named}"), header
    rows = _rows(out)
    # frame k at k / rate: the rate the header names is the one that timed the rows
    np.testing.assert_allclose(rows["t_s"], rows["frame"] / rate, rtol=1e-9)


def test_track_header_names_a_camera_files_own_header(footage, tmp_path):
    with open_source(footage) as src:
        images = np.stack([src.read(i).image for i in range(src.n_frames)])
    write_cine(tmp_path / "rec.cine", images, bits=8, packed=False, first_no=0, rate=1000)
    out = tmp_path / "angles.csv"
    argv = ["track", str(tmp_path / "rec.cine"), "--rig", str(footage / "rig.toml")]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    assert _header(out).endswith(" 1000 frames/s from the cine header")


# ---- FFmpeg's complaints about a damaged video -----------------------------------------------


def test_track_of_a_damaged_video_prints_no_ffmpeg_lines(footage, tmp_path):
    """FFmpeg writes to the process's stderr itself (no Python stream catches it), and it reads
    OPENCV_FFMPEG_LOGLEVEL when the first capture opens: a fresh process, cv2 imported before
    ``stabfit track`` runs, and no such variable in its environment."""
    clip = write_video(footage, tmp_path / "clip.avi")
    with clip.open("r+b") as f:  # the second half of the file is lost
        f.truncate(clip.stat().st_size // 2)
    out = tmp_path / "angles.csv"
    code = (
        "import sys\n"
        "import cv2\n"  # imported, as a script would, before the reader sets the variable
        "from stabfit.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    argv = ["track", str(clip), "--rig", str(footage / "rig.toml"), "--out", str(out), "--quiet"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENCV_FFMPEG")}
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          env=env, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert not FFMPEG_LINE.findall(done.stderr), done.stderr[:500]
    quality = _rows(out)["quality"]
    # the damage is real: the lost frames are rows of their own, flagged
    assert len(quality) == len(_frame_files(footage))
    assert "unreadable" in quality and "ok" in quality


def test_the_ffmpeg_line_pattern_sees_ffmpeg(footage, tmp_path):
    """The check above can fail: a bare OpenCV capture of the damaged file does complain."""
    clip = write_video(footage, tmp_path / "clip.avi")
    with clip.open("r+b") as f:
        f.truncate(clip.stat().st_size // 2)
    code = "import cv2, sys\ncap = cv2.VideoCapture(sys.argv[1])\nwhile cap.read()[0]:\n    pass\n"
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENCV_FFMPEG")}
    done = subprocess.run([sys.executable, "-c", code, str(clip)], capture_output=True,
                          text=True, env=env, timeout=60)  # fmt: skip
    assert FFMPEG_LINE.findall(done.stderr)


# ---- frame entries that are no image file ----------------------------------------------------


def _dangling_link(path):
    os.symlink(path.parent / "nowhere" / "frame.png", path)
    return "a symbolic link to"


def _directory(path):
    path.mkdir()
    return "a folder, not an image file"


def _pipe(path):
    os.mkfifo(path)  # opening it would wait for a writer forever
    return "not a regular file"


def _zero_bytes(path):  # the case that already worked, for comparison
    path.write_bytes(b"")
    return "not a PNG image"


NOT_IMAGES = [_dangling_link, _directory, _pipe, _zero_bytes]


def _film_with(tmp, footage, make):
    """The footage's frames with frame 3 replaced by ``make``; returns folder, message."""
    folder = tmp / "film"
    shutil.copytree(footage / "frames", folder)
    victim = _frame_files(footage)[3]
    (folder / victim.name).unlink()
    return folder, make(folder / victim.name)


@pytest.mark.parametrize("make", NOT_IMAGES)
def test_an_entry_named_like_a_frame_is_a_flagged_frame(footage, tmp_path, make):
    folder, message = _film_with(tmp_path, footage, make)
    n = len(_frame_files(footage))
    with open_source(folder, frame_rate=250.0) as src:
        assert src.n_frames == n
        np.testing.assert_array_equal(src.frame_numbers, np.arange(n))
        frames = list(src)
    bad = frames[3]
    assert bad.image is None and bad.number == 3
    assert "frame 3" in bad.error and message in bad.error, bad.error
    assert all(f.ok for i, f in enumerate(frames) if i != 3)


@pytest.mark.parametrize("make", NOT_IMAGES)
def test_track_writes_an_unreadable_row_for_an_entry_that_is_no_image(footage, tmp_path,
                                                                     capsys, make):  # fmt: skip
    folder, _ = _film_with(tmp_path, footage, make)
    n = len(_frame_files(footage))
    out = tmp_path / "angles.csv"
    argv = ["track", str(folder), "--rig", str(footage / "rig.toml"), "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    assert f"{n - 1} of {n} frames tracked" in capsys.readouterr().out
    rows = _rows(out)
    np.testing.assert_array_equal(rows["frame"], np.arange(n))  # every frame is a row
    assert rows["quality"][3] == "unreadable"
    assert np.isnan(rows["alpha_rad"][3]) and np.isnan(rows["beta_rad"][3])


@pytest.mark.parametrize("make", [_dangling_link, _directory, _pipe])
def test_the_films_bytes_are_its_regular_files(footage, tmp_path, make):
    """A run's input hash reads every listed file: the entry without bytes is not listed
    (else hashing it fails, or waits on the pipe), and its number stays the same."""
    folder, _ = _film_with(tmp_path, footage, make)
    entries, numbers = list_frames(folder, every_entry=True)
    files, file_numbers = list_frames(folder)
    assert len(entries) == len(_frame_files(footage)) and entries[3] not in files
    np.testing.assert_array_equal(file_numbers, np.delete(numbers, 3))
    assert input_files(folder) == files


def test_a_folder_holding_a_camera_file_says_to_pass_the_file(footage, tmp_path, capsys):
    # a Photron recording's folder (.cih + .mraw, no frame images): the one line named
    # only "point at the folder of frames"
    folder = tmp_path / "recording"
    folder.mkdir()
    (folder / "run_1.cih").write_text("#Camera Information Header\n", encoding="utf-8")
    (folder / "run_1.mraw").write_bytes(b"\0" * 16)
    out = tmp_path / "angles.csv"
    argv = ["track", str(folder), "--rig", str(footage / "rig.toml"), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "it holds run_1.cih: pass that file" in err, err
    assert not out.exists()


def test_overlay_and_out_at_one_path_are_refused_as_such(footage, tmp_path, capsys):
    # the same path for both: the lock said a writer (this very process) held it
    same = tmp_path / "same"
    argv = ["track", str(footage / "frames"), "--rig", str(footage / "rig.toml"),
            "--out", str(same), "--overlay", str(same)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == f"stabfit track: error: {same}: --overlay and --out must be different paths\n"
    assert not same.exists()


def test_a_dangling_frame_entry_changes_the_films_hash(footage, tmp_path):
    # the run's input hash counts the entries that are unreadable rows: adding one made a
    # rerun say "unchanged" although the film gained a row
    from stabfit._run_folder import input_hash

    film = tmp_path / "film"
    shutil.copytree(footage / "frames", film)
    before = input_hash(film)
    assert input_hash(film) == before
    (film / "frame_000099.png").symlink_to(tmp_path / "nowhere.png")
    assert input_hash(film) != before


@pytest.mark.parametrize(("fourcc", "warned"), [("mp4v", True), ("MJPG", False)])
def test_an_inter_frame_video_is_said_to_understate_sigma(footage, tmp_path, caplog, fourcc,
                                                           warned):  # fmt: skip
    # an mp4v re-encoding of a seed film: RMS error 3.2x the median sigma, without a word
    # (MJPG, one JPEG a frame, stayed at or below 1x)
    from tracking import track

    path = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 250.0, (640, 480),
                             isColor=False)  # fmt: skip
    if not writer.isOpened():
        pytest.skip(f"this OpenCV build cannot write {fourcc}")
    for f in _frame_files(footage):
        writer.write(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    writer.release()
    with caplog.at_level("WARNING", logger="tracking"):
        # (FFmpeg reads mp4v back as FMP4, its own name for it); said by track, once for
        # the film: a reader opened in each worker said it again
        track(path, footage / "rig.toml", frame_rate=250.0, workers=2)
    said = [r.getMessage() for r in caplog.records if "inter-frame codec" in r.getMessage()]
    assert len(said) == int(warned), said


def test_sigmas_below_the_films_own_scatter_are_said_to_be(tmp_path, caplog):
    # a film smoothed after capture (a Gaussian of 0.8 px on the finished frames: the noise
    # is no longer independent from pixel to pixel) was tracked at an RMS error 2.3x its
    # sigma without a word; its angles' frame-to-frame scatter says so (the film as rendered
    # scatters at ~1x and is not warned of)
    from tracking import track

    out = tmp_path / "run"
    render(scenario("seed-table1-sim", duration=0.4), out, defects="default", seed=6)
    smoothed = tmp_path / "smoothed"
    smoothed.mkdir()
    for f in sorted((out / "frames").glob("*.png")):
        image = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(smoothed / f.name), cv2.GaussianBlur(image, (0, 0), 0.8))
    rig = out / "rig.toml"

    def warned(film):
        caplog.clear()
        with caplog.at_level("WARNING", logger="tracking"):
            track(film, rig)
        return [
            r.getMessage() for r in caplog.records if "frame-to-frame scatter" in r.getMessage()
        ]

    assert warned(out) == []
    said = warned(smoothed)
    assert len(said) == 2 and "alpha's" in said[0] and "beta's" in said[1], said
    ratios = [float(m.split("scatter is ")[1].split("x")[0]) for m in said]
    assert all(1.5 < r < 4.0 for r in ratios), ratios  # the truth's: 2.3 and 2.2
