"""Diagnosis: hidden effects are named, null records are not, the contract holds (issue 6)."""

import json

import numpy as np
import pytest

import fitting
from conftest import NOISE_003, hidden_record

RIG = fitting.default_rig()


def test_null_record_names_nothing():
    d = fitting.diagnose(hidden_record({}, seed=11), RIG)
    assert d.judged and d.effects == ()
    assert d.summary.startswith("The baseline equations explain the data")
    assert d.remaining["white"]


@pytest.mark.parametrize(
    ("effects", "seed"),
    [
        ({"coulomb_friction_pitch": 0.2}, 1),
        ({"cross_coupling_yaw_from_pitch": 2.0}, 2),
        ({"axis_misalignment": 0.01}, 3),
    ],
)
def test_hidden_effect_is_named(effects, seed):
    d = fitting.diagnose(hidden_record(effects, seed), RIG)
    assert d.effects == tuple(effects), d.report()
    assert d.gain["srsq_extended"] < d.gain["srsq_baseline"]
    assert d.gain["delta_bic"] < 0
    assert d.gain["holdout_rms_extended_rad"] < d.gain["holdout_rms_baseline_rad"]
    name = next(iter(effects))
    primary = fitting.EFFECTS[name].parameters[0].name
    value, std = d.extended.parameters[primary]
    # the magnitude is recovered: within 4 sigma of what was hidden
    assert abs(value - effects[name]) < 4 * std
    assert primary in d.readings


def test_pair_of_effects_is_named_together():
    effects = {"coulomb_friction_yaw": 0.2, "cross_coupling_pitch_from_yaw": 3.0}
    d = fitting.diagnose(hidden_record(effects, seed=4), RIG)
    assert set(d.effects) == set(effects), d.report()
    assert " and " in d.summary


def test_steady_sinusoid_is_named_periodic_forcing():
    record = hidden_record({}, seed=5)
    # a steady 3.3 Hz, 0.1 deg sinusoid in alpha: the steady response of a forcing
    alpha = record.alpha + np.radians(0.1) * np.sin(2 * np.pi * 3.3 * record.t)
    d = fitting.diagnose(fitting.record_from_arrays(record.t, alpha, record.beta), RIG)
    assert d.effects == ("periodic_forcing_pitch",), d.report()
    f, std = d.extended.parameters["periodic_forcing_pitch.f"]
    assert abs(f - 3.3) < 0.01 * 3.3  # issue 10: frequency within 1 %
    assert d.gain["holdout_z"] > 1


def test_motion_locked_structure_is_told_apart():
    record = hidden_record({}, seed=5)
    # a 6 Hz component that decays with the motion (a harmonic-like, motion-locked residual
    # the vocabulary has no term for): flagged as motion-locked, not named as forcing
    decay = np.exp(-1.5 * record.t)
    alpha = record.alpha + np.radians(0.1) * decay * np.sin(2 * np.pi * 6.0 * record.t)
    d = fitting.diagnose(fitting.record_from_arrays(record.t, alpha, record.beta), RIG)
    assert "periodic_forcing_pitch" not in d.effects, d.report()
    assert d.remaining["white"] is False
    assert d.remaining["kind"] == "motion-locked"
    assert d.remaining["peak_hz"] == pytest.approx(6.0, abs=0.5)
    assert "motion-locked structure at 6.0" in d.summary


def test_short_record_gets_a_statement_not_a_verdict():
    record = hidden_record({"coulomb_friction_pitch": 0.3}, seed=6, duration=1.0)
    d = fitting.diagnose(record, RIG)
    assert not d.judged and d.effects == ()
    assert d.summary.startswith("No verdict: no axis can be judged")
    assert "cycles of its mode" in d.summary
    assert d.to_dict()["verdict"]["effects"] == []


