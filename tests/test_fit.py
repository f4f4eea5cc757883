import numpy as np
import pytest

import fitting
from conftest import TABLE1, hidden_record, noisy_record, reference_motion
from fitting._model import refine_plan

NOISE = np.radians(0.03)


def test_table1_noise_free_recovers_every_coefficient(table1_truth):
    t, X = table1_truth
    result = fitting.fit(fitting.record_from_arrays(t, X[:, 0], X[:, 2]), fitting.default_rig())
    assert result.success, result.message
    for name, value in TABLE1.items():
        # issue 2: within 1e-4 relative (the Note got 16-17 % on the delta^2 damping terms);
        # measured ~3e-8 on the worst (Cmq2), limited by the RK4 step and the DOP853 truth.
        assert result.coefficients[name][0] == pytest.approx(value, rel=1e-4), name


def test_table1_noisy_within_three_sigma(table1_truth):
    t, X = table1_truth
    result = fitting.fit(noisy_record(t, X, NOISE, seed=7), fitting.default_rig())
    assert result.success, result.message
    for name, value in TABLE1.items():
        estimate, std = result.coefficients[name]
        assert abs(estimate - value) < 3 * std, name
    # noise level recovered from the residuals (relaxation): 1500 samples give ~2 % scatter
    assert result.noise_std == pytest.approx([NOISE, NOISE], rel=0.1)
    assert result.residual_rms == pytest.approx([NOISE, NOISE], rel=0.1)


def test_two_amplitudes_pin_the_delta_squared_terms():
    t = np.arange(750) / 250.0
    large = reference_motion(TABLE1, t, np.radians([30.0, 0.0, 30.0, 0.0]))
    small = reference_motion(TABLE1, t, np.radians([12.0, 0.0, -10.0, 0.0]))
    rig = fitting.default_rig()
    records = [noisy_record(t, large, NOISE, 1, "large"), noisy_record(t, small, NOISE, 2, "small")]
    both = fitting.fit(records, rig)
    alone = [fitting.fit(r, rig) for r in records]
    assert both.success and all(alone)
    assert both.initial_conditions.shape == (2, 4)
    for name in ("Cma2", "Cmq2", "Cnb2", "Cnr2"):
        assert both.coefficients[name][1] < min(a.coefficients[name][1] for a in alone), name


def test_missing_samples_and_uneven_time(table1_truth):
    t, X = table1_truth
    rng = np.random.default_rng(3)
    keep = np.ones(len(t), dtype=bool)
    keep[rng.choice(len(t), 40, replace=False)] = False  # dropped frames: rows gone
    record = noisy_record(t[keep], X[keep], NOISE, seed=4)
    alpha = record.alpha.copy()
    alpha[100:130] = np.nan  # a lost mark: empty alpha cells
    record = fitting.record_from_arrays(record.t, alpha, record.beta)
    result = fitting.fit(record, fitting.default_rig())
    assert result.success
    assert result.n_observations == 2 * keep.sum() - 30
    assert np.all(np.isnan(result.residuals[0][100:130, 0]))
    for name, value in TABLE1.items():
        estimate, std = result.coefficients[name]
        assert abs(estimate - value) < 3.5 * std, name


@pytest.mark.parametrize("lost", [3, 50])
def test_marks_lost_at_the_start_of_a_film_that_begins_mid_swing(lost):
    # the film starts 0.1 s after the release (the model swinging at ~290 deg/s) and its
    # first rows have no angles: the start's initial state is taken back to the first
    # time from the measured samples, not from a resampled channel held flat there (whose
    # start held delta^2 terms at zero, with 3 lost rows as with 50)
    t = np.arange(775) / 250.0
    X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))[25:]
    record = noisy_record(t[25:], X, NOISE, seed=7)  # the seed of the Table-1 accuracy test
    alpha, beta = record.alpha.copy(), record.beta.copy()
    alpha[:lost] = beta[:lost] = np.nan
    result = fitting.fit(fitting.record_from_arrays(record.t, alpha, beta), fitting.default_rig())
    assert result.success, result.message
    assert not result.held, result.held
    for name, value in TABLE1.items():
        estimate, std = result.coefficients[name]
        assert abs(estimate - value) < 3 * std, name


