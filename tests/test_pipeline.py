"""stabfit run / batch / demo: the pipeline on rendered footage, resumability, data safety.

The campaign is made by synth inside the session (two short Table-1 releases with the default
film defects, a copy of one with a truncated frame, a junk video, a note, an empty folder)
and cached on disk for tests/test_batch_dask.py, which runs it again through a real Dask
scheduler.
"""

import json
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

import fitting
from conftest import TABLE1
from stabfit._pipeline import COLUMNS, confined, run_name, run_one, safe_name
from stabfit.cli import main
from stabfit_common import OutputExists

GOOD = {"a": (1.6, 1), "b": (1.2, 2)}  # run -> (duration [s], defect seed)


def render_run(out, duration, seed, effects=None):
    """A Table-1 release rendered with the default defects (no dropped/duplicated slots)."""
    from synth import scenario
    from synth._defects import defects_preset
    from synth._output import render, resolve_rig

    rig = resolve_rig(None)
    motion = scenario(
        "seed-table1-sim", rig=rig.physics, frame_rate=250.0, duration=duration, effects=effects
    )
    defects = defects_preset("default").replace(dropped=0.0, duplicated=0.0)
    render(motion, out, rig=rig, defects=defects, seed=seed)
    return Path(out)


def truncate(path, fraction=0.3):
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[: int(len(data) * fraction)])


def make_campaign(base):
    """The campaign folder (made once per session) and its rig; see the module docstring."""
    base = Path(base)
    campaign = base / "campaign"
    if not (base / "campaign.done").exists():
        shutil.rmtree(campaign, ignore_errors=True)
        campaign.mkdir(parents=True)
        for name, (duration, seed) in GOOD.items():
            render_run(campaign / f"run_{name}", duration, seed)
        shutil.copytree(campaign / "run_b", campaign / "run_corrupt")
        truncate(campaign / "run_corrupt" / "frames" / "frame_000100.png")
        rng = np.random.default_rng(7)
        (campaign / "junk.avi").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
        (campaign / "notes.txt").write_text("run log written by hand\n")
        (campaign / "run_empty").mkdir()
        shutil.copy(campaign / "run_a" / "rig.toml", base / "rig.toml")
        (base / "campaign.done").write_text("")
    return campaign, base / "rig.toml"


def batch_once(base, name, extra=()):
    """Run the campaign once into base/name (cached); returns (outdir, exit code, seconds)."""
    campaign, rig = make_campaign(base)
    out = Path(base) / name
    stamp = Path(base) / f"{name}.json"
    if not stamp.exists():
        shutil.rmtree(out, ignore_errors=True)
        started = time.perf_counter()
        code = main(["batch", str(campaign), "--rig", str(rig), "--out", str(out), *extra])
        stamp.write_text(json.dumps({"code": code, "seconds": time.perf_counter() - started}))
    info = json.loads(stamp.read_text())
    return out, info["code"], info["seconds"]


def read_summary(path):
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        return {row["run"]: row for row in csv.DictReader(f)}


