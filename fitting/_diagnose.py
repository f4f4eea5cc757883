"""Diagnosis: what the baseline model gets wrong, its physical cause, and the gain.

Forward stepwise selection over the effect vocabulary. Each round fits the current model
plus each remaining candidate by output error (warm-started from the current fit) and
scores it by the likelihood-ratio statistic

    LR = sum_c N_c ln(SRSQ_c,current / SRSQ_c,candidate) / kappa

(kappa >= 1: the candidate fit's coloured-residual variance factor, so that correlated noise
does not pass for structure), against a chi-square with as many degrees of freedom as the
candidate adds, Bonferroni-corrected over the candidates of the round. The best candidate
enters when its corrected p-value is below ``level``; the search stops otherwise. The false
alarm rate of this rule on records without any effect is measured in
benchmarks/diagnose_false_alarms.py and published in docs/diagnosis.md.
"""

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from fitting._errors import InputError
from fitting._estimate import _as_records, fit, score_test
from fitting._readings import readings
from fitting._records import Record
from fitting._residual_tests import cross_correlation, decay_envelope, spectrum, whiteness
from fitting._result import json_safe
from fitting._rig import COEFFICIENT_NAMES, Rig, load_rig
from fitting._terms import EFFECTS, TANH, regressor

SCHEMA = "stabfit.diagnosis/1"
LEVEL = 0.01
MAX_EFFECTS = 3
MIN_CYCLES = 3.0
HOLDOUT_FRACTION = 0.25
# A candidate is fitted in full only when its score statistic reaches this fraction of the
# selection threshold (the score approximates the likelihood ratio), and at most this many
# per round, best scores first.
SCREEN_FRACTION = 0.3
MAX_FITTED = 4


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """Outcome of :func:`fitting.diagnose`.

    Attributes
    ----------
    judged : bool
        False when the records cannot support a verdict (too short, baseline failed).
    summary : str
        The verdict as one plain sentence.
    effects : tuple of str
        Effects named (empty when the baseline explains the data).
    baseline, extended : FitResult
    residual_tests : dict
        Whiteness, spectrum, cross-correlation and decay-envelope tests of the baseline.
    candidates : list of dict
        Every candidate fit of every round, with its score.
    gain : dict
    shifts : dict
        Coefficient -> change when the effects were modelled, absolute and in sigmas.
    remaining : dict
        Whiteness of the extended fit's residuals and their dominant frequency.
    readings : dict
        Physical readings of the named effects' parameters.
    seconds : float
    """

    judged: bool
    summary: str
    effects: tuple
    baseline: object
    extended: object
    residual_tests: dict = field(default_factory=dict)
    candidates: list = field(default_factory=list)
    gain: dict = field(default_factory=dict)
    shifts: dict = field(default_factory=dict)
    remaining: dict = field(default_factory=dict)
    readings: dict = field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self):
        """The diagnosis.json contract (DESIGN.md), JSON-safe."""
        base = self.baseline.to_dict() if self.baseline is not None else {}
        base["residual_tests"] = self.residual_tests
        return json_safe(
            {
                "schema": SCHEMA,
                "judged": self.judged,
                "seconds": self.seconds,
                "baseline": base,
                "candidates": self.candidates,
                "verdict": {"effects": list(self.effects), "summary": self.summary},
                "gain": self.gain,
                "coefficient_shifts": self.shifts,
                "readings": self.readings,
                "extended_fit": self.extended.to_dict() if self.extended is not None else None,
                "remaining_structure": self.remaining,
            }
        )

    def report(self):
        """A readable summary: verdict, candidate table, gain."""
        lines = [self.summary]
        if not self.judged:
            return "\n".join(lines)
        lines.append("")
        lines.append(f"{'round':<6}{'candidate':<34}{'LR':>10}{'p (corr.)':>12}{'dBIC':>10}")
        for c in self.candidates:
            if c.get("screened_out"):
                lr, p, dbic = f"({c['score']:.1f})", "screened", ""
            elif not c["converged"]:
                lr, p, dbic = "failed", "", ""
            else:
                lr, p, dbic = f"{c['lr']:.1f}", f"{c['p_corrected']:.2g}", f"{c['delta_bic']:.1f}"
            mark = " *" if c["selected"] else ""
            lines.append(f"{c['round']:<6}{c['effect']:<34}{lr:>10}{p:>12}{dbic:>10}{mark}")
        if self.effects:
            g = self.gain
            lines.append("")
            lines.append(
                f"SRSQ {g['srsq_baseline']:.4g} -> {g['srsq_extended']:.4g} rad^2 "
                f"({g['srsq_reduction_pct']:.1f} % less), delta BIC {g['delta_bic']:.1f}"
            )
            if g.get("holdout_rms_baseline_rad") is not None:
                lines.append(
                    f"hold-out RMS {np.degrees(g['holdout_rms_baseline_rad']):.4f} -> "
                    f"{np.degrees(g['holdout_rms_extended_rad']):.4f} deg"
                )
            for name, r in self.readings.items():
                value = f"{r['value']:.4g} ± {r['std']:.2g} {r['unit']}"
                lines.append(f"{name}: {r['label']} = {value}")
            moved = [
                f"{c} {s['sigmas']:+.1f}σ" for c, s in self.shifts.items() if abs(s["sigmas"]) >= 2
            ]
            if moved:
                lines.append("baseline coefficients that moved: " + ", ".join(moved))
        return "\n".join(lines)


