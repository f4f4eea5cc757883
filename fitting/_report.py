"""The diagnosis report: one self-contained HTML page with its figures.

:func:`write_report` writes ``report.html`` and the figures as PNG files into a folder the
caller has made; the page embeds the same PNGs as base64 so it stands alone. The plots are
in :mod:`fitting._plots` (each takes ``ax=None``); this module lays out the page: provenance,
verdict, the final model's estimates with their Cramér-Rao bounds, the size of each named
effect against the aerodynamic moment it competes with (computed in
:mod:`fitting._effect_sizes`), the figures, and the tests, from the HTML pieces of
:mod:`fitting._html`.
"""

from pathlib import Path

import numpy as np

from fitting._effect_sizes import effect_sizes
from fitting._html import CSS, esc, figure, fmt, p_sentence, p_text, png, section, table
from fitting._plots import (
    CHANNELS,
    CURVES,
    coefficient_curve,
    coefficient_figure,
    correlation_figure,
    has_zoom,
    history_figure,
    lissajous_figure,
    max_delta,
    model_label,
    plot_coefficient_curve,
    plot_correlation,
    plot_lissajous,
    plot_residual_spectrum,
    plot_residuals,
    plot_time_history,
    residual_figure,
    residual_spectrum,
    shows,
    strong_pairs,
)
from fitting._provenance import default_provenance
from fitting._rig import COEFFICIENT_NAMES
from fitting._tables import (
    STRONG_CORRELATION,
    coefficient_unit,
    format_estimate,
    parameter_units,
    sigma_percent,
    unit_text,
)
from fitting._units import from_rad

__all__ = [
    "CURVES",
    "REPORT_NAME",
    "SECTIONS",
    "coefficient_curve",
    "coefficient_figure",
    "effect_sizes",
    "format_estimate",
    "history_figure",
    "lissajous_figure",
    "max_delta",
    "plot_coefficient_curve",
    "plot_correlation",
    "plot_lissajous",
    "plot_residual_spectrum",
    "plot_residuals",
    "plot_time_history",
    "residual_figure",
    "residual_spectrum",
    "write_report",
]

REPORT_NAME = "report.html"
#: Section ids of a judged report, top to bottom (an unjudged one has the first three).
SECTIONS = (
    "provenance",
    "verdict",
    "effects",
    "final-model",
    "correlation",
    "time-histories",
    "residuals",
    "coefficients",
    "gain",
    "candidates",
    "lissajous",
    "remaining",
    "residual-tests",
)
# A shift of the baseline coefficients is marked only when it is both significant (2 sigma
# of the final estimate) and large enough to matter (1 % of the value): with sigmas of
# 0.001 %, a 0.035 % change is 50 sigma and still irrelevant to anyone using the number.
MOVED_SIGMAS = 2.0
MOVED_PERCENT = 1.0


def _physics(rig):
    """One rig's physical constants, in its units, for the provenance."""
    q_unit = "lbf/ft²" if rig.system == "imperial" else "Pa"
    length = rig.units["length"]
    return (
        f"Q = {fmt(rig.dynamic_pressure)} {q_unit}, u = {fmt(rig.speed)} {length}/s, "
        f"d = {fmt(rig.reference_length)} {length}, Iy = {fmt(rig.Iy)}, Iz = {fmt(rig.Iz)} "
        f"{rig.units['mass']}·{length}²; δ of the *2 coefficients in {rig.polynomial_angle}"
    )


def _provenance_html(diagnosis, about):
    base = diagnosis.baseline
    items = []
    if about.get("sources"):
        items.append(("source", "<br>".join(esc(s) for s in about["sources"])))
    rig_files = about.get("rig")
    if rig_files:
        # one file, or one per record (a campaign across tunnel conditions): listed, not
        # printed as a Python list
        listed = [rig_files] if isinstance(rig_files, str) else list(rig_files)
        items.append(("rig", "<br>".join(esc(str(r)) for r in listed)))
    if base is not None:
        items.append(("records", ", ".join(esc(n) for n in base.record_names)
                      + f" ({base.n_samples} samples)"))  # fmt: skip
        if base.record_scales is None:
            items.append(("rig physics", _physics(base.rig)))
        else:
            # each record's own condition; the coefficients are the first record's rig's
            for name, rig in zip(base.record_names, base.rigs, strict=True):
                items.append((f"rig physics of {esc(name)}", _physics(rig)))
            items.append(("coefficients", "refer to the first record's rig; each record's "
                          "own K and condition are in fit.json's records block"))  # fmt: skip
    flagged = about.get("flagged_frames")
    if flagged:
        items.append(("flagged frames", ", ".join(f"{esc(k)}: {int(v)}"
                                                  for k, v in flagged.items())
                      + " (frames without angles, left out of the fit)"))  # fmt: skip
    items.append(("created", esc(about.get("created_utc", "–")) + " (UTC)"))
    items.append(("stabfit", esc(about.get("stabfit_version", "–"))))
    items.append(("diagnosis time", f"{fmt(diagnosis.seconds, '.2f')} s"))
    rows = "\n".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in items)
    return f'<dl class="provenance">\n{rows}\n</dl>'


