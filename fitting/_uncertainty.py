"""Cramer-Rao bounds, corrected for coloured residuals (Morelli & Klein).

With whitened residuals e and whitened sensitivities J (rows scaled by 1/sigma), the bound is
M^-1 with M = J^T J. Real residuals are coloured, which makes M^-1 optimistic; the correction

    cov = M^-1 [sum_i sum_j J_i^T R_ee(i - j) J_j] M^-1

uses the residual autocorrelation R_ee. Summed over all lags the estimated R_ee is far too
noisy (for white noise it scatters the variance by about 60 %), so the sum is taken with a
Parzen lag window whose bandwidth follows Andrews' (1991) automatic rule for an AR(1)
approximation of the residuals: a few lags for white residuals, many for strongly coloured
ones. (Parzen rather than Bartlett: its bias falls as 1/L^2 instead of 1/L; with AR(1)
residuals of lag-one correlation 0.8 the Bartlett sum left the sigmas ~15 % low.)
"""

from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.linalg.lapack import dpotrf, dpotrs

from fitting._integrate import lagged_products_direct

#: Below this many lags the middle's lagged sums are taken directly (compiled, ~15 us a lag
#: for a 750-sample record), above it by FFT (~0.6 ms whatever the lags).
DIRECT_LAGS = 48


@dataclass(frozen=True)
class Covariance:
    """Parameter covariance and how it was obtained."""

    covariance: np.ndarray | None
    bandwidth: int
    colour_factor: float  # mean ratio of corrected to uncorrected variances
    white: np.ndarray | None = None  # M^-1, the bound before the correction