def _channel_srsq(result):
    """Per-channel sum of squared residuals and measured-sample counts."""
    srsq, n = np.zeros(2), np.zeros(2)
    for res in result.residuals:
        ok = np.isfinite(res)
        srsq += np.sum(np.where(ok, res, 0.0) ** 2, axis=0)
        n += ok.sum(axis=0)
    return srsq, n


def modal_frequencies(result):
    """Undamped natural frequencies of pitch and yaw [Hz] from K3 and K8 (NaN if unstable)."""
    values = dict(zip(result.names, result.values, strict=True))
    out = {}
    for axis, k in (("pitch", "K3"), ("yaw", "K8")):
        out[axis] = float(np.sqrt(-values[k]) / (2 * np.pi)) if values[k] < 0 else float("nan")
    return out


def _score(current, candidate, added):
    """Likelihood-ratio statistic, its corrected-for-colour value and p-value."""
    s0, n = _channel_srsq(current)
    s1, _ = _channel_srsq(candidate)
    lr = float(np.sum(n * np.log(np.maximum(s0, 1e-300) / np.maximum(s1, 1e-300))))
    kappa = max(1.0, candidate.colour_factor) if np.isfinite(candidate.colour_factor) else 1.0
    return lr, lr / kappa, float(stats.chi2.sf(max(lr / kappa, 0.0), added)), kappa


def _candidate_signals(result):
    """Each candidate's regressors along the baseline's motion, per record and channel."""
    states = [
        result.model.simulate(t, result.values, x0, plan)[0]
        for t, x0, plan in zip(result.times, result.initial_conditions, result.plans, strict=True)
    ]
    signals = {}
    for name, effect in EFFECTS.items():
        if effect.kind != "dynamic":
            continue
        per_record = []
        for x in states:
            d2 = x[:, 0] ** 2 + x[:, 2] ** 2
            s = np.zeros((len(x), 2))
            for term in effect.terms:
                width = result.model.coulomb_width if term.kind == TANH else 1.0
                g, _, _ = regressor(term.kind, x[:, term.variable], d2, width)
                s[:, term.axis] += term.sign * g
            per_record.append(s)
        signals[name] = per_record
    return signals


def _candidate_fit(records, rig, effects, current):
    """Fit with one more effect, warm-started from the current fit.

    The new parameters start at their equation-error estimates, and at zero when that
    start ends no better than without the effect (a nonconvex term can lead it astray).
    """
    trial = fit(records, rig, effects, initial=current, warm_start_new="equation_error")
    if trial and trial.srsq < current.srsq:
        return trial
    retry = fit(records, rig, effects, initial=current)
    if not trial or (retry and retry.srsq < trial.srsq):
        return retry
    return trial


def _truncate(record, fraction):
    keep = record.t <= record.t[0] + (1 - fraction) * (record.t[-1] - record.t[0])
    return Record(
        t=record.t[keep],
        alpha=record.alpha[keep],
        beta=record.beta[keep],
        sigma_alpha=None if record.sigma_alpha is None else record.sigma_alpha[keep],
        sigma_beta=None if record.sigma_beta is None else record.sigma_beta[keep],
        name=record.name,
    )


