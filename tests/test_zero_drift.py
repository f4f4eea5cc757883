"""zero_drift_pitch / _yaw: a recorded angle's zero creeping at d rad/s, hidden and found."""

import csv

import numpy as np
import pytest

import fitting
from conftest import NOISE_003, TABLE1, assert_sensitivities_match, hidden_record, reference_motion
from stabfit.cli import main
from synth import simulate

RIG = fitting.default_rig()
X0 = np.radians([25.0, 0.0, -22.0, 0.0])


@pytest.mark.parametrize(("name", "axis"), [("zero_drift_pitch", 0), ("zero_drift_yaw", 1)])
def test_synth_adds_the_drift_to_the_recorded_angle_only(name, axis):
    d = 2e-3  # rad/s
    motion = simulate(TABLE1, initial=X0, duration=1.5, effects={name: d})
    truth = reference_motion(TABLE1, motion.t, X0)  # the literal equations, no drift
    drift = np.zeros_like(truth)
    drift[:, 2 * axis] = d * motion.t  # the recorded angle walks away from the motion ...
    drift[:, 2 * axis + 1] = d  # ... and so does its rate
    # DOP853 at rtol 1e-11 against the reference at 1e-13: ~1e-11 rad; 1e-9 leaves room
    assert np.max(np.abs(motion.states - (truth + drift))[:, [0, 2]]) < 1e-9
    np.testing.assert_allclose(motion.states[:, [1, 3]], (truth + drift)[:, [1, 3]], atol=1e-7)
    # the dynamics never see it
    assert np.max(np.abs(motion.dynamic_states - truth)[:, [0, 2]]) < 1e-9


def _model_and_theta():
    effects = ("zero_drift_pitch", "zero_drift_yaw", "axis_misalignment")
    model = fitting.build_model(effects)
    params = fitting.coefficients_to_K(TABLE1, RIG, trims=(0.3, -0.2))
    params.update({"zero_drift_pitch.d": 3e-3, "zero_drift_yaw.d": -2e-3,
                   "axis_misalignment.phi": 0.02})  # fmt: skip
    return model, model.vector(params, default=0.0)