def andrews_bandwidth(residuals, n):
    """Parzen-window bandwidth [lags] from lag-1 autocorrelations of whitened residuals."""
    rhos = []
    for e in residuals:
        for c in range(e.shape[1]):
            x = e[:, c]
            denom = np.dot(x, x)
            if denom > 0:
                rhos.append(np.dot(x[1:], x[:-1]) / denom)
    if not rhos:
        return 0
    rho = float(np.clip(max(rhos, key=abs), -0.97, 0.97))
    alpha2 = 4 * rho**2 / (1 - rho) ** 4
    return int(min(np.ceil(2.6614 * (alpha2 * n) ** 0.2), n // 2))


def parzen(k, bandwidth):
    """Parzen lag-window weight of lag k (zero from lag ``bandwidth`` on)."""
    x = abs(k) / bandwidth if bandwidth > 0 else 1.0
    if x <= 0.5:
        return 1.0 - 6 * x**2 + 6 * x**3
    return 2 * (1 - x) ** 3 if x < 1 else 0.0


def coloured_covariance(jacobians, residuals, masks, information, correct=True):
    """Covariance of the estimates from whitened per-record Jacobians and residuals.

    Parameters
    ----------
    jacobians : list of ndarray of shape (N_r, 2, n)
        Whitened sensitivities of each record, zero rows at missing samples.
    residuals : list of ndarray of shape (N_r, 2)
        Whitened residuals, zero at missing samples.
    masks : list of ndarray of shape (N_r, 2) of bool
        Which samples were measured.
    information : ndarray of shape (n, n)
        M = sum J^T J.
    correct : bool
        Apply the coloured-residual correction.

    Returns
    -------
    Covariance
    """

    def middle(lag_weights):
        out = np.zeros_like(information)
        for J in jacobians:
            for k in range(len(lag_weights)):
                for a in range(2):
                    for b in range(2):
                        if lag_weights[k, a, b] == 0:
                            continue
                        term = lag_weights[k, a, b] * (J[: len(J) - k, a, :].T @ J[k:, b, :])
                        out += term if k == 0 else term + term.T
        return out

    return sandwich_covariance(middle, residuals, masks, information, correct)


def _lagged_sums(x, lags):
    """out[k, a, b] = sum_i x[i, a] x[i + k, b] for k <= lags, x of shape (N, 2).

    By FFT: the direct sums cost N per lag, and a coloured record's bandwidth runs to
    hundreds of lags.
    """
    n = len(x)
    size = scipy.fft.next_fast_len(n + lags + 1, real=True)
    spectra = scipy.fft.rfft(x, size, axis=0)
    # the four cross spectra (a, b), each transformed back on its own contiguous row
    cross = (np.conj(spectra.T)[:, None, :] * spectra.T[None, :, :]).reshape(4, -1)
    return scipy.fft.irfft(cross, size, axis=1)[:, : lags + 1].T.reshape(lags + 1, 2, 2)


def lag_weights(residuals, masks, bandwidth):
    """Parzen weight times the pooled residual correlation, shape (bandwidth + 1, 2, 2).

    Entry [k, a, b] weighs channel a at lag k before channel b. Each correlation is
    normalised by the number of measured pairs it sums.
    """
    rho = np.zeros((bandwidth + 1, 2, 2))
    pairs = np.zeros((bandwidth + 1, 2, 2))
    for e, m in zip(residuals, masks, strict=True):
        lags = min(bandwidth, len(e) - 1)
        rho[: lags + 1] += _lagged_sums(np.asarray(e, dtype=float), lags)
        if m.all():  # every sample measured: n - k pairs at lag k
            pairs[: lags + 1] += (len(m) - np.arange(lags + 1))[:, None, None]
        else:  # counts: whole numbers, whatever the FFT's rounding
            pairs[: lags + 1] += np.rint(_lagged_sums(m.astype(float), lags))
    rho = np.divide(rho, pairs, out=np.zeros_like(rho), where=pairs > 0)
    return rho * np.array([parzen(k, bandwidth) for k in range(bandwidth + 1)])[:, None, None]


def lagged_products(rows, w, lag_weights):
    """The middle of the coloured-residual sandwich from Jacobian rows kept by the fit.

    sum over samples i, lags k and channels a, b of lag_weights[k, a, b] J_a(i - k)^T J_b(i)
    plus its transpose (the lag-0 term counted once), in rows whitened by sqrt(w): for a
    few lags directly, for many (a coloured residual's hundreds) per channel a causal
    convolution of the rows with the lag weights by FFT and one matrix product.

    Parameters
    ----------
    rows : ndarray of shape (N, 2, nj)
    w : ndarray of shape (N, 2)
    lag_weights : ndarray of shape (L + 1, 2, 2)

    Returns
    -------
    ndarray of shape (nj, nj)
    """
    n = len(rows)
    lags = min(len(lag_weights), n) - 1
    if lags < DIRECT_LAGS:
        return lagged_products_direct(rows, w, lag_weights)
    whitened = rows * np.sqrt(w)[:, :, None]
    taps = np.array(lag_weights[: lags + 1], dtype=float)
    taps[0] *= 0.5
    size = scipy.fft.next_fast_len(n + lags, real=True)
    rows_f = scipy.fft.rfft(whitened, size, axis=0)  # (F, 2, nj)
    taps_f = scipy.fft.rfft(taps, size, axis=0)  # (F, 2, 2)
    filtered = [
        scipy.fft.irfft(
            taps_f[:, 0, b, None] * rows_f[:, 0] + taps_f[:, 1, b, None] * rows_f[:, 1],
            size,
            axis=0,
        )[:n]
        for b in range(2)
    ]
    middle = filtered[0].T @ whitened[:, 0] + filtered[1].T @ whitened[:, 1]
    return middle + middle.T


def sandwich_covariance(middle, residuals, masks, information, correct=True):
    """Covariance M^-1 [middle] M^-1 with the middle from a lag-weighted Jacobian sum.

    Parameters
    ----------
    middle : callable
        ``middle(lag_weights)`` -> ndarray of shape (n, n): sum over records, lags k and
        channels a, b of lag_weights[k, a, b] J_a(i)^T J_b(i + k) (plus its transpose for
        k > 0) in whitened rows, or None when it cannot be had.
    residuals, masks, information, correct
        As for :func:`coloured_covariance`.

    Returns
    -------
    Covariance
    """
    # LAPACK's Cholesky factor and solve called directly: scipy.linalg.cho_factor and
    # cho_solve call the same two, after checks that cost more than they do at this size
    if not np.all(np.isfinite(information)):
        return Covariance(None, 0, np.nan)
    factor, info = dpotrf(information, lower=False, clean=False)
    if info != 0:
        return Covariance(None, 0, np.nan)
    inverse, info = dpotrs(factor, np.eye(len(information)), lower=False)
    if info != 0:
        return Covariance(None, 0, np.nan)
    if not correct:
        return Covariance(inverse, 0, 1.0, inverse)
    n_time = sum(len(e) for e in residuals)
    bandwidth = andrews_bandwidth(residuals, n_time / max(len(residuals), 1))
    central = middle(lag_weights(residuals, masks, bandwidth))
    if central is None:
        return Covariance(None, 0, np.nan)
    covariance = inverse @ central @ inverse
    covariance = 0.5 * (covariance + covariance.T)
    ratio = np.diag(covariance) / np.diag(inverse)
    return Covariance(covariance, bandwidth, float(np.mean(ratio)), inverse)


def correlation(covariance):
    """Correlation matrix of a covariance matrix (None passes through)."""
    if covariance is None:
        return None
    s = np.sqrt(np.clip(np.diag(covariance), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        return covariance / np.outer(s, s)