def _estimate_cells(value, std):
    v, s = format_estimate(value, std)
    return [v, s, sigma_percent(value, std)]


def _final_model_html(final, d):
    """SIDPAC-style tables of the final model: coefficients, parameters, ICs, statistics."""
    rig = final.rig
    unit = rig.polynomial_angle
    est = ["value", "Cramér-Rao 1σ", "1σ [% of value]"]
    parts = [
        f'<p class="note">Model: <b>{esc(model_label(final))}</b>. 1σ is the Cramér-Rao '
        f"bound corrected for coloured residuals (Morelli-Klein; the correction multiplied the "
        f"variances by κ = {fmt(final.colour_factor, '.3g')} on average, summing "
        f"{final.bandwidth} lags). Values are rounded to the digits their σ supports.</p>",
        '<div class="columns"><div>',
        "<h3>Aerodynamic coefficients</h3>",
    ]
    rows = [[c, *_estimate_cells(final.coefficients_values[c], final.coefficients_std[c]),
             coefficient_unit(c, unit)] for c in COEFFICIENT_NAMES]  # fmt: skip
    parts.append(table(["coefficient", *est, "unit"], rows))
    units = parameter_units()
    rows = [[esc(n), *_estimate_cells(v, s), esc(units.get(n, "–"))]
            for n, v, s in zip(final.names, final.values, final.std, strict=True)]  # fmt: skip
    parts.append("</div><div><h3>System parameters</h3>")
    parts.append(table(["parameter", *est, "unit"], rows))
    parts.append("</div></div>")
    parts.append("<h3>Initial conditions</h3>")
    rows = []
    for name, ic, ic_std in zip(final.record_names, final.initial_conditions,
                                final.initial_conditions_std, strict=True):  # fmt: skip
        cells = []
        for v, s in zip(ic, ic_std, strict=True):
            value, sigma = format_estimate(float(np.degrees(v)), float(np.degrees(s)))
            cells.append(f"{value} ± {sigma}")
        rows.append([esc(name), *cells])
    parts.append(table(["record", "α₀ [deg]", "α̇₀ [deg/s]", "β₀ [deg]", "β̇₀ [deg/s]"], rows))
    parts.append("<h3>Fit statistics</h3>")
    deg = np.degrees
    rows = [
        ["noise σ assumed by the weights [deg]", fmt(deg(final.noise_std[0]), ".3g"),
         fmt(deg(final.noise_std[1]), ".3g")],
        ["residual RMS [deg]", fmt(deg(final.residual_rms[0]), ".3g"),
         fmt(deg(final.residual_rms[1]), ".3g")],
    ]  # fmt: skip
    parts.append(table(["per channel [unit]", "α", "β"], rows))
    rows = [
        ["Gauss-Newton iterations [count]", str(final.iterations)],
        ["samples / measured values / unknowns [count]",
         f"{final.n_samples} / {final.n_observations} / {final.n_unknowns}"],
        ["SRSQ [rad²]", fmt(final.srsq)],
        ["BIC [–]", fmt(final.bic, ".1f")],
        ["colour factor κ [–]", fmt(final.colour_factor, ".3g")],
        ["estimation time [s]", fmt(final.seconds, ".3g")],
    ]  # fmt: skip
    parts.append(table(["quantity [unit]", "value"], rows))
    return "\n".join(parts)


