"""Diagnosis: what the baseline model gets wrong, its physical cause, and the gain.

Forward stepwise selection over the effect vocabulary. Each round fits the current model
plus each remaining candidate by output error (warm-started from the current fit) and
scores it by the likelihood-ratio statistic

    LR = sum_c N_c ln(SRSQ_c,current / SRSQ_c,candidate) / kappa

where kappa >= 1 is the coloured-residual variance factor of the candidate's *own* new
parameters (the trace of their corrected covariance against the white-noise bound): tracker
errors that are correlated in time or between alpha and beta inflate the bound of exactly
the directions they mimic, so they do not pass for structure. The statistic is compared with
a chi-square of as many degrees of freedom as the candidate adds, Bonferroni-corrected over
the candidates of the round (and over the frequencies searched, for periodic forcing). The
best candidate enters when its corrected p-value is below ``level``, its size reaches the
detection threshold of these records (the true size the significance test alone would pass
in 90 % of such records, from the candidate's colour-corrected bound; since the estimate
must reach it, the whole rule names an effect of that true size in about half of them, and
one of ``(z + 2 x 1.28) sigma`` in 90 %) *and* it predicts held-out data (interleaved
blocks a quarter period long) better than the current model by more than the sampling scatter
of that comparison (a Diebold-Mariano statistic above 1). For records carrying a tracker's
sigma columns, what the effect explains (the RMS of the residual it removes) must also
exceed the tracker's bias budget (BIAS_FRACTION of the median sigma).

Before the search, samples more than OUTLIER_Z robust standard deviations off the baseline
(a tracker's occasional wrong frame) are set aside, and each axis is judged on its own:
an axis that is not measured, not excited above the noise, or holds too few cycles is not
judged, and only the effects that the judged axes can reveal are searched (cross-coupling
into a quiet axis included). The false-alarm rate of this rule on records without any
effect is measured in benchmarks/diagnose_detection.py and published in docs/diagnosis.md.

This module owns the search; its parts are one module each: what the records can support
(``_readiness``), a candidate's start, fit and score (``_candidates``), the hold-out test
(``_holdout``) and the typed outcome (``_diagnosis``).
"""

import time

import numpy as np
from scipy import special

from fitting._candidates import candidate_fit, candidate_signals, forcing_seed, score_candidate
from fitting._diagnosis import Diagnosis
from fitting._errors import InputError
from fitting._estimate import as_records, fit, score_test
from fitting._holdout import HOLDOUT_BLOCK, holdout_rms, holdout_squared_errors, holdout_test
from fitting._readiness import axes_status, measurement_budget, set_outliers_aside
from fitting._readings import readings
from fitting._records import AXES
from fitting._residual_tests import (
    characterise,
    cross_correlation,
    decay_envelope,
    modal_frequencies,
    spectrum,
    whiteness,
)
from fitting._rig import COEFFICIENT_NAMES, as_rigs, conditions
from fitting._terms import EFFECTS as SINGLE_EFFECTS
from fitting._terms import TRENDS

# The search vocabulary: the effects one record can show, then the campaign trends (a
# coefficient changing with the dynamic pressure), searched only across tunnel conditions.
EFFECTS = {**SINGLE_EFFECTS, **TRENDS}

LEVEL = 0.01
MAX_EFFECTS = 3
HOLDOUT_FRACTION = 1.0 / 3.0  # two folds: block classes 1 and 2 of 3
# A candidate is fitted in full only when its score statistic reaches this fraction of the
# selection threshold (the score approximates the likelihood ratio), and at most this many
# per round, best scores first.
SCREEN_FRACTION = 0.3
MAX_FITTED = 4
# The periodogram peak is the forcing's likelihood ratio at the seed frequency already (the
# refinement of f, A and phi adds little): a forcing candidate is fitted from 0.8.
SCREEN_FRACTION_FORCING = 0.8
# The hold-out comparison must beat its own sampling scatter: Diebold-Mariano z above this.
HOLDOUT_Z = 1.0
# Power used to state an effect's detection threshold: the true size at which the
# significance test alone passes in 90 % of records like this one (the estimate must then
# reach that size, so the whole rule names it in about half of them).
DETECTION_POWER_Z = 1.2816


