"""The fault and bad-input catalogue of stabfit run / batch (and the angle files of fit and
diagnose): each gives a flagged row, a failed row with its reason, or one clear line on
stderr with nothing written; never a traceback, never a lost result."""

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_pipeline import make_campaign, read_summary

from stabfit.cli import main
from synth._output import resolve_rig


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "stabfit_campaign"


def huge_header(src, dst, size=100_000):
    """A copy of a PNG whose header claims size x size pixels (a forged or damaged file)."""
    data = bytearray(Path(src).read_bytes())
    data[16:20] = size.to_bytes(4, "big")
    data[20:24] = size.to_bytes(4, "big")
    Path(dst).write_bytes(bytes(data))


@pytest.fixture(scope="module")
def faults(base, tmp_path_factory):
    """A campaign of damaged runs made from the 300 frames of run_b, run with 2 workers."""
    campaign, rig = make_campaign(base)
    frames = campaign / "run_b" / "frames"
    root = tmp_path_factory.mktemp("faults")
    camp = root / "campaign"
    camp.mkdir()
    rng = np.random.default_rng(11)
    # lost marks: ten frames show the tunnel's grey and grain but no model
    shutil.copytree(frames, camp / "lost")
    for i in range(100, 110):
        image = np.clip(rng.normal(90, 4, (480, 640)), 0, 255).astype(np.uint8)
        cv2.imwrite(str(camp / "lost" / f"frame_{i:06d}.png"), image)
    # a frame that is not an image at all
    shutil.copytree(frames, camp / "text_frame")
    (camp / "text_frame" / "frame_000020.png").write_text("not a picture\n")
    # one frame whose header claims 100000 x 100000 px; and a film made only of such frames
    shutil.copytree(frames, camp / "huge_one")
    huge_header(frames / "frame_000010.png", camp / "huge_one" / "frame_000010.png")
    (camp / "huge_all").mkdir()
    for i in range(12):
        huge_header(frames / f"frame_{i:06d}.png", camp / "huge_all" / f"frame_{i:06d}.png")
    # too short to fit, and frames with nothing on them
    (camp / "short").mkdir()
    for i in range(5):
        shutil.copy(frames / f"frame_{i:06d}.png", camp / "short")
    (camp / "blank").mkdir()
    for i in range(20):
        cv2.imwrite(str(camp / "blank" / f"frame_{i:06d}.png"), np.full((480, 640), 90, np.uint8))
    # an MJPG video of the run, cut in half (a copy interrupted mid-file)
    writer = cv2.VideoWriter(
        str(root / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 250.0, (640, 480), isColor=False
    )
    for i in range(300):
        writer.write(cv2.imread(str(frames / f"frame_{i:06d}.png"), cv2.IMREAD_GRAYSCALE))
    writer.release()
    data = (root / "clip.avi").read_bytes()
    (camp / "cut.avi").write_bytes(data[: len(data) // 2])
    # Photron header without its .mraw
    (camp / "orphan.cihx").write_text("<cih></cih>\n")
    out = root / "out"
    code = main(["batch", str(camp), "--rig", str(rig), "--out", str(out), "--workers", "2"])
    return code, read_summary(out / "summary.csv"), out


@pytest.mark.parametrize(
    ("run", "status", "message"),
    [
        ("lost", "flagged", "frame 100 lost"),
        ("text_frame", "flagged", "frame 20 unreadable"),
        ("cut", "flagged", "unreadable"),
        ("huge_one", "failed", "frame_000010.png is 100000x100000 px but 299 other frames"),
        ("huge_all", "failed", "frames are 100000x100000 px but the rig's camera is 640x480"),
        ("short", "failed", "a record this short cannot be fitted"),
        ("blank", "failed", "no frame could be tracked"),
        ("orphan", "failed", "orphan"),
    ],
)
def test_fault_rows(faults, run, status, message):
    code, rows, out = faults
    assert code == 3
    row = rows[run]
    assert row["status"] == status, row
    assert message in row["message"], row["message"]
    assert "Traceback" not in row["message"] and "\n" not in row["message"]
    assert "Traceback" not in (out / run / "run.log").read_text()
    if status == "flagged":
        # the damaged frames are rows without angles; the rest of the film still has results
        assert int(row["flagged"]) > 0 and int(row["tracked"]) > 0
        assert row["Cma0"] and (out / run / "fit.json").is_file()


def test_lost_frames_are_rows(faults):
    _, rows, out = faults
    assert rows["lost"]["flagged"] == "10" and "10 lost" in rows["lost"]["flags"]
    text = (out / "lost" / "angles.csv").read_text().splitlines()
    lost = [line for line in text if line.endswith(",lost")]
    assert len(lost) == 10 and all(",,," in line for line in lost)


@pytest.fixture
def inputs(base, tmp_path):
    campaign, rig = make_campaign(base)
    text = Path(rig).read_text()
    files = {
        "rig": rig,
        "campaign": campaign,
        "film": campaign / "run_b",
        "not_toml": tmp_path / "bad.toml",
        "binary": tmp_path / "bin.toml",
        "neg_iy": tmp_path / "neg_iy.toml",
        "no_speed": tmp_path / "no_speed.toml",
        "bad_rate": tmp_path / "bad_rate.toml",
        "folder_rig": tmp_path / "folder.toml",
        "file": tmp_path / "a_file.txt",
        "busy": tmp_path / "busy",
        "empty_campaign": tmp_path / "nothing",
        "nan": tmp_path / "nan.csv",
        "backwards": tmp_path / "backwards.csv",
    }
    files["not_toml"].write_text("this is [not toml\n")
    files["binary"].write_bytes(np.random.default_rng(3).integers(0, 256, 300).astype(np.uint8))
    files["neg_iy"].write_text(text.replace("Iy = 0.00051", "Iy = -1.0"))
    files["no_speed"].write_text(text.replace("speed = 50.0", "speed = 0.0"))
    files["bad_rate"].write_text(text.replace("frame_rate = 250.0", "frame_rate = -5.0"))
    assert files["neg_iy"].read_text() != text and files["bad_rate"].read_text() != text
    files["folder_rig"].mkdir()
    files["file"].write_text("x\n")
    files["busy"].mkdir()
    (files["busy"] / "thesis.tex").write_text("precious\n")
    files["empty_campaign"].mkdir()
    t = np.arange(20) * 0.004
    rows = [f"{float(x)!r},0.1,0.1" for x in t]
    rows[3] = "0.012,nan,0.1"
    files["nan"].write_text("t_s,alpha_rad,beta_rad\n" + "\n".join(rows) + "\n")
    t[10], t[11] = t[11], t[10]
    files["backwards"].write_text(
        "t_s,alpha_rad,beta_rad\n" + "\n".join(f"{float(x)!r},0.1,0.1" for x in t) + "\n"
    )
    return files


CATALOGUE = [
    # (command with {placeholders}, expected text in the one stderr line)
    ("batch {campaign} --rig {not_toml} --out {new}", "not valid TOML"),
    ("batch {campaign} --rig {binary} --out {new}", "cannot read rig file"),
    ("batch {campaign} --rig {neg_iy} --out {new}", "[model] Iy = -1.0 must be positive"),
    ("batch {campaign} --rig {no_speed} --out {new}", "[flow] speed = 0.0 must be positive"),
    ("batch {campaign} --rig {bad_rate} --out {new}", "frame_rate: expected a positive number"),
    ("batch {campaign} --rig {folder_rig} --out {new}", "cannot read rig file"),
    ("batch {campaign} --rig {tmp}/missing.toml --out {new}", "rig file not found"),
    ("batch {tmp}/missing --rig {rig} --out {new}", "no such campaign folder"),
    ("batch {file} --rig {rig} --out {new}", "a campaign is a folder of runs"),
    ("batch {film}/frames --rig {rig} --out {new}", "it is one run, not a campaign"),
    ("batch {empty_campaign} --rig {rig} --out {new}", "holds no runs"),
    ("batch {campaign} --rig {rig} --out {busy}", "is not a stabfit batch output"),
    ("batch {campaign} --rig {rig} --out {file}", "is not a folder"),
    ("batch {campaign} --rig {rig} --out {tmp}/no/such/out", "does not exist"),
    ("batch {campaign} --rig {rig} --out {new} --workers 0", "--workers: expected a positive"),
    ("run {tmp}/missing --rig {rig} --out {new}", "no such film"),
    ("run {film} --rig {not_toml} --out {new}", "not valid TOML"),
    ("run {film} --rig {rig} --out {new} --workers 0", "--workers: expected a positive"),
    ("run {film} --rig {rig} --out {busy}", "is not a complete stabfit run; pass --force"),
    ("fit {nan} --rig {rig} --out {new}", "'nan' is not finite; leave the cell empty"),
    ("diagnose {backwards} --rig {rig} --out {new}", "time 0.04 s does not increase"),
]


@pytest.mark.parametrize(("command", "expected"), CATALOGUE)
def test_one_clear_line(inputs, tmp_path, capsys, command, expected):
    new = tmp_path / "new_output"
    before = sorted(p.name for p in tmp_path.iterdir())
    busy_before = sorted(p.name for p in inputs["busy"].iterdir())
    argv = command.format(tmp=tmp_path, new=new, **inputs).split()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and expected in err, err
    assert "Traceback" not in err
    assert not new.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written anywhere
    assert sorted(p.name for p in inputs["busy"].iterdir()) == busy_before


def test_an_interrupt_right_after_the_outdir_is_made_leaves_its_summary(tmp_path, monkeypatch):
    # SIGINT right after OUTDIR's mkdir: the folder must not be left without summary.csv
    # (seen once in the interrupt tests, when the mkdir came before the campaign's handler)
    import stabfit._campaign as campaign_module

    camp = tmp_path / "campaign"
    (camp / "run_a").mkdir(parents=True)
    (camp / "run_a" / "frame_0001.png").write_bytes(b"")
    rig = tmp_path / "rig.toml"
    rig.write_text("")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    # the first call after the mkdir: the run's folder name checked against OUTDIR
    monkeypatch.setattr(campaign_module, "confined", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        campaign_module.run_campaign(camp, rig, out)
    lines = (out / "summary.csv").read_text(encoding="utf-8").splitlines()
    assert len(lines) == 1 and lines[0].startswith("run,")
    assert sorted(p.name for p in out.iterdir()) == ["summary.csv"]


def test_a_combined_fit_without_any_run_with_results_is_a_failed_row(tmp_path, capsys):
    # every run failed: the combined row says why, and summary.csv is written (an
    # IndexError traceback lost it)
    camp = tmp_path / "campaign"
    (camp / "empty").mkdir(parents=True)
    (camp / "junk").mkdir()
    (camp / "junk" / "frame_000001.png").write_bytes(b"not a picture")
    rig = tmp_path / "rig.toml"
    rig.write_text(resolve_rig(None).to_toml(header=("seed rig",)), encoding="utf-8")
    out = tmp_path / "out"
    code = main(["batch", str(camp), "--rig", str(rig), "--out", str(out), "--combine"])
    err = capsys.readouterr().err
    assert code == 3 and "Traceback" not in err, err
    rows = read_summary(out / "summary.csv")
    assert rows["_combined"]["status"] == "failed"
    assert rows["_combined"]["message"] == "a combined fit needs at least two runs with results"
    assert rows["_combined"]["source"] == "0 runs"


@pytest.mark.parametrize("workers", ["0", "-1"])
def test_refused_workers_are_not_announced_first(inputs, tmp_path, capsys, workers):
    # "batch: 2 run(s) ... on -1 local process(es)" was printed before the refusal
    argv = ["batch", str(inputs["campaign"]), "--rig", str(inputs["rig"]),
            "--out", str(tmp_path / "out"), "--workers", workers]  # fmt: skip
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and f"--workers: expected a positive integer, got {workers}" in (
        captured.err
    )
