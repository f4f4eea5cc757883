"""Automatic starting values: smoothed derivatives and an equation-error regression.

SIDPAC's habit: smooth each record, differentiate it numerically (Savitzky-Golay over a
fraction of the dominant period), regress alpha'' and beta'' on the model's regressors by
linear least squares, and take the initial conditions from the smoothed first samples.
Parameters that do not enter linearly (the drift rate, the output rotation) start at zero.
"""

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from fitting._terms import TANH, regressor

POLYORDER = 4
WINDOW_FRACTION = 1.0 / 3.0  # of the dominant period
EE_SIGN_WIDTH = 1e-2  # of the peak rate: the smooth-sign width used in the regression
# Samples per dominant period on the analysis grid: ~40 in the Savitzky-Golay window, plenty
# for a quartic over a third of a period, and a record at 250 frames/s of a 2 Hz motion
# (125 per period) keeps its own samples.
ANALYSIS_PER_PERIOD = 120
FREQUENCY_SAMPLES = 1 << 15  # at most this many (block-averaged) samples for the periodogram


@dataclass(frozen=True, eq=False)
class Smoothed:
    """A record resampled on a uniform grid and smoothed.

    Attributes
    ----------
    t : ndarray of shape (M,) [s]
    X : ndarray of shape (M, 4)
        Smoothed [alpha, alpha_dot, beta, beta_dot].
    acc : ndarray of shape (M, 2)
        Smoothed [alpha'', beta''].
    interior : ndarray of shape (M,) of bool
        Samples far enough from the ends (and from long gaps) for the derivatives to be good.
    dominant_hz : float
    window : int
        Savitzky-Golay window [samples].
    first : ndarray of shape (4,)
        [alpha, alpha_dot, beta, beta_dot] at the first sample, from a one-sided fit.
    """

    t: np.ndarray
    X: np.ndarray
    acc: np.ndarray
    interior: np.ndarray
    dominant_hz: float
    window: int
    first: np.ndarray


def dominant_frequency(t, y):
    """Frequency [Hz] of the largest periodogram peak of samples y(t) (NaN-free, uniform).

    ``y`` of shape (n,) or (n, channels): then the largest of the channels' own peaks.
    """
    y = np.asarray(y, dtype=float).reshape(len(t), -1)
    y = y - np.mean(y, axis=0)
    n = len(y)
    dt = (t[-1] - t[0]) / (n - 1)
    n_fft = 1 << int(np.ceil(np.log2(8 * n)))
    # one transform per channel along contiguous memory (scipy's pocketfft, which the
    # coloured-residual sums use too, ~1.4x numpy's on this strided batch)
    spectra = scipy.fft.rfft(np.ascontiguousarray((y * _hann(n)[:, None]).T), n_fft, axis=1)
    power = spectra.real**2 + spectra.imag**2
    power[:, 0] = 0.0
    return float(np.max(np.argmax(power, axis=1)) * (1.0 / (n_fft * dt)))  # rfftfreq's


@functools.lru_cache(maxsize=16)
def _hann(n):
    """``np.hanning(n)``, made once per length (a campaign's records share a few)."""
    window = np.hanning(n)
    window.flags.writeable = False
    return window


def _distance_to_nearest(points, sorted_samples):
    """Distance from each point to the nearest of the sorted samples."""
    i = np.clip(np.searchsorted(sorted_samples, points), 1, len(sorted_samples) - 1)
    left = np.abs(points - sorted_samples[i - 1])
    right = np.abs(sorted_samples[i] - points)
    return np.minimum(left, right)


@functools.lru_cache(maxsize=64)
def _savgol_kernels(window, dt):
    """Savitzky-Golay convolution kernels of value, rate and acceleration.

    ``scipy.signal.savgol_coeffs(window, POLYORDER, deriv=d, delta=dt)`` bit for bit (the
    same least-squares problem, solved by the same LAPACK driver; tests/test_fit.py checks
    it): importing scipy.signal (and scipy.ndimage for the filtering) took 0.8 s of a 1.8 s
    ``stabfit fit``, more than the fit. Cached: a campaign's records share a few windows,
    and the kernels' least-squares solutions cost more than filtering a record.
    """
    half = window // 2
    x = np.arange(half, -half - 1, -1, dtype=float)  # convolution order
    powers = x ** np.arange(POLYORDER + 1).reshape(-1, 1)
    kernels = []
    for d in range(3):
        unit = np.zeros(POLYORDER + 1)
        unit[d] = math.factorial(d) / dt**d
        kernels.append(np.linalg.lstsq(powers, unit, rcond=None)[0])
    return tuple(kernels)