def _correlation_html(final):
    pairs = strong_pairs(final, STRONG_CORRELATION)
    if not pairs:
        return (f'<p class="note">No pair of estimates correlates by more than '
                f"|ρ| = {STRONG_CORRELATION}.</p>")  # fmt: skip
    rows = [[esc(a), esc(b), (f"{r:+.3f}", "strong")] for a, b, r in pairs]
    return (
        f'<p class="note">{len(pairs)} pair(s) of estimates correlate by more than '
        f"|ρ| = {STRONG_CORRELATION}: the data cannot tell them apart well, and their σ are "
        "large for that reason (more releases at other amplitudes separate them).</p>"
        + table(["unknown", "unknown", "ρ [–]"], rows, left=2)
    )


def _effects_html(final, readings):
    """Readings of the named parameters and each effect's size against the aerodynamics."""
    units = parameter_units()
    rows = []
    for n, v, s in zip(final.names, final.values, final.std, strict=True):
        if "." not in n:
            continue
        value, sigma = format_estimate(v, s)
        r = readings.get(n)
        if r:
            rv, rs = format_estimate(r["value"], r["std"])
            reading = [esc(unit_text(r["label"])), f"{rv} ± {rs}", esc(unit_text(r["unit"]))]
        else:
            reading = ["–", "–", ""]
        times = (r or {}).get("times_threshold")
        above = f"{times:.3g}×" if times is not None and np.isfinite(times) else "–"
        rows.append([esc(n), f"{value} ± {sigma}", esc(units.get(n, "–")), *reading, above])
    parts = [
        "<h3>Fitted parameters and what they mean</h3>",
        table(
            [
                "parameter (fit.json)",
                "value ± 1σ",
                "unit",
                "physical reading",
                "reading ± 1σ",
                "reading unit",
                "size / detection threshold of these records [–]",
            ],
            rows,
            left=1,
        ),  # fmt: skip
    ]
    sizes = effect_sizes(final)
    if sizes:
        torque = esc(final.rig.units["torque"])
        rows = []
        for z in sizes:
            if "peak_angle_deg" in z:
                size = f"{fmt(z['peak_angle_deg'], '.3g')} deg of {z.get('angle_is', 'cross-talk')}"
                rows.append([esc(z["effect"]), z["axis"], size, esc(z["competes_with"]), "–",
                             fmt(z["share_pct"], ".3g")])  # fmt: skip
                continue
            rows.append([esc(z["effect"]), z["axis"], fmt(z["peak_torque"], ".3g"),
                         esc(z["competes_with"]), fmt(z["competing_peak_torque"], ".3g"),
                         fmt(z["share_pct"], ".3g")])  # fmt: skip
        parts.append("<h3>Size of each effect</h3>")
        parts.append(
            '<p class="note">Peak over the fitted motion of the moment the effect adds (its '
            "acceleration times the axis' moment of inertia), against the peak of the "
            "aerodynamic moment it competes with on the same axis.</p>"
        )
        header = ["effect", "axis", f"peak effect moment [{torque}]", "competes with",
                  f"peak of that moment [{torque}]", "share [%]"]  # fmt: skip
        parts.append(table(header, rows, left=2))
    return "\n".join(parts)


def _gain_table(gain, named):
    """Baseline against the extended model; the baseline alone when no effect was named."""
    deg = lambda v: None if v is None else float(from_rad(v, "deg"))  # noqa: E731
    holdout = f"hold-out RMS, last {fmt(100 * gain.get('holdout_fraction', 0), '.0f')} % [deg]"
    if not named:
        rows = [["SRSQ [rad²]", fmt(gain.get("srsq_baseline"))],
                ["BIC [–]", fmt(gain.get("bic_baseline"), ".1f")],
                [holdout, fmt(deg(gain.get("holdout_rms_baseline_rad")))]]  # fmt: skip
        return table(["quantity [unit]", "baseline"], rows)
    rows = [
        ["SRSQ [rad²]", fmt(gain.get("srsq_baseline")), fmt(gain.get("srsq_extended")),
         f"{fmt(gain.get('srsq_reduction_pct'), '.1f')} % less"],
        ["BIC [–]", fmt(gain.get("bic_baseline"), ".1f"), fmt(gain.get("bic_extended"), ".1f"),
         f"ΔBIC {fmt(gain.get('delta_bic'), '.1f')}"],
        [holdout, fmt(deg(gain.get("holdout_rms_baseline_rad"))),
         fmt(deg(gain.get("holdout_rms_extended_rad"))), ""],
    ]  # fmt: skip
    return table(["quantity [unit]", "baseline", "extended", "change"], rows)


