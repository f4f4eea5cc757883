"""Inputs that are well-formed files but wrong: refused in one line, before any work.

A rig.toml key of the wrong type or far outside any tunnel rig, one release given twice to a
fit, a motion file with degrees in a ``_rad`` column. Each case goes through the command line:
exit 2, exactly one line on stderr naming the file and the key, line or inputs, no
traceback, nothing written, the inputs untouched.
"""

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import fitting
from conftest import PHYSICS_RIG_TOML, TABLE1, reference_motion
from stabfit.cli import main
from synth import InputError as SynthInputError
from synth import load_motion


def _tree(folder):
    """Every path under ``folder`` (hidden ones too) with a hash of each file's bytes."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            out[str(p.relative_to(folder))] = (
                hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            )
    return out


def _refused(argv, folder, capsys, expected):
    """Run the command line; assert exit 2, one stderr line holding ``expected``, no change."""
    before = _tree(folder)
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("stabfit"), err
    assert "Traceback" not in err
    for text in expected:
        assert text in err, err
    assert _tree(folder) == before  # nothing written, no lock or temporary left


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A clean release (1.2 s of the Table-1 motion, 0.01 deg noise), a copy of it under
    another name, and the seed rig's physics tables."""
    w = tmp_path_factory.mktemp("input_faults")
    rng = np.random.default_rng(11)
    t = np.arange(300) / 250.0
    x = reference_motion(TABLE1, t, np.radians([20.0, 0.0, 20.0, 0.0]))
    noise = np.radians(0.01)  # well above rounding, far below the motion
    record = fitting.record_from_arrays(
        t, x[:, 0] + rng.normal(0, noise, len(t)), x[:, 2] + rng.normal(0, noise, len(t))
    )
    (w / "run1.csv").write_text(fitting.record_csv(record), encoding="utf-8")
    shutil.copyfile(w / "run1.csv", w / "run1_copy.csv")
    (w / "rig.toml").write_text(PHYSICS_RIG_TOML, encoding="utf-8")
    return w


# (replace in the seed rig's physics tables, with, the key named in the one line).
# Each crashed with a traceback, ran a fit on numbers of no rig, or passed unchecked.
RIG_CASES = [
    ('system = "imperial"', 'system = ["imperial"]', "[units] system = ['imperial']; use"),
    ('system = "imperial"', 'system = { name = "si" }', "[units] system = {'name': 'si'}; use"),
    (
        'system = "imperial"',
        'system = "imperial"\npolynomial_angle = ["rad"]',
        "[units] polynomial_angle = ['rad']; use 'rad' or 'deg'",
    ),
    # pi d^2 / 4 underflowed: ZeroDivisionError in parameter_scales
    ("reference_length = 0.0833333", "reference_length = 1e-200", "reference_length = 1e-200 ft"),
    # a subnormal area made every rig factor zero
    ("Iy = 5.1e-4", "reference_area = 1e-320\nIy = 5.1e-4", "reference_area = 1e-320 ft^2"),
    # u^2 overflowed: OverflowError
    ("speed = 50.0", "speed = 1e200", "[flow] speed = 1e+200 ft/s"),
    # Q S d^2 / (2 u Iy) underflowed to zero: ZeroDivisionError
    ("speed = 50.0", "speed = 1e-300", "[flow] speed = 1e-300 ft/s"),
    # fitted (exit 0) with stiffness factors of 1e296 per radian
    ("Iy = 5.1e-4", "Iy = 5.1e-300", "[model] Iy = 5.1e-300 slug·ft^2"),
    ("Iz = 4.5e-4", "Iz = 1e300", "[model] Iz = 1e+300 slug·ft^2"),
    ("density = 0.002377", "density = 1e-300", "[flow] density = 1e-300 slug/ft^3"),
    # a density overridden by dynamic_pressure was not read at all
    (
        "density = 0.002377",
        'density = "sea level"\ndynamic_pressure = 2.971',
        "[flow] density = 'sea level' is not a number",
    ),
]


@pytest.mark.parametrize(("old", "new", "expected"), RIG_CASES)
@pytest.mark.parametrize("command", ["fit", "diagnose"])
def test_rig_key_of_wrong_type_or_beyond_any_rig(work, tmp_path, capsys, command, old, new,
                                                 expected):  # fmt: skip
    assert old in PHYSICS_RIG_TOML
    rig = tmp_path / "bad_rig.toml"
    rig.write_text(PHYSICS_RIG_TOML.replace(old, new), encoding="utf-8")
    argv = [command, work / "run1.csv", "--rig", rig, "--out", tmp_path / "out.json"]
    _refused(argv, tmp_path, capsys, [str(rig), expected])
    # the library says the same (notebooks and every command read rigs through it)
    with pytest.raises(fitting.InputError, match=None) as info:
        fitting.load_rig(rig)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_the_rig_range_holds_every_real_rig():
    # the seed rig, a large SI model and a small one at low speed all pass (the bound is for
    # unit and typing errors, not for unusual tunnels)
    for tables in (
        {"flow": {"speed": 50.0, "density": 0.002377},
         "model": {"reference_length": 1 / 12, "Iy": 5.1e-4, "Iz": 4.5e-4}},
        {"units": {"system": "si"}, "flow": {"speed": 300.0, "dynamic_pressure": 5e5},
         "model": {"reference_length": 0.5, "Iy": 20.0, "Iz": 20.0}},
        {"units": {"system": "si"}, "flow": {"speed": 2.0, "density": 1000.0},
         "model": {"reference_length": 0.005, "Iy": 1e-9, "Iz": 1e-9}},
    ):  # fmt: skip
        rig = fitting.rig_from_dict(tables)
        assert all(np.isfinite(v) and v != 0 for v in rig.k_scales().values())