def test_diagnosis_json_contract():
    d = fitting.diagnose(hidden_record({"dynamic_pressure_drift": 0.02}, seed=7), RIG)
    out = json.loads(json.dumps(d.to_dict()))  # JSON-safe
    assert out["schema"] == "stabfit.diagnosis/1"
    assert set(out) >= {"baseline", "candidates", "verdict", "gain", "extended_fit",
                        "remaining_structure"}  # fmt: skip
    assert out["verdict"]["effects"] == ["dynamic_pressure_drift"]
    assert set(out["gain"]) >= {"srsq_baseline", "srsq_extended", "srsq_reduction_pct",
                                "delta_bic", "holdout_rms_baseline_rad",
                                "holdout_rms_extended_rad"}  # fmt: skip
    assert set(out["remaining_structure"]) == {"white", "whiteness_p", "peak_hz"}
    assert out["extended_fit"]["model"]["effects"] == ["dynamic_pressure_drift"]
    assert "residual_tests" in out["baseline"]
    tests = out["baseline"]["residual_tests"]
    assert set(tests) == {"whiteness", "spectrum", "cross_correlation", "decay_envelope"}
    chosen = [c for c in out["candidates"] if c["selected"]]
    assert [c["effect"] for c in chosen] == ["dynamic_pressure_drift"]
    assert {"effect", "srsq", "delta_bic", "parameters"} <= set(chosen[0])
    # drift reads in %/s: 0.02 /s is 2 %/s
    assert out["readings"]["dynamic_pressure_drift.r"]["unit"] == "%/s"
    assert out["readings"]["dynamic_pressure_drift.r"]["value"] == pytest.approx(2.0, rel=0.1)


def test_decay_envelope_shape():
    from conftest import TABLE1 as TABLE1_SIMULATION
    from fitting._residual_tests import decay_envelope
    from synth import simulate

    # dry friction alone takes a fixed amplitude per cycle (a linear envelope); viscous
    # damping alone a fixed fraction (exponential). With no aerodynamic damping at all:
    undamped = {**TABLE1_SIMULATION, "Cmq0": 0.0, "Cmq2": 0.0, "Cnr0": 0.0, "Cnr2": 0.0}
    dry = simulate(undamped, effects={"coulomb_friction_pitch": 2.0, "coulomb_friction_yaw": 2.0})
    viscous = simulate(TABLE1_SIMULATION)
    for motion, shape in ((dry, "linear"), (viscous, "exponential")):
        record = fitting.record_from_arrays(motion.t, motion.alpha, motion.beta)
        envelope = decay_envelope(record)
        assert envelope["alpha"]["shape"] == shape
        assert envelope["beta"]["shape"] == shape


def test_bad_diagnose_arguments():
    record = hidden_record({}, seed=9)
    with pytest.raises(fitting.InputError, match="unknown effect 'gremlin'"):
        fitting.diagnose(record, RIG, candidates=["gremlin"])
    with pytest.raises(fitting.InputError, match="level = 2"):
        fitting.diagnose(record, RIG, level=2)


@pytest.mark.slow
def test_end_to_end_from_rendered_footage(tmp_path):
    """Rendered film with hidden dry friction -> tracker -> diagnosis names it."""
    import synth
    from tracking._track import track

    motion = synth.simulate(
        synth.TABLE1_SIMULATION,
        initial=np.radians([25.0, 0.0, -22.0, 0.0]),
        effects={"coulomb_friction_pitch": 0.3},
    )
    out = tmp_path / "film"
    synth.render(motion, out, defects="default", seed=3, image_format="tiff")
    tracked = track(out, out / "rig.toml")
    assert tracked.tracked.mean() >= 0.99
    record = fitting.record_from_arrays(
        tracked.t_s, tracked.alpha, tracked.beta,
        sigma_alpha=np.where(tracked.tracked, tracked.sigma_alpha, 1.0),
        sigma_beta=np.where(tracked.tracked, tracked.sigma_beta, 1.0),
    )  # fmt: skip
    d = fitting.diagnose(record, fitting.load_rig(out / "rig.toml"))
    assert d.effects == ("coulomb_friction_pitch",), d.report()
    F, std = d.extended.parameters["coulomb_friction_pitch.F"]
    assert abs(F - 0.3) < 4 * std + 0.02  # tracker bias budget: 0.02 rad/s^2


# Minimum detectable magnitudes at 0.03 deg noise (benchmarks/diagnose_detection.py,
# docs/diagnosis.md): the smallest magnitude named in >= 90 % of seeded records, as each
# effect declares it in the registry (fitting.effects).
DETECTION_THRESHOLD = {name: e.detection.threshold for name, e in fitting.EFFECTS.items()}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(fitting.EFFECTS))
def test_every_effect_is_named_above_its_threshold(name):
    rng = np.random.default_rng(100 + list(fitting.EFFECTS).index(name))
    # a random magnitude 2-4x the documented threshold (where detection measured >= 99 %),
    # random sign where the physics allows one, a random release and noise
    magnitude = DETECTION_THRESHOLD[name] * rng.uniform(2.0, 4.0)
    if fitting.EFFECTS[name].signed:
        magnitude *= rng.choice([-1.0, 1.0])
    d = fitting.diagnose(hidden_record({name: magnitude}, seed=int(rng.integers(1e6))), RIG)
    assert d.effects == (name,), d.report()


