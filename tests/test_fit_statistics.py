"""Reported uncertainties against observed scatter over seeded repeats (issue 2)."""

import numpy as np
import pytest
from scipy.signal import lfilter

import fitting
from conftest import TABLE1

NOISE = np.radians(0.03)
REPEATS = 100


def repeat_fits(table1_truth, noise):
    t, X = table1_truth
    rig = fitting.default_rig()
    estimates, sigmas = [], []
    for seed in range(REPEATS):
        e = noise(np.random.default_rng(seed))
        result = fitting.fit(fitting.record_from_arrays(t, X[:, 0] + e[0], X[:, 2] + e[1]), rig)
        assert result.success, result.message
        estimates.append([result.coefficients[c][0] for c in TABLE1])
        sigmas.append([result.coefficients[c][1] for c in TABLE1])
    estimates, sigmas = np.array(estimates), np.array(sigmas)
    observed = estimates.std(axis=0, ddof=1)
    reported = np.sqrt(np.mean(sigmas**2, axis=0))
    return estimates, reported / observed


@pytest.mark.slow
def test_white_noise_sigma_matches_scatter(table1_truth):
    estimates, ratio = repeat_fits(table1_truth, lambda rng: rng.normal(0, NOISE, (2, 750)))
    # issue 2: within 25 %. The scatter of 100 repeats is itself uncertain by 1/sqrt(2*99)
    # ~ 7 %, so 25 % is a 3.5-sigma band; measured 0.95-1.09.
    assert np.all(np.abs(ratio - 1) < 0.25), dict(zip(TABLE1, ratio, strict=True))
    # unbiased: the mean of 100 estimates is within 3 standard errors of the truth
    truth = np.array(list(TABLE1.values()))
    standard_error = estimates.std(axis=0, ddof=1) / np.sqrt(REPEATS)
    assert np.all(np.abs(estimates.mean(axis=0) - truth) < 3 * standard_error)


@pytest.mark.slow
def test_coloured_noise_correction(table1_truth):
    rho = 0.8

    def ar1(rng):
        white = rng.normal(0, NOISE * np.sqrt(1 - rho**2), (2, 750))
        return lfilter([1.0], [1.0, -rho], white, axis=1)

    _, ratio = repeat_fits(table1_truth, ar1)
    # Uncorrected, M^-1 reports ~0.35 of the scatter here (measured). Corrected it reports
    # 0.80-0.98: the residuals of a fit carry a little less low-frequency power than the
    # noise, so the estimated correlation is biased low. Band: 0.7-1.3.
    assert np.all((ratio > 0.7) & (ratio < 1.3)), dict(zip(TABLE1, ratio, strict=True))


@pytest.mark.parametrize("lags", [0, 5, 47, 48, 217])
def test_lagged_sums_match_their_definition(lags):
    # the sandwich's middle and the lag weights, by FFT for many lags and directly for few,
    # against their sums written out: products of whitened rows at every lag
    from fitting._uncertainty import lag_weights, lagged_products, parzen

    rng = np.random.default_rng(lags)
    n = 750
    rows = rng.normal(size=(n, 2, 15))
    w = rng.uniform(0.5, 2.0, size=(n, 2))
    w[100:130, 1] = 0.0  # unmeasured samples weigh nothing
    weights = rng.normal(size=(lags + 1, 2, 2))
    weights[0] = 0.5 * (weights[0] + weights[0].T)  # lag 0: a correlation matrix's symmetry
    J = rows * np.sqrt(w)[:, :, None]
    middle = np.zeros((15, 15))
    for k in range(lags + 1):
        for a in range(2):
            for b in range(2):
                term = weights[k, a, b] * (J[: n - k, a].T @ J[k:, b])
                middle += term if k == 0 else term + term.T
    got = lagged_products(rows, w, weights)
    # FFT rounding: ~1e-15 of the largest entry
    assert np.max(np.abs(got - middle)) <= 1e-12 * np.max(np.abs(middle))
    residuals = [rng.normal(size=(n, 2)), rng.normal(size=(300, 2))]
    masks = [np.ones((n, 2), dtype=bool), rng.random((300, 2)) > 0.1]
    residuals[1][~masks[1]] = 0.0
    rho, pairs = np.zeros((lags + 1, 2, 2)), np.zeros((lags + 1, 2, 2))
    for e, m in zip(residuals, masks, strict=True):
        for k in range(lags + 1):
            rho[k] += e[: len(e) - k].T @ e[k:]
            pairs[k] += m[: len(m) - k].T.astype(float) @ m[k:].astype(float)
    expected = rho / pairs * np.array([parzen(k, lags) for k in range(lags + 1)])[:, None, None]
    assert np.max(np.abs(lag_weights(residuals, masks, lags) - expected)) <= 1e-14
