"""The plots of a fit and of a diagnosis, each on the axes given (``ax=None``) or its own.

Every ``plot_*`` function draws on the matplotlib Axes it is given, or on a new
:class:`matplotlib.figure.Figure` with an Agg canvas (pyplot is never imported and no global
matplotlib state changes), and returns the axes. The ``*_figure`` functions assemble the
report's figures from them.

Angles are radians inside; the plots show degrees, and the C(delta) curves use the rig's
``polynomial_angle`` unit for delta, as the ``*2`` coefficients do.
"""

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from fitting._residual_tests import modal_frequencies, periodogram
from fitting._rig import COEFFICIENT_NAMES
from fitting._tables import correlated_pairs, max_delta
from fitting._units import from_rad

CHANNELS = ("alpha", "beta")
_SYMBOL = {"alpha": r"$\alpha$", "beta": r"$\beta$"}

# C(delta) = C0 + C2 delta^2: the four coefficient pairs (docs/contracts.md) and their labels.
CURVES = {
    "Cma": ("Cma0", "Cma2", r"$C_{m\alpha}$"),
    "Cmq": ("Cmq0", "Cmq2", r"$C_{mq} + C_{m\dot\alpha}$"),
    "Cnb": ("Cnb0", "Cnb2", r"$C_{n\beta}$"),
    "Cnr": ("Cnr0", "Cnr2", r"$C_{nr} - C_{n\dot\beta}$"),
}

# Measured samples as light markers under the model lines: at 250 frames/s dark dots would
# hide the lines (and the difference between two fits) completely.
_MEASURED = {"color": "0.45", "marker": "o", "markersize": 2.4, "markeredgewidth": 0,
             "alpha": 0.35, "linestyle": "none", "zorder": 1}  # fmt: skip
_BASELINE = {"color": "tab:orange", "linewidth": 1.5, "linestyle": "--", "zorder": 3}
_EXTENDED = {"color": "tab:blue", "linewidth": 1.2, "zorder": 4}
# The periodogram of white noise is exponentially distributed about its level: 95 % of the
# bins lie between -ln(0.975) and -ln(0.025) times the level, and the median is ln 2 of it.
_FLOOR_BAND = (-np.log(0.975), -np.log(0.025))
DPI = 100


# ---------------------------------------------------------------- data from the fits


def measured(result, record):
    """Measured (alpha, beta) of one record of a fit [rad], (N, 2), NaN where missing."""
    return result.predicted[record] + result.residuals[record]


def shows(extended, baseline):
    """Whether ``extended`` is a different model from ``baseline`` worth drawing."""
    return extended is not None and extended is not baseline and bool(extended.effects)


def model_label(result):
    """'baseline' or 'baseline + <effects>'."""
    if not result.effects:
        return "baseline"
    return "baseline + " + " + ".join(e.replace("_", " ") for e in result.effects)


def _new_axes(ax, figsize):
    if ax is not None:
        return ax
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def _filled(t, v):
    """A series with its missing samples interpolated (for a spectrum), or None."""
    ok = np.isfinite(v)
    if ok.sum() < 8:
        return None
    return np.interp(t, t[ok], v[ok])


def residual_spectrum(t, v):
    """Periodogram of a residual series (Hann window, missing samples interpolated).

    Parameters
    ----------
    t : ndarray of shape (N,) [s]
    v : ndarray of shape (N,) [rad], NaN where missing

    Returns
    -------
    f : ndarray [Hz]
        Frequencies from the first non-zero bin to Nyquist.
    pxx : ndarray [rad^2/Hz]
    """
    filled = _filled(t, v)
    if filled is None:
        return np.array([]), np.array([])
    dt = float(np.median(np.diff(t)))
    f, pxx = periodogram(filled, 1.0 / dt)  # (its mean removed there)
    return f[1:], pxx[1:]


def noise_floor(pxx):
    """Level of a white-noise periodogram from its bins, and its 95 % band [unit of pxx].

    The median of exponentially distributed bins is ln 2 times their mean, so a few peaks do
    not lift the estimate.

    Returns
    -------
    level, low, high : float
    """
    level = float(np.median(pxx) / np.log(2.0))
    return level, level * _FLOOR_BAND[0], level * _FLOOR_BAND[1]


