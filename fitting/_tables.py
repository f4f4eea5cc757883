"""A fit's numbers as people read them: units, estimates with their bounds, the tables.

The unit of every coefficient and parameter in print, an estimate with its Cramér-Rao
1σ and its σ in %, the strongly correlated pairs, and the coefficient table that
``FitResult.report``, the command line and the report page show.
"""

import numpy as np

from fitting._terms import BASELINE, EFFECTS, TRENDS

#: |rho| above which two estimates are called out as strongly correlated.
STRONG_CORRELATION = 0.9
_UNIT_TEXT = {"^2": "²", "^3": "³", " rad": "·rad", "s rad": "s·rad"}


def unit_text(text):
    for a, b in _UNIT_TEXT.items():
        text = text.replace(a, b)
    return text


def parameter_units():
    units = {p.name: unit_text(p.unit) for p in BASELINE.parameters}
    for e in (*EFFECTS.values(), *TRENDS.values()):
        units.update({p.name: unit_text(p.unit) for p in e.parameters})
    return units


def coefficient_unit(name, polynomial_angle):
    """Unit of an aerodynamic coefficient: per rad, the ``*2`` ones per rad per delta-unit²."""
    if not name.endswith("2"):
        return "1/rad"
    return "1/rad³" if polynomial_angle == "rad" else "1/(rad·deg²)"


def format_estimate(value, std):
    """An estimate and its 1-sigma bound as text, the value's digits following sigma.

    Sigma keeps two significant digits and the value is rounded to the same decimal place
    (``-60.00060``, ``0.00042``); very small or very large numbers use an exponent.

    Returns
    -------
    value, std : str
    """
    if value is None or not np.isfinite(value):
        return "–", "–"
    if std is None or not np.isfinite(std) or std <= 0:
        return format(float(value), ".5g"), "–"
    decimals = 1 - int(np.floor(np.log10(std)))
    magnitude = abs(value)
    if decimals > 6 or magnitude >= 1e6:
        exponent = int(np.floor(np.log10(magnitude))) if magnitude > 0 else 0
        return format(value, f".{max(decimals + exponent, 1)}e"), format(std, ".2g")
    decimals = max(decimals, 0)
    return format(value, f".{decimals}f"), format(std, f".{decimals}f")


def sigma_percent(value, std):
    """Sigma as a percentage of abs(value)."""
    if value is None or std is None or not (np.isfinite(value) and np.isfinite(std)):
        return "–"
    if value == 0:
        return "–"
    pct = 100.0 * abs(std / value)
    return format(pct, ".0f") if pct >= 100 else format(pct, ".2g")


def max_delta(result):
    """Largest total angle delta = sqrt(alpha^2 + beta^2) measured in any record of a fit [rad].

    The measured angles are the fit's predictions plus its residuals (NaN where missing). An
    axis without a value in a sample (the locked axis of a one-axis release, which has no
    residuals) counts as zero there: the hypot of the two, NaN, made the first such record's
    peak NaN and the figure's range with it.
    """
    peaks = []
    for predicted, residuals in zip(result.predicted, result.residuals, strict=True):
        m = predicted + residuals
        seen = np.isfinite(m).any(axis=1)
        if seen.any():
            peaks.append(float(np.sqrt(np.nansum(m[seen] ** 2, axis=1)).max()))
    return float(max(peaks)) if peaks else float("nan")


def correlated_pairs(names, matrix, threshold=None):
    """Pairs of unknowns whose estimates correlate by more than ``threshold`` in magnitude.

    Parameters
    ----------
    names : sequence of str
    matrix : array_like of shape (n, n) or None
        Correlation matrix (None entries or NaN where it cannot be had).
    threshold : float, optional
        Default :data:`STRONG_CORRELATION` (0.9).

    Returns
    -------
    list of (str, str, float)
        (name, name, rho), strongest first.
    """
    if matrix is None:
        return []
    threshold = STRONG_CORRELATION if threshold is None else threshold
    rho = np.array(matrix, dtype=float)
    pairs = [
        (names[i], names[j], float(rho[i, j]))
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if np.isfinite(rho[i, j]) and abs(rho[i, j]) > threshold
    ]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def fit_table(fit, parameters="effects"):
    """The final model's estimates as a text table, from a fit.json dict.

    Parameters
    ----------
    fit : dict
        A converged fit's ``to_dict()`` (the content of fit.json).
    parameters : {"effects", "all"}
        Which system parameters to list after the coefficients: the effect parameters only,
        or K1..K10 as well.

    Returns
    -------
    str
        Coefficient, value, Cramér-Rao 1 sigma, sigma as % of the value, unit; values
        rounded to the digits their sigma supports; then the noise level per channel.
    """
    angle = fit.get("rig", {}).get("polynomial_angle", "rad")
    units = parameter_units()
    rows = [(c, e["value"], e["std"], coefficient_unit(c, angle))
            for c, e in fit.get("coefficients", {}).items()]  # fmt: skip
    rows += [(n, e["value"], e["std"], units.get(n, ""))
             for n, e in fit.get("parameters", {}).items()
             if parameters == "all" or "." in n]  # fmt: skip
    cells = [(n, *format_estimate(v, s), sigma_percent(v, s), u) for n, v, s, u in rows]
    entries = {**fit.get("coefficients", {}), **fit.get("parameters", {})}
    cells = [
        (c[0], c[1], "held", c[3], c[4]) if "held" in entries.get(c[0], {}) else c for c in cells
    ]
    width = max([len(c[0]) for c in cells] + [11])
    header = ("coefficient", "value", "Cramér-Rao 1σ", "1σ [%]", "unit")
    widths = (width, max([len(c[1]) for c in cells] + [5]), 13, 7)
    line = lambda c: (f"{c[0]:<{widths[0]}}  {c[1]:>{widths[1]}}  {c[2]:>{widths[2]}}  "  # noqa: E731
                      f"{c[3]:>{widths[3]}}  {c[4]}").rstrip()  # fmt: skip
    lines = [line(header), *(line(c) for c in cells)]
    corr = fit.get("correlation") or {}
    pairs = correlated_pairs(corr.get("names", []), corr.get("matrix"))
    if pairs:
        text = ", ".join(f"{a} ~ {b} {rho:+.3f}" for a, b, rho in pairs[:6])
        more = f" and {len(pairs) - 6} more" if len(pairs) > 6 else ""
        lines.append(f"strongly correlated estimates (|ρ| > {STRONG_CORRELATION}): {text}{more}")
    noise = fit.get("noise_std_rad")
    if noise:
        level = {
            k: f"{np.degrees(v):.3g} deg" if v is not None else "not measured"
            for k, v in noise.items()
        }
        lines.append(f"noise σ: alpha {level['alpha']}, beta {level['beta']}")
    held = fit.get("held") or {}
    if held:
        lines.append("held (not estimated): " + "; ".join(f"{n}: {w}" for n, w in held.items()))
    return "\n".join(lines)


def symmetric_unit(rho):
    """A correlation matrix exactly symmetric with a unit diagonal (rounding removed)."""
    rho = 0.5 * (rho + rho.T)
    np.fill_diagonal(rho, np.where(np.isfinite(np.diag(rho)), 1.0, np.nan))
    return rho