def _holdout_rms(records, rig, effects, fraction, start):
    """Fit the first part of every record; RMS of the prediction over the rest [rad]."""
    train = [_truncate(r, fraction) for r in records]
    result = fit(train, rig, effects, initial=start)
    if not result:
        return None
    sq, n = 0.0, 0
    for i, record in enumerate(records):
        y = result.predict(i, record.t)
        held = record.t > record.t[0] + (1 - fraction) * (record.t[-1] - record.t[0])
        res = (record.measured - y)[held]
        ok = np.isfinite(res)
        sq += float(np.sum(res[ok] ** 2))
        n += int(ok.sum())
    return float(np.sqrt(sq / max(n, 1)))


def _summary(effects, readings_, remaining, gain):
    if not effects:
        sentence = "The baseline equations explain the data: no effect of the vocabulary is needed"
    else:
        named = " and ".join(e.replace("_", " ") for e in effects)
        sentence = (
            f"The baseline misses {named}; modelling it cuts the residual sum of squares by "
            f"{gain['srsq_reduction_pct']:.0f} %"
        )
    if not remaining.get("white", True):
        peak = remaining.get("peak_hz")
        where = f" at {peak:.2f} Hz" if peak else ""
        sentence += (
            f", but structure remains in the residuals{where} that no effect in the "
            "vocabulary explains"
        )
    return sentence + "."


def diagnose(records, rig, *, candidates=None, level=LEVEL, max_effects=MAX_EFFECTS,
             holdout=HOLDOUT_FRACTION):  # fmt: skip
    """Diagnose what the baseline model gets wrong.

    Parameters
    ----------
    records : Record, path or sequence of them
    rig : Rig or path
    candidates : iterable of str, optional
        Effects to consider (default: the whole vocabulary).
    level : float
        Family-wise false-alarm level of each selection round.
    max_effects : int
        Most effects named at once.
    holdout : float
        Fraction of each record (its end) held out to measure prediction gain.

    Returns
    -------
    Diagnosis
    """
    started = time.perf_counter()
    if not isinstance(rig, Rig):
        rig = load_rig(rig)
    records = _as_records(records)
    names = list(EFFECTS) if candidates is None else [c.strip() for c in candidates]
    for name in names:
        if name not in EFFECTS:
            raise InputError(f"unknown effect {name!r}; choose from {', '.join(EFFECTS)}")
    if not 0 < level < 1:
        raise InputError(f"level = {level!r} must lie between 0 and 1")

    baseline = fit(records, rig)
    if not baseline:
        return Diagnosis(False, f"No verdict: the baseline fit failed ({baseline.message}).",
                         (), baseline, None, gain=_no_gain(baseline, holdout),
                         remaining=_NOT_TESTED, seconds=time.perf_counter() - started)  # fmt: skip
    modal = modal_frequencies(baseline)
    slowest = min((f for f in modal.values() if np.isfinite(f)), default=float("nan"))
    duration = max(r.t[-1] - r.t[0] for r in records)
    cycles = duration * slowest if np.isfinite(slowest) else 0.0
    if cycles < MIN_CYCLES:
        summary = (
            f"No verdict: the record holds {cycles:.1f} cycles of the slower mode; at least "
            f"{MIN_CYCLES:.0f} are needed to tell a missing effect from the baseline."
        )
        return Diagnosis(False, summary, (), baseline, baseline, _baseline_tests(baseline, records),
                         gain=_no_gain(baseline, holdout), remaining=_remaining(baseline),
                         seconds=time.perf_counter() - started)  # fmt: skip

    tests = _baseline_tests(baseline, records)

    current, selected, table = baseline, [], []
    for round_ in range(1, max_effects + 1):
        pool = [c for c in names if c not in selected]
        if not pool:
            break
        scored = []
        threshold = {n: stats.chi2.isf(level / len(pool), len(EFFECTS[n].parameters)) for n in pool}
        screen = {}
        for name in pool:
            statistic, _ = score_test(records, selected + [name], current)
            screen[name] = statistic / threshold[name] if np.isfinite(statistic) else np.inf
        ranked = sorted(pool, key=lambda n: -screen[n])
        for rank, name in enumerate(ranked):
            entry = {"round": round_, "effect": name, "srsq": None, "delta_bic": None,
                     "parameters": {}, "score": screen[name] * threshold[name],
                     "selected": False}  # fmt: skip
            if screen[name] < SCREEN_FRACTION or rank >= MAX_FITTED:
                # the score test says this candidate cannot pass: not worth a full fit
                entry.update({"fitted": False, "converged": None, "screened_out": True})
                table.append(entry)
                continue
            trial = _candidate_fit(records, rig, selected + [name], current)
            entry.update({"fitted": True, "converged": bool(trial), "screened_out": False})
            if trial:
                added = len(EFFECTS[name].parameters)
                lr, lr_corrected, p, kappa = _score(current, trial, added)
                entry.update(
                    {
                        "srsq": trial.srsq,
                        "lr": lr,
                        "lr_colour_corrected": lr_corrected,
                        "colour_factor": kappa,
                        "dof": added,
                        "p_value": p,
                        "p_corrected": min(1.0, p * len(pool)),
                        "delta_bic": trial.bic - current.bic,
                        "parameters": {
                            n: {"value": float(v), "std": float(s)}
                            for n, v, s in zip(trial.names, trial.values, trial.std, strict=True)
                            if n.startswith(name + ".")
                        },
                    }
                )
                scored.append((entry["p_corrected"], -lr_corrected, entry, trial))
            else:
                entry["message"] = trial.message
            table.append(entry)
        if not scored:
            break
        scored.sort(key=lambda s: (s[0], s[1]))
        p_best, _, entry, trial = scored[0]
        if p_best >= level:
            break
        entry["selected"] = True
        selected.append(entry["effect"])
        current = trial

    extended = current
    remaining = _remaining(extended)
    gain = _gain(records, rig, baseline, extended, selected, holdout)
    shifts = {}
    for c in COEFFICIENT_NAMES:
        b, e = baseline.coefficients[c][0], extended.coefficients[c]
        shifts[c] = {"baseline": b, "extended": e[0], "change": e[0] - b,
                     "sigmas": (e[0] - b) / e[1] if e[1] > 0 else 0.0}  # fmt: skip
    reads = {}
    for n, v, s in zip(extended.names, extended.values, extended.std, strict=True):
        r = readings(n, v, s, rig) if "." in n else None
        if r:
            reads[n] = {"label": r[0], "value": r[1], "std": r[2], "unit": r[3]}
    summary = _summary(selected, reads, remaining, gain)
    return Diagnosis(True, summary, tuple(extended.effects), baseline, extended, tests, table,
                     gain, shifts, remaining, reads, time.perf_counter() - started)  # fmt: skip


