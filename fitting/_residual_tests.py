"""Tests of what a fit left behind: whiteness, spectrum, cross-correlation, decay shape."""

import numpy as np
import scipy.fft
from scipy import special

WHITENESS_LAGS = 20
WHITENESS_LEVEL = 0.001  # p-value below which residuals are called coloured


# The periodogram and the analytic signal are written out here rather than taken from
# scipy.signal (they are scipy.signal.periodogram(v, fs, window="hann") and
# scipy.signal.hilbert to rounding; tests/test_diagnose.py checks both against them), and the
# chi-square tail comes from scipy.special: importing scipy.signal and scipy.stats took
# ~1.2 s of a command-line diagnosis, several times the diagnosis itself.


def periodogram(v, fs):
    """One-sided power spectral density of a series through a periodic Hann window.

    Parameters
    ----------
    v : ndarray of shape (N,)
        Uniformly sampled, finite; its mean is removed first.
    fs : float
        Sampling rate [Hz].

    Returns
    -------
    f : ndarray of shape (N // 2 + 1,) [Hz]
    pxx : ndarray of shape (N // 2 + 1,) [unit^2/Hz]
    """
    n = len(v)
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    spectrum = scipy.fft.rfft((v - v.mean()) * window)
    pxx = (spectrum.real**2 + spectrum.imag**2) / (fs * np.sum(window**2))
    # every bin but zero (and Nyquist, for an even length) stands for its negative twin too
    pxx[1 : (n + 1) // 2] *= 2.0
    return scipy.fft.rfftfreq(n, 1.0 / fs), pxx


def analytic_signal(y):
    """The analytic signal y + i H[y] of a real series (its envelope is the modulus)."""
    n = len(y)
    spectrum = scipy.fft.fft(y)
    # positive frequencies doubled, negative ones dropped (zero and Nyquist kept as they are)
    spectrum[1 : (n + 1) // 2] *= 2.0
    spectrum[n // 2 + 1 :] = 0.0
    return scipy.fft.ifft(spectrum)


def _channels(result):
    """(record index, channel, times, residual series, its measured samples or None).

    A series with missing samples (lost marks, a film's unmeasured first rows) comes with
    its measured mean removed and zero where a sample is missing, so that a missing sample
    adds nothing to a lagged sum or a spectrum. Interpolated across, a gap was a smooth run
    of residuals that the tests read as structure (a false finding on white residuals).
    """
    for r, (t, res) in enumerate(zip(result.times, result.residuals, strict=True)):
        for c in range(2):
            v = res[:, c]
            ok = np.isfinite(v)
            if ok.sum() > WHITENESS_LAGS + 5:
                if ok.all():
                    yield r, c, t, v, None
                else:
                    yield r, c, t, np.where(ok, v - v[ok].mean(), 0.0), ok


def modal_frequencies(result):
    """Undamped natural frequencies of pitch and yaw [Hz] from K3 and K8 (NaN if unstable)."""
    values = dict(zip(result.names, result.values, strict=True))
    out = {}
    for axis, k in (("pitch", "K3"), ("yaw", "K8")):
        held = k in getattr(result, "held", {})
        ok = values[k] < 0 and not held
        out[axis] = float(np.sqrt(-values[k]) / (2 * np.pi)) if ok else float("nan")
    return out


def modal_relation(f, modal_hz, resolution=0.0):
    """How frequency f [Hz] relates to the modes: "pitch frequency", "2x yaw frequency", ...

    A match is within 8 % of 1, 2 or 3 times a modal frequency (or ``resolution`` [Hz],
    the spectrum's own, when that is wider); None when there is none.
    """
    for name, fm in modal_hz.items():
        for multiple in (1, 2, 3):
            if np.isfinite(fm) and abs(f - multiple * fm) <= max(0.08 * fm, resolution):
                prefix = f"{multiple}x " if multiple > 1 else ""
                return f"{prefix}{name} frequency"
    return None


def autocorrelation(v, lags, measured=None):
    """Normalised autocorrelation of v at lags 0..lags.

    ``measured``: which samples are measured, or None for all; then ``v`` is zero where
    one is missing and has its measured mean removed (see :func:`_channels`).
    """
    if measured is None:
        v = v - v.mean()
    denom = np.dot(v, v)
    return np.array([np.dot(v[: len(v) - k], v[k:]) / denom for k in range(lags + 1)])


def ljung_box(v, lags=WHITENESS_LAGS, measured=None):
    """Ljung-Box portmanteau statistic and its chi-square p-value.

    With missing samples (``measured``, see :func:`autocorrelation`) each lag's
    autocorrelation sums only the n_k pairs measured at both ends, and its term is weighed
    by n (n + 2) / n_k with n the measured samples: under white residuals each term is then
    chi-square with one degree of freedom, as n - k pairs make it without a gap.
    """
    n = len(v) if measured is None else int(measured.sum())
    rho = autocorrelation(v, lags, measured)[1:]
    if measured is None:
        pairs = n - np.arange(1, lags + 1)
    else:
        m = measured.astype(float)
        pairs = np.array([np.dot(m[: len(m) - k], m[k:]) for k in range(1, lags + 1)])
    q = n * (n + 2) * np.sum(rho**2 / np.maximum(pairs, 1.0))
    return float(q), float(special.chdtrc(lags, q))  # P(chi2(lags) > q)


def whiteness(result):
    """Portmanteau test of every channel of every record, combined by Bonferroni.

    Returns
    -------
    dict
        ``white`` (bool), ``p_value`` (smallest p times the number of series, capped at 1),
        per-channel Q statistics, and the 95 % band of a single autocorrelation.
    """
    rows, ps, band = [], [], None
    for r, c, _, v, measured in _channels(result):
        q, p = ljung_box(v, measured=measured)
        rho = autocorrelation(v, WHITENESS_LAGS, measured)
        band = 1.96 / np.sqrt(len(v) if measured is None else measured.sum())
        rows.append(
            {
                "record": result.record_names[r],
                "channel": ("alpha", "beta")[c],
                "ljung_box_q": q,
                "p_value": p,
                "lags": WHITENESS_LAGS,
                "outside_band": int(np.sum(np.abs(rho[1:]) > band)),
            }
        )
        ps.append(p)
    if not ps:
        return {"white": True, "p_value": 1.0, "tests": [], "band_95": None}
    p_all = float(min(1.0, min(ps) * len(ps)))
    return {"white": p_all >= WHITENESS_LEVEL, "p_value": p_all, "tests": rows, "band_95": band}


def spectrum(result, modal_hz):
    """Dominant residual frequency per channel and how it relates to the modal frequencies.

    Parameters
    ----------
    result : FitResult
    modal_hz : dict
        {"pitch": f_alpha, "yaw": f_beta} [Hz] (NaN where not oscillatory).
    """
    peaks = []
    for r, c, t, v, _ in _channels(result):
        dt = float(np.median(np.diff(t)))
        f, pxx = periodogram(v, 1.0 / dt)  # (its mean removed there)
        f, pxx = f[1:], pxx[1:]
        i = int(np.argmax(pxx))
        # how far above the median level: a peak of white noise is ~ln(N) times the median
        prominence = float(pxx[i] / np.median(pxx))
        relation = modal_relation(f[i], modal_hz, resolution=2 * f[0])
        peaks.append(
            {
                "record": result.record_names[r],
                "channel": ("alpha", "beta")[c],
                "peak_hz": float(f[i]),
                "peak_over_median": prominence,
                "relation": relation,
            }
        )
    return {"modal_hz": modal_hz, "peaks": peaks}


def cross_correlation(result, signals):
    """Zero-lag correlation of the residuals with candidate signals.

    Parameters
    ----------
    signals : dict
        name -> list over records of (N, 2) arrays: the signal's effect on each channel.
    """
    out = {}
    for name, per_record in signals.items():
        num, den_v, den_s = 0.0, 0.0, 0.0
        for res, s in zip(result.residuals, per_record, strict=True):
            ok = np.isfinite(res)
            v = np.where(ok, res, 0.0)
            s = np.where(ok, s, 0.0)
            num += float(np.sum(v * s))
            den_v += float(np.sum(v * v))
            den_s += float(np.sum(s * s))
        out[name] = num / np.sqrt(den_v * den_s) if den_v > 0 and den_s > 0 else 0.0
    return out


def decay_envelope(record):
    """Whether each channel's envelope decays exponentially (viscous) or linearly (dry).

    The envelope is the magnitude of the analytic signal of the measured angle; the middle
    80 % is fitted by a straight line in log amplitude (exponential) and in amplitude
    (linear), and the better fit is named.
    """
    out = {}
    for c, name in enumerate(("alpha", "beta")):
        y = record.measured[:, c]
        ok = np.isfinite(y)
        if ok.sum() < 50:
            out[name] = None
            continue
        t = record.t
        y = np.interp(t, t[ok], y[ok])
        env = np.abs(analytic_signal(y - np.median(y)))
        n = len(t)
        keep = slice(n // 10, n - n // 10)
        tt, ee = t[keep], env[keep]
        floor = max(np.percentile(ee, 1), 1e-12)
        lin = np.polyfit(tt, ee, 1)
        exp = np.polyfit(tt, np.log(np.maximum(ee, floor)), 1)
        lin_rms = float(np.sqrt(np.mean((np.polyval(lin, tt) - ee) ** 2)))
        exp_rms = float(np.sqrt(np.mean((np.exp(np.polyval(exp, tt)) - ee) ** 2)))
        out[name] = {
            "shape": "linear" if lin_rms < exp_rms else "exponential",
            "linear_rms_rad": lin_rms,
            "exponential_rms_rad": exp_rms,
            "decay_rate_per_s": float(-exp[0]),
        }
    return out


def _sinusoid(t, v, f):
    """Amplitude [rad] and the fitted values of the best sinusoid of frequency f in v(t)."""
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones(len(t))])
    coef, *_ = np.linalg.lstsq(basis, v, rcond=None)
    return float(np.hypot(coef[0], coef[1])), basis @ coef


def characterise(result, budget=None):
    """What the residual structure of a fit is, when its residuals are not white.

    Returns the ``remaining_structure`` block: ``white``, ``whiteness_p`` and ``peak_hz``
    always; when not white also the ``axis`` (alpha or beta) of the strongest periodogram
    peak (above four cycles per record, so that each half holds two), the sinusoid's
    ``amplitude_rad`` there, its ``relation`` to the modal frequencies (e.g. "2x pitch
    frequency"), and ``kind``: "motion-locked" when it decays with the motion (its amplitude
    ratio between the record's second and first halves is below the square root of the
    motion's own ratio: it fades at least half as fast, on a log scale) or "external" when
    it holds its amplitude (a fixed-frequency disturbance: buffet, shedding, tunnel or sting
    resonance); ``description`` says it in words.

    ``budget`` [rad]: the amplitude of systematic measurement error the records' own sigma
    columns allow (a tracker's bias); structure below it is reported with
    ``within_measurement_budget`` true and is not called unexplained physics.
    """
    test = whiteness(result)
    out = {"white": test["white"], "whiteness_p": test["p_value"], "peak_hz": None}
    if test["white"]:
        return out
    modal = modal_frequencies(result)
    best = None
    for r, c, t, v, measured in _channels(result):
        # the series least like white noise carries the structure; a peak of its periodogram
        # smoothed over three bins (a decaying component spreads over neighbouring bins,
        # a noise spike does not)
        _, p_white = ljung_box(v, measured=measured)
        dt = float(np.median(np.diff(t)))
        f, pxx = periodogram(v, 1.0 / dt)  # (its mean removed there)
        pxx = np.convolve(pxx, np.ones(3) / 3, mode="same")
        keep = f >= 4.0 / (t[-1] - t[0])
        if not keep.any():
            continue
        f, pxx = f[keep], pxx[keep]
        i = int(np.argmax(pxx))
        if best is None or p_white < best[0]:
            best = (p_white, r, c, float(f[i]))
    if best is None:
        return out
    _, r, c, f = best
    t = result.times[r]
    v = result.residuals[r][:, c]
    measured = result.predicted[r][:, c] + v
    ok = np.isfinite(v)
    t, v, measured = t[ok], v[ok], measured[ok]
    amplitude, _ = _sinusoid(t, v, f)
    half = len(t) // 2
    a1, _ = _sinusoid(t[:half], v[:half], f)
    a2, _ = _sinusoid(t[half:], v[half:], f)
    m1 = np.sqrt(np.mean((measured[:half] - np.mean(measured[:half])) ** 2))
    m2 = np.sqrt(np.mean((measured[half:] - np.mean(measured[half:])) ** 2))
    ratio = a2 / a1 if a1 > 0 else np.inf
    motion_ratio = m2 / m1 if m1 > 0 else 1.0
    locked = ratio < np.sqrt(motion_ratio)
    kind = "motion-locked" if locked else "external"
    relation = modal_relation(f, modal)
    channel = ("alpha", "beta")[c]
    where = f" ({relation})" if relation else ""
    description = (
        f"{kind} structure at {f:.2f} Hz{where} in {channel}, {np.degrees(amplitude):.2g} deg"
    )
    out.update(
        {
            "peak_hz": f,
            "axis": channel,
            "amplitude_rad": amplitude,
            "relation": relation,
            "kind": kind,
            "amplitude_ratio_halves": float(ratio),
            "motion_ratio_halves": float(motion_ratio),
            "description": description,
            "measurement_budget_rad": budget,
            "within_measurement_budget": bool(budget is not None and amplitude < budget),
        }
    )
    return out
