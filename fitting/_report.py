"""The diagnosis report: one self-contained HTML page with its figures.

:func:`write_report` writes ``report.html`` and the figures as PNG files into a folder the
caller has made; the page embeds the same PNGs as base64 so it stands alone. The plotting
functions are separate and take ``ax=None``: they draw on the axes given, or on a new
:class:`matplotlib.figure.Figure` (Agg canvas, no pyplot, no change to global state).

Angles are radians inside; the figures show degrees, and the C(delta) curves use the rig's
``polynomial_angle`` unit for delta, as the ``*2`` coefficients do.
"""

import base64
import html
import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import signal

from fitting._diagnose import modal_frequencies
from fitting._rig import COEFFICIENT_NAMES
from fitting._units import from_rad

REPORT_NAME = "report.html"
CHANNELS = ("alpha", "beta")
_SYMBOL = {"alpha": r"$\alpha$", "beta": r"$\beta$"}

# C(delta) = C0 + C2 delta^2: the four coefficient pairs of docs/contracts.md and their labels.
CURVES = {
    "Cma": ("Cma0", "Cma2", r"$C_{m\alpha}$"),
    "Cmq": ("Cmq0", "Cmq2", r"$C_{mq} + C_{m\dot\alpha}$"),
    "Cnb": ("Cnb0", "Cnb2", r"$C_{n\beta}$"),
    "Cnr": ("Cnr0", "Cnr2", r"$C_{nr} - C_{n\dot\beta}$"),
}

_MEASURED = {"color": "0.2", "marker": ".", "markersize": 2.0, "linestyle": "none", "zorder": 3}
_BASELINE = {"color": "tab:orange", "linewidth": 1.3}
_EXTENDED = {"color": "tab:blue", "linewidth": 1.1}
DPI = 100


# ---------------------------------------------------------------- data from the fits


def _measured(result, record):
    """Measured (alpha, beta) of one record of a fit [rad], (N, 2), NaN where missing."""
    return result.predicted[record] + result.residuals[record]


def _shows(extended, baseline):
    """Whether ``extended`` is a different model from ``baseline`` worth drawing."""
    return extended is not None and extended is not baseline and bool(extended.effects)