def _baseline_tests(baseline, records):
    """The residual tests of the baseline fit (diagnosis.json ``baseline.residual_tests``)."""
    return {
        "whiteness": whiteness(baseline),
        "spectrum": spectrum(baseline, modal_frequencies(baseline)),
        "cross_correlation": cross_correlation(baseline, _candidate_signals(baseline)),
        "decay_envelope": {r.name: decay_envelope(r) for r in records},
    }


# remaining_structure when no fit could be tested
_NOT_TESTED = {"white": None, "whiteness_p": None, "peak_hz": None}


def _no_gain(baseline, holdout):
    """The gain block when no effect was sought: nothing gained (contract keys kept)."""
    srsq = baseline.srsq if baseline else None
    bic = baseline.bic if baseline else None
    return {
        "srsq_baseline": srsq,
        "srsq_extended": srsq,
        "srsq_reduction_pct": 0.0 if baseline else None,
        "delta_bic": 0.0 if baseline else None,
        "bic_baseline": bic,
        "bic_extended": bic,
        "holdout_fraction": holdout,
        "holdout_rms_baseline_rad": None,
        "holdout_rms_extended_rad": None,
    }


def _remaining(result):
    test = whiteness(result)
    peak = None
    if not test["white"]:
        peaks = spectrum(result, modal_frequencies(result))["peaks"]
        if peaks:
            peak = max(peaks, key=lambda p: p["peak_over_median"])["peak_hz"]
    return {"white": test["white"], "whiteness_p": test["p_value"], "peak_hz": peak}


def _gain(records, rig, baseline, extended, effects, holdout):
    s0, s1 = baseline.srsq, extended.srsq
    gain = {
        "srsq_baseline": s0,
        "srsq_extended": s1,
        "srsq_reduction_pct": 100.0 * (1 - s1 / s0) if s0 > 0 else 0.0,
        "delta_bic": extended.bic - baseline.bic,
        "bic_baseline": baseline.bic,
        "bic_extended": extended.bic,
        "holdout_fraction": holdout,
        "holdout_rms_baseline_rad": None,
        "holdout_rms_extended_rad": None,
    }
    if holdout > 0:
        gain["holdout_rms_baseline_rad"] = _holdout_rms(records, rig, (), holdout, baseline)
        gain["holdout_rms_extended_rad"] = (
            _holdout_rms(records, rig, effects, holdout, extended)
            if effects
            else gain["holdout_rms_baseline_rad"]
        )
    return gain