def _candidate_table(candidates):
    """Fitted candidates in a table; those screened out by their score folded below it."""
    header = ["round", "effect", "score [–]", "LR [–]", "LR / κ [–]", "p, Bonferroni [–]",
              "ΔBIC [–]", "status"]  # fmt: skip
    rows, classes, screened = [], [], []
    for c in candidates:
        if c.get("screened_out"):
            screened.append([str(c["round"]), esc(c["effect"]), fmt(c.get("score"), ".1f")])
            continue
        if not c.get("converged"):
            status, cls = f"fit failed: {esc(c.get('message', ''))}", ""
            cells = ["–"] * 4
        else:
            status = "selected" if c["selected"] else "not selected"
            cls = "selected" if c["selected"] else ""
            cells = [fmt(c["lr"], ".1f"), fmt(c["lr_colour_corrected"], ".1f"),
                     p_text(c["p_corrected"]), fmt(c["delta_bic"], ".1f")]  # fmt: skip
        rows.append([str(c["round"]), esc(c["effect"]), fmt(c.get("score"), ".1f"), *cells,
                     status])  # fmt: skip
        classes.append(cls)
    out = [table(header, rows, left=2, row_classes=classes)]
    if screened:
        out.append(
            f"<details><summary>{len(screened)} candidate(s) screened out by their score "
            "statistic (too far below the threshold to be worth a fit)</summary>"
            + table(["round", "effect", "score [–]"], screened, left=2)
            + "</details>"
        )
    return "\n".join(out)


def _shift_table(baseline, extended, shifts):
    """Coefficients of baseline and final model and how far they moved, in sigma and in %."""
    unit = baseline.rig.polynomial_angle
    rows = []
    for c in COEFFICIENT_NAMES:
        b, bs = baseline.coefficients_values[c], baseline.coefficients_std[c]
        e, es = extended.coefficients_values[c], extended.coefficients_std[c]
        s = shifts.get(c, {}).get("sigmas")
        pct = 100.0 * (e - b) / abs(b) if b else None
        moved = (
            "moved"
            if s is not None and abs(s) >= MOVED_SIGMAS and pct is not None
            and abs(pct) >= MOVED_PERCENT
            else ""
        )  # fmt: skip
        bv, bsig = format_estimate(b, bs)
        ev, esig = format_estimate(e, es)
        rows.append([c, coefficient_unit(c, unit), f"{bv} ± {bsig}", f"{ev} ± {esig}",
                     (fmt(e - b, ".3g"), moved), (fmt(s, "+.1f"), moved),
                     (fmt(pct, "+.3g"), moved)])  # fmt: skip
    header = ["coefficient", "unit", "baseline ± 1σ", "final ± 1σ", "shift (final − baseline)",
              "shift [σ of final]", "shift [% of baseline]"]  # fmt: skip
    return table(header, rows, left=2)


def _baseline_coefficient_table(baseline):
    unit = baseline.rig.polynomial_angle
    rows = [[c, coefficient_unit(c, unit),
             *_estimate_cells(baseline.coefficients_values[c], baseline.coefficients_std[c])]
            for c in COEFFICIENT_NAMES]  # fmt: skip
    return table(["coefficient", "unit", "value", "Cramér-Rao 1σ", "1σ [% of value]"], rows, 2)


