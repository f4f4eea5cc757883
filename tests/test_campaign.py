"""Campaigns across tunnel conditions: a rig per record, coefficients shared (issue 13)."""

import dataclasses
import json
import re

import numpy as np
import pytest

import fitting
from fitting._estimate import Options as FitOptions
from fitting._estimate import _setup
from stabfit.cli import main
from synth import simulate

# The Note's Table 1, simulation column, written out (not imported from the code under test).
TABLE1 = {"Cma0": -60.0, "Cma2": 0.1, "Cmq0": -1500.0, "Cmq2": -2.5,
          "Cnb0": 40.0, "Cnb2": 0.05, "Cnr0": -1500.0, "Cnr2": 7.0}  # fmt: skip
NOISE = np.radians(0.03)  # the issues' reference measurement noise [rad]
RELEASE = np.radians([28.0, 0.0, 28.0, 0.0])


def rig_at(speed, density=0.002377, system="imperial"):
    """The seed rig's model at another tunnel speed [ft/s]."""
    return fitting.rig_from_dict(
        {
            "units": {"system": system},
            "flow": {"speed": speed, "density": density},
            "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4},
        }
    )


def rig_toml(speed):
    return (
        f'[units]\nsystem = "imperial"\n[flow]\nspeed = {speed}\ndensity = 0.002377\n'
        f"[model]\nreference_length = {1.0 / 12.0!r}\nIy = 5.1e-4\nIz = 4.5e-4\n"
    )


def release(rig, coefficients=TABLE1, noise=0.0, seed=0, name="r", initial=RELEASE):
    """A 3 s release at 250 frames/s flown by synth (DOP853, not our RK4) at ``rig``."""
    m = simulate(coefficients, rig=rig, initial=initial, duration=3.0)
    rng = np.random.default_rng(seed)
    n = len(m.t)
    return fitting.record_from_arrays(
        m.t, m.alpha + rng.normal(0, noise, n), m.beta + rng.normal(0, noise, n), name=name
    )


@pytest.fixture(scope="module")
def two_speeds():
    rigs = [rig_at(40.0), rig_at(60.0)]
    return rigs, [release(r, name=f"u{r.speed:.0f}") for r in rigs]


def test_noise_free_two_speeds_recover_table1(two_speeds):
    rigs, records = two_speeds
    result = fitting.fit(records, rigs)
    assert result, result.message
    for c, truth in TABLE1.items():
        # synth integrates by DOP853 at rtol 1e-11 and the fit by RK4 at |lambda| h <= 0.02
        # (phase error ~1e-9 per cycle): 1e-6 relative is what the issue asks, with margin
        assert result.coefficients[c][0] == pytest.approx(truth, rel=1e-6), c
    # the shared K are the first record's; the second record's K follow from its own rig
    d = result.to_dict()
    assert d["rig"]["reference_record"] == "u40"
    own = d["records"]["u60"]
    assert own["speed"] == 60.0
    expected = fitting.coefficients_to_K(TABLE1, rigs[1])
    for k in ("K1", "K3", "K6", "K8"):
        assert own["K"][k]["value"] == pytest.approx(expected[k], rel=1e-6)
        assert own["coefficients"]["Cma0"]["value"] == pytest.approx(-60.0, rel=1e-6)
    json.dumps(d, allow_nan=False)


def test_one_condition_is_exactly_the_one_rig_fit(two_speeds):
    rigs, records = two_speeds
    same = [rigs[0], rigs[0]]
    pair = [records[0], release(rigs[0], seed=3, noise=NOISE, name="b")]
    a = fitting.fit(pair, rigs[0])
    b = fitting.fit(pair, same)
    # a rig per record at one condition multiplies by exact ones: the same numbers bit for bit
    assert np.array_equal(a.values, b.values)
    assert np.array_equal(a.std, b.std)
    assert b.record_scales is None and "records" not in b.to_dict()


def test_combined_sigma_smaller_and_within_three_sigma():
    rigs = [rig_at(40.0), rig_at(60.0)]
    records = [release(r, noise=NOISE, seed=11 + i, name=f"u{i}") for i, r in enumerate(rigs)]
    both = fitting.fit(records, rigs)
    alone = [fitting.fit([rec], rig) for rec, rig in zip(records, rigs, strict=True)]
    assert both and all(alone)
    for c, truth in TABLE1.items():
        value, std = both.coefficients[c]
        # a 3-sigma band holds 99.7 % of estimates when the bound is honest (the scatter is
        # checked against the bound in benchmarks/campaign.py over 40 seeds)
        assert abs(value - truth) < 3 * std, c
        # pooling adds information: the combined bound is below either speed's own
        assert std < min(a.coefficients[c][1] for a in alone), c