def coefficient_curve(result, name, delta):
    """C(delta) = C0 + C2 delta^2 and its standard deviation from the coefficient covariance.

    Parameters
    ----------
    result : FitResult
    name : {"Cma", "Cmq", "Cnb", "Cnr"}
    delta : ndarray [rig.polynomial_angle]
        Total angle in the unit of the ``*2`` coefficients.

    Returns
    -------
    value, std : ndarray like ``delta`` [1/rad]
        ``std`` is NaN when the fit has no covariance.
    """
    c0, c2, _ = CURVES[name]
    d2 = np.asarray(delta, dtype=float) ** 2
    value = result.coefficients_values[c0] + result.coefficients_values[c2] * d2
    cov = result.coefficients_covariance
    if cov is None:
        return value, np.full_like(value, np.nan)
    i, j = COEFFICIENT_NAMES.index(c0), COEFFICIENT_NAMES.index(c2)
    var = cov[i, i] + 2.0 * d2 * cov[i, j] + d2**2 * cov[j, j]
    return value, np.sqrt(np.maximum(var, 0.0))


def last_cycles(baseline, record=0, cycles=2.0):
    """The time window [s] of the last ``cycles`` periods of the slower mode of a record."""
    t = baseline.times[record]
    finite = [f for f in modal_frequencies(baseline).values() if np.isfinite(f) and f > 0]
    span = cycles / min(finite) if finite else 0.25 * (t[-1] - t[0])
    return max(float(t[0]), float(t[-1]) - span), float(t[-1])


# ---------------------------------------------------------------- plotting functions