def snapshot(folder):
    """Every file under folder -> (mtime_ns, bytes)."""
    return {
        p.relative_to(folder): (p.stat().st_mtime_ns, p.read_bytes())
        for p in sorted(Path(folder).rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "stabfit_campaign"


@pytest.fixture(scope="module")
def local(base):
    return batch_once(base, "local", ["--workers", "2"])


def test_campaign_summary(local, capsys):
    out, code, _ = local
    assert code == 3  # two runs have no results (empty folder, junk video)
    rows = read_summary(out / "summary.csv")
    assert list(rows) == ["junk", "notes", "run_a", "run_b", "run_corrupt", "run_empty"]
    assert list(next(iter(rows.values()))) == list(COLUMNS)
    for name in ("run_a", "run_b"):
        row = rows[name]
        assert row["status"] == "ok", row["message"]
        assert row["tracked"] == row["frames"]
        assert row["polynomial_angle"] == "rad"  # the unit of delta in the *2 columns
        for c, truth in TABLE1.items():
            value, sigma = float(row[c]), float(row[f"{c}_sigma"])
            # the tracker works at its Cramer-Rao bound and the fit's sigma is honest (the
            # tracking and fitting tests show both), so 5 sigma holds unless something broke
            assert abs(value - truth) < 5 * sigma, (name, c, value, sigma)
        # 1.2-1.6 s hold fewer than 3 cycles of the yaw mode: the diagnosis does not judge
        # the beta axis (and, below 3 cycles of the pitch mode too, gives no verdict at all)
        verdict = row["verdict"]
        assert verdict.startswith("No verdict") or "beta axis was not judged" in verdict
    bad = rows["run_corrupt"]
    assert bad["status"] == "flagged"
    assert bad["flagged"] == "1" and "1 unreadable" in bad["flags"]
    assert "frame 100 unreadable" in bad["message"] and "frame_000100.png" in bad["message"]
    # one lost frame out of 300 barely moves the estimates: within 0.2 sigma of the clean run
    for c in TABLE1:
        assert abs(float(bad[c]) - float(rows["run_b"][c])) < 0.2 * float(bad[f"{c}_sigma"])
    assert rows["run_empty"]["status"] == "failed"
    assert "folder holds no frames" in rows["run_empty"]["message"]
    assert rows["junk"]["status"] == "failed"
    assert "OpenCV cannot open this video" in rows["junk"]["message"]
    assert rows["notes"]["status"] == "ignored"
    assert "not a film ('.txt')" in rows["notes"]["message"]


def test_campaign_outputs(local):
    out, _, _ = local
    for name in ("run_a", "run_b", "run_corrupt"):
        folder = out / name
        for f in ("angles.csv", "fit.json", "diagnosis.json", "report.html", "run.log"):
            assert (folder / f).is_file(), (name, f)
        assert list(folder.glob("*.png")), name
        manifest = json.loads((folder / "manifest.json").read_text())
        assert manifest["row"]["status"] in ("ok", "flagged")
        assert set(manifest["outputs"]) >= {"angles.csv", "fit.json", "run.log"}
    # the corrupted frame is a row of angles.csv with empty angles and its flag
    record = fitting.load_record(out / "run_corrupt" / "angles.csv")
    i = int(np.flatnonzero(record.frame == 100)[0])
    assert record.quality[i] == "unreadable"
    assert np.isnan(record.alpha[i]) and np.isnan(record.beta[i])
    assert np.isfinite(record.alpha[i - 1]) and np.isfinite(record.alpha[i + 1])
    # failed runs keep their log with the reason; no temporary folders are left behind
    log = (out / "run_empty" / "run.log").read_text()
    assert "folder holds no frames" in log and "status failed" in log
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_rerun_skips_everything_and_changes_no_file(base, local, capsys, monkeypatch):
    import tracking

    out, _, _ = local
    before = snapshot(out)
    campaign, rig = make_campaign(base)
    capsys.readouterr()

    def no_tracking(*args, **kwargs):
        raise AssertionError("the rerun tracked a film it should have skipped")

    # The rerun only hashes the frames: tracking any film again (the first pass's cost) fails.
    monkeypatch.setattr(tracking, "track", no_tracking)
    code = main(["batch", str(campaign), "--rig", str(rig), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 3
    assert snapshot(out) == before  # same bytes, same modification times
    assert "5 unchanged, skipped" in text and "(unchanged)" in text


def test_changed_input_refused_without_force_redone_with_it(base, tmp_path):
    campaign, rig = make_campaign(base)
    film = tmp_path / "film"
    shutil.copytree(campaign / "run_b", film)
    out = tmp_path / "out"
    row = run_one(film, rig, out)
    assert row["status"] == "ok" and not row["skipped"]
    assert run_one(film, rig, out)["skipped"]
    before = snapshot(out)
    # a frame replaced by its neighbour: the content hash changes, names and sizes may not
    frames = film / "frames"
    shutil.copy(frames / "frame_000011.png", frames / "frame_000010.png")
    row = run_one(film, rig, out)
    assert row["status"] == "exists"
    assert "holds results of other inputs" in row["message"] and "--force" in row["message"]
    assert snapshot(out) == before
    row = run_one(film, rig, out, force=True)
    assert row["status"] == "flagged"  # frame 11 now repeats frame 10 exactly
    assert "duplicate" in row["flags"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert (
        manifest["identity"]["input_sha256"]
        != json.loads(before[Path("manifest.json")][1])["identity"]["input_sha256"]
    )
    # a changed rig file is a changed input too
    rig2 = tmp_path / "rig.toml"
    rig2.write_text(Path(rig).read_text() + "\n# a comment\n")
    assert run_one(film, rig2, out)["status"] == "exists"


def test_run_command(base, tmp_path, capsys):
    campaign, rig = make_campaign(base)
    out = tmp_path / "one"
    assert main(["run", str(campaign / "run_b"), "--rig", str(rig), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "No verdict" in text
    for f in ("angles.csv", "fit.json", "diagnosis.json", "report.html", "run.log"):
        assert (out / f).is_file()
    fit = json.loads((out / "fit.json").read_text())
    assert fit["converged"] and set(fit["coefficients"]) == set(TABLE1)
    # the coefficient table of the final model, as `stabfit fit` prints it
    assert "Cramér-Rao 1σ" in text
    for c in TABLE1:
        value, sigma = fitting.format_estimate(fit["coefficients"][c]["value"],
                                               fit["coefficients"][c]["std"])  # fmt: skip
        assert re.search(rf"^{c}\s+{re.escape(value)}\s+{re.escape(sigma)}\s", text, re.M), c
    # provenance: the film and the rig it came from; the frame rate's true origin
    assert fit["provenance"]["sources"] == [str(campaign / "run_b")]
    assert fit["provenance"]["rig"] == str(rig)
    assert "frames/s from the rig's [camera] frame_rate" in (out / "angles.csv").read_text()
    before = snapshot(out)
    assert main(["run", str(campaign / "run_b"), "--rig", str(rig), "--out", str(out)]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert snapshot(out) == before
    # another film into the same folder: refused in one line, nothing touched
    code = main(["run", str(campaign / "run_a"), "--rig", str(rig), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pass --force" in err
    assert snapshot(out) == before
    # a failing film: exit 3, its log kept
    bad = tmp_path / "bad"
    code = main(["run", str(campaign / "run_empty"), "--rig", str(rig), "--out", str(bad)])
    err = capsys.readouterr().err
    assert code == 3 and "folder holds no frames" in err and "Traceback" not in err
    assert (bad / "run.log").is_file()


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("run 7", "run_7"),
        ("../../etc", "etc"),
        ("a/b\\c", "a_b_c"),
        ("..", "run"),
        (".hidden", "hidden"),
        ("Lauf-ä", "Lauf"),
        ("C:\\x", "C_x"),
        ("", "run"),
    ],
)
def test_safe_name(name, expected):
    assert safe_name(name) == expected


def test_long_names_stay_unique():
    a, b = safe_name("x" * 200 + "1"), safe_name("x" * 200 + "2")
    assert a != b and len(a) <= 80 and len(b) <= 80


def test_outputs_confined(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    assert confined(out, "run_1") == out / "run_1"
    for bad in ("..", "../x", "a/b", ""):
        with pytest.raises(OutputExists, match="plain folder inside"):
            confined(out, bad)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    os.symlink(elsewhere, out / "run_1")
    with pytest.raises(OutputExists, match="plain folder inside"):
        confined(out, "run_1")


def test_campaign_names_cannot_escape(base, tmp_path):
    """Run folders named like paths land inside OUTDIR; a symlinked run folder is refused."""
    campaign, rig = make_campaign(base)
    camp = tmp_path / "camp"
    camp.mkdir()
    (camp / "x..y").mkdir()  # dots never reach a folder name
    (camp / "--force").mkdir()  # nor leading dashes
    (camp / ".git").mkdir()  # hidden entries are not runs
    (camp / "same name").mkdir()
    (camp / "same_name").mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.csv").write_text("")
    outside = tmp_path / "outside"
    outside.mkdir()
    (camp / "linked").mkdir()
    os.symlink(outside, out / "linked")
    code = main(["batch", str(camp), "--rig", str(rig), "--out", str(out), "--workers", "1"])
    assert code == 3
    rows = read_summary(out / "summary.csv")
    # a name that had to be made plain carries a hash of the entry's own name: stable
    # whatever other entries come and go, and never the name of another entry
    changed = {n: run_name(n) for n in ("x..y", "--force", "same name")}
    assert all(re.fullmatch(r"[A-Za-z0-9_-]+-[0-9a-f]{8}", v) for v in changed.values())
    assert changed["x..y"].startswith("x_y-") and changed["same name"].startswith("same_name-")
    assert set(rows) == {*changed.values(), "linked", "same_name"}
    assert "plain folder inside" in rows["linked"]["message"]
    assert list(outside.iterdir()) == []
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*changed.values(), "linked", "same_name", "summary.csv"]
    )


def test_demo(tmp_path, capsys):
    """The README's main-job command: hidden quadratic pitch damping, named and measured."""
    out = tmp_path / "demo-out"
    assert main(["demo", str(out)]) == 0
    text = capsys.readouterr().out
    assert "the diagnosis named the hidden effect" in text
    # the demo says what it does before each long step, and prints the coefficient table
    assert text.index("synth: rendering") < text.index("track: reading")
    assert text.index("track: reading") < text.index("diagnose: fitting")
    assert "Cramér-Rao 1σ" in text and "quadratic_damping_pitch.c" in text
    # every path the run recorded is the footage where it stays, not a temporary folder
    footage = str(out / "footage")
    for name in ("run.log", "manifest.json", "angles.csv"):
        content = (out / "run" / name).read_text(encoding="utf-8")
        assert footage in content and ".tmp" not in content, name
    fit = json.loads((out / "run" / "fit.json").read_text())
    assert fit["model"]["effects"] == ["quadratic_damping_pitch"]
    c = fit["parameters"]["quadratic_damping_pitch.c"]
    # the footage's truth is c = 0.1 1/rad; the sigma is honest (tests/test_fit_statistics.py)
    assert abs(c["value"] - 0.1) < 5 * c["std"], c
    for name, truth in TABLE1.items():
        est = fit["coefficients"][name]
        assert abs(est["value"] - truth) < 5 * est["std"], (name, est)
    for f in ("footage/truth.csv", "run/report.html", "run/angles.csv", "truth_vs_estimate.csv"):
        assert (out / f).is_file(), f
    # no overwrite without --force
    assert main(["demo", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_combined_fit_of_one_condition(base, local, tmp_path, capsys):
    """--combine fits the runs with results together: shared coefficients, tighter sigma."""
    out, _, _ = local
    campaign, rig = make_campaign(base)
    copy = tmp_path / "out"
    shutil.copytree(out, copy, symlinks=True)
    argv = ["batch", str(campaign), "--rig", str(rig), "--out", str(copy), "--combine"]
    assert main(argv) == 3
    assert "5 unchanged, skipped" in capsys.readouterr().out  # the runs themselves are done
    rows = read_summary(copy / "summary.csv")
    assert list(rows)[-1] == "_combined"
    both = rows["_combined"]
    assert both["status"] == "ok", both["message"]
    assert both["source"] == "3 runs: run_a run_b run_corrupt"
    for c, truth in TABLE1.items():
        value, sigma = float(both[c]), float(both[f"{c}_sigma"])
        assert abs(value - truth) < 5 * sigma, (c, value, sigma)  # as for one run
        # three releases pin the shared coefficients better than the longest one alone
        assert sigma < float(rows["run_a"][f"{c}_sigma"]), c
    assert (copy / "_combined" / "report.html").is_file()
    fit = json.loads((copy / "_combined" / "fit.json").read_text())
    # one set per release, each named by its run folder (not angles_1, angles_2, ...)
    assert list(fit["initial_conditions"]) == ["run_a", "run_b", "run_corrupt"]
    assert fit["provenance"]["records"] == ["run_a", "run_b", "run_corrupt"]
    page = (copy / "_combined" / "report.html").read_text(encoding="utf-8")
    assert "run_corrupt" in page and "angles_1" not in page
    before = snapshot(copy)
    assert main(argv) == 3
    text = capsys.readouterr().out
    assert "6 unchanged, skipped" in text
    assert snapshot(copy) == before
    # batch says what it is about to do, then the coefficients of every run with results
    assert text.startswith("batch: 5 run(s) in ")
    table = text[text.index("Cma0 [1/rad]") :]
    for name in ("run_a", "run_b", "run_corrupt", "_combined"):
        assert re.search(rf"^{name}\s+-?\d", table, re.M), name


def test_batch_force_redoes_finished_runs(base, tmp_path, capsys):
    campaign, rig = make_campaign(base)
    camp = tmp_path / "camp"
    camp.mkdir()
    shutil.copy(campaign / "junk.avi", camp)
    (camp / "run_empty").mkdir()
    out = tmp_path / "out"
    argv = ["batch", str(camp), "--rig", str(rig), "--out", str(out), "--workers", "1"]
    assert main(argv) == 3
    logs = {p: p.stat().st_mtime_ns for p in out.glob("*/run.log")}
    assert len(logs) == 2
    time.sleep(0.01)
    assert main([*argv, "--force"]) == 3
    assert "skipped" not in capsys.readouterr().out.splitlines()[-1]
    for p, mtime in logs.items():
        assert p.stat().st_mtime_ns != mtime  # written anew
    assert set(read_summary(out / "summary.csv")) == {"junk", "run_empty"}


def test_logs_of_concurrent_runs_stay_apart(base, tmp_path):
    """Dask may run several tasks in one process: each run.log holds its own run only, and
    the logger levels come back as they were."""
    import logging
    from concurrent.futures import ThreadPoolExecutor

    _, rig = make_campaign(base)
    levels = {n: logging.getLogger(n).level for n in ("stabfit", "tracking", "fitting")}
    films = []
    for i in range(4):
        (tmp_path / f"film{i}").mkdir()
        films.append(tmp_path / f"film{i}")
    with ThreadPoolExecutor(4) as pool:
        rows = list(pool.map(lambda f: run_one(f, rig, tmp_path / f"out_{f.name}"), films))
    assert [r["status"] for r in rows] == ["failed"] * 4
    for f in films:
        log = (tmp_path / f"out_{f.name}" / "run.log").read_text()
        assert f"run out_{f.name}:" in log
        others = [g.name for g in films if g != f]
        assert not any(f"out_{o}" in log for o in others), log
    assert {n: logging.getLogger(n).level for n in levels} == levels


def test_report_failure_loses_no_result(base, tmp_path, monkeypatch):
    import fitting

    def broken(diagnosis, directory, provenance=None):
        raise RuntimeError("figure backend exploded")

    monkeypatch.setattr(fitting, "write_report", broken)
    campaign, rig = make_campaign(base)
    row = run_one(campaign / "run_b", rig, tmp_path / "out")
    assert row["status"] == "ok"
    assert row["message"] == "report not written: RuntimeError: figure backend exploded"
    assert row["Cma0"] and (tmp_path / "out" / "fit.json").is_file()
    assert "figure backend exploded" in (tmp_path / "out" / "run.log").read_text()