@pytest.mark.slow
def test_false_alarm_rate_on_null_records():
    # issue 6: <= 5 % over at least 40 seeds; measured 1 of 60 (benchmarks/diagnose_detection.py)
    named = [fitting.diagnose(hidden_record({}, seed=7000 + s), RIG).effects for s in range(40)]
    assert sum(bool(e) for e in named) <= 2, named


def _with_noise(motion, rng, noise=NOISE_003):
    """Both axes of a motion plus white noise (0.03 deg, the issues' reference level)."""
    n = len(motion.t)
    return fitting.record_from_arrays(
        motion.t, motion.alpha + rng.normal(0.0, noise, n), motion.beta + rng.normal(0.0, noise, n)
    )


def _one_axis_record(axis, seed, effects=None):
    """A Table-1 release of one axis (the other locked at zero), 0.03 deg noise."""
    from conftest import TABLE1 as TABLE1_SIMULATION
    from synth import simulate

    rng = np.random.default_rng(seed)
    amplitude = np.radians(rng.uniform(25.0, 35.0))
    initial = [amplitude, 0.0, 0.0, 0.0] if axis == "alpha" else [0.0, 0.0, amplitude, 0.0]
    motion = simulate(TABLE1_SIMULATION, initial=initial, effects=effects)
    angle = motion.alpha if axis == "alpha" else motion.beta
    y = angle + rng.normal(0.0, np.radians(0.03), len(motion.t))
    return fitting.record_from_arrays(
        motion.t, y if axis == "alpha" else None, y if axis == "beta" else None
    )


@pytest.mark.parametrize("axis", ["alpha", "beta"])
def test_one_axis_release_recovers_its_coefficients(axis):
    # Table 1, literal (not imported from the code under test)
    truth = {"Cma0": -60.0, "Cma2": 0.1, "Cmq0": -1500.0, "Cmq2": -2.5,
             "Cnb0": 40.0, "Cnb2": 0.05, "Cnr0": -1500.0, "Cnr2": 7.0}  # fmt: skip
    result = fitting.fit(_one_axis_record(axis, seed=21), RIG)
    assert result, result.message
    mine = ("Cma0", "Cma2", "Cmq0", "Cmq2") if axis == "alpha" else ("Cnb0", "Cnb2", "Cnr0", "Cnr2")
    for c in fitting.COEFFICIENT_NAMES:
        value, std = result.coefficients[c]
        if c in mine:
            assert abs(value - truth[c]) < 3 * std, (c, value, std)
        else:
            assert np.isnan(value) and np.isnan(std)  # the locked axis has no coefficients
    out = result.to_dict()
    assert out["coefficients"][mine[0]]["value"] is not None
    other = "Cnb0" if axis == "alpha" else "Cma0"
    assert out["coefficients"][other]["value"] is None and "held" in out["coefficients"][other]


def test_one_axis_csv_round_trip(tmp_path):
    record = _one_axis_record("beta", seed=3)
    path = tmp_path / "yaw_only.csv"
    path.write_text(fitting.record_csv(record))
    header = path.read_text().splitlines()[0]
    assert header == "t_s,beta_rad"
    loaded = fitting.load_record(path)
    assert loaded.axes == ("beta",)
    assert np.array_equal(loaded.alpha, np.zeros(len(loaded)))


def test_effect_hidden_in_a_one_axis_release_is_named():
    record = _one_axis_record("alpha", seed=22, effects={"quadratic_damping_pitch": 0.2})
    d = fitting.diagnose(record, RIG)
    assert d.effects == ("quadratic_damping_pitch",), d.report()
    assert d.axes["beta"]["measured"] is False
    # effects that need the locked axis are not searched
    searched = {c["effect"] for c in d.candidates}
    assert not searched & {"cross_coupling_pitch_from_yaw", "axis_misalignment",
                           "coulomb_friction_yaw"}  # fmt: skip