def test_sensitivities_match_finite_differences():
    # with a camera roll as well: the drift is added after the rotation of the recorded axes
    model, theta = _model_and_theta()
    t = 0.7 + np.arange(300) / 250.0  # t counts from the record's first sample, not from 0
    x0 = np.radians([20.0, 10.0, -15.0, 5.0])
    h = 5e-4
    J = assert_sensitivities_match(model, t, theta, x0, h)
    # the drift's own column is exactly the elapsed time on its axis
    i = model.names.index("zero_drift_yaw.d")
    np.testing.assert_allclose(J[:, 1, i], t - t[0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(J[:, 0, i], 0.0)


def test_the_compiled_normal_equations_carry_the_drift():
    # the fit's kernel sums w J^T J and w J^T (z - y) itself: they must be the sums of the
    # Jacobian and prediction that predict() gives, drift columns and offsets included
    model, theta = _model_and_theta()
    rng = np.random.default_rng(3)
    t = np.arange(400) / 250.0
    x0 = np.radians([20.0, 0.0, -15.0, 0.0])
    y, J, ok = model.predict(t, theta, x0, 1e-3, sens=True)
    z = y + rng.normal(0.0, NOISE_003, y.shape)
    w = np.ones_like(z)
    _, srsq, M, g, _, ok2 = model.normal(t, theta, x0, 1e-3, z, w)
    assert ok and ok2
    for c in range(2):
        # one integration, two summation orders: agreement to rounding (1e-9 relative)
        np.testing.assert_allclose(
            M[c], J[:, c].T @ J[:, c], rtol=1e-9, atol=1e-9 * np.abs(M[c]).max()
        )
        np.testing.assert_allclose(g[c], J[:, c].T @ (z - y)[:, c], rtol=1e-9,
                                   atol=1e-9 * np.abs(g[c]).max())  # fmt: skip
        assert srsq[c] == pytest.approx(np.sum((z - y)[:, c] ** 2), rel=1e-9)


def test_fit_recovers_the_drift_with_an_honest_sigma():
    d = 4e-4  # rad/s: 0.07 deg over 3 s, about 17 sigma of one record's estimate
    values, stds = [], []
    for seed in range(20):
        record = hidden_record({"zero_drift_yaw": d}, seed=300 + seed)
        result = fitting.fit(record, RIG, effects=["zero_drift_yaw"])
        assert result, result.message
        value, std = result.parameters["zero_drift_yaw.d"]
        values.append(value)
        stds.append(std)
    values, stds = np.array(values), np.array(stds)
    # unbiased: the mean of 20 within 3 standard errors of the truth
    assert abs(values.mean() - d) < 3 * np.median(stds) / np.sqrt(len(values))
    # 20 repeats estimate a scatter to ~16 % (1 / sqrt(2 * 19)): 3 of those either side
    ratio = np.median(stds) / np.std(values, ddof=1)
    assert 0.52 < ratio < 1.48, ratio


@pytest.mark.parametrize(("name", "seed", "sign"), [("zero_drift_pitch", 21, 1.0),
                                                     ("zero_drift_yaw", 22, -1.0)])  # fmt: skip
def test_diagnosis_names_a_hidden_drift_and_recovers_its_size(name, seed, sign):
    # 4x the documented minimum detectable magnitude: named alone in every seed measured there
    d = sign * 4 * fitting.EFFECTS[name].detection.threshold
    diagnosis = fitting.diagnose(hidden_record({name: d}, seed), RIG)
    assert diagnosis.effects == (name,), diagnosis.report()
    value, std = diagnosis.extended.parameters[f"{name}.d"]
    # the size is recovered within 4 sigma of what was hidden
    assert abs(value - d) < 4 * std
    reading = diagnosis.readings[f"{name}.d"]
    assert reading["unit"] == "deg/s"
    assert reading["value"] == pytest.approx(np.degrees(value))
    assert reading["times_threshold"] > 1
    # the report sizes it by the angle it adds by the end of the record (3 s less a frame)
    (size,) = fitting.effect_sizes(diagnosis.extended)
    assert size["axis"] == ("pitch" if name.endswith("pitch") else "yaw")
    assert size["peak_angle_deg"] == pytest.approx(np.degrees(abs(value) * 2.996), rel=1e-9)


def test_null_records_do_not_name_the_drift():
    for seed in (41, 42, 43):
        diagnosis = fitting.diagnose(hidden_record({}, seed), RIG)
        searched = {c["effect"] for c in diagnosis.candidates}
        assert {"zero_drift_pitch", "zero_drift_yaw"} <= searched  # it was a candidate
        assert diagnosis.effects == (), diagnosis.report()


def test_a_slow_tunnel_drift_is_not_taken_for_a_zero_drift():
    # both grow with time; the dynamic-pressure drift changes the oscillation, not its zero
    diagnosis = fitting.diagnose(hidden_record({"dynamic_pressure_drift": 0.02}, seed=7), RIG)
    assert diagnosis.effects == ("dynamic_pressure_drift",), diagnosis.report()


def test_synth_command_hides_the_drift_in_truth_csv(tmp_path, capsys):
    out = tmp_path / "film"
    code = main(["synth", "--scenario", "zero_drift_yaw", "--effect", "zero_drift_yaw=0.01",
                 "--duration", "0.1", "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    with open(out / "truth.csv", newline="") as f:
        rows = [r for r in csv.DictReader(line for line in f if not line.startswith("#"))]
    t = np.array([float(r["t_s"]) for r in rows])
    recorded = np.array([float(r["beta_rad"]) for r in rows])
    dynamic = np.array([float(r["beta_dynamic_rad"]) for r in rows])
    # truth.csv writes its angles to 1e-12 rad or better
    np.testing.assert_allclose(recorded - dynamic, 0.01 * t, atol=1e-10)