def test_scaled_sensitivities_match_finite_differences(two_speeds):
    rigs, records = two_speeds
    problem, p, _ = _setup(records, ("cmq_varies_with_q",), FitOptions(), None, rigs)
    steps = [1e-3 / 8] * len(records)
    ev = problem.evaluate(p, steps, sens=True)
    assert ev["ok"] and problem.varies
    for i in range(problem.n_global):
        # a step that moves the angles by ~1e-4 rad: rounding (~1e-14 rad) and the central
        # difference's truncation (~(1e-4)^2 relative) both stay far below the tolerance
        peak = max(np.abs(J[:, :, i]).max() for J in ev["rows"])
        h = 1e-4 / peak
        up, down = p.copy(), p.copy()
        up[i] += h
        down[i] -= h
        yu = problem.evaluate(up, steps, sens=False)["y"]
        yd = problem.evaluate(down, steps, sens=False)["y"]
        for r in range(len(records)):
            fd = (yu[r] - yd[r]) / (2 * h)
            J = ev["rows"][r][:, :, i]
            assert np.abs(fd - J).max() < 1e-5 * peak, (problem.names[i], r)
    # the normal equations summed in the kernel carry the same chain factor as the rows
    for r, (M, g) in enumerate(ev["normal"]):
        rows, w, v = ev["rows"][r], problem.base[r], ev["v"][r]
        for c in range(2):
            expected = rows[:, c, :].T @ (w[:, c, None] * rows[:, c, :])
            assert np.allclose(M[c], expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
            assert np.allclose(g[c], rows[:, c, :].T @ (w[:, c] * v[:, c]), rtol=1e-7, atol=0)


def test_trend_recovers_a_ten_percent_change_of_cmq():
    rigs = [rig_at(40.0), rig_at(60.0)]
    changed = dict(TABLE1, Cmq0=TABLE1["Cmq0"] * 1.1)
    records = [release(rigs[0], name="u40"), release(rigs[1], changed, name="u60")]
    result = fitting.fit(records, rigs, effects="cmq_varies_with_q")
    assert result, result.message
    # noise-free: the slope is the change over the change of Q, to the fit's 1e-6
    q0, q1 = rigs[0].dynamic_pressure, rigs[1].dynamic_pressure
    slope = 0.1 * TABLE1["Cmq0"] / (q1 - q0)
    from fitting._readings import readings

    name = "cmq_varies_with_q.b"
    value, std = result.parameters[name]
    label, reading, _, _ = readings(name, value, std, rigs[0])
    assert label == "dCmq0/dQ"
    assert reading == pytest.approx(slope, rel=1e-5)
    d = result.to_dict()
    assert d["records"]["u60"]["coefficients"]["Cmq0"]["value"] == pytest.approx(-1650.0, rel=1e-6)
    assert result.coefficients["Cmq0"][0] == pytest.approx(-1500.0, rel=1e-6)


@pytest.mark.parametrize(
    ("rigs", "effects", "message"),
    [
        ([rig_at(40.0)] * 3, (), "3 rigs for 2 records; give one rig for all records or one per"),
        ([rig_at(40.0), rig_at(60.0, 1.2, "si")], (), "rig of record 2: [units] system = 'si'"),
        ([rig_at(40.0)] * 2, ("cma_varies_with_q",), "needs records at two or more dynamic"),
    ],
)
def test_bad_campaigns(two_speeds, rigs, effects, message):
    _, records = two_speeds
    with pytest.raises(fitting.InputError, match=None) as info:
        fitting.fit(records, rigs, effects=effects)
    assert message in str(info.value)


def test_cli_fit_takes_a_rig_per_record(tmp_path, two_speeds, capsys):
    rigs, records = two_speeds
    paths, rig_paths = [], []
    for rec, rig in zip(records, rigs, strict=True):
        path = tmp_path / f"{rec.name}.csv"
        path.write_text(fitting.record_csv(rec), encoding="utf-8")
        rig_path = tmp_path / f"rig{rig.speed:.0f}.toml"
        rig_path.write_text(rig_toml(rig.speed), encoding="utf-8")
        paths.append(str(path))
        rig_paths.append(str(rig_path))
    out = tmp_path / "fit.json"
    wrong = main(["fit", *paths, "--rig", rig_paths[0], "--rig", rig_paths[1], "--rig",
                  rig_paths[1], "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert wrong != 0 and not out.exists()
    assert err.strip().endswith(
        "--rig given 3 times for 2 angles files; give one rig for all, or one per ANGLES in "
        "the same order"
    )
    assert "Traceback" not in err
    code = main(["fit", *paths, "--rig", rig_paths[0], "--rig", rig_paths[1], "--out", str(out)])
    assert code == 0
    d = json.loads(out.read_text(encoding="utf-8"))
    assert d["provenance"]["rig"] == rig_paths
    assert d["coefficients"]["Cnb0"]["value"] == pytest.approx(40.0, rel=1e-6)
    assert set(d["records"]) == {"u40", "u60"}


@pytest.mark.slow
def test_combined_runs_at_two_speeds(tmp_path, two_speeds):
    """batch --combine's path: run folders with their own rig.toml are fitted together."""
    from stabfit._pipeline import combine_runs, run_rig

    rigs, _ = two_speeds
    records = [release(r, noise=NOISE, seed=21 + i, name=f"u{r.speed:.0f}")
               for i, r in enumerate(rigs)]  # fmt: skip
    files, rig_files = [], []
    for rec, rig in zip(records, rigs, strict=True):
        run = tmp_path / "campaign" / rec.name
        run.mkdir(parents=True)
        (run / "rig.toml").write_text(rig_toml(rig.speed), encoding="utf-8")
        out = tmp_path / "out" / rec.name
        out.mkdir(parents=True)
        (out / "angles.csv").write_text(fitting.record_csv(rec), encoding="utf-8")
        files.append(out / "angles.csv")
        rig_files.append(run_rig(run, tmp_path / "campaign.toml"))
    assert rig_files[1] == tmp_path / "campaign" / "u60" / "rig.toml"
    # a run without its own rig.toml (or a video file) takes the campaign's
    assert run_rig(tmp_path / "out" / "u40", "campaign.toml").name == "campaign.toml"
    row = combine_runs(files, rig_files, tmp_path / "out" / "_combined")
    assert row["status"] == "ok", row.get("message")
    fit = json.loads((tmp_path / "out" / "_combined" / "fit.json").read_text(encoding="utf-8"))
    assert fit["provenance"]["rig"] == [str(r) for r in rig_files]
    assert fit["rig"]["reference_record"] == "u40"
    assert set(fit["records"]) == {"u40", "u60"}
    for c, truth in TABLE1.items():
        entry = fit["coefficients"][c]
        # an honest bound holds 99.7 % of estimates within 3 sigma
        assert abs(entry["value"] - truth) < 3 * entry["std"], c


@pytest.mark.slow
def test_diagnosis_names_a_cmq_that_changes_with_speed(tmp_path):
    """Cmq0 10 % larger at 60 ft/s: the trend is named, its reading has the right sign."""
    rigs = [rig_at(40.0), rig_at(60.0)]
    changed = dict(TABLE1, Cmq0=TABLE1["Cmq0"] * 1.1)
    records = [release(rigs[0], noise=NOISE, seed=41, name="u40"),
               release(rigs[1], changed, noise=NOISE, seed=42, name="u60")]  # fmt: skip
    d = fitting.diagnose(records, rigs, candidates=list(fitting.TRENDS))
    assert d.effects == ("cmq_varies_with_q",), d.summary
    reading = d.readings["cmq_varies_with_q.b"]
    slope = 0.1 * TABLE1["Cmq0"] / (rigs[1].dynamic_pressure - rigs[0].dynamic_pressure)
    # an honest bound: within 3 sigma of the true slope (and far above its threshold)
    assert abs(reading["value"] - slope) < 3 * reading["std"]
    assert reading["times_threshold"] > 5
    fitting.write_report(d, tmp_path, provenance={"rig": ["r40.toml", "r60.toml"]})
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "cmq_varies_with_q" in page
    # each record's condition is on the page (only the first rig's was, and the rig files
    # as a Python list literal)
    assert "rig physics of u40</dt><dd>Q = 1.902 lbf/ft², u = 40 ft/s" in page
    assert "rig physics of u60</dt><dd>Q = 4.279 lbf/ft², u = 60 ft/s" in page
    assert "r40.toml<br>r60.toml" in page and "[&#x27;r40.toml" not in page


def test_parameter_scales_follow_the_physics():
    """What each parameter shares between conditions (docs/fitting.md table), by hand."""
    from fitting._rig import parameter_scales

    ref = rig_at(40.0)
    other = fitting.rig_from_dict(
        {"flow": {"speed": 60.0, "density": 0.002377},
         "model": {"reference_length": 1.0 / 12.0, "Iy": 6.0e-4, "Iz": 4.0e-4}})  # fmt: skip
    model = fitting.build_model(["coulomb_friction_pitch", "cross_coupling_yaw_from_pitch",
                                 "axis_misalignment", "cmq_varies_with_q"])  # fmt: skip
    s = dict(zip(model.names, parameter_scales(model.parameters, [ref, other])[1], strict=True))
    q = (60.0 / 40.0) ** 2  # same density: Q grows with u^2
    assert s["K1"] == pytest.approx(q * (40.0 / 60.0) * 5.1e-4 / 6.0e-4)  # Q/u / Iy
    assert s["K3"] == pytest.approx(q * 5.1e-4 / 6.0e-4)  # Q / Iy
    assert s["K8"] == pytest.approx(q * 4.5e-4 / 4.0e-4)  # Q / Iz (the sign cancels)
    assert s["coulomb_friction_pitch.F"] == pytest.approx(5.1e-4 / 6.0e-4)  # a torque
    assert s["cross_coupling_yaw_from_pitch.k_q"] == pytest.approx(s["K6"])  # yaw damping
    assert s["axis_misalignment.phi"] == 1.0  # the camera's roll, whatever the flow
    assert s["cmq_varies_with_q.b"] == pytest.approx(s["K1"] * (q - 1.0))  # K1's times x


def test_rig_files_in_two_unit_systems_are_named_by_their_files(tmp_path):
    # given as files, the refusal names them (it said "rig of record 2")
    from conftest import PHYSICS_RIG_TOML
    from fitting._rig import as_rigs

    imperial, si = tmp_path / "imperial.toml", tmp_path / "si.toml"
    imperial.write_text(PHYSICS_RIG_TOML, encoding="utf-8")
    si.write_text(PHYSICS_RIG_TOML.replace('system = "imperial"', 'system = "si"'), "utf-8")
    with pytest.raises(fitting.InputError, match=f"^{re.escape(str(si))}: .* but "
                       f"{re.escape(str(imperial))} \\(the first record's\\)"):  # fmt: skip
        as_rigs([imperial, si], 2)


def test_loaded_rigs_in_two_unit_systems_are_named_by_their_files(tmp_path):
    # the command line hands the fit loaded rigs: each keeps its file's name for the refusal
    # (it said "rig of record 2" there)
    from conftest import PHYSICS_RIG_TOML
    from fitting._rig import as_rigs

    imperial, si = tmp_path / "imperial.toml", tmp_path / "si.toml"
    imperial.write_text(PHYSICS_RIG_TOML, encoding="utf-8")
    si.write_text(PHYSICS_RIG_TOML.replace('system = "imperial"', 'system = "si"'), "utf-8")
    loaded = [fitting.load_rig(imperial), fitting.load_rig(si)]
    assert loaded[1].source == str(si)
    with pytest.raises(fitting.InputError, match=f"^{re.escape(str(si))}: .* but "
                       f"{re.escape(str(imperial))} \\(the first record's\\)"):  # fmt: skip
        as_rigs(loaded, 2)
    # the file's name is provenance, not physics: the same constants are the same rig
    assert dataclasses.replace(loaded[0], source="") == loaded[0]


def test_a_rig_stating_the_same_dynamic_pressure_is_the_same_condition():
    # docs/contracts.md: rigs of the same physics give exactly the one-rig fit.json. A Q
    # written out (2.97125) against the same one made from density and speed
    # (2.9712500000000004) made "two conditions": a records block and other last digits,
    # while --effects cmq_varies_with_q on the same pair said "one tunnel condition"
    made = rig_at(50.0)
    stated = fitting.rig_from_dict(
        {"flow": {"speed": 50.0, "dynamic_pressure": 2.97125},
         "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4}})  # fmt: skip
    assert stated.dynamic_pressure != made.dynamic_pressure
    records = [release(made, noise=np.radians(0.03), seed=s, name=f"r{s}") for s in (1, 2)]
    one = fitting.fit(records, made).to_dict()
    two = fitting.fit(records, [made, stated]).to_dict()
    assert "records" not in two
    assert two["coefficients"] == one["coefficients"]


def test_the_summary_row_says_the_unit_of_its_polynomial_coefficients():
    # a campaign's runs may have rigs in rad or in deg: Cma2 3.05e-5 (per deg^2) and 0.100
    # (per rad^2) sat in one column without a word
    from stabfit._run_folder import fit_columns

    deg = fitting.rig_from_dict(
        {"units": {"polynomial_angle": "deg"}, "flow": {"speed": 50.0, "density": 0.002377},
         "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4}})  # fmt: skip
    record = release(rig_at(50.0), noise=np.radians(0.03), seed=3)
    rows = {}
    for rig in (rig_at(50.0), deg):
        rows[rig.polynomial_angle] = row = {}
        fit_columns(row, fitting.fit(record, rig))
    assert rows["rad"]["polynomial_angle"] == "rad" and rows["deg"]["polynomial_angle"] == "deg"
    # one optimum in two units: the fits agree to their convergence tolerance (~1e-8)
    ratio = float(rows["rad"]["Cma2"]) / float(rows["deg"]["Cma2"])
    assert ratio == pytest.approx(np.degrees(1.0) ** 2, rel=1e-6)