@pytest.mark.parametrize("command", ["fit", "diagnose"])
def test_one_file_given_twice_is_refused_naming_both(work, tmp_path, capsys, command):
    a = work / "run1.csv"
    a_again = f"{work}/./run1.csv"  # the same file spelt another way
    argv = [command, a, a_again, "--rig", work / "rig.toml", "--out", tmp_path / "out.json"]
    _refused(argv, tmp_path, capsys, [f"{a} and {a_again} are the same angles file"])


@pytest.mark.parametrize("command", ["fit", "diagnose"])
def test_a_copy_under_another_name_is_refused_naming_both(work, tmp_path, capsys, command):
    a, b = work / "run1.csv", work / "run1_copy.csv"
    argv = [command, a, b, "--rig", work / "rig.toml", "--out", tmp_path / "out.json"]
    _refused(argv, tmp_path, capsys, ["'run1' and record 'run1_copy' hold the same release"])


def test_the_library_refuses_a_release_given_twice(work):
    """fitting.fit and fitting.diagnose (as_records): paths or records, before any work."""
    a, b = work / "run1.csv", work / "run1_copy.csv"
    record = fitting.load_record(a)
    cases = [
        ([a, a], f"{a} (input 1) and {a} (input 2) are the same file"),
        ([a, b], f"{a} and {b} hold the same release (identical times and angles)"),
        ([record, record], "record 'run1' (input 1) and record 'run1' (input 2) hold the same"),
    ]
    for records, message in cases:
        for call in (fitting.fit, fitting.diagnose):
            with pytest.raises(fitting.InputError, match=None) as info:
                call(records, work / "rig.toml")
            assert message in str(info.value), info.value
            assert "sigma too small by sqrt 2" in str(info.value)


def test_records_at_the_same_times_with_other_angles_still_fit_together(work):
    # the refusal is of identical angles, not of shared sample times
    record = fitting.load_record(work / "run1.csv")
    other = fitting.record_from_arrays(record.t, record.alpha * 0.9, record.beta * 0.9)
    from fitting._estimate import as_records

    assert [r.name for r in as_records([record, other])] == ["run1", "record"]


@pytest.mark.parametrize(
    ("header", "cell", "expected"),
    [
        # degrees typed into a radian column (/tmp/probeB/motions/huge.csv)
        ("alpha_rad", "40", "line 5, column 'alpha_rad': 40 rad is more than half a turn; "
                            "degrees in a _rad column?"),
        ("beta_rad", "-3.2", "line 5, column 'beta_rad': -3.2 rad is more than half a turn"),
        ("alpha_deg", "200", "line 5, column 'alpha_deg': 200 deg is more than half a turn"),
    ],
)  # fmt: skip
def test_motion_angle_beyond_half_a_turn(tmp_path, capsys, header, cell, expected):
    other = "beta_rad" if header.startswith("alpha") else "alpha_rad"
    columns = ["t_s", header, other] if header.startswith("alpha") else ["t_s", other, header]
    rows = [[f"{0.004 * i:g}", "0.1", "0.1"] for i in range(8)]
    rows[3][columns.index(header)] = cell  # line 5: after the header and three rows
    motion = tmp_path / "motion.csv"
    motion.write_text("\n".join([",".join(columns), *(",".join(r) for r in rows)]) + "\n")
    argv = ["synth", "--out", tmp_path / "out", "--motion", motion, "--quiet"]
    _refused(argv, tmp_path, capsys, [str(motion), expected])
    with pytest.raises(SynthInputError, match=None) as info:
        load_motion(motion)
    assert expected in str(info.value)


def test_motion_angles_up_to_half_a_turn_are_read(tmp_path):
    # the bound is the records' (docs/contracts.md): pi itself is an angle, 1.5 rad too
    motion = tmp_path / "motion.csv"
    motion.write_text("t_s,alpha_rad,beta_deg\n0,1.5,-180\n0.004,3.141592653589793,0\n")
    states = load_motion(motion).states
    assert states[1, 0] == np.pi and states[0, 2] == -np.pi


def test_a_locked_axis_written_as_zeros_or_empty_says_to_leave_its_columns_out(
    work, tmp_path, capsys
):
    # a pitch-only release whose beta column is kept: all empty (refused on reading) or all
    # zeros (no information on the yaw terms); both messages say how a one-axis release is
    # written, instead of only what is missing
    record = fitting.load_record(work / "run1.csv")
    out = tmp_path / "fit.json"
    rows = "".join(f"{t:.17g},{a:.17g},\n" for t, a in zip(record.t, record.alpha, strict=True))
    (tmp_path / "empty.csv").write_text("t_s,alpha_rad,beta_rad\n" + rows, encoding="utf-8")
    argv = ["fit", tmp_path / "empty.csv", "--rig", work / "rig.toml", "--out", out]
    expected = ["channel beta_rad has no values", "leave the beta columns out"]
    _refused(argv, tmp_path, capsys, expected)
    zeros = fitting.record_from_arrays(record.t, record.alpha, np.zeros(len(record.t)))
    (tmp_path / "zeros.csv").write_text(fitting.record_csv(zeros), encoding="utf-8")
    code = main(["fit", str(tmp_path / "zeros.csv"), "--rig", str(work / "rig.toml"),
                 "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3 and err.count("\n") == 1, err
    assert "beta never changes: a locked axis is left out of the file" in err
    assert not out.exists()