def _filtered(y, kernels):
    """``y`` convolved with each of the odd-length ``kernels``, mirrored at the ends.

    The mirror is d c b | a b c d (the kernels share one length): scipy.ndimage.convolve1d's
    ``mode="mirror"`` to rounding (1e-14 of the data).
    """
    half = len(kernels[0]) // 2
    if half < len(y) - 1:  # one reflection at each end (np.pad's, ~10x faster)
        padded = np.concatenate((y[half:0:-1], y, y[-2 : -half - 2 : -1]))
    else:
        padded = np.pad(y, half, mode="reflect")
    return [np.convolve(padded, kernel, mode="valid") for kernel in kernels]


def _block_means(y, q):
    """Means of consecutive blocks of q samples (the last, partial block dropped).

    A block mean is a low-pass filter and keeps each block's time at its centre: the
    decimation that puts any sampling rate on the same analysis grid.
    """
    if q <= 1:
        return y
    n = len(y) // q * q
    return y[:n].reshape(-1, q, *y.shape[1:]).mean(axis=1)


@functools.lru_cache(maxsize=32)
def smooth(record):
    """Resample ``record`` on a uniform grid, smooth it and differentiate it twice.

    The analysis grid depends on the motion, not on the camera: samples are averaged in
    blocks down to about ANALYSIS_PER_PERIOD per dominant period (a record sampled more
    coarsely keeps its own spacing), so the Savitzky-Golay window, a fixed fraction of the
    period, spans the same time and about the same number of points at 250 or 50 000
    frames/s (a window of thousands of points makes its polynomial fit ill-conditioned,
    and its cost grows with the rate).

    Cached per record object (records are immutable): a diagnosis fits one record many
    times.
    """
    t = record.t
    dt = float(np.median(np.diff(t)))
    n = max(int(round((t[-1] - t[0]) / dt)) + 1, len(t))
    grid = t[0] + dt * np.arange(n)
    channels, gaps = [], np.zeros(n, dtype=bool)
    # every grid point beside its own sample: a complete channel has no gap to look for
    beside = n == len(t) and float(np.max(np.abs(grid - t))) <= 1.5 * dt
    for y in (record.alpha, record.beta):
        ok = np.isfinite(y)
        channels.append(np.interp(grid, t[ok], y[ok]))
        # a grid point is unreliable when it is far from any measured sample
        if not (beside and ok.all()):
            gaps |= _distance_to_nearest(grid, t[ok]) > 1.5 * dt
    # the dominant frequency from block means of at most FREQUENCY_SAMPLES (its resolution
    # is set by the record's duration, not by its rate)
    q0 = -(-n // FREQUENCY_SAMPLES)
    coarse_t = _block_means(grid, q0)
    f = dominant_frequency(coarse_t, _block_means(np.column_stack(channels), q0))
    q = max(1, int(1.0 / f / dt / ANALYSIS_PER_PERIOD)) if f > 0 else max(1, q0)
    if q > 1 and n // q < 4 * (POLYORDER + 3):
        q = 1
    if q > 1:
        grid = _block_means(grid, q)
        channels = [_block_means(c, q) for c in channels]
        gaps = _block_means(gaps.astype(float), q) > 0
        dt = dt * q
        n = len(grid)
    period = 1.0 / f / dt if f > 0 else n / 4
    window = int(round(period * WINDOW_FRACTION)) | 1
    window = min(max(window, POLYORDER + 3), max(POLYORDER + 3, (n // 3) | 1))
    X = np.empty((n, 4))
    acc = np.empty((n, 2))
    kernels = _savgol_kernels(window, dt)
    for axis, y in enumerate(channels):
        # interior by convolution (the ends are cut from the regression below)
        X[:, 2 * axis], X[:, 2 * axis + 1], acc[:, axis] = _filtered(y, kernels)
    # the first sample's value and rate, which seed the initial conditions, by a one-sided
    # fit: the first window's polynomial (both channels at once), at the record's first time
    local = grid[:window] - t[0]
    value, rate = _one_sided(local, np.column_stack(channels)[:window], POLYORDER)
    first = np.array([value[0], rate[0], value[1], rate[1]])
    for axis, y in enumerate((record.alpha, record.beta)):
        if not np.isfinite(y[0]) and np.isfinite(y).any():
            # lost at the start: the resampled channel is flat there (held at its first
            # measured value), so the polynomial goes through the measured samples instead
            first[2 * axis : 2 * axis + 2] = _leading_state(t, y, local[-1])
    interior = np.zeros(n, dtype=bool)
    half = window // 2
    interior[half : n - half] = True
    if gaps.any():
        near_gap = np.convolve(gaps.astype(float), np.ones(window), mode="same") > 0
        interior &= ~near_gap
    return Smoothed(grid, X, acc, interior, f, window, first)


def _one_sided(times, values, order):
    """Value and rate at time 0 of the least-squares polynomial of ``order`` through values.

    ``times`` [s] from the instant wanted, (n,); ``values`` (n,) or (n, channels).
    """
    span = float(np.max(np.abs(times))) or 1.0
    vandermonde = np.vander(times / span, order + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(vandermonde, values, rcond=None)
    return coef[0], (coef[1] / span if order >= 1 else np.zeros_like(coef[0]))


def _leading_state(t, y, length):
    """Value and rate at t[0] of a channel whose first samples are lost.

    The one-sided polynomial of :func:`smooth` through the first measured samples that
    span ``length`` [s] (at least POLYORDER + 3 of them), taken back to t[0].
    """
    ok = np.flatnonzero(np.isfinite(y))
    times = t[ok] - t[0]
    n = max(int(np.searchsorted(times, times[0] + length, side="right")), POLYORDER + 3)
    times, values = times[:n], y[ok[:n]]
    return _one_sided(times, values, min(POLYORDER, len(times) - 1))


LINEAR_NAMES = frozenset({"K1", "K3", "K5", "K6", "K8", "K10"})


def equation_error(model, smoothed, linear_only=False, scales=None):
    """Least-squares K (and linear effect parameters) from smoothed accelerations.

    Parameters
    ----------
    model : Model
    smoothed : list of Smoothed
    linear_only : bool
        Regress only the constant-coefficient baseline terms (K1, K3, K5, K6, K8, K10),
        leaving the rest at zero: a safer start when the data hardly pin the others.
    scales : ndarray of shape (n_records, n_params), optional
        Per record, the factor from the shared parameters to the record's own (records at
        different tunnel conditions, see ``fitting._rig.parameter_scales``); default ones.

    Returns
    -------
    ndarray of shape (n_params,)
    """
    return equation_errors(model, smoothed, (linear_only,), scales)[0]


def equation_errors(model, smoothed, linear_only=(False, True), scales=None):
    """:func:`equation_error` for each ``linear_only`` choice, the regressors made once."""
    thetas = [np.zeros(len(model.parameters)) for _ in linear_only]
    terms = model.term_int.tolist()
    A, b = _regressors(model, smoothed, terms, scales)
    for axis in (0, 1):
        rows = [i for i, term in enumerate(terms) if term[0] == axis]
        names = [model.names[terms[i][3]] for i in rows]
        A_axis = A[:, rows]
        norms = np.linalg.norm(A_axis, axis=0)
        for theta, linear in zip(thetas, linear_only, strict=True):
            # the linear candidate: the same columns (and their norms) of the same matrix
            chosen = [c for c, name in enumerate(names) if not linear or name in LINEAR_NAMES]
            scale = norms[chosen]
            scale[scale == 0] = 1.0
            coef, *_ = np.linalg.lstsq(A_axis[:, chosen] / scale, b[:, axis], rcond=None)
            for k, c in enumerate(chosen):
                theta[terms[rows[c]][3]] += coef[k] / scale[k]
    return thetas


def _regressors(model, smoothed, terms, scales):
    """The regressions' matrix, one column per term, and their targets (alpha'', beta'')."""
    columns, target = [], []
    for r, s in enumerate(smoothed):
        x = s.X[s.interior]
        d2 = x[:, 0] ** 2 + x[:, 2] ** 2
        block = np.empty((len(x), len(terms)))
        for c, (_, kind, v, p, _) in enumerate(terms):
            width = model.term_width[c]
            if kind == TANH:
                # a sign of the smoothed rate is noise where the motion stands still
                # (dry friction holding it): widen it past the rate's noise there
                width = max(width, EE_SIGN_WIDTH * np.max(np.abs(s.X[:, v])))
            g, _, _ = regressor(kind, x[:, v], d2, width)
            block[:, c] = model.term_sign[c] * g
            if scales is not None:
                block[:, c] *= scales[r, p]
        columns.append(block)
        target.append(s.acc[s.interior])
    return np.vstack(columns), np.concatenate(target)


def initial_state(smoothed):
    """[alpha, alpha_dot, beta, beta_dot] at the first sample, from the smoothed record."""
    return smoothed.first.copy()