def test_combined_fit_mixes_one_and_two_axis_records():
    two = hidden_record({}, seed=31)
    result = fitting.fit([two, _one_axis_record("alpha", seed=32)], RIG)
    assert result, result.message
    assert not any(n.startswith("K") for n in result.held)  # both axes measured somewhere
    assert set(result.held) == {"record.beta_rad", "record.beta_dot_rad_s"}  # fit.json names


def test_quiet_axis_driven_through_coupling():
    from conftest import TABLE1 as TABLE1_SIMULATION
    from synth import simulate

    rng = np.random.default_rng(41)
    # yaw released, pitch at rest and driven only by the yaw motion through coupling
    coupling = {"cross_coupling_pitch_from_yaw": {"k_beta": 5.0, "k_r": 0.2}}
    motion = simulate(
        TABLE1_SIMULATION, initial=np.radians([0.0, 0.0, 30.0, 0.0]), effects=coupling
    )
    record = _with_noise(motion, rng)
    d = fitting.diagnose(record, RIG)
    assert d.judged
    assert "cross_coupling_pitch_from_yaw" in d.effects, d.report()
    assert d.axes["beta"]["judged"]


@pytest.mark.slow
def test_unpinned_parameters_are_held_and_the_rest_have_honest_sigma():
    from conftest import TABLE1 as TABLE1_SIMULATION
    from synth import simulate

    # yaw released from 30 deg; pitch at rest, driven to 0.25 deg only through coupling:
    # the pitch delta^2 damping (K2) cannot be pinned by a pitch motion this small
    coupling = {"cross_coupling_pitch_from_yaw": {"k_beta": 1.0, "k_r": 0.02}}
    motion = simulate(
        TABLE1_SIMULATION, initial=np.radians([0.0, 0.0, 30.0, 0.0]), effects=coupling
    )
    values, stds = [], []
    for seed in range(30):
        record = _with_noise(motion, np.random.default_rng(500 + seed))
        result = fitting.fit(record, RIG, effects=list(coupling))
        assert result, result.message  # converges instead of creeping to max_iterations
        assert "K2" in result.held and np.isnan(result.parameters["K2"][1])
        values.append(result.values)
        stds.append(result.std)
    names = list(result.names)
    values, stds = np.array(values), np.array(stds)
    for name in ("K1", "K3", "K6", "K8", "cross_coupling_pitch_from_yaw.k_beta"):
        i = names.index(name)
        ratio = np.median(stds[:, i]) / np.std(values[:, i], ddof=1)
        # 30 repeats estimate a scatter to ~13 % (1 / sqrt(2 * 29)): 3 of those either side
        assert 0.6 < ratio < 1.45, (name, ratio)


def test_forcing_in_both_axes_is_named_with_its_frequency():
    from conftest import TABLE1 as TABLE1_SIMULATION
    from synth import simulate

    rng = np.random.default_rng(61)
    # a 9 Hz disturbance on both axes (say a sting resonance), 3 rad/s^2: ~0.06 deg response
    forcing = {"periodic_forcing_pitch": {"A": 3.0, "f": 9.0, "phi": 0.3},
               "periodic_forcing_yaw": {"A": 3.0, "f": 9.0, "phi": -1.0}}  # fmt: skip
    motion = simulate(TABLE1_SIMULATION, initial=np.radians([25.0, 0.0, -22.0, 0.0]),
                      effects=forcing)  # fmt: skip
    record = _with_noise(motion, rng)
    d = fitting.diagnose(record, RIG)
    assert set(d.effects) == set(forcing), d.report()
    for name in forcing:
        f, std = d.extended.parameters[f"{name}.f"]
        assert abs(f - 9.0) < 0.01 * 9.0  # issue 10: within 1 %
        assert abs(f - 9.0) < 4 * std + 1e-3
    assert d.gain["srsq_reduction_pct"] > 0 and d.gain["holdout_z"] > 1
    assert d.remaining["white"], d.remaining


