"""``stabfit diagnose``: the contract, the report folder, the bad-input catalogue (issue 6)."""

import json

import numpy as np
import pytest

import fitting
from conftest import PHYSICS_RIG_TOML, hidden_record
from stabfit.cli import main

RIG = PHYSICS_RIG_TOML


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Input files (never written to by the tests): a friction record, a short one, a rig."""
    folder = tmp_path_factory.mktemp("inputs")
    angles = folder / "friction.csv"
    angles.write_text(fitting.record_csv(hidden_record({"coulomb_friction_pitch": 0.2}, 1)))
    short = folder / "short.csv"
    short.write_text(fitting.record_csv(hidden_record({}, 6, duration=1.0)))
    t = np.arange(750) / 250.0
    flat = folder / "flat.csv"
    flat.write_text(fitting.record_csv(fitting.record_from_arrays(t, 0 * t, 0 * t)))
    rig = folder / "rig.toml"
    rig.write_text(RIG)
    return folder, angles, short, flat, rig


def _with_report(angles, rig, tmp_path):
    """``stabfit diagnose`` arguments writing tmp_path/diagnosis.json and tmp_path/report."""
    out, report = tmp_path / "diagnosis.json", tmp_path / "report"
    argv = ["diagnose", str(angles), "--rig", str(rig), "--out", str(out), "--report", str(report)]
    return argv, out, report


def _listing(*folders):
    return {f: sorted(p.name for p in f.iterdir()) for f in folders}


def test_diagnose_writes_json_and_report(inputs, tmp_path, capsys):
    folder, angles, _, _, rig = inputs
    argv, out, report = _with_report(angles, rig, tmp_path)
    assert main(argv) == 0
    d = json.loads(out.read_text())
    assert d["schema"] == "stabfit.diagnosis/1" and d["judged"]
    assert d["verdict"]["effects"] == ["coulomb_friction_pitch"]
    stdout = capsys.readouterr().out
    assert stdout.startswith(d["verdict"]["summary"] + "\n")
    assert "coulomb_friction_pitch" in stdout and "SRSQ" in stdout
    assert sorted(p.name for p in report.iterdir()) == [
        "coefficients.png", "correlation.png", "history_1.png", "lissajous_1.png", "report.html",
        "residuals_1.png",
    ]  # fmt: skip
    assert d["verdict"]["summary"] in (report / "report.html").read_text(encoding="utf-8")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["diagnosis.json", "report"]  # no temp


def test_json_only_without_report(inputs, tmp_path):
    _, angles, _, _, rig = inputs
    out = tmp_path / "diagnosis.json"
    assert main(["diagnose", str(angles), "--rig", str(rig), "--out", str(out)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["diagnosis.json"]


def test_short_record_gets_a_statement(inputs, tmp_path, capsys):
    _, _, short, _, rig = inputs
    argv, out, report = _with_report(short, rig, tmp_path)
    assert main(argv) == 0
    d = json.loads(out.read_text())
    assert not d["judged"] and d["verdict"]["effects"] == []
    summary = d["verdict"]["summary"]
    assert summary.startswith("No verdict: no axis can be judged")
    assert capsys.readouterr().out == summary + "\n"
    assert sorted(p.name for p in report.iterdir()) == ["history_1.png", "report.html"]


def test_failed_baseline_exits_3_and_writes_nothing(inputs, tmp_path, capsys):
    _, _, _, flat, rig = inputs
    argv, out, report = _with_report(flat, rig, tmp_path)
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert err == (
        "stabfit diagnose: error: No verdict: the baseline fit failed (the data carry no "
        "information on K1, K2, K3, K4, K6, K7, K8, K9 (alpha and beta never change: the "
        "records hold no motion)). Nothing written.\n"
    )
    assert list(tmp_path.iterdir()) == []


def _bad_cases(src, angles, rig, tmp):
    def csv(name, text):
        path = src / name
        path.write_text(text)
        return path

    empty = csv("empty.csv", "")
    binary = src / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage\x00")
    ragged = csv("ragged.csv", "t_s,alpha_rad,beta_rad\n0,0.1,0.1\n0.004,0.1\n")
    no_beta = csv("no_angles.csv", "t_s,frame\n" + "".join(f"{i},{i}\n" for i in range(20)))
    misnamed = csv("misnamed.csv", "time,alpha_rad,beta_rad\n0,0.1,0.1\n")
    text = csv("text.csv", "t_s,alpha_rad,beta_rad\n0,0.1,0.1\n0.004,0.1,zz\n")
    few = csv("few.csv", "t_s,alpha_rad,beta_rad\n" + "".join(f"{i},0.1,0.1\n" for i in range(5)))
    no_beta_values = csv("blank_beta.csv", "t_s,alpha_rad,beta_rad\n"
                         + "".join(f"{i / 250},0.1,\n" for i in range(20)))  # fmt: skip
    # 12 valid samples pass the reader but cannot carry the fit's 14 unknowns
    tiny = csv("tiny.csv", "t_s,alpha_rad,beta_rad\n"
               + "".join(f"{i / 250},0.1,0.1\n" for i in range(12)))  # fmt: skip
    rig_missing = csv("rig_missing.toml", RIG.replace("Iy = 5.1e-4\n", ""))
    rig_zero = csv("rig_zero.toml", RIG.replace("Iz = 4.5e-4", "Iz = 0.0"))
    rig_unknown = csv("rig_unknown.toml", RIG + "Ix = 1.0\n")
    rig_garbled = csv("rig_garbled.toml", "[flow\nspeed = 50\n")
    exists = tmp / "exists.json"
    exists.write_text("{}")
    existing_report = tmp / "existing_report"
    existing_report.mkdir()
    out = str(tmp / "diagnosis.json")
    a, r = str(angles), str(rig)
    # each bad angles file, with the good rig, and each bad rig, with the good angles: the
    # message names the file
    bad_angles = [
        (empty, "no header row; expected columns t_s, alpha_rad, beta_rad"),
        (binary, "not a text CSV file"),
        (ragged, "line 3 has 2 cells, the header has 3"),
        (no_beta, "missing column 'alpha_rad' or 'beta_rad' (or '_deg'): give one axis at "
         "least; header is ['t_s', 'frame']"),
        (misnamed, "missing column 't_s' (time in seconds); header is "
         "['time', 'alpha_rad', 'beta_rad']"),
        (text, "line 3, column 'beta_rad': 'zz' is not a number"),
        (few, "5 samples; at least 10 are needed"),
        (no_beta_values, "channel beta_rad has no values (all samples missing); for a "
         "one-axis release leave the beta columns out of the file"),
        (src / "nope.csv", "angles file not found"),
    ]  # fmt: skip
    bad_rigs = [
        (src / "nope.toml", "rig file not found"),
        (rig_missing, "missing key 'Iy' in [model]"),
        (rig_zero, "[model] Iz = 0.0 must be positive"),
        (rig_unknown, "unknown key 'Ix' in [model]; expected one of reference_length, "
         "reference_area, Iy, Iz"),
        (rig_garbled, "not valid TOML (Expected ']' at the end of a table declaration "
         "(at line 1, column 6))"),
    ]  # fmt: skip
    return [
        *(([str(path), "--rig", r, "--out", out], f"{path}: {message}")
          for path, message in bad_angles),
        ([str(tiny), "--rig", r, "--out", out],
         f"record {tiny.stem!r}: 24 measured values for 14 unknowns; a record this short "
         "cannot be fitted (give at least twice as many samples as unknowns)"),
        *(([a, "--rig", str(path), "--out", out], f"{path}: {message}")
          for path, message in bad_rigs),
        ([a, "--rig", r, "--out", str(exists)],
         f"{exists}: already exists; pass --force to replace it"),
        ([a, "--rig", r, "--out", out, "--report", str(existing_report)],
         f"{existing_report}: already exists; pass --force to replace it"),
        ([a, "--rig", r, "--out", str(tmp / "no" / "d.json")],
         f"{tmp / 'no' / 'd.json'}: folder {tmp / 'no'} does not exist; create it first"),
        ([a, "--rig", r, "--out", out, "--report", str(tmp / "no" / "rep")],
         f"{tmp / 'no' / 'rep'}: folder {tmp / 'no'} does not exist; create it first"),
        ([a, "--rig", r, "--out", out, "--report", out],
         f"{out}: --report and --out must be different paths"),
        # diagnosis.json inside the report folder, which --force replaces whole: it was
        # written into the folder the report then replaced, and lost (exit 0)
        ([a, "--rig", r, "--out", str(existing_report / "d.json"), "--report",
          str(existing_report), "--force"],
         f"--out {existing_report / 'd.json'}: inside --report {existing_report}, which the "
         "report replaces whole; write diagnosis.json outside the report folder"),
        # an existing output is refused before anything is read: the bad angles never matter
        ([str(text), "--rig", r, "--out", str(exists)],
         f"{exists}: already exists; pass --force to replace it"),
    ]  # fmt: skip


def test_bad_inputs_one_line_nothing_written(inputs, tmp_path, capsys):
    folder, angles, _, _, rig = inputs
    src = tmp_path / "src"
    src.mkdir()
    cases = _bad_cases(src, angles, rig, tmp_path)
    for args, message in cases:
        before = _listing(tmp_path, src, folder)
        assert main(["diagnose", *args]) == 2, args
        err = capsys.readouterr().err
        assert err == f"stabfit diagnose: error: {message}\n", (args, err)
        assert "Traceback" not in err
        assert _listing(tmp_path, src, folder) == before, args
    assert (tmp_path / "exists.json").read_text() == "{}"
    assert list((tmp_path / "existing_report").iterdir()) == []


def _backwards(inputs, tmp_path):
    rig = inputs[4]
    rows = "".join(f"{i / 250},0.1,0.1\n" for i in range(20))
    backwards = tmp_path / "backwards.csv"
    backwards.write_text("t_s,alpha_rad,beta_rad\n" + rows + "0.02,0.1,0.1\n")
    out = tmp_path / "diagnosis.json"
    code = main(["diagnose", str(backwards), "--rig", str(rig), "--out", str(out)])
    return code, backwards


def test_time_not_increasing_is_refused(inputs, tmp_path, capsys):
    code, backwards = _backwards(inputs, tmp_path)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"stabfit diagnose: error: {backwards}: line 22: time ")
    assert "does not increase" in err
    assert [p.name for p in tmp_path.iterdir()] == ["backwards.csv"]


def test_time_not_increasing_message_reads_plainly(inputs, tmp_path, capsys):
    _, backwards = _backwards(inputs, tmp_path)
    assert capsys.readouterr().err == (
        f"stabfit diagnose: error: {backwards}: line 22: time 0.02 s does not increase "
        "(previous 0.076 s)\n"
    )


def test_force_replaces_outputs(inputs, tmp_path):
    _, angles, _, _, rig = inputs
    argv, out, report = _with_report(angles, rig, tmp_path)
    out.write_text("{}")
    report.mkdir()
    (report / "stale.txt").write_text("old")
    assert main(argv) == 2  # refused without --force
    assert main([*argv, "--force"]) == 0
    assert json.loads(out.read_text())["verdict"]["effects"] == ["coulomb_friction_pitch"]
    assert not (report / "stale.txt").exists() and (report / "report.html").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["diagnosis.json", "report"]


def test_a_failing_report_leaves_nothing(inputs, tmp_path, monkeypatch):
    import fitting

    _, angles, _, _, rig = inputs

    def broken(diagnosis, directory, provenance=None):
        (directory / "half.png").write_bytes(b"\x89PNG")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fitting, "write_report", broken)
    argv, out, report = _with_report(angles, rig, tmp_path)
    with pytest.raises(RuntimeError, match="disk full"):
        main(argv)
    assert list(tmp_path.iterdir()) == []