def plot_time_history(baseline, extended=None, *, record=0, channel=0, window=None, ax=None):
    """Measured angle of one channel (light markers) with the model lines on top [deg].

    Parameters
    ----------
    baseline : FitResult
        Supplies the measured angles (predicted + residuals) and the baseline prediction.
    extended : FitResult, optional
        A fit of the same records with effects added; not drawn when it is ``baseline``.
    record : int
        Index of the record in the fits.
    channel : {0, 1}
        0 for alpha, 1 for beta.
    window : (float, float), optional
        Time range to show [s] (a zoom); default the whole record.
    ax : matplotlib Axes, optional

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = _new_axes(ax, (8, 3))
    t = baseline.times[record]
    keep = slice(None) if window is None else (t >= window[0]) & (t <= window[1])
    ax.plot(t[keep], from_rad(measured(baseline, record)[keep, channel], "deg"),
            label="measured", **_MEASURED)  # fmt: skip
    if baseline:  # a failed fit's last iterate is no fit: draw the data alone
        ax.plot(t[keep], from_rad(baseline.predicted[record][keep, channel], "deg"),
                label="baseline fit", **_BASELINE)  # fmt: skip
    if shows(extended, baseline):
        ax.plot(t[keep], from_rad(extended.predicted[record][keep, channel], "deg"),
                label=model_label(extended) + " fit", **_EXTENDED)  # fmt: skip
    name = CHANNELS[channel]
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{_SYMBOL[name]} [deg]")
    ax.axhline(0.0, color="0.85", linewidth=0.6, zorder=0)
    if window is not None:
        ax.set_xlim(*window)
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_residuals(result, *, record=0, channel=0, label=None, ax=None):
    """Residuals (measured minus predicted) of one model and channel against time [deg].

    Each model gets its own axes and scale: the final model's residual, often a hundredth
    of the baseline's, would be a flat line on the baseline's scale. The grey band is
    +-2 sigma of the noise level the fit estimated for the channel.

    Parameters
    ----------
    result : FitResult
    record, channel : int
        As :func:`plot_time_history`.
    label : str, optional
        The model's name in the legend (default from its effects).
    ax : matplotlib Axes, optional
    """
    ax = _new_axes(ax, (6, 3))
    t = result.times[record]
    res = from_rad(result.residuals[record][:, channel], "deg")
    style = _EXTENDED if result.effects else _BASELINE
    rms = float(np.sqrt(np.nanmean(res**2))) if np.any(np.isfinite(res)) else float("nan")
    ax.plot(t, res, label=label or model_label(result),
            **{**style, "linestyle": "-", "linewidth": 0.8})  # fmt: skip
    ax.text(0.01, 0.97, f"RMS {rms:.2g} deg", transform=ax.transAxes, va="top",
            fontsize="small", color=style["color"])  # fmt: skip
    noise = float(from_rad(result.noise_std[channel], "deg"))
    if np.isfinite(noise):
        ax.axhspan(-2 * noise, 2 * noise, color="0.88", zorder=0, label="±2σ noise")
    ax.axhline(0.0, color="0.5", linewidth=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{_SYMBOL[CHANNELS[channel]]} residual [deg]")
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_residual_spectrum(baseline, extended=None, *, record=0, channel=0, peaks=(), fmax=None,
                           ax=None):  # fmt: skip
    """Periodograms of the residuals of one channel up to Nyquist, with a noise-floor band.

    The pitch and yaw natural frequencies (from the baseline's K3 and K8,
    :func:`fitting._residual_tests.modal_frequencies`) are vertical lines; ``peaks`` (the
    frequencies the residual tests reported) are marked with triangles; the grey band is the
    95 % range of a white-noise periodogram at the level of the final model's residuals.

    Parameters
    ----------
    baseline, extended, record, channel, ax
        As :func:`plot_time_history`.
    peaks : sequence of float
        Frequencies to mark [Hz].
    fmax : float, optional
        Upper frequency limit [Hz]; default the Nyquist frequency.
    """
    ax = _new_axes(ax, (6, 3))
    t = baseline.times[record]
    modal = modal_frequencies(baseline)
    series = [(baseline, "baseline", _BASELINE)]
    if shows(extended, baseline):
        series.append((extended, model_label(extended), _EXTENDED))
    shown = []
    for result, label, style in series:
        f, p = residual_spectrum(t, result.residuals[record][:, channel])
        if len(f) == 0:
            continue
        p = from_rad(from_rad(p, "deg"), "deg")
        ax.plot(f, p, label=label, **{**style, "linestyle": "-", "linewidth": 0.7})
        shown.append((f, p))
    ax.set_xscale("log")
    ax.set_yscale("log")
    # minor ticks of a log axis are most of the figure's layout time and say little here
    ax.yaxis.set_minor_locator(NullLocator())
    if shown:
        f, p = shown[-1]
        highest = np.max([q for _, q in shown], axis=0)  # a peak is marked on the top curve
        level, low, high = noise_floor(p)
        ax.axhspan(low, high, color="0.88", zorder=0, label="white-noise 95 % band")
        ax.axhline(level, color="0.6", linewidth=0.7, zorder=0)
        top = max(float(np.max(q)) for _, q in shown)
        # peaks are what the plot is about: six decades below the highest is plenty, and a
        # bounded range keeps the log axis cheap to lay out
        ax.set_ylim(max(low * 0.3, top * 1e-6), top * 12.0)  # room for the peak marks
        fmax = float(f[-1]) if fmax is None else min(fmax, float(f[-1]))
        for k, hz in enumerate(sorted(set(peaks))):
            if not (f[0] <= hz <= fmax):
                continue
            i = int(np.argmin(np.abs(f - hz)))
            ax.plot(f[i], highest[i] * 1.8, marker="v", color="tab:red", markersize=6,
                    linestyle="none", zorder=5,
                    label="reported peak" if k == 0 else "_peak")  # fmt: skip
            # a label near Nyquist would run off the axes: it hangs to the left there
            ha = "right" if f[i] > 0.6 * fmax else "center"
            ax.annotate(f"{hz:.3g} Hz", (f[i], highest[i] * 2.6), ha=ha, fontsize="x-small",
                        color="tab:red")  # fmt: skip
        ax.set_xlim(f[0], fmax)
    for (axis, fm), style in zip(modal.items(), ("--", ":"), strict=True):
        if np.isfinite(fm):
            ax.axvline(fm, color="0.3", linestyle=style, linewidth=0.9,
                       label=f"{axis} mode {fm:.2f} Hz")  # fmt: skip
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel(f"{_SYMBOL[CHANNELS[channel]]} residual PSD [deg²/Hz]")
    ax.legend(loc="lower left", fontsize="x-small", frameon=False)
    return ax


def plot_lissajous(baseline, extended=None, *, record=0, ax=None):
    """The alpha-beta path of one record: measured and fitted [deg].

    Parameters as :func:`plot_time_history` (without ``channel``).
    """
    ax = _new_axes(ax, (5, 5))
    m = from_rad(measured(baseline, record), "deg")
    ax.plot(m[:, 1], m[:, 0], label="measured", **_MEASURED)
    best = extended if shows(extended, baseline) else baseline
    if best:
        y = from_rad(best.predicted[record], "deg")
        style = _EXTENDED if best is not baseline else _BASELINE
        ax.plot(y[:, 1], y[:, 0], label=model_label(best) + " fit",
                **{**style, "linewidth": 0.8, "linestyle": "-"})  # fmt: skip
    ax.set_xlabel(r"$\beta$ [deg]")
    ax.set_ylabel(r"$\alpha$ [deg]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_coefficient_curve(baseline, extended=None, *, name="Cma", delta_max=None, ax=None):
    """C(delta) = C0 + C2 delta^2 of one coefficient pair with its +-2 sigma band [1/rad].

    Parameters
    ----------
    baseline, extended : FitResult
        The band comes from each fit's coefficient covariance (C0, C2 and their covariance).
    name : {"Cma", "Cmq", "Cnb", "Cnr"}
        The pair: Cm_alpha, Cmq + Cm_alpha_dot, Cn_beta or Cnr - Cn_beta_dot.
    delta_max : float, optional
        Largest total angle [rad]; default the largest measured in the baseline's records.
    ax : matplotlib Axes, optional
    """
    ax = _new_axes(ax, (5, 3.5))
    unit = baseline.rig.polynomial_angle
    if delta_max is None:
        delta_max = max_delta(baseline)
    delta = np.linspace(0.0, float(from_rad(delta_max, unit)), 200)
    fits = [(baseline, _BASELINE)]
    if shows(extended, baseline):
        fits.append((extended, _EXTENDED))
    for result, style in fits:
        value, std = coefficient_curve(result, name, delta)
        ax.plot(delta, value, label=model_label(result), **style)
        if np.all(np.isfinite(std)):
            ax.fill_between(delta, value - 2 * std, value + 2 * std, color=style["color"],
                            alpha=0.2, linewidth=0)  # fmt: skip
    ax.set_xlabel(rf"$\delta$ [{unit}]")
    ax.set_ylabel(CURVES[name][2] + " [1/rad]")
    ax.set_xlim(0.0, delta[-1] if delta[-1] > 0 else 1.0)
    ax.legend(loc="best", fontsize="small", frameon=False)
    return ax


def strong_pairs(result, threshold=0.9):
    """Pairs of unknowns of a fit whose estimates correlate by more than ``threshold``.

    Returns
    -------
    list of (str, str, float)
        (name, name, rho), strongest first; empty without a correlation matrix.
    """
    return correlated_pairs(result.unknown_names, result.correlation, threshold)


def plot_correlation(result, *, threshold=0.9, ax=None):
    """Heat map of the correlation of every unknown; cells with |rho| > threshold annotated.

    Parameters
    ----------
    result : FitResult
    threshold : float
        |rho| above which the value is written in the cell.
    ax : matplotlib Axes, optional
    """
    names = result.unknown_names
    n = len(names)
    ax = _new_axes(ax, (0.26 * n + 3.8, 0.26 * n + 2.8))
    rho = result.correlation if result.correlation is not None else np.full((n, n), np.nan)
    image = ax.imshow(rho, cmap="RdBu_r", vmin=-1.0, vmax=1.0, interpolation="nearest")
    ax.figure.colorbar(image, ax=ax, shrink=0.8, label="ρ [–]")
    ax.set_xticks(range(n), names, rotation=90, fontsize="x-small")
    ax.set_yticks(range(n), names, fontsize="x-small")
    for i in range(n):
        for j in range(n):
            if i != j and np.isfinite(rho[i, j]) and abs(rho[i, j]) > threshold:
                ax.text(j, i, f"{rho[i, j]:.2f}", ha="center", va="center", fontsize=6,
                        color="white")  # fmt: skip
    ax.set_title(f"correlation of the estimates: {model_label(result)}", fontsize="small")
    return ax


# ---------------------------------------------------------------- figures of the report


def _figure(figsize, rows, cols, **kw):
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False, **kw)


def _figure_legend(fig, axes):
    """One legend under the figure instead of one per panel (they would hide the data)."""
    handles = {}
    for ax in axes.ravel():
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               ncols=min(len(handles), 4), frameon=False, fontsize="small")  # fmt: skip


def has_zoom(baseline, record=0):
    """Whether the last two cycles are a small enough part of the record to be worth a zoom."""
    t = baseline.times[record]
    t0, t1 = last_cycles(baseline, record)
    return (t1 - t0) < 0.6 * (t[-1] - t[0])


def history_figure(baseline, extended=None, record=0):
    """Both channels of one record: the whole record and a zoom on its last cycles.

    The zoom is left out when the last two cycles of the slower mode are most of the record.
    """
    zoom = has_zoom(baseline, record)
    fig, axes = _figure((11, 5.6), 2, 2, width_ratios=(2.2, 1)) if zoom else _figure((9, 5.2), 2, 1)
    window = last_cycles(baseline, record)
    for c in range(2):
        plot_time_history(baseline, extended, record=record, channel=c, ax=axes[c, 0])
        if zoom:
            plot_time_history(baseline, extended, record=record, channel=c, window=window,
                              ax=axes[c, 1])  # fmt: skip
            axes[c, 1].set_ylabel("")
    if zoom:
        axes[0, 1].set_title(f"zoom: last {window[1] - window[0]:.2f} s", fontsize="small")
    _figure_legend(fig, axes)
    fig.suptitle(f"Time histories: {baseline.record_names[record]}")
    return fig


def residual_figure(baseline, extended=None, record=0, peaks=None):
    """Residuals of baseline and final model (each on its own scale) and their spectra.

    ``peaks`` maps a channel index to the frequencies to mark [Hz].
    """
    final = extended if shows(extended, baseline) else None
    cols = 3 if final is not None else 2
    fig, axes = _figure((12 if final is not None else 10, 6.4), 2, cols)
    for c in range(2):
        plot_residuals(baseline, record=record, channel=c, label="baseline", ax=axes[c, 0])
        if final is not None:
            plot_residuals(final, record=record, channel=c, ax=axes[c, 1])
        plot_residual_spectrum(baseline, final, record=record, channel=c,
                               peaks=(peaks or {}).get(c, ()), ax=axes[c, -1])  # fmt: skip
    axes[0, 0].set_title("baseline residuals", fontsize="small")
    if final is not None:
        axes[0, 1].set_title("final-model residuals (own scale)", fontsize="small")
    axes[0, -1].set_title("residual spectra, to Nyquist", fontsize="small")
    _figure_legend(fig, axes)
    fig.suptitle(f"Residuals: {baseline.record_names[record]}")
    return fig


def lissajous_figure(baseline, extended=None, record=0):
    """The alpha-beta Lissajous plot of one record (a Figure)."""
    fig, axes = _figure((5.5, 5.5), 1, 1)
    plot_lissajous(baseline, extended, record=record, ax=axes[0, 0])
    fig.suptitle(f"Lissajous: {baseline.record_names[record]}")
    return fig


def coefficient_figure(baseline, extended=None):
    """The four C(delta) curves with their +-2 sigma bands (a Figure)."""
    fig, axes = _figure((9, 6.5), 2, 2)
    delta_max = max_delta(baseline)
    for ax, name in zip(axes.ravel(), CURVES, strict=True):
        plot_coefficient_curve(baseline, extended, name=name, delta_max=delta_max, ax=ax)
    _figure_legend(fig, axes)
    fig.suptitle(r"Stability coefficients against total angle $\delta$ (bands ±2σ)")
    return fig


def correlation_figure(result):
    """The correlation heat map of the final model's estimates (a Figure)."""
    n = len(result.unknown_names)
    size = min(0.26 * n + 2.8, 8.0)
    fig, axes = _figure((size + 1.0, size), 1, 1)
    plot_correlation(result, ax=axes[0, 0])
    return fig