@pytest.mark.parametrize("n", [750, 751, 64, 33])
def test_the_periodogram_and_the_envelope_are_scipy_signals(n):
    """The residual tests' periodogram and analytic signal against scipy.signal's own.

    Rounding only: the Hann window and the scaling are summed in another order (1e-12 of
    the largest value is ~1e4 times double precision).
    """
    from scipy import signal

    from fitting._residual_tests import analytic_signal, periodogram

    rng = np.random.default_rng(n)
    t = np.arange(n) / 250.0
    v = np.sin(2 * np.pi * 3.1 * t) * np.exp(-t) + rng.normal(0.0, 0.3, n)
    f, pxx = periodogram(v, 250.0)
    f_ref, pxx_ref = signal.periodogram(v, fs=250.0, window="hann")
    assert np.array_equal(f, f_ref)
    assert np.max(np.abs(pxx - pxx_ref)) <= 1e-12 * np.max(pxx_ref)
    assert int(np.argmax(pxx)) == int(np.argmax(pxx_ref))
    z, z_ref = analytic_signal(v), signal.hilbert(v)
    assert np.max(np.abs(z - z_ref)) <= 1e-12 * np.max(np.abs(z_ref))


def test_the_whiteness_p_value_is_the_chi_square_tail():
    from scipy import stats

    from fitting._residual_tests import ljung_box

    v = np.random.default_rng(3).normal(size=500)
    q, p = ljung_box(v, 20)
    assert p == pytest.approx(stats.chi2.sf(q, 20), rel=1e-12)


def test_white_residuals_with_a_run_of_lost_samples_test_white():
    # a lost mark leaves a run of missing residuals: the portmanteau test sums only the
    # pairs measured at both ends of each lag, so on white residuals its p-values stay
    # uniform (interpolated across, the 40-sample run read as structure: p ~ 1e-17)
    from types import SimpleNamespace

    from scipy import stats

    from fitting._residual_tests import whiteness

    rng = np.random.default_rng(0)
    t = np.arange(750) / 250.0
    p_values = []
    for _ in range(200):
        res = rng.normal(size=(750, 2))
        res[300:340] = np.nan
        result = SimpleNamespace(times=[t], residuals=[res], record_names=["r"])
        p_values.extend(row["p_value"] for row in whiteness(result)["tests"])
    # 400 p-values of a true null: a KS test rejects uniformity at 1e-3 once in a thousand
    assert stats.kstest(p_values, "uniform").pvalue > 1e-3


@pytest.mark.slow
def test_forcing_is_sought_in_the_rigs_band_whatever_the_frame_rate():
    # 1.5 s of a clean release at 20 000 frames/s: searched up to its Nyquist frequency, the
    # forcing's seed was the white residual's largest ordinate (kHz) and each candidate
    # stepped that forcing without converging; in the rig's band the seed is below 60 x
    # the faster mode and the diagnosis needs no effect
    from conftest import TABLE1, noisy_record, reference_motion
    from fitting._candidates import FORCING_BAND_MODES, forcing_seed
    from fitting._residual_tests import modal_frequencies

    t = np.arange(30_000) / 20_000.0
    X = reference_motion(TABLE1, t, np.radians([20.0, 0.0, 20.0, 0.0]))
    record = noisy_record(t, X, NOISE_003, seed=3)
    baseline = fitting.fit(record, RIG)
    top = FORCING_BAND_MODES * max(modal_frequencies(baseline).values())
    for axis, name in enumerate(("pitch", "yaw")):
        seed, _ = forcing_seed(baseline, axis)
        assert 0 < seed[f"periodic_forcing_{name}.f"] <= top
    d = fitting.diagnose(record, RIG)
    assert d.effects == (), d.report()
    assert all(c["converged"] for c in d.to_dict()["candidates"] if c["fitted"]), d.report()


def test_lost_rows_at_the_end_do_not_make_a_short_record_judgeable():
    # 1 s of motion (1.7 cycles of the yaw mode) followed by 2 s of lost frames: the cycles
    # counted over the whole time column made it "judged" (and its verdict a finding)
    short = hidden_record({}, seed=6, duration=1.0)
    n = 3 * len(short.t)
    t = np.arange(n) / 250.0
    pad = np.full(n - len(short.t), np.nan)
    padded = fitting.record_from_arrays(
        t, np.r_[short.alpha, pad], np.r_[short.beta, pad], name="padded"
    )
    alone, with_tail = fitting.diagnose(short, RIG), fitting.diagnose(padded, RIG)
    assert not alone.judged and not with_tail.judged
    for axis in ("alpha", "beta"):
        assert with_tail.axes[axis]["cycles"] == pytest.approx(alone.axes[axis]["cycles"])
