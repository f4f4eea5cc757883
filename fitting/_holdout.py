"""The diagnosis's hold-out test: a candidate must predict data it was not fitted to.

Each record is cut into interleaved blocks a fraction of a period long; every fold is fitted
without its blocks, which it then predicts, and the squared prediction errors of two models
are compared by a Diebold-Mariano statistic (docs/diagnosis.md).
"""

from dataclasses import replace

import numpy as np

from fitting._estimate import fit

# Hold-out block length in periods of the slower judged mode: short enough that every fold
# holds out samples at every amplitude, long enough that a block is predicted, not
# interpolated between neighbouring samples.
HOLDOUT_BLOCK = 0.25


def _mask(record, held):
    """The record with the samples ``held`` (bool, shape (N,)) missing."""
    return replace(
        record,
        alpha=np.where(held, np.nan, record.alpha),
        beta=np.where(held, np.nan, record.beta),
    )


def _holdout_folds(records, fraction, period):
    """Per fold, per record, the samples held out: interleaved blocks ``period`` long [s].

    Each record is cut into blocks (HOLDOUT_BLOCK of a slower-mode period); with
    k = round(1 / fraction) block classes (block index modulo k), fold c holds out class c
    for c = 1 .. k - 1. Class 0, which holds the release, always trains, so the initial state stays
    pinned; every fold holds blocks at large and at small amplitude alike.
    """
    k = max(2, int(round(1.0 / fraction)))
    blocks = [np.floor((r.t - r.t[0]) / period).astype(int) % k for r in records]
    return [[b == c for b in blocks] for c in range(1, k)]


def holdout_squared_errors(records, rig, effects, fraction, start, period):
    """Squared prediction errors of the held-out blocks of every record, every fold.

    Returns a list over folds and records of (N_held, 2) arrays of squared errors [rad^2]
    (NaN where not measured), or None when a fit fails.
    """
    out = []
    for held in _holdout_folds(records, fraction, period):
        train = [_mask(r, h) for r, h in zip(records, held, strict=True)]
        # only its predictions serve: no coloured-residual correction of its bounds (the
        # same optimum, without the lagged sums)
        result = fit(train, rig, effects, initial=start, coloured=False)
        if not result:
            return None
        for i, record in enumerate(records):
            res = (record.measured - result.predicted[i])[held[i]]
            out.append(np.where(record.measured_axes[None, :], res, np.nan) ** 2)
    return out


def holdout_test(base_sq, ext_sq, noise):
    """Diebold-Mariano comparison of two models' hold-out squared errors.

    The loss of a sample is its squared errors over each channel's noise variance
    ``noise**2`` (one scale for both models), summed over channels. Returns z, the mean loss
    difference over its standard error (Bartlett window over the lags where the
    differences correlate); positive when the second model predicts better.
    """
    scale = np.where(np.isfinite(noise) & (noise > 0), noise, 1.0) ** 2
    d = np.concatenate(
        [np.nansum((b - e) / scale, axis=1) for b, e in zip(base_sq, ext_sq, strict=True)]
    )
    d = d[np.isfinite(d)]
    n = len(d)
    if n < 10:
        return float("nan")
    dc = d - d.mean()
    lags = int(np.ceil(4 * (n / 100) ** (2 / 9)))
    var = float(dc @ dc) / n
    for k in range(1, min(lags, n - 1) + 1):
        var += 2 * (1 - k / (lags + 1)) * float(dc[:-k] @ dc[k:]) / n
    if not var > 0:
        return float("inf") if d.mean() > 0 else 0.0
    return float(d.mean() / np.sqrt(var / n))


def holdout_rms(squares):
    """RMS [rad] of hold-out errors given as squares [rad^2]."""
    total = sum(float(np.nansum(sq)) for sq in squares)
    count = sum(int(np.isfinite(sq).sum()) for sq in squares)
    return float(np.sqrt(total / max(count, 1)))