def _effect_axes(effect):
    """(axes the effect acts on, axes it reads) of a vocabulary effect."""
    acts = {t.axis for t in effect.terms}
    reads = {t.variable // 2 for t in effect.terms}
    if effect.axis is not None:
        acts.add(effect.axis)
    if effect.kind in ("drift", "output"):
        acts, reads = {0, 1}, {0, 1}
    return acts, reads


def _budget(effect):
    """The fitting budget a candidate competes in: "forcing", "output" or "other"."""
    return effect.kind if effect.kind in ("forcing", "output") else "other"


def _searchable(name, status, n_records):
    """Whether the judged axes can reveal effect ``name``."""
    effect = EFFECTS[name]
    measured = [status[a]["measured"] for a in AXES]
    judged = [status[a]["judged"] for a in AXES]
    acts, reads = _effect_axes(effect)
    if effect.kind == "forcing" and n_records > 1:
        return False  # one phase for several records started at unrelated times
    if effect.kind == "output":
        return all(measured) and any(judged)
    if effect.kind == "drift":
        return any(judged)
    if not all(measured[a] for a in acts | reads):
        return False
    if acts == reads or effect.kind == "forcing":
        return all(judged[a] for a in acts)
    # cross-coupling: the driving axis must be judged; the driven one measured suffices
    return all(judged[a] for a in reads - acts)


def _detection_threshold(extended, name, n_pool, level):
    """The detection threshold of effect ``name``'s primary parameter: ``(z + 1.28) sigma``.

    The true size at which the significance test alone passes in 90 % of such records; the
    estimate must reach it to be named.
    """
    primary = EFFECTS[name].parameters[0].name
    i = extended.names.index(primary)
    std = extended.std[i]
    if not np.isfinite(std):
        return None
    z = np.sqrt(special.chdtri(1, level / max(n_pool, 1)))
    return float((z + DETECTION_POWER_Z) * std)


def _summary(effects, readings_, remaining, gain, axes):
    if not effects:
        sentence = "The baseline equations explain the data: no effect of the vocabulary is needed"
    else:
        named = " and ".join(e.replace("_", " ") for e in effects)
        sentence = (
            f"The baseline misses {named}; modelling it cuts the residual sum of squares by "
            f"{gain['srsq_reduction_pct']:.0f} %"
        )
    if remaining.get("white") is False and not remaining.get("within_measurement_budget"):
        what = remaining.get("description") or "structure"
        sentence += f", but {what} remains in the residuals that no vocabulary effect explains"
    sentence += "."
    unjudged = [
        f"the {name} axis was not judged: {a['reason']}"
        for name, a in axes.items()
        if a["measured"] and not a["judged"]
    ]
    if unjudged:
        sentence += " " + "; ".join(unjudged).capitalize() + "."
    return sentence


def diagnose(records, rig, *, candidates=None, level=LEVEL, max_effects=MAX_EFFECTS,
             holdout=HOLDOUT_FRACTION):  # fmt: skip
    """Diagnose what the baseline model gets wrong.

    Parameters
    ----------
    records : Record, path or sequence of them
        One- and two-axis records may be mixed.
    rig : Rig or path, or a sequence of them
        One rig for all records, or one per record (releases at several tunnel conditions:
        the coefficients then refer to the first record's rig, and the ``*_varies_with_q``
        trends are searched as well when the records span two or more dynamic pressures).
    candidates : iterable of str, optional
        Effects to consider (default: the whole vocabulary, trends included). A
        comma-separated string is accepted too.
    level : float
        Family-wise false-alarm level of each selection round.
    max_effects : int
        Most effects named at once.
    holdout : float
        Fraction of each record held out per fold, in interleaved blocks a quarter of a
        slower-mode period long, to confirm a candidate's prediction gain (0.05 <= holdout
        < 0.5: 1/holdout - 1 folds; 0 turns the confirmation off).

    Returns
    -------
    Diagnosis
    """
    started = time.perf_counter()
    if isinstance(candidates, str):
        candidates = candidates.split(",")
    names = list(EFFECTS) if candidates is None else [c.strip() for c in candidates]
    for name in names:
        if name not in EFFECTS:
            raise InputError(f"unknown effect {name!r}; choose from {', '.join(EFFECTS)}")
    if not 0 < level < 1:
        raise InputError(f"level = {level!r} must lie between 0 and 1")
    if not (holdout == 0 or 0.05 <= holdout < 0.5):
        raise InputError(f"holdout = {holdout!r} must be 0 (off) or lie in [0.05, 0.5)")
    if int(max_effects) != max_effects or max_effects < 0:
        raise InputError(f"max_effects = {max_effects!r} must be a whole number >= 0")
    records = as_records(records)
    rig = as_rigs(rig, len(records))  # one per record

    def elapsed():
        return time.perf_counter() - started

    baseline, n_outliers = fit(records, rig), 0
    if baseline:
        cleaned, n_outliers = set_outliers_aside(baseline, records)
        if n_outliers:
            records = cleaned
            refit = fit(records, rig, initial=baseline)
            baseline = refit if refit else fit(records, rig)
    if not baseline:
        return Diagnosis(False, f"No verdict: the baseline fit failed ({baseline.message}).",
                         (), baseline, None, gain=_no_gain(baseline, holdout),
                         remaining=dict(_NOT_TESTED), outliers=n_outliers,
                         seconds=elapsed())  # fmt: skip
    axes = axes_status(baseline, records)
    tests = _baseline_tests(baseline, records)
    if not any(a["judged"] for a in axes.values()):
        reasons = "; ".join(f"{n}: {a['reason']}" for n, a in axes.items())
        summary = f"No verdict: no axis can be judged ({reasons})."
        return Diagnosis(False, summary, (), baseline, baseline, tests,
                         gain=_no_gain(baseline, holdout),
                         remaining=characterise(baseline, measurement_budget(records)),
                         axes=axes, outliers=n_outliers, seconds=elapsed())  # fmt: skip

    pool_all = [
        n
        for n in names
        if _searchable(n, axes, len(records)) and (n not in TRENDS or conditions(rig) > 1)
    ]
    # hold-out blocks a fraction of a period of the slower judged mode long
    period = HOLDOUT_BLOCK / min(a["frequency_hz"] for a in axes.values() if a["judged"])
    duration = max(r.t[-1] - r.t[0] for r in records)
    budget = measurement_budget(records)
    current, selected, table = baseline, [], []
    holdout_cache = {}

    def holdout_errors(effects, start):
        key = tuple(effects)
        if key not in holdout_cache:
            holdout_cache[key] = holdout_squared_errors(
                records, rig, effects, holdout, start, period
            )
        return holdout_cache[key]

    for round_ in range(1, max_effects + 1):
        pool = [c for c in pool_all if c not in selected]
        if not pool:
            break
        n_samples = sum(len(r) for r in records)
        screen, seeds, search, dof = {}, {}, {}, {}
        for name in pool:
            effect = EFFECTS[name]
            if effect.kind == "forcing":
                # a sinusoid of unknown frequency: searched over ~N/2 independent frequencies,
                # 2 degrees of freedom at the best one
                seeds[name], statistic = forcing_seed(current, effect.axis)
                search[name], dof[name] = max(n_samples / 2, 1.0), 2
            else:
                statistic, _ = score_test(records, selected + [name], current)
                search[name], dof[name] = 1.0, len(effect.parameters)
            threshold = special.chdtri(dof[name], level / (len(pool) * search[name]))
            screen[name] = statistic / threshold if np.isfinite(statistic) else np.inf
        # score tests and periodogram peaks are not on one scale: forcing ranks apart; and
        # measurement-side effects (a change of the record, not of the motion) have their
        # own fitting budget, so that they cannot crowd the equations' terms out of it
        ranked = sorted(pool, key=lambda n: -screen[n])
        rank = {}
        for kind in ("forcing", "output", "other"):
            same = [n for n in ranked if _budget(EFFECTS[n]) == kind]
            rank.update({n: i for i, n in enumerate(same)})
        scored = []
        for name in ranked:
            entry = {"round": round_, "effect": name, "srsq": None, "delta_bic": None,
                     "parameters": {}, "score": screen[name], "selected": False}  # fmt: skip
            floor = SCREEN_FRACTION_FORCING if EFFECTS[name].kind == "forcing" else SCREEN_FRACTION
            if screen[name] < floor or rank[name] >= MAX_FITTED:
                # the score test says this candidate cannot pass: not worth a full fit
                entry.update({"fitted": False, "converged": None, "screened_out": True})
                table.append(entry)
                continue
            trial = candidate_fit(records, rig, selected + [name], current, seeds.get(name))
            entry.update({"fitted": True, "converged": bool(trial), "screened_out": False})
            if trial:
                added = {p.name for p in EFFECTS[name].parameters}
                lr, lr_corrected, p, kappa = score_candidate(
                    current, trial, added, dof[name], search[name]
                )
                entry.update(
                    {
                        "srsq": trial.srsq,
                        "lr": lr,
                        "lr_colour_corrected": lr_corrected,
                        "colour_factor": kappa,
                        "dof": dof[name],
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
        scored.sort(key=lambda s: (s[0], s[1]))
        chosen = None
        for p_value, _, entry, trial in scored:
            if p_value >= level:
                break
            effect = EFFECTS[entry["effect"]]
            if effect.kind == "forcing":
                # a sinusoid that completes less than one cycle over the record is a trend
                # (a drifting zero, say), not a fixed-frequency disturbance: the seed search
                # already excludes such frequencies and the refinement may not reach them
                f = abs(trial.values[trial.names.index(f"{effect.name}.f")])
                entry["cycles"] = float(f * duration)
                if f * duration < 1.0:
                    continue
            # named only when its estimated size reaches the records' detection threshold:
            # a marginal pass on coloured tracker error is not an effect
            # and only when what it explains stands above the tracker's own bias budget
            explained = np.sqrt(max(current.srsq - trial.srsq, 0.0) / current.n_observations)
            entry["explained_rms_rad"] = float(explained)
            if budget is not None and explained < budget:
                continue
            primary = EFFECTS[entry["effect"]].parameters[0].name
            threshold = _detection_threshold(trial, entry["effect"], len(pool), level)
            size = abs(trial.values[trial.names.index(primary)])
            entry["times_threshold"] = size / threshold if threshold else None
            if not threshold or size < threshold:
                continue
            if holdout > 0:
                base_sq = holdout_errors(selected, current)
                ext_sq = holdout_errors(selected + [entry["effect"]], trial)
                if base_sq is None or ext_sq is None:
                    entry["holdout_z"] = None
                    continue
                z = holdout_test(base_sq, ext_sq, baseline.noise_std)
                entry["holdout_z"] = z
                if not z > HOLDOUT_Z:
                    continue
            chosen = (entry, trial)
            break
        if chosen is None:
            break
        entry, trial = chosen
        entry["selected"] = True
        selected.append(entry["effect"])
        current = trial

    extended = current
    remaining = characterise(extended, budget)
    gain = _gain(records, rig, baseline, extended, selected, holdout, holdout_errors)
    shifts = {}
    for c in COEFFICIENT_NAMES:
        b, e = baseline.coefficients_values[c], extended.coefficients_values[c]
        es = extended.coefficients_std[c]
        shifts[c] = {"baseline": b, "extended": e, "change": e - b,
                     "relative_pct": 100 * (e - b) / b if b else None,
                     "sigmas": (e - b) / es if es > 0 else 0.0}  # fmt: skip
    reads = {}
    n_pool = max(len(pool_all), 1)
    for n, v, s in zip(extended.names, extended.values, extended.std, strict=True):
        r = readings(n, v, s, rig[0]) if "." in n else None
        if r:
            reads[n] = {"label": r[0], "value": r[1], "std": r[2], "unit": r[3]}
            effect = n.split(".")[0]
            if n == EFFECTS[effect].parameters[0].name:
                threshold = _detection_threshold(extended, effect, n_pool, level)
                factor = r[1] / v if v else None
                reads[n]["detection_threshold"] = (
                    abs(threshold * factor) if threshold and factor else None
                )
                reads[n]["times_threshold"] = abs(v) / threshold if threshold else None
    summary = _summary(selected, reads, remaining, gain, axes)
    return Diagnosis(True, summary, tuple(extended.effects), baseline, extended, tests, table,
                     gain, shifts, remaining, reads, axes, n_outliers, elapsed())  # fmt: skip


def _baseline_tests(baseline, records):
    """The residual tests of the baseline fit (diagnosis.json ``baseline.residual_tests``)."""
    return {
        "whiteness": whiteness(baseline),
        "spectrum": spectrum(baseline, modal_frequencies(baseline)),
        "cross_correlation": cross_correlation(baseline, candidate_signals(baseline)),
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
        "holdout_z": None,
    }


def _gain(records, rig, baseline, extended, effects, holdout, holdout_errors):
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
        "holdout_z": None,
    }
    if holdout > 0:
        base_sq = holdout_errors((), baseline)
        ext_sq = holdout_errors(tuple(effects), extended) if effects else base_sq
        if base_sq is not None:
            gain["holdout_rms_baseline_rad"] = holdout_rms(base_sq)
        if ext_sq is not None:
            gain["holdout_rms_extended_rad"] = holdout_rms(ext_sq)
        if effects and base_sq is not None and ext_sq is not None:
            gain["holdout_z"] = holdout_test(base_sq, ext_sq, baseline.noise_std)
    return gain