def _remaining_note(remaining):
    p = fmt(remaining.get("whiteness_p"), ".2g")
    if remaining.get("white", True):
        return (
            f'<p class="note">The residuals of the final model are white (portmanteau '
            f"p = {p}, Bonferroni over channels): no structure is left that the tests can "
            "see.</p>"
        )
    peak = remaining.get("peak_hz")
    where = f", strongest at {fmt(peak, '.2f')} Hz" if peak else ""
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
            f"residuals are <b>{verdict}</b> (combined {p_sentence(white['p_value'])}).</p>"
        )
        rows = [[esc(r["record"]), r["channel"], fmt(r["ljung_box_q"], ".1f"),
                 p_text(r["p_value"]), str(r["outside_band"])] for r in white["tests"]]  # fmt: skip
        parts.append(table(["record", "channel", "Q [–]", "p [–]",
                             "lags outside 95 % band [count]"], rows, 2))  # fmt: skip
    peaks = tests.get("spectrum", {}).get("peaks", [])
    if peaks:
        parts.append("<p>Dominant residual frequency per channel (marked ▼ in the spectra):</p>")
        rows = [[esc(r["record"]), r["channel"], fmt(r["peak_hz"], ".3g"),
                 fmt(r["peak_over_median"], ".1f"), esc(r["relation"] or "–")]
                for r in peaks]  # fmt: skip
        parts.append(table(["record", "channel", "peak [Hz]", "peak / median [–]", "at"],
                            rows, 2))  # fmt: skip
    decay = tests.get("decay_envelope", {})
    rows = []
    for name, channels in decay.items():
        for channel, d in (channels or {}).items():
            if d:
                rows.append([esc(name), channel, d["shape"], fmt(d["decay_rate_per_s"], ".3g")])
    if rows:
        parts.append("<p>Decay envelope (linear suggests dry friction, exponential viscous "
                     "damping):</p>")  # fmt: skip
        parts.append(table(["record", "channel", "shape", "exp. decay rate [1/s]"], rows, 2))
    xc = tests.get("cross_correlation", {})
    if xc:
        ranked = sorted(xc.items(), key=lambda kv: -abs(kv[1]))
        rows = [[esc(n), fmt(v, "+.3f")] for n, v in ranked]
        parts.append("<p>Correlation of the baseline residuals with each candidate's signal:</p>")
        parts.append(table(["effect", "correlation [–]"], rows))
    return "\n".join(parts)


def _has_curves(result):
    return any(np.any(np.isfinite(y + v)) for y, v in zip(result.predicted, result.residuals,
                                                          strict=True))  # fmt: skip


def _peaks(diagnosis, record_name):
    """Reported residual frequencies per channel index of one record [Hz]."""
    out = {0: [], 1: []}
    for p in diagnosis.residual_tests.get("spectrum", {}).get("peaks", []):
        if p.get("record") == record_name and p.get("peak_hz") is not None:
            out[CHANNELS.index(p["channel"])].append(float(p["peak_hz"]))
    final_peak = (diagnosis.remaining or {}).get("peak_hz")
    if final_peak:
        for c in (0, 1):
            out[c].append(float(final_peak))
    return out


# ---------------------------------------------------------------- the page


