import json

import numpy as np
import pytest

import fitting
from conftest import PHYSICS_RIG_TOML, noisy_record
from stabfit.cli import main

RIG = PHYSICS_RIG_TOML


@pytest.fixture
def files(tmp_path, table1_truth):
    t, X = table1_truth
    angles = tmp_path / "run1.csv"
    angles.write_text(fitting.record_csv(noisy_record(t, X, np.radians(0.03), 1)))
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    return tmp_path, angles, rig


def test_fit_writes_the_contract(files, capsys):
    tmp, angles, rig = files
    out = tmp / "fit.json"
    assert main(["fit", str(angles), "--rig", str(rig), "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["schema"] == "stabfit.fit/1" and d["converged"]
    assert d["coefficients"]["Cma0"]["value"] == pytest.approx(-60, abs=0.1)
    assert "Cma0" in capsys.readouterr().out
    assert [p.name for p in tmp.iterdir() if p.name.startswith(".")] == []  # no temp left


def _bad_cases(tmp, angles, rig):
    garbled = tmp / "garbled.csv"
    garbled.write_text("t_s,alpha_rad,beta_rad\n" + "0,0.1,zz\n" * 12)
    empty = tmp / "empty.csv"
    empty.write_text("")
    short = tmp / "short.csv"
    short.write_text("t_s,alpha_rad,beta_rad\n" + "".join(f"{i},0.1,0.1\n" for i in range(12)))
    bad_rig = tmp / "bad_rig.toml"
    bad_rig.write_text(RIG.replace("Iz = 4.5e-4", "Iz = 0.0"))
    exists = tmp / "exists.json"
    exists.write_text("{}")
    out = str(tmp / "fit.json")
    return [
        (["fit", str(empty), "--rig", str(rig), "--out", out], "no header row"),
        (["fit", str(garbled), "--rig", str(rig), "--out", out], "'zz' is not a number"),
        (["fit", str(tmp / "nope.csv"), "--rig", str(rig), "--out", out], "angles file not found"),
        (["fit", str(short), "--rig", str(rig), "--out", out], "cannot be fitted"),
        (["fit", str(angles), "--rig", str(bad_rig), "--out", out], "Iz = 0.0 must be positive"),
        (["fit", str(angles), "--rig", str(rig), "--out", str(exists)], "pass --force"),
        (["fit", str(angles), "--rig", str(rig), "--out", out, "--effects", "gremlins"],
         "unknown effect 'gremlins'"),
        (["fit", str(angles), "--rig", str(rig), "--out", str(tmp / "no" / "fit.json")],
         "does not exist"),
    ]  # fmt: skip


def test_bad_inputs_one_line_nothing_written(files, capsys):
    tmp, angles, rig = files
    for argv, message in _bad_cases(tmp, angles, rig):
        before = sorted(p.name for p in tmp.iterdir())
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err, (argv, err)
        assert err.count("\n") == 1 and "Traceback" not in err
        assert sorted(p.name for p in tmp.iterdir()) == before
    assert (tmp / "exists.json").read_text() == "{}"


def test_force_replaces(files):
    tmp, angles, rig = files
    out = tmp / "fit.json"
    out.write_text("{}")
    assert main(["fit", str(angles), "--rig", str(rig), "--out", str(out), "--force"]) == 0
    assert json.loads(out.read_text())["converged"]


@pytest.mark.parametrize("axis", ["alpha", "beta"])
def test_one_axis_record_in_degrees_is_fitted(files, axis, capsys):
    # the command line's own bounds (stabfit/_checks.py) take what fitting.load_record takes:
    # a one-axis release (the other axis locked at zero), here with its angles in degrees
    tmp, angles, rig = files
    record = fitting.load_record(angles)
    values = np.degrees(record.alpha if axis == "alpha" else record.beta)
    one = tmp / "one_axis" / "angles.csv"
    one.parent.mkdir()
    rows = "".join(f"{t:.17g},{v:.17g}\n" for t, v in zip(record.t, values, strict=True))
    one.write_text(f"t_s,{axis}_deg\n" + rows)
    out = tmp / "fit.json"
    assert main(["fit", str(one), "--rig", str(rig), "--out", str(out)]) == 0, capsys.readouterr()
    d = json.loads(out.read_text())
    assert d["converged"] and "provenance" in d
    mine, other = ("Cma0", "Cnb0") if axis == "alpha" else ("Cnb0", "Cma0")
    assert d["coefficients"][mine]["value"] is not None
    assert d["coefficients"][other]["value"] is None