def test_an_axis_that_never_moved_is_held_not_fitted_to_its_noise():
    # pitch released from 28 deg, yaw never moving: its channel is 0.03 deg of noise, to
    # which a 37 Hz "oscillation" fitted with Cnb0 = 18182 +- 1 % (truth 40). The yaw
    # parameters are held as not excited; pitch is fitted as before
    t = np.arange(750) / 250.0
    X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 0.0, 0.0]))
    assert np.all(X[:, 2:] == 0.0)
    result = fitting.fit(noisy_record(t, X, NOISE, seed=21), fitting.default_rig())
    assert result.success, result.message
    for name in ("K6", "K8", "K9", "K10"):
        assert result.held[name].startswith("not excited: the records' beta"), name
    assert not any(name in result.held for name in ("K1", "K3", "K5"))
    for name in ("Cma0", "Cma2", "Cmq0", "Cmq2"):
        estimate, std = result.coefficients[name]
        assert abs(estimate - TABLE1[name]) < 3 * std, name


def test_a_record_of_noise_alone_holds_every_coefficient_instead_of_failing():
    # a camera filming a model that never moved: the search on its noise ended in a model
    # that no longer integrated ("the model stopped integrating"); the axes are found still
    # from the records themselves and every coefficient is held as not excited
    t = np.arange(750) / 250.0
    record = noisy_record(t, np.zeros((750, 4)), NOISE, seed=22)
    result = fitting.fit(record, fitting.default_rig())
    assert result.success, result.message
    for name in ("K1", "K3", "K6", "K8"):
        assert result.held[name].startswith("not excited"), name


def test_an_axis_moving_a_few_noise_levels_is_still_fitted():
    # yaw released from 0.5 deg beside pitch from 28 deg: 17x the 0.03 deg noise at the
    # start, decaying; its model gains thousands over a straight line, far above the bar
    t = np.arange(750) / 250.0
    X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 0.5, 0.0]))
    result = fitting.fit(noisy_record(t, X, NOISE, seed=21), fitting.default_rig())
    assert result.success, result.message
    assert not any(reason.startswith("not excited") for reason in result.held.values())
    for name in ("Cnb0", "Cnr0"):
        estimate, std = result.coefficients[name]
        assert abs(estimate - TABLE1[name]) < 3 * std, name


def test_sigma_columns_weight_the_channels(table1_truth):
    t, X = table1_truth
    rng = np.random.default_rng(11)
    sa, sb = NOISE, 4 * NOISE
    record = fitting.record_from_arrays(
        t, X[:, 0] + rng.normal(0, sa, len(t)), X[:, 2] + rng.normal(0, sb, len(t)),
        sigma_alpha=np.full(len(t), sa), sigma_beta=np.full(len(t), sb),
    )  # fmt: skip
    given = fitting.fit(record, fitting.default_rig(), noise="sigma")
    estimated = fitting.fit(record, fitting.default_rig(), noise="estimate")
    assert given.success and estimated.success
    # honest sigmas: the relaxation finds the channel weights within a few per cent, and a few
    # per cent of weight moves the estimate by a few per cent of its 2e-4 relative sigma.
    cma0 = estimated.coefficients["Cma0"][0]
    assert given.coefficients["Cma0"][0] == pytest.approx(cma0, rel=1e-4)
    assert estimated.noise_std == pytest.approx([sa, sb], rel=0.1)
    assert given.noise_std == pytest.approx([sa, sb], rel=1e-12)


def test_failed_fit_is_never_a_result(table1_truth):
    t, X = table1_truth
    result = fitting.fit(noisy_record(t, X, NOISE, 5), fitting.default_rig(), max_iterations=1)
    assert not result
    assert result.status == "max_iterations"
    assert result.to_dict() == {
        k: result.to_dict()[k]
        for k in ("schema", "model", "converged", "status", "message", "iterations",
                  "seconds", "n_samples", "n_observations", "n_unknowns")
    }  # fmt: skip
    assert result.to_dict()["converged"] is False
    with pytest.raises(fitting.FailedFit, match="did not converge"):
        result.coefficients  # noqa: B018
    assert result.report().startswith("FIT FAILED")