def write_report(diagnosis, directory, provenance=None):
    """Write the diagnosis report: ``report.html`` and its figures as PNG files.

    Parameters
    ----------
    diagnosis : Diagnosis
        From :func:`fitting.diagnose`.
    directory : path-like
        An existing folder (the caller makes it, e.g. atomically); files in it with the
        names written here are replaced.
    provenance : dict, optional
        Where the data came from (:func:`fitting.provenance`: sources, rig, flagged frames);
        by default the stabfit version, the time and the record names.

    Returns
    -------
    Path
        The report.html written.

    Notes
    -----
    Figures: ``history_<i>.png``, ``residuals_<i>.png`` and ``lissajous_<i>.png`` for each
    record i = 1, 2, ..., ``coefficients.png`` and ``correlation.png``. An unjudged
    diagnosis gets its provenance, its statement and the baseline time histories only (no
    figure at all when the baseline produced no prediction).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: report folder does not exist; create it first")
    d = diagnosis
    base, ext = d.baseline, d.extended
    final = ext if (d.judged and shows(ext, base)) else base
    about = provenance or default_provenance(base.record_names if base is not None else ())
    figures = []  # (file name, png bytes, alt, caption)

    def add(fig, filename, alt, caption):
        figures.append((filename, png(fig), alt, caption))

    n_records = len(base.times) if base is not None else 0
    drawable = base is not None and _has_curves(base)
    for r in range(n_records if drawable else 0):
        name = esc(base.record_names[r])
        extended = ext if d.judged else None
        add(history_figure(base, extended, r), f"history_{r + 1}.png",
            f"time histories of {base.record_names[r]}",
            f"Record {name}: measured angles (light dots)"
            + (", baseline fit (dashed)" if base else "; the baseline fit failed, so no "
               "prediction is drawn")
            + (f" and {esc(model_label(ext))} fit (solid)" if d.judged and shows(ext, base)
               else "")
            + ("; right: the last two cycles of the slower mode" if has_zoom(base, r) else "")
            + ".")  # fmt: skip
        if d.judged:
            add(
                residual_figure(base, ext, r, _peaks(d, base.record_names[r])),
                f"residuals_{r + 1}.png",
                f"residuals of {base.record_names[r]}",
                f"Record {name}: residuals of each model on its own scale (grey: ±2σ of the "
                "estimated noise) and their periodograms up to the Nyquist frequency; grey "
                "band: 95 % range of white noise at the final model's level; dashed and "
                "dotted lines: pitch and yaw natural frequencies of the baseline; ▼: the "
                "residual peaks the tests report.",
            )
            add(lissajous_figure(base, ext, r), f"lissajous_{r + 1}.png",
                f"alpha-beta path of {base.record_names[r]}",
                f"Record {name}: the α-β Lissajous pattern, measured and fitted.")  # fmt: skip
    if d.judged:
        unit = base.rig.polynomial_angle
        add(coefficient_figure(base, ext), "coefficients.png", "C(delta) curves",
            f"C(δ) = C0 + C2 δ² [1/rad] over the measured range of δ ({unit}), with ±2σ "
            "bands from each fit's coefficient covariance.")  # fmt: skip
        add(correlation_figure(final), "correlation.png", "correlation matrix",
            f"Correlation of the estimates of the final model; cells with |ρ| > "
            f"{STRONG_CORRELATION} carry their value.")  # fmt: skip
    for filename, data, _, _ in figures:
        (directory / filename).write_bytes(data)
    imgs = {filename: figure(data, alt, caption) for filename, data, alt, caption in figures}

    def figs(prefix):
        return "\n".join(v for k, v in imgs.items() if k.startswith(prefix))

    body = [
        section("provenance", "Provenance", _provenance_html(d, about)),
        section("verdict", "Verdict",
                 f'<p class="verdict{"" if d.judged else " none"}">{esc(d.summary)}</p>'),
    ]  # fmt: skip
    if not d.judged:
        if imgs:
            body.append(section("time-histories", "Time histories", figs("history_")))
        else:
            body.append('<p class="note">The baseline fit left nothing to plot.</p>')
    else:
        named = bool(d.effects)
        if named:
            body.append(section("effects", "Named effects", _effects_html(final, d.readings)))
        else:
            body.append(section("effects", "Named effects",
                                 '<p class="note">No effect named: the baseline is the final '
                                 "model.</p>"))  # fmt: skip
        body.append(section("final-model", "Final model", _final_model_html(final, d)))
        body.append(section("correlation", "Correlation of the estimates",
                             _correlation_html(final), figs("correlation")))  # fmt: skip
        body.append(section("time-histories", "Time histories", figs("history_")))
        body.append(section("residuals", "Residuals and their spectra", figs("residuals_")))
        if named:
            coefficients = (
                '<p class="note">Baseline against the final model. A shift is marked when it is '
                f"at least {MOVED_SIGMAS:g}σ of the final estimate <i>and</i> at least "
                f"{MOVED_PERCENT:g} % of the value.</p>" + _shift_table(base, ext, d.shifts)
            )
        else:
            coefficients = _baseline_coefficient_table(base)
        body.append(section("coefficients", "Stability coefficients", coefficients,
                             figs("coefficients")))  # fmt: skip
        body.append(section("gain", "Gain", _gain_table(d.gain, named)))
        body.append(section(
            "candidates", "Candidates",
            '<p class="note">Forward stepwise selection. <i>score</i>: score statistic that '
            "screens candidates; <i>LR</i>: likelihood-ratio statistic; <i>LR / κ</i>: "
            "corrected for coloured residuals; <i>p</i>: chi-square p-value of LR / κ, "
            "Bonferroni-corrected over the round; <i>ΔBIC</i>: candidate minus current "
            "model.</p>",
            _candidate_table(d.candidates)))  # fmt: skip
        body.append(section("lissajous", "Lissajous pattern", figs("lissajous_")))
        body.append(section("remaining", "Remaining structure", _remaining_note(d.remaining)))
        body.append(section("residual-tests", "Residual tests of the baseline fit",
                             _residual_tests_html(d.residual_tests)))  # fmt: skip
    page = (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        "<title>stabfit diagnosis</title>\n"
        f"<style>{CSS}</style>\n</head>\n<body>\n<h1>stabfit diagnosis</h1>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )
    path = directory / REPORT_NAME
    path.write_text(page, encoding="utf-8")
    return path