def _model_label(result):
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
        Frequencies without the zero bin.
    pxx : ndarray [rad^2/Hz]
    """
    filled = _filled(t, v)
    if filled is None:
        return np.array([]), np.array([])
    dt = float(np.median(np.diff(t)))
    f, pxx = signal.periodogram(filled - filled.mean(), fs=1.0 / dt, window="hann")
    return f[1:], pxx[1:]


def max_delta(result):
    """Largest total angle delta = sqrt(alpha^2 + beta^2) measured in any record [rad]."""
    peaks = []
    for r in range(len(result.times)):
        m = _measured(result, r)
        if np.any(np.isfinite(m)):
            peaks.append(np.nanmax(np.hypot(m[:, 0], m[:, 1])))
    return float(max(peaks)) if peaks else float("nan")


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
    value, std : ndarray like ``delta``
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


# ---------------------------------------------------------------- plotting functions


def plot_time_history(baseline, extended=None, *, record=0, channel=0, ax=None):
    """Measured angle of one channel with the baseline (and extended) fit.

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
    ax : matplotlib Axes, optional

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = _new_axes(ax, (8, 3))
    t = baseline.times[record]
    ax.plot(t, from_rad(_measured(baseline, record)[:, channel], "deg"), label="measured",
            **_MEASURED)  # fmt: skip
    if baseline:  # a failed fit's last iterate is no fit: draw the data alone
        ax.plot(t, from_rad(baseline.predicted[record][:, channel], "deg"), label="baseline fit",
                **_BASELINE)  # fmt: skip
    if _shows(extended, baseline):
        ax.plot(t, from_rad(extended.predicted[record][:, channel], "deg"),
                label=_model_label(extended), **_EXTENDED)  # fmt: skip
    name = CHANNELS[channel]
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{_SYMBOL[name]} [deg]")
    ax.axhline(0.0, color="0.8", linewidth=0.6, zorder=0)
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_residuals(baseline, extended=None, *, record=0, channel=0, ax=None):
    """Residuals (measured minus predicted) of one channel against time [deg].

    Parameters as :func:`plot_time_history`.
    """
    ax = _new_axes(ax, (6, 3))
    t = baseline.times[record]
    rb = from_rad(baseline.residuals[record][:, channel], "deg")
    ax.plot(t, rb, label="baseline", **_BASELINE)
    if _shows(extended, baseline):
        ax.plot(t, from_rad(extended.residuals[record][:, channel], "deg"),
                label=_model_label(extended), **_EXTENDED)  # fmt: skip
    ax.axhline(0.0, color="0.5", linewidth=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{_SYMBOL[CHANNELS[channel]]} residual [deg]")
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_residual_spectrum(baseline, extended=None, *, record=0, channel=0, fmax=None, ax=None):
    """Periodogram of the residuals of one channel, the modal frequencies marked.

    The pitch and yaw natural frequencies (from the baseline's K3 and K8,
    :func:`fitting._diagnose.modal_frequencies`) are drawn as vertical lines: structure the
    equations miss often sits at a modal frequency or a multiple of one.

    Parameters
    ----------
    baseline, extended, record, channel, ax
        As :func:`plot_time_history`.
    fmax : float, optional
        Upper frequency limit [Hz]; default max(10 Hz, 4 x the faster mode), within Nyquist.
    """
    ax = _new_axes(ax, (6, 3))
    t = baseline.times[record]
    modal = modal_frequencies(baseline)
    finite = [v for v in modal.values() if np.isfinite(v)]
    if fmax is None:
        fmax = max(10.0, 4.0 * max(finite, default=0.0))
    series = [(baseline, "baseline", _BASELINE)]
    if _shows(extended, baseline):
        series.append((extended, _model_label(extended), _EXTENDED))
    shown = []
    for result, label, style in series:
        f, p = residual_spectrum(t, result.residuals[record][:, channel])
        keep = f <= fmax
        if np.any(keep):
            fmax = min(fmax, float(f[-1]))
            p = from_rad(from_rad(p[keep], "deg"), "deg")
            ax.plot(f[keep], p, label=label, **style)
            shown.append(p[p > 0])
    ax.set_yscale("log")
    if shown:
        # the plot is about peaks: four decades below the highest is enough, and a narrow
        # range keeps the log axis cheap to lay out
        top = max(float(np.max(v)) for v in shown if len(v))
        bottom = min(float(np.min(v)) for v in shown if len(v))
        ax.set_ylim(max(bottom, top * 1e-4), top * 2.0)
    for (axis, fm), style in zip(modal.items(), ("--", ":"), strict=True):
        if np.isfinite(fm):
            ax.axvline(fm, color="0.3", linestyle=style, linewidth=0.9,
                       label=f"{axis} {fm:.2f} Hz")  # fmt: skip
    ax.set_xlim(0.0, fmax)
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel(f"{_SYMBOL[CHANNELS[channel]]} residual PSD [deg²/Hz]")
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_lissajous(baseline, extended=None, *, record=0, ax=None):
    """The alpha-beta path of one record: measured and fitted.

    Parameters as :func:`plot_time_history` (without ``channel``).
    """
    ax = _new_axes(ax, (5, 5))
    m = from_rad(_measured(baseline, record), "deg")
    ax.plot(m[:, 1], m[:, 0], label="measured", **_MEASURED)
    best = extended if _shows(extended, baseline) else baseline
    if best:
        y = from_rad(best.predicted[record], "deg")
        style = _EXTENDED if best is not baseline else _BASELINE
        ax.plot(y[:, 1], y[:, 0], label=_model_label(best) + " fit", **{**style, "linewidth": 0.8})
    ax.set_xlabel(r"$\beta$ [deg]")
    ax.set_ylabel(r"$\alpha$ [deg]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    return ax


def plot_coefficient_curve(baseline, extended=None, *, name="Cma", delta_max=None, ax=None):
    """C(delta) = C0 + C2 delta^2 of one coefficient pair with its +-2 sigma band.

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
    if _shows(extended, baseline):
        fits.append((extended, _EXTENDED))
    for result, style in fits:
        value, std = coefficient_curve(result, name, delta)
        ax.plot(delta, value, label=_model_label(result), **style)
        if np.all(np.isfinite(std)):
            ax.fill_between(delta, value - 2 * std, value + 2 * std, color=style["color"],
                            alpha=0.2, linewidth=0)  # fmt: skip
    ax.set_xlabel(rf"$\delta$ [{unit}]")
    ax.set_ylabel(CURVES[name][2])
    ax.set_xlim(0.0, delta[-1] if delta[-1] > 0 else 1.0)
    ax.legend(loc="best", fontsize="small", frameon=False)
    return ax


# ---------------------------------------------------------------- figures of the report


def _figure(figsize, rows, cols):
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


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


def history_figure(baseline, extended=None, record=0):
    """Both channels' time histories of one record (a Figure)."""
    fig, axes = _figure((9, 5.2), 2, 1)
    for c in range(2):
        plot_time_history(baseline, extended, record=record, channel=c, ax=axes[c, 0])
    _figure_legend(fig, axes)
    fig.suptitle(f"Time histories: {baseline.record_names[record]}")
    return fig


def residual_figure(baseline, extended=None, record=0):
    """Residuals and their spectra, both channels of one record (a Figure)."""
    fig, axes = _figure((10, 6.4), 2, 2)
    for c in range(2):
        plot_residuals(baseline, extended, record=record, channel=c, ax=axes[c, 0])
        plot_residual_spectrum(baseline, extended, record=record, channel=c, ax=axes[c, 1])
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


def _png(fig):
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


# ---------------------------------------------------------------- HTML

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1050px; margin: 2em auto; color: #222;
       line-height: 1.4; padding: 0 1em; }
.verdict { font-size: 1.35em; font-weight: 600; border-left: 6px solid #1f77b4;
           background: #eef4fa; padding: 0.7em 1em; }
.verdict.none { border-color: #888; background: #f2f2f2; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.92em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.25em 0.7em; text-align: right; }
th { background: #f5f5f5; } td.l, th.l { text-align: left; }
tr.selected td { font-weight: 600; background: #eef4fa; }
tr.screened td { color: #888; }
td.moved { font-weight: 600; color: #b3541e; }
img { max-width: 100%; } figure { margin: 1em 0; }
figcaption { color: #555; font-size: 0.9em; }
.meta, .note { color: #444; }
"""


def _esc(value):
    return html.escape(str(value))


def _fmt(value, spec=".4g"):
    if value is None:
        return "–"
    value = float(value)
    if not np.isfinite(value):
        return "–"
    return format(value, spec)


def _p(value):
    if value is None:
        return "–"
    # chi-square tail probabilities underflow to 0 below ~1e-300
    return "&lt; 1e-300" if value == 0 else _fmt(value, ".2g")


def _table(header, rows, left=1, row_classes=None):
    """An HTML table; the first ``left`` columns are left-aligned; cells are HTML already."""
    out = ["<table>", "<tr>"]
    out += [
        f'<th class="l">{h}</th>' if i < left else f"<th>{h}</th>" for i, h in enumerate(header)
    ]
    out.append("</tr>")
    for k, row in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        out.append(f"<tr{cls}>")
        for i, cell in enumerate(row):
            if isinstance(cell, tuple):  # (html, css class)
                cell, extra = cell
            else:
                extra = ""
            classes = " ".join(c for c in ("l" if i < left else "", extra) if c)
            out.append(f'<td class="{classes}">{cell}</td>' if classes else f"<td>{cell}</td>")
        out.append("</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(data, alt, caption):
    encoded = base64.b64encode(data).decode("ascii")
    return (
        f'<figure><img src="data:image/png;base64,{encoded}" alt="{_esc(alt)}">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def _gain_table(gain, named):
    """Baseline against the extended model; the baseline alone when no effect was named."""
    deg = lambda v: None if v is None else float(from_rad(v, "deg"))  # noqa: E731
    holdout = f"hold-out RMS, last {_fmt(100 * gain.get('holdout_fraction', 0), '.0f')} % [deg]"
    if not named:
        rows = [["SRSQ [rad²]", _fmt(gain.get("srsq_baseline"))],
                ["BIC", _fmt(gain.get("bic_baseline"), ".1f")],
                [holdout, _fmt(deg(gain.get("holdout_rms_baseline_rad")))]]  # fmt: skip
        return _table(["", "baseline"], rows)
    rows = [
        ["SRSQ [rad²]", _fmt(gain.get("srsq_baseline")), _fmt(gain.get("srsq_extended")),
         f"{_fmt(gain.get('srsq_reduction_pct'), '.1f')} % less"],
        ["BIC", _fmt(gain.get("bic_baseline"), ".1f"), _fmt(gain.get("bic_extended"), ".1f"),
         f"ΔBIC {_fmt(gain.get('delta_bic'), '.1f')}"],
        [holdout, _fmt(deg(gain.get("holdout_rms_baseline_rad"))),
         _fmt(deg(gain.get("holdout_rms_extended_rad"))), ""],
    ]  # fmt: skip
    return _table(["", "baseline", "extended", "change"], rows)


def _readings_table(readings):
    rows = [
        [_esc(n), _esc(r["label"]), f"{_fmt(r['value'])} ± {_fmt(r['std'], '.2g')}",
         _esc(r["unit"])]
        for n, r in readings.items()
    ]  # fmt: skip
    return _table(["parameter", "reading", "value", "unit"], rows, left=2)


def _candidate_table(candidates):
    rows, classes = [], []
    for c in candidates:
        if c.get("screened_out"):
            status, cls = "screened out by its score (not fitted)", "screened"
            cells = ["–"] * 4
        elif not c.get("converged"):
            status, cls = f"fit failed: {_esc(c.get('message', ''))}", ""
            cells = ["–"] * 4
        else:
            status = "selected" if c["selected"] else "not selected"
            cls = "selected" if c["selected"] else ""
            cells = [_fmt(c["lr"], ".1f"), _fmt(c["lr_colour_corrected"], ".1f"),
                     _p(c["p_corrected"]), _fmt(c["delta_bic"], ".1f")]  # fmt: skip
        rows.append([str(c["round"]), _esc(c["effect"]), _fmt(c.get("score"), ".1f"), *cells,
                     status])  # fmt: skip
        classes.append(cls)
    header = ["round", "effect", "score", "LR", "LR / κ", "p (Bonferroni)", "ΔBIC", "status"]
    return _table(header, rows, left=2, row_classes=classes)


def _coefficient_table(baseline, extended, shifts):
    """Coefficients +- sigma; with effects named, the extended fit's and the shifts too."""
    unit = baseline.rig.polynomial_angle
    named = _shows(extended, baseline)
    rows = []
    for c in COEFFICIENT_NAMES:
        b, bs = baseline.coefficients_values[c], baseline.coefficients_std[c]
        row = [c, f"per {unit}²" if c.endswith("2") else "", f"{_fmt(b)} ± {_fmt(bs, '.2g')}"]
        if named:
            e, es = extended.coefficients_values[c], extended.coefficients_std[c]
            s = shifts.get(c, {}).get("sigmas")
            moved = "moved" if s is not None and abs(s) >= 2 else ""
            row += [f"{_fmt(e)} ± {_fmt(es, '.2g')}", (_fmt(e - b), moved),
                    (f"{_fmt(s, '+.1f')} σ", moved)]  # fmt: skip
        rows.append(row)
    header = ["coefficient", "unit", "baseline"]
    if named:
        header += ["extended", "shift", "shift / σ (extended)"]
    return _table(header, rows, left=2)


def _remaining_note(remaining):
    p = _fmt(remaining.get("whiteness_p"), ".2g")
    if remaining.get("white", True):
        return (
            f'<p class="note">The residuals of the final model are white (portmanteau '
            f"p = {p}, Bonferroni over channels): no structure is left that the tests can "
            "see.</p>"
        )
    peak = remaining.get("peak_hz")
    where = f", strongest at {_fmt(peak, '.2f')} Hz" if peak else ""
    return (
        f'<p class="note">The residuals of the final model are <b>not white</b> (portmanteau '
        f"p = {p}){where}: structure remains that no effect of the vocabulary explains.</p>"
    )


def _residual_tests_html(tests):
    parts = []
    white = tests.get("whiteness", {})
    if white.get("tests"):
        verdict = "white" if white["white"] else "coloured"
        parts.append(
            f"<p>Whiteness (Ljung-Box, {white['tests'][0]['lags']} lags): the baseline "
            f"residuals are <b>{verdict}</b> (combined p = {_p(white['p_value'])}).</p>"
        )
        rows = [[_esc(r["record"]), r["channel"], _fmt(r["ljung_box_q"], ".1f"),
                 _p(r["p_value"]), str(r["outside_band"])] for r in white["tests"]]  # fmt: skip
        parts.append(_table(["record", "channel", "Q", "p", "lags outside 95 % band"], rows, 2))
    peaks = tests.get("spectrum", {}).get("peaks", [])
    if peaks:
        parts.append("<p>Dominant residual frequency per channel:</p>")
        rows = [[_esc(r["record"]), r["channel"], _fmt(r["peak_hz"], ".2f"),
                 _fmt(r["peak_over_median"], ".1f"), _esc(r["relation"] or "–")]
                for r in peaks]  # fmt: skip
        parts.append(_table(["record", "channel", "peak [Hz]", "peak / median", "at"], rows, 2))
    decay = tests.get("decay_envelope", {})
    rows = []
    for name, channels in decay.items():
        for channel, d in (channels or {}).items():
            if d:
                rows.append([_esc(name), channel, d["shape"], _fmt(d["decay_rate_per_s"], ".3g")])
    if rows:
        parts.append("<p>Decay envelope (linear suggests dry friction, exponential viscous "
                     "damping):</p>")  # fmt: skip
        parts.append(_table(["record", "channel", "shape", "exp. decay rate [1/s]"], rows, 2))
    xc = tests.get("cross_correlation", {})
    if xc:
        ranked = sorted(xc.items(), key=lambda kv: -abs(kv[1]))
        rows = [[_esc(n), _fmt(v, "+.3f")] for n, v in ranked]
        parts.append("<p>Correlation of the baseline residuals with each candidate's signal:</p>")
        parts.append(_table(["effect", "correlation"], rows))
    return "\n".join(parts)


def _has_curves(result):
    return any(np.any(np.isfinite(y + v)) for y, v in zip(result.predicted, result.residuals,
                                                          strict=True))  # fmt: skip


def write_report(diagnosis, directory):
    """Write the diagnosis report: ``report.html`` and its figures as PNG files.

    Parameters
    ----------
    diagnosis : Diagnosis
        From :func:`fitting.diagnose`.
    directory : path-like
        An existing folder (the caller makes it, e.g. atomically); files in it with the
        names written here are replaced.

    Returns
    -------
    Path
        The report.html written.

    Notes
    -----
    Figures: ``history_<i>.png``, ``residuals_<i>.png`` and ``lissajous_<i>.png`` for each
    record i = 1, 2, ... and ``coefficients.png``. An unjudged diagnosis gets its statement
    and the baseline time histories only (no figure at all when the baseline produced no
    prediction).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: report folder does not exist; create it first")
    d = diagnosis
    base, ext = d.baseline, d.extended
    figures = []  # (file name, png bytes, alt, caption)

    def add(fig, filename, alt, caption):
        figures.append((filename, _png(fig), alt, caption))

    n_records = len(base.times) if base is not None else 0
    drawable = base is not None and _has_curves(base)
    for r in range(n_records if drawable else 0):
        name = _esc(base.record_names[r])
        extended = ext if d.judged else None
        add(history_figure(base, extended, r), f"history_{r + 1}.png",
            f"time histories of {base.record_names[r]}",
            f"Record {name}: measured angles (dots)"
            + (", baseline fit" if base else "; the baseline fit failed, so no prediction is "
               "drawn")
            + (f" and {_esc(_model_label(ext))} fit" if d.judged and _shows(ext, base) else "")
            + ".")  # fmt: skip
        if d.judged:
            add(
                residual_figure(base, ext, r),
                f"residuals_{r + 1}.png",
                f"residuals of {base.record_names[r]}",
                f"Record {name}: residuals and their periodograms; dashed and dotted lines "
                "mark the pitch and yaw natural frequencies of the baseline fit.",
            )
            add(lissajous_figure(base, ext, r), f"lissajous_{r + 1}.png",
                f"alpha-beta path of {base.record_names[r]}",
                f"Record {name}: the α-β Lissajous pattern, measured and fitted.")  # fmt: skip
    if d.judged:
        unit = base.rig.polynomial_angle
        add(coefficient_figure(base, ext), "coefficients.png", "C(delta) curves",
            f"C(δ) = C0 + C2 δ² over the measured range of δ ({unit}), with ±2σ bands from "
            "each fit's coefficient covariance.")  # fmt: skip
    for filename, data, _, _ in figures:
        (directory / filename).write_bytes(data)
    imgs = {filename: _img(data, alt, caption) for filename, data, alt, caption in figures}

    def section(prefix):
        return "\n".join(v for k, v in imgs.items() if k.startswith(prefix))

    body = [f'<p class="verdict{"" if d.judged else " none"}">{_esc(d.summary)}</p>']
    if base is not None:
        names = ", ".join(_esc(n) for n in base.record_names)
        rig = base.rig
        body.append(
            f'<p class="meta">{n_records} record(s) ({names}), {base.n_samples} samples; '
            f"dynamic pressure {_fmt(rig.dynamic_pressure)} "
            f"{'lbf/ft²' if rig.system == 'imperial' else 'Pa'}; δ in the *2 coefficients "
            f"in {rig.polynomial_angle}; the diagnosis took {_fmt(d.seconds, '.2f')} s.</p>"
        )
    if not d.judged:
        if imgs:
            body.append("<h2>Baseline fit</h2>" if base else "<h2>Measured angles</h2>")
            body.append(section("history_"))
        else:
            body.append('<p class="note">The baseline fit left nothing to plot.</p>')
    else:
        body.append("<h2>Gain</h2>")
        body.append(_gain_table(d.gain, bool(d.effects)))
        if d.readings:
            body.append("<h2>Readings of the named effects</h2>")
            body.append(_readings_table(d.readings))
        body.append("<h2>Time histories</h2>")
        body.append(section("history_"))
        body.append("<h2>Residuals and their spectrum</h2>")
        body.append(section("residuals_"))
        body.append("<h2>Candidates</h2>")
        body.append(
            '<p class="note">Forward stepwise selection. <i>score</i>: score statistic that '
            "screens candidates; <i>LR</i>: likelihood-ratio statistic; <i>LR / κ</i>: "
            "corrected for coloured residuals; <i>p</i>: chi-square p-value of LR / κ, "
            "Bonferroni-corrected over the round; <i>ΔBIC</i>: candidate minus current "
            "model.</p>"
        )
        body.append(_candidate_table(d.candidates))
        body.append("<h2>Stability coefficients</h2>")
        body.append(
            '<p class="note">Baseline against the extended model; a shift of 2σ or more is '
            "marked.</p>"
            if d.effects
            else '<p class="note">No effect named: the baseline is the final model.</p>'
        )
        body.append(_coefficient_table(base, ext, d.shifts))
        body.append(section("coefficients"))
        body.append("<h2>Lissajous pattern</h2>")
        body.append(section("lissajous_"))
        body.append("<h2>Remaining structure</h2>")
        body.append(_remaining_note(d.remaining))
        body.append("<h2>Residual tests of the baseline fit</h2>")
        body.append(_residual_tests_html(d.residual_tests))
    page = (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        "<title>stabfit diagnosis</title>\n"
        f"<style>{_CSS}</style>\n</head>\n<body>\n<h1>stabfit diagnosis</h1>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )
    path = directory / REPORT_NAME
    path.write_text(page, encoding="utf-8")
    return path