def test_result_json_contract(table1_truth):
    t, X = table1_truth
    result = fitting.fit(noisy_record(t, X, NOISE, 6), fitting.default_rig())
    d = result.to_dict()
    assert d["schema"] == "stabfit.fit/1" and d["converged"] is True
    assert d["n_samples"] == 750 and d["model"] == {"effects": []}
    assert set(d["coefficients"]) == set(TABLE1)
    assert set(d["parameters"]) == {f"K{i}" for i in range(1, 11)}
    assert d["residual_rms_rad"]["alpha"] > 0
    ic = d["initial_conditions"]["record"]
    assert ic["alpha_rad"]["value"] == pytest.approx(np.radians(28), abs=5 * NOISE)
    report = result.report()
    assert "Cma0" in report and "converged" in report


def test_drift_counts_from_the_record_start():
    from conftest import hidden_record

    record = hidden_record({"dynamic_pressure_drift": 0.02}, seed=12)
    later = fitting.record_from_arrays(record.t + 5.0, record.alpha, record.beta)
    rig = fitting.default_rig()
    a = fitting.fit(record, rig, ["dynamic_pressure_drift"])
    b = fitting.fit(later, rig, ["dynamic_pressure_drift"])
    # the same film started later on the clock is the same fit: K and r refer to its start
    np.testing.assert_allclose(b.values, a.values, rtol=1e-6, atol=1e-9)
    assert a.parameters["dynamic_pressure_drift.r"][0] == pytest.approx(0.02, abs=0.005)


def test_table1_experimental_column_from_the_automatic_start():
    from synth import TABLE1_EXPERIMENTAL, scenario

    motion = scenario("seed-experimental")
    rng = np.random.default_rng(21)
    noise = rng.normal(0.0, NOISE, (2, len(motion.t)))
    record = fitting.record_from_arrays(motion.t, motion.alpha + noise[0], motion.beta + noise[1])
    result = fitting.fit(record, fitting.default_rig())
    assert result.success, result.message
    for name, value in TABLE1_EXPERIMENTAL.items():
        estimate, std = result.coefficients[name]
        assert abs(estimate - value) < 3 * std, name


def test_warm_start_reaches_the_automatic_start_optimum():
    # dry friction in pitch drawn by synth's exact stick-slip simulation; the fit adding it
    # from the baseline fit (its optimum and step plans) and the fit from the automatic
    # start must reach the same least-squares optimum
    record = hidden_record({"coulomb_friction_pitch": 0.2}, 5)
    rig = fitting.default_rig()
    baseline = fitting.fit(record, rig)
    effect = "coulomb_friction_pitch"
    warm = fitting.fit(record, rig, effect, initial=baseline, warm_start_new="equation_error")
    cold = fitting.fit(record, rig, effect)
    assert baseline and warm and cold
    assert warm.names == cold.names
    # both optima sit on plans of |lambda| h <= 0.02 (RK4 error ~1e-9 relative), their
    # difference is the search's stopping tolerance, far inside 0.05 sigma
    assert np.all(np.abs(warm.values - cold.values) <= 0.05 * cold.std)
    # the warm fit's plans refine the baseline's, never coarsen them: nowhere is the
    # baseline's plan the finer (RK4 and DP5 substeps compared at the same error)
    assert all(
        np.array_equal(refine_plan(b, w), w)
        for w, b in zip(warm.plans, baseline.plans, strict=True)
    )


@pytest.mark.parametrize("window", [7, 41, 125, 401])
def test_savitzky_golay_kernels_are_scipys_and_filter_as_ndimage_mirror(window):
    """The start's smoothing without importing scipy.signal and scipy.ndimage (0.8 s of a
    command-line fit): scipy's kernels bit for bit, and its mirrored convolution to rounding
    (the sums run in another order: 1e-13 of the data's scale)."""
    from scipy.ndimage import convolve1d
    from scipy.signal import savgol_coeffs

    from fitting._initial import POLYORDER, _filtered, _savgol_kernels

    dt = 1.0 / 250.0
    kernels = _savgol_kernels(window, dt)
    for d, kernel in enumerate(kernels):
        np.testing.assert_array_equal(kernel, savgol_coeffs(window, POLYORDER, deriv=d, delta=dt))
    rng = np.random.default_rng(window)
    # a record three windows long (the shortest smooth() makes), and one shorter than the
    # window's half (the ends then reflect more than once)
    for n in (3 * window, window // 2):
        y = np.cumsum(rng.normal(size=n))
        for kernel, ours in zip(kernels, _filtered(y, kernels), strict=True):
            theirs = convolve1d(y, kernel, mode="mirror")
            scale = np.sum(np.abs(kernel)) * np.max(np.abs(y))
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-13 * scale)
