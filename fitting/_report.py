"""The diagnosis report: one self-contained HTML page with its figures.

:func:`write_report` writes ``report.html`` and the figures as PNG files into a folder the
caller has made; the page embeds the same PNGs as base64 so it stands alone. The plots are
in :mod:`fitting._plots` (each takes ``ax=None``); this module lays out the page: provenance,
verdict, the final model's estimates with their Cramér-Rao bounds, the size of each named
effect against the aerodynamic moment it competes with, the figures, and the tests.
"""

import base64
import html
import io
from pathlib import Path

import numpy as np

from fitting._plots import (
    CHANNELS,
    CURVES,
    DPI,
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
from fitting._result import (
    STRONG_CORRELATION,
    _default_provenance,
    _parameter_units,
    _relative,
    _unit,
    coefficient_unit,
    format_estimate,
)
from fitting._rig import COEFFICIENT_NAMES
from fitting._units import from_rad
from fitting.effects import AXIS_NAMES, EFFECTS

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


def _esc(value):
    return html.escape(str(value))


def _fmt(value, spec=".4g"):
    if value is None:
        return "–"
    value = float(value)
    if not np.isfinite(value):
        return "–"
    return format(value, spec)


def _p_is(value):
    """'p = 0.21' or 'p &lt; 1e-300', for a sentence."""
    text = _p(value)
    return f"p {text}" if text.startswith("&lt;") else f"p = {text}"


def _p(value):
    if value is None:
        return "–"
    # chi-square tail probabilities underflow to 0 below ~1e-300
    return "&lt; 1e-300" if value == 0 else _fmt(value, ".2g")


# ---------------------------------------------------------------- effect sizes

# What each effect competes with: the aerodynamic damping or stiffness moment of the axis it
# acts on (friction and velocity-squared damping dissipate, as the aerodynamic damping does;
# the others add to or against the restoring moment).
_COMPETES = {
    "coulomb_friction": "damping",
    "quadratic_damping": "damping",
    "asymmetric_stiffness": "stiffness",
    "cross_coupling": "stiffness",
    "periodic_forcing": "stiffness",
    "dynamic_pressure_drift": "aerodynamic",
}
_TERMS = {
    "damping": (("K1", "K2"), ("K6", "K7")),
    "stiffness": (("K3", "K4"), ("K8", "K9")),
    "aerodynamic": (("K1", "K2", "K3", "K4"), ("K6", "K7", "K8", "K9")),
}
_MOMENT = {"damping": "aerodynamic damping moment", "stiffness": "aerodynamic restoring moment",
           "aerodynamic": "aerodynamic moment"}  # fmt: skip


def _axes_of(effect):
    if effect.endswith("_pitch") or effect.endswith("pitch_from_yaw"):
        return (0,)
    if effect.endswith("_yaw") or effect.endswith("yaw_from_pitch"):
        return (1,)
    return (0, 1)


def _state(result, record):
    """[alpha, alpha_dot, beta, beta_dot] along the final model's prediction [rad, rad/s]."""
    t = result.times[record]
    y = result.predicted[record]
    rates = np.gradient(y, t, axis=0)
    return np.column_stack([y[:, 0], rates[:, 0], y[:, 1], rates[:, 1]])


def effect_sizes(result):
    """Each named effect's size in physical terms and as a share of what it competes with.

    Along the final model's predicted motion of every record, the effect's contribution to
    alpha'' or beta'' (the model with and without the effect's parameters) is compared with
    the aerodynamic moment it competes with: the damping moment for friction and
    velocity-squared damping, the restoring moment for stiffness, coupling and forcing terms,
    all aerodynamic terms for a drifting dynamic pressure. Moments are the accelerations times
    the axis' moment of inertia. A camera roll (``axis_misalignment``) is sized by the angle
    it mixes from one axis into the other, a drifting zero by the angle it adds.

    Parameters
    ----------
    result : FitResult
        The final model's fit.

    Returns
    -------
    list of dict
        One per effect and axis: ``effect``, ``axis`` ("pitch"/"yaw"), ``peak_torque`` and
        ``competing_peak_torque`` [rig torque unit], ``share_pct`` [%] (peak over peak),
        ``competes_with`` (text), ``unit``; for a camera roll ``peak_angle_deg`` instead, and
        for a readout term (a drifting zero) ``peak_angle_deg`` with ``angle_is`` "offset".
    """
    from fitting._model import accelerations

    if not result or not result.effects:
        return []
    rig = result.rig
    inertia = (rig.Iy, rig.Iz)
    values = dict(zip(result.names, result.values, strict=True))
    sizes = []
    for effect in result.effects:
        if effect == "axis_misalignment":
            phi = values.get("axis_misalignment.phi", 0.0)
            peak = max_delta(result)
            sizes.append({"effect": effect, "axis": "both", "competes_with": "the measured angle",
                          "peak_angle_deg": float(np.degrees(abs(phi) * peak)),
                          "share_pct": float(100.0 * abs(np.sin(phi))), "unit": "deg"})  # fmt: skip
            continue
        readout = EFFECTS[effect].readout if effect in EFFECTS else ()
        for term in readout:
            # a readout term (a drifting zero) is sized by the angle it adds to the record by
            # the end of the longest record, against the recorded angle's peak
            span = max(float(t[-1] - t[0]) for t in result.times)
            peak = abs(float(values.get(term.parameter, 0.0))) * span**term.power
            recorded = max(float(np.nanmax(np.abs(y[:, term.axis]))) for y in result.predicted)
            sizes.append({"effect": effect, "axis": AXIS_NAMES[term.axis],
                          "competes_with": "the measured angle",
                          "peak_angle_deg": float(np.degrees(peak)), "angle_is": "offset",
                          "share_pct": 100.0 * peak / recorded if recorded > 0 else None,
                          "unit": "deg"})  # fmt: skip
        if readout:
            continue
        own = [n for n in result.names if n.startswith(effect + ".")]
        kind = next((v for k, v in _COMPETES.items() if effect.startswith(k)), "aerodynamic")
        for axis in _axes_of(effect):
            peak_effect = peak_aero = 0.0
            for r in range(len(result.times)):
                t = result.times[r] - result.times[r][0]
                x = _state(result, r)
                if not np.all(np.isfinite(x)):
                    continue
                # each record at its own tunnel condition (a campaign's records differ)
                own_values = dict(zip(result.names, result.record_values(r), strict=True))
                without = {**own_values, **dict.fromkeys(own, 0.0)}
                full = accelerations(t[:, None], x, own_values, result.effects)
                less = accelerations(t[:, None], x, without, result.effects)
                terms = {k: 0.0 for k in ("K1", "K3", "K6", "K8")}
                terms.update({k: own_values[k] for k in _TERMS[kind][axis]})
                aero = accelerations(t[:, None], x, terms, ())
                peak_effect = max(peak_effect, float(np.max(np.abs(full - less)[:, axis])))
                peak_aero = max(peak_aero, float(np.max(np.abs(aero[:, axis]))))
            sizes.append(
                {
                    "effect": effect,
                    "axis": ("pitch", "yaw")[axis],
                    "peak_acceleration_rad_s2": peak_effect,
                    "peak_torque": peak_effect * inertia[axis],
                    "competes_with": _MOMENT[kind],
                    "competing_peak_torque": peak_aero * inertia[axis],
                    "share_pct": 100.0 * peak_effect / peak_aero if peak_aero > 0 else None,
                    "unit": rig.units["torque"],
                }
            )
    return sizes


# ---------------------------------------------------------------- HTML pieces

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1320px; margin: 1.5em auto; color: #222;
       line-height: 1.4; padding: 0 1em; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
h3 { margin-bottom: 0.2em; }
.verdict { font-size: 1.35em; font-weight: 600; border-left: 6px solid #1f77b4;
           background: #eef4fa; padding: 0.7em 1em; }
.verdict.none { border-color: #888; background: #f2f2f2; }
dl.provenance { display: grid; grid-template-columns: max-content auto; gap: 0.1em 1.2em;
                font-size: 0.9em; color: #333; margin: 0.4em 0 1em; }
dl.provenance dt { font-weight: 600; } dl.provenance dd { margin: 0; word-break: break-all; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.22em 0.7em; text-align: right; }
th { background: #f5f5f5; } td.l, th.l { text-align: left; }
td { font-variant-numeric: tabular-nums; }
tr.selected td { font-weight: 600; background: #eef4fa; }
tr.screened td { color: #888; }
td.moved { font-weight: 600; color: #b3541e; }
td.strong { font-weight: 600; color: #b3541e; }
img { max-width: 100%; } figure { margin: 1em 0; }
figcaption { color: #555; font-size: 0.9em; }
.meta, .note { color: #444; }
details summary { cursor: pointer; color: #333; }
.columns { display: flex; flex-wrap: wrap; gap: 0 2.5em; align-items: flex-start; }
"""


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


def _png(fig):
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def _provenance_html(diagnosis, about):
    base = diagnosis.baseline
    items = []
    if about.get("sources"):
        items.append(("source", "<br>".join(_esc(s) for s in about["sources"])))
    if about.get("rig"):
        items.append(("rig", _esc(about["rig"])))
    if base is not None:
        rig = base.rig
        q_unit = "lbf/ft²" if rig.system == "imperial" else "Pa"
        items.append(("records", ", ".join(_esc(n) for n in base.record_names)
                      + f" ({base.n_samples} samples)"))  # fmt: skip
        items.append(("rig physics", f"Q = {_fmt(rig.dynamic_pressure)} {q_unit}, "
                      f"u = {_fmt(rig.speed)} {rig.units['length']}/s, "
                      f"d = {_fmt(rig.reference_length)} {rig.units['length']}, "
                      f"Iy = {_fmt(rig.Iy)}, Iz = {_fmt(rig.Iz)} "
                      f"{rig.units['mass']}·{rig.units['length']}²; δ of the *2 coefficients "
                      f"in {rig.polynomial_angle}"))  # fmt: skip
    flagged = about.get("flagged_frames")
    if flagged:
        items.append(("flagged frames", ", ".join(f"{_esc(k)}: {int(v)}"
                                                  for k, v in flagged.items())
                      + " (frames without angles, left out of the fit)"))  # fmt: skip
    items.append(("created", _esc(about.get("created_utc", "–")) + " (UTC)"))
    items.append(("stabfit", _esc(about.get("stabfit_version", "–"))))
    items.append(("diagnosis time", f"{_fmt(diagnosis.seconds, '.2f')} s"))
    rows = "\n".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in items)
    return f'<dl class="provenance">\n{rows}\n</dl>'


def _estimate_cells(value, std):
    v, s = format_estimate(value, std)
    return [v, s, _relative(value, std)]


def _final_model_html(final, d):
    """SIDPAC-style tables of the final model: coefficients, parameters, ICs, statistics."""
    rig = final.rig
    unit = rig.polynomial_angle
    est = ["value", "Cramér-Rao 1σ", "1σ [% of value]"]
    parts = [
        f'<p class="note">Model: <b>{_esc(model_label(final))}</b>. 1σ is the Cramér-Rao '
        f"bound corrected for coloured residuals (Morelli-Klein; the correction multiplied the "
        f"variances by κ = {_fmt(final.colour_factor, '.3g')} on average, summing "
        f"{final.bandwidth} lags). Values are rounded to the digits their σ supports.</p>",
        '<div class="columns"><div>',
        "<h3>Aerodynamic coefficients</h3>",
    ]
    rows = [[c, *_estimate_cells(final.coefficients_values[c], final.coefficients_std[c]),
             coefficient_unit(c, unit)] for c in COEFFICIENT_NAMES]  # fmt: skip
    parts.append(_table(["coefficient", *est, "unit"], rows))
    units = _parameter_units()
    rows = [[_esc(n), *_estimate_cells(v, s), _esc(units.get(n, "–"))]
            for n, v, s in zip(final.names, final.values, final.std, strict=True)]  # fmt: skip
    parts.append("</div><div><h3>System parameters</h3>")
    parts.append(_table(["parameter", *est, "unit"], rows))
    parts.append("</div></div>")
    parts.append("<h3>Initial conditions</h3>")
    rows = []
    for name, ic, ic_std in zip(final.record_names, final.initial_conditions,
                                final.initial_conditions_std, strict=True):  # fmt: skip
        cells = []
        for v, s in zip(ic, ic_std, strict=True):
            value, sigma = format_estimate(float(np.degrees(v)), float(np.degrees(s)))
            cells.append(f"{value} ± {sigma}")
        rows.append([_esc(name), *cells])
    parts.append(_table(["record", "α₀ [deg]", "α̇₀ [deg/s]", "β₀ [deg]", "β̇₀ [deg/s]"], rows))
    parts.append("<h3>Fit statistics</h3>")
    deg = np.degrees
    rows = [
        ["noise σ assumed by the weights [deg]", _fmt(deg(final.noise_std[0]), ".3g"),
         _fmt(deg(final.noise_std[1]), ".3g")],
        ["residual RMS [deg]", _fmt(deg(final.residual_rms[0]), ".3g"),
         _fmt(deg(final.residual_rms[1]), ".3g")],
    ]  # fmt: skip
    parts.append(_table(["per channel [unit]", "α", "β"], rows))
    rows = [
        ["Gauss-Newton iterations [count]", str(final.iterations)],
        ["samples / measured values / unknowns [count]",
         f"{final.n_samples} / {final.n_observations} / {final.n_unknowns}"],
        ["SRSQ [rad²]", _fmt(final.srsq)],
        ["BIC [–]", _fmt(final.bic, ".1f")],
        ["colour factor κ [–]", _fmt(final.colour_factor, ".3g")],
        ["estimation time [s]", _fmt(final.seconds, ".3g")],
    ]  # fmt: skip
    parts.append(_table(["quantity [unit]", "value"], rows))
    return "\n".join(parts)


def _correlation_html(final):
    pairs = strong_pairs(final, STRONG_CORRELATION)
    if not pairs:
        return (f'<p class="note">No pair of estimates correlates by more than '
                f"|ρ| = {STRONG_CORRELATION}.</p>")  # fmt: skip
    rows = [[_esc(a), _esc(b), (f"{r:+.3f}", "strong")] for a, b, r in pairs]
    return (
        f'<p class="note">{len(pairs)} pair(s) of estimates correlate by more than '
        f"|ρ| = {STRONG_CORRELATION}: the data cannot tell them apart well, and their σ are "
        "large for that reason (more releases at other amplitudes separate them).</p>"
        + _table(["unknown", "unknown", "ρ [–]"], rows, left=2)
    )


def _effects_html(final, readings):
    """Readings of the named parameters and each effect's size against the aerodynamics."""
    units = _parameter_units()
    rows = []
    for n, v, s in zip(final.names, final.values, final.std, strict=True):
        if "." not in n:
            continue
        value, sigma = format_estimate(v, s)
        r = readings.get(n)
        if r:
            rv, rs = format_estimate(r["value"], r["std"])
            reading = [_esc(_unit(r["label"])), f"{rv} ± {rs}", _esc(_unit(r["unit"]))]
        else:
            reading = ["–", "–", ""]
        times = (r or {}).get("times_threshold")
        above = f"{times:.3g}×" if times is not None and np.isfinite(times) else "–"
        rows.append([_esc(n), f"{value} ± {sigma}", _esc(units.get(n, "–")), *reading, above])
    parts = [
        "<h3>Fitted parameters and what they mean</h3>",
        _table(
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
        torque = _esc(final.rig.units["torque"])
        rows = []
        for z in sizes:
            if "peak_angle_deg" in z:
                size = (
                    f"{_fmt(z['peak_angle_deg'], '.3g')} deg of {z.get('angle_is', 'cross-talk')}"
                )
                rows.append([_esc(z["effect"]), z["axis"], size, _esc(z["competes_with"]), "–",
                             _fmt(z["share_pct"], ".3g")])  # fmt: skip
                continue
            rows.append([_esc(z["effect"]), z["axis"], _fmt(z["peak_torque"], ".3g"),
                         _esc(z["competes_with"]), _fmt(z["competing_peak_torque"], ".3g"),
                         _fmt(z["share_pct"], ".3g")])  # fmt: skip
        parts.append("<h3>Size of each effect</h3>")
        parts.append(
            '<p class="note">Peak over the fitted motion of the moment the effect adds (its '
            "acceleration times the axis' moment of inertia), against the peak of the "
            "aerodynamic moment it competes with on the same axis.</p>"
        )
        header = ["effect", "axis", f"peak effect moment [{torque}]", "competes with",
                  f"peak of that moment [{torque}]", "share [%]"]  # fmt: skip
        parts.append(_table(header, rows, left=2))
    return "\n".join(parts)


def _gain_table(gain, named):
    """Baseline against the extended model; the baseline alone when no effect was named."""
    deg = lambda v: None if v is None else float(from_rad(v, "deg"))  # noqa: E731
    holdout = f"hold-out RMS, last {_fmt(100 * gain.get('holdout_fraction', 0), '.0f')} % [deg]"
    if not named:
        rows = [["SRSQ [rad²]", _fmt(gain.get("srsq_baseline"))],
                ["BIC [–]", _fmt(gain.get("bic_baseline"), ".1f")],
                [holdout, _fmt(deg(gain.get("holdout_rms_baseline_rad")))]]  # fmt: skip
        return _table(["quantity [unit]", "baseline"], rows)
    rows = [
        ["SRSQ [rad²]", _fmt(gain.get("srsq_baseline")), _fmt(gain.get("srsq_extended")),
         f"{_fmt(gain.get('srsq_reduction_pct'), '.1f')} % less"],
        ["BIC [–]", _fmt(gain.get("bic_baseline"), ".1f"), _fmt(gain.get("bic_extended"), ".1f"),
         f"ΔBIC {_fmt(gain.get('delta_bic'), '.1f')}"],
        [holdout, _fmt(deg(gain.get("holdout_rms_baseline_rad"))),
         _fmt(deg(gain.get("holdout_rms_extended_rad"))), ""],
    ]  # fmt: skip
    return _table(["quantity [unit]", "baseline", "extended", "change"], rows)


def _candidate_table(candidates):
    """Fitted candidates in a table; those screened out by their score folded below it."""
    header = ["round", "effect", "score [–]", "LR [–]", "LR / κ [–]", "p, Bonferroni [–]",
              "ΔBIC [–]", "status"]  # fmt: skip
    rows, classes, screened = [], [], []
    for c in candidates:
        if c.get("screened_out"):
            screened.append([str(c["round"]), _esc(c["effect"]), _fmt(c.get("score"), ".1f")])
            continue
        if not c.get("converged"):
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
    out = [_table(header, rows, left=2, row_classes=classes)]
    if screened:
        out.append(
            f"<details><summary>{len(screened)} candidate(s) screened out by their score "
            "statistic (too far below the threshold to be worth a fit)</summary>"
            + _table(["round", "effect", "score [–]"], screened, left=2)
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
                     (_fmt(e - b, ".3g"), moved), (_fmt(s, "+.1f"), moved),
                     (_fmt(pct, "+.3g"), moved)])  # fmt: skip
    header = ["coefficient", "unit", "baseline ± 1σ", "final ± 1σ", "shift (final − baseline)",
              "shift [σ of final]", "shift [% of baseline]"]  # fmt: skip
    return _table(header, rows, left=2)


def _baseline_coefficient_table(baseline):
    unit = baseline.rig.polynomial_angle
    rows = [[c, coefficient_unit(c, unit),
             *_estimate_cells(baseline.coefficients_values[c], baseline.coefficients_std[c])]
            for c in COEFFICIENT_NAMES]  # fmt: skip
    return _table(["coefficient", "unit", "value", "Cramér-Rao 1σ", "1σ [% of value]"], rows, 2)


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
            f"residuals are <b>{verdict}</b> (combined {_p_is(white['p_value'])}).</p>"
        )
        rows = [[_esc(r["record"]), r["channel"], _fmt(r["ljung_box_q"], ".1f"),
                 _p(r["p_value"]), str(r["outside_band"])] for r in white["tests"]]  # fmt: skip
        parts.append(_table(["record", "channel", "Q [–]", "p [–]",
                             "lags outside 95 % band [count]"], rows, 2))  # fmt: skip
    peaks = tests.get("spectrum", {}).get("peaks", [])
    if peaks:
        parts.append("<p>Dominant residual frequency per channel (marked ▼ in the spectra):</p>")
        rows = [[_esc(r["record"]), r["channel"], _fmt(r["peak_hz"], ".3g"),
                 _fmt(r["peak_over_median"], ".1f"), _esc(r["relation"] or "–")]
                for r in peaks]  # fmt: skip
        parts.append(_table(["record", "channel", "peak [Hz]", "peak / median [–]", "at"],
                            rows, 2))  # fmt: skip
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
        parts.append(_table(["effect", "correlation [–]"], rows))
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


def _section(sid, title, *content):
    return f'<section id="{sid}">\n<h2>{title}</h2>\n' + "\n".join(content) + "\n</section>"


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
    about = provenance or _default_provenance(base.record_names if base is not None else ())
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
            f"Record {name}: measured angles (light dots)"
            + (", baseline fit (dashed)" if base else "; the baseline fit failed, so no "
               "prediction is drawn")
            + (f" and {_esc(model_label(ext))} fit (solid)" if d.judged and shows(ext, base)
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
    imgs = {filename: _img(data, alt, caption) for filename, data, alt, caption in figures}

    def figs(prefix):
        return "\n".join(v for k, v in imgs.items() if k.startswith(prefix))

    body = [
        _section("provenance", "Provenance", _provenance_html(d, about)),
        _section("verdict", "Verdict",
                 f'<p class="verdict{"" if d.judged else " none"}">{_esc(d.summary)}</p>'),
    ]  # fmt: skip
    if not d.judged:
        if imgs:
            body.append(_section("time-histories", "Time histories", figs("history_")))
        else:
            body.append('<p class="note">The baseline fit left nothing to plot.</p>')
    else:
        named = bool(d.effects)
        if named:
            body.append(_section("effects", "Named effects", _effects_html(final, d.readings)))
        else:
            body.append(_section("effects", "Named effects",
                                 '<p class="note">No effect named: the baseline is the final '
                                 "model.</p>"))  # fmt: skip
        body.append(_section("final-model", "Final model", _final_model_html(final, d)))
        body.append(_section("correlation", "Correlation of the estimates",
                             _correlation_html(final), figs("correlation")))  # fmt: skip
        body.append(_section("time-histories", "Time histories", figs("history_")))
        body.append(_section("residuals", "Residuals and their spectra", figs("residuals_")))
        if named:
            coefficients = (
                '<p class="note">Baseline against the final model. A shift is marked when it is '
                f"at least {MOVED_SIGMAS:g}σ of the final estimate <i>and</i> at least "
                f"{MOVED_PERCENT:g} % of the value.</p>" + _shift_table(base, ext, d.shifts)
            )
        else:
            coefficients = _baseline_coefficient_table(base)
        body.append(_section("coefficients", "Stability coefficients", coefficients,
                             figs("coefficients")))  # fmt: skip
        body.append(_section("gain", "Gain", _gain_table(d.gain, named)))
        body.append(_section(
            "candidates", "Candidates",
            '<p class="note">Forward stepwise selection. <i>score</i>: score statistic that '
            "screens candidates; <i>LR</i>: likelihood-ratio statistic; <i>LR / κ</i>: "
            "corrected for coloured residuals; <i>p</i>: chi-square p-value of LR / κ, "
            "Bonferroni-corrected over the round; <i>ΔBIC</i>: candidate minus current "
            "model.</p>",
            _candidate_table(d.candidates)))  # fmt: skip
        body.append(_section("lissajous", "Lissajous pattern", figs("lissajous_")))
        body.append(_section("remaining", "Remaining structure", _remaining_note(d.remaining)))
        body.append(_section("residual-tests", "Residual tests of the baseline fit",
                             _residual_tests_html(d.residual_tests)))  # fmt: skip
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
