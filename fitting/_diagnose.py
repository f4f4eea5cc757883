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
detection threshold of these records (the size the test would name in 90 % of such records,
from the candidate's colour-corrected bound) *and* it predicts held-out data (interleaved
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
"""

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage, signal, stats

from fitting._errors import InputError
from fitting._estimate import _as_records, fit, score_test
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
from fitting._result import json_safe
from fitting._rig import COEFFICIENT_NAMES, as_rigs, conditions
from fitting._terms import EFFECTS as SINGLE_EFFECTS
from fitting._terms import TANH, TRENDS, regressor

# The search vocabulary: the effects one record can show, then the campaign trends (a
# coefficient changing with the dynamic pressure), searched only across tunnel conditions.
EFFECTS = {**SINGLE_EFFECTS, **TRENDS}

SCHEMA = "stabfit.diagnosis/1"
LEVEL = 0.01
MAX_EFFECTS = 3
MIN_CYCLES = 3.0
HOLDOUT_FRACTION = 1.0 / 3.0  # two folds: block classes 1 and 2 of 3
# Hold-out block length in periods of the slower judged mode: short enough that every fold
# holds out samples at every amplitude, long enough that a block is predicted, not
# interpolated between neighbouring samples.
HOLDOUT_BLOCK = 0.25
# A candidate is fitted in full only when its score statistic reaches this fraction of the
# selection threshold (the score approximates the likelihood ratio), and at most this many
# per round, best scores first.
SCREEN_FRACTION = 0.3
MAX_FITTED = 4
# The periodogram peak is the forcing's likelihood ratio at the seed frequency already (the
# refinement of f, A and phi adds little): a forcing candidate is fitted from 0.8.
SCREEN_FRACTION_FORCING = 0.8
# An axis is judged when its motion stands this many noise levels above the noise (peak
# angle over the residual RMS) and its stiffness is pinned to this relative bound.
EXCITATION_SNR = 20.0
STIFFNESS_REL_STD = 0.05
# A sample further than this many robust standard deviations from the baseline is set aside
# (Gaussian noise puts one sample in ~2 million there).
OUTLIER_Z = 5.0
OUTLIER_WINDOW = 7
# Iterations allowed a periodic-forcing candidate (a frequency that wanders off its seed is
# not converging to a disturbance, and costs many RK4 substeps per sample).
FORCING_MAX_ITERATIONS = 25
# The hold-out comparison must beat its own sampling scatter: Diebold-Mariano z above this.
HOLDOUT_Z = 1.0
# Records with sigma columns come from a tracker whose systematic error (bias that follows the
# pose) can reach a fraction of its per-frame random error: residual structure smaller than
# this fraction of the median sigma is within the measurement's own error budget.
BIAS_FRACTION = 0.5
# Relative half-width of the bands around the modal frequencies and their harmonics where a
# periodic forcing is not sought.
LOCKED_BAND = 0.08
# Power used to state an effect's detection threshold: the size at which the test names it
# in 90 % of records like this one.
DETECTION_POWER_Z = 1.2816
_STIFFNESS = {0: "K3", 1: "K8"}


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """Outcome of :func:`fitting.diagnose`.

    Attributes
    ----------
    judged : bool
        False when the records cannot support a verdict (too short, baseline failed).
    summary : str
        The verdict as one plain sentence (or a few).
    effects : tuple of str
        Effects named (empty when the baseline explains the data).
    baseline, extended : FitResult
    residual_tests : dict
        Whiteness, spectrum, cross-correlation and decay-envelope tests of the baseline.
    candidates : list of dict
        Every candidate of every round, with its score.
    gain : dict
    shifts : dict
        Coefficient -> change when the effects were modelled, absolute and in sigmas.
    remaining : dict
        Whiteness of the extended fit's residuals and, when they are not white, what the
        structure is (frequency, axis, amplitude, motion-locked or external).
    readings : dict
        Physical readings of the named effects' parameters, with each effect's size against
        the detection threshold of these records.
    axes : dict
        Per axis (alpha, beta): measured, judged, and why not.
    outliers : int
        Samples set aside as outliers before the search.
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
    axes: dict = field(default_factory=dict)
    outliers: int = 0
    seconds: float = 0.0

    def to_dict(self):
        """The diagnosis.json contract (docs/contracts.md), JSON-safe."""
        base = self.baseline.to_dict() if self.baseline is not None else {}
        base["residual_tests"] = self.residual_tests
        return json_safe(
            {
                "schema": SCHEMA,
                "judged": self.judged,
                "seconds": self.seconds,
                "axes": self.axes,
                "outliers": self.outliers,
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
        lines.append(f"{'round':<6}{'candidate':<34}{'LR/k':>10}{'p (corr.)':>12}{'dBIC':>10}")
        for c in self.candidates:
            if c.get("screened_out"):
                lr, p, dbic = f"({c['score']:.1f})", "screened", ""
            elif not c["converged"]:
                lr, p, dbic = "failed", "", ""
            else:
                lr = f"{c['lr_colour_corrected']:.1f}"
                p, dbic = f"{c['p_corrected']:.2g}", f"{c['delta_bic']:.1f}"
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
                    f"hold-out RMS {np.degrees(g['holdout_rms_baseline_rad']):.5f} -> "
                    f"{np.degrees(g['holdout_rms_extended_rad']):.5f} deg"
                )
            for name, r in self.readings.items():
                value = f"{r['value']:.4g} ± {r['std']:.2g} {r['unit']}"
                times = r.get("times_threshold")
                above = f" ({times:.0f}x the detection threshold)" if times else ""
                lines.append(f"{name}: {r['label']} = {value}{above}")
            # moved: beyond 2 sigma and by more than 1 % (a 50-sigma shift of 0.03 % is not news)
            moved = [
                f"{c} {s['sigmas']:+.1f}σ ({s['relative_pct']:+.1f} %)"
                for c, s in self.shifts.items()
                if abs(s["sigmas"]) >= 2 and abs(s.get("relative_pct") or 0.0) >= 1.0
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


def _new_kappa(trial, added):
    """Coloured-residual variance factor of the new parameters of a candidate fit (>= 1)."""
    if trial.covariance is None or trial.white_covariance is None:
        return 1.0
    index = [i for i, n in enumerate(trial.names) if n in added and n not in trial.held]
    if not index:
        return 1.0
    corrected = trial.covariance[np.ix_(index, index)]
    white = trial.white_covariance[np.ix_(index, index)]
    try:
        ratio = float(np.trace(np.linalg.solve(white, corrected))) / len(index)
    except np.linalg.LinAlgError:
        return 1.0
    return max(1.0, ratio) if np.isfinite(ratio) else 1.0


def _score(current, candidate, added, dof, search):
    """Likelihood-ratio statistic, its colour-corrected value, p-value and kappa."""
    s0, n = _channel_srsq(current)
    s1, _ = _channel_srsq(candidate)
    ok = n > 0
    lr = float(np.sum(n[ok] * np.log(np.maximum(s0[ok], 1e-300) / np.maximum(s1[ok], 1e-300))))
    kappa = _new_kappa(candidate, added)
    p = min(1.0, float(stats.chi2.sf(max(lr / kappa, 0.0), dof)) * search)
    return lr, lr / kappa, p, kappa


def _candidate_signals(result):
    """Each candidate's regressors along the baseline's motion, per record and channel."""
    states = [
        result.model.simulate(t, result.record_values(r), x0, plan)[0]
        for r, (t, x0, plan) in enumerate(
            zip(result.times, result.initial_conditions, result.plans, strict=True)
        )
    ]
    signals = {}
    for name, effect in SINGLE_EFFECTS.items():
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


def _forcing_seed(current, axis):
    """A start for periodic forcing on ``axis`` from the current fit's residual.

    The frequency is the peak of the zero-padded periodogram of the axis's residual, away
    from the modal frequencies and their second and third harmonics (within LOCKED_BAND of
    them a residual is what a missing dynamic term leaves, not a disturbance); the
    residual's sinusoid there is the forced response, so the forcing is that response times
    the axis's transfer denominator s^2 - K_damping s - K_stiffness at s = i 2 pi f.

    Returns
    -------
    seed : dict
        Start values of A [rad/s^2], f [Hz], phi [rad] (with the forcing's names).
    statistic : float
        The periodogram peak over the local noise level (a running median of the
        periodogram), as a chi-square(2) statistic.
    """
    prefix = f"periodic_forcing_{('pitch', 'yaw')[axis]}"
    values = dict(zip(current.names, current.values, strict=True))
    modal = modal_frequencies(current)
    k_damp, k_stiff = (values["K1"], values["K3"]) if axis == 0 else (values["K6"], values["K8"])
    best = None
    for t, res in zip(current.times, current.residuals, strict=True):
        v = res[:, axis]
        ok = np.isfinite(v)
        if ok.sum() < 20:
            continue
        tt, vv = t[ok] - t[0], v[ok]
        dt = float(np.median(np.diff(tt)))
        n_fft = 1 << int(np.ceil(np.log2(8 * len(vv))))
        grid = np.interp(t[0] + dt * np.arange(len(vv)), t[ok], vv)
        power = np.abs(np.fft.rfft(grid - grid.mean(), n_fft)) ** 2 / len(vv)
        freqs = np.fft.rfftfreq(n_fft, dt)
        # the noise level around each frequency: a running median over +-10 Fourier bins
        # (median of an exponential = ln 2 x its mean), so that coloured residual, from a
        # missing dynamic term or a tracker, does not pass for a line
        pad = n_fft // len(vv)
        floor = ndimage.median_filter(power, size=20 * pad + 1, mode="reflect") / np.log(2)
        statistic = 2.0 * power / np.maximum(floor, 1e-300)
        # below one cycle over the record a sinusoid is a trend, not a frequency; at the
        # modes and their first harmonics it is what a missing dynamic term leaves behind
        statistic[freqs < 1.0 / (tt[-1] - tt[0])] = 0.0
        for fm in modal.values():
            for multiple in (1, 2, 3) if np.isfinite(fm) else ():
                statistic[np.abs(freqs - multiple * fm) <= LOCKED_BAND * fm] = 0.0
        i = int(np.argmax(statistic))
        f, statistic = float(freqs[i]), float(statistic[i])
        basis = np.column_stack([np.sin(2 * np.pi * f * tt), np.cos(2 * np.pi * f * tt)])
        (a_sin, a_cos), *_ = np.linalg.lstsq(basis, vv, rcond=None)
        if best is None or statistic > best[1]:
            response = complex(a_sin, a_cos)  # r sin(wt + p) = Re-part bookkeeping below
            s = 2j * np.pi * f
            forcing = response * (s * s - k_damp * s - k_stiff)
            best = (
                {
                    f"{prefix}.A": float(abs(forcing)),
                    f"{prefix}.f": f,
                    f"{prefix}.phi": float(np.angle(forcing)),
                },
                statistic,
            )
    return best if best is not None else ({}, 0.0)


def _candidate_fit(records, rig, effects, current, seed=None):
    """Fit with one more effect, warm-started from the current fit.

    The new parameters start at ``seed`` when given (periodic forcing), otherwise at their
    equation-error estimates, and at zero when that start ends no better than without the
    effect (a nonconvex term can lead it astray).
    """
    if seed:
        return fit(records, rig, effects, initial=current, warm_start_new=seed,
                   max_iterations=FORCING_MAX_ITERATIONS)  # fmt: skip
    trial = fit(records, rig, effects, initial=current, warm_start_new="equation_error")
    if trial and trial.srsq < current.srsq:
        return trial
    retry = fit(records, rig, effects, initial=current)
    if not trial or (retry and retry.srsq < trial.srsq):
        return retry
    return trial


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


def _holdout_errors(records, rig, effects, fraction, start, period):
    """Squared prediction errors of the held-out blocks of every record, every fold.

    Returns a list over folds and records of (N_held, 2) arrays of squared errors [rad^2]
    (NaN where not measured), or None when a fit fails.
    """
    out = []
    for held in _holdout_folds(records, fraction, period):
        train = [_mask(r, h) for r, h in zip(records, held, strict=True)]
        result = fit(train, rig, effects, initial=start)
        if not result:
            return None
        for i, record in enumerate(records):
            res = (record.measured - result.predicted[i])[held[i]]
            out.append(np.where(record.measured_axes[None, :], res, np.nan) ** 2)
    return out


def _holdout_test(base_sq, ext_sq, noise):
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


def _rms(squares):
    """RMS [rad] of hold-out errors given as squares [rad^2]."""
    total = sum(float(np.nansum(sq)) for sq in squares)
    count = sum(int(np.isfinite(sq).sum()) for sq in squares)
    return float(np.sqrt(total / max(count, 1)))


def _axes_status(baseline, records):
    """Per axis: measured, judged, and why not (the verdict covers the judged ones)."""
    measured = np.any([r.measured_axes for r in records], axis=0)
    values = dict(zip(baseline.names, baseline.values, strict=True))
    stds = dict(zip(baseline.names, baseline.std, strict=True))
    modal = modal_frequencies(baseline)
    duration = max(r.t[-1] - r.t[0] for r in records)
    out = {}
    for axis, name in enumerate(AXES):
        entry = {"measured": bool(measured[axis]), "judged": False, "reason": None,
                 "frequency_hz": None, "cycles": None, "motion_over_noise": None}  # fmt: skip
        if not measured[axis]:
            entry["reason"] = "not measured (a one-axis release)"
            out[name] = entry
            continue
        peak = max(
            float(np.nanmax(np.abs(r.measured[:, axis]))) for r in records if r.measured_axes[axis]
        )
        noise = float(baseline.residual_rms[axis])
        snr = peak / noise if noise > 0 else np.inf
        f = modal["pitch" if axis == 0 else "yaw"]
        k = _STIFFNESS[axis]
        rel = abs(stds[k] / values[k]) if values[k] != 0 and np.isfinite(stds[k]) else np.inf
        entry.update({"frequency_hz": f if np.isfinite(f) else None,
                      "cycles": duration * f if np.isfinite(f) else None,
                      "motion_over_noise": snr})  # fmt: skip
        if snr < EXCITATION_SNR:
            entry["reason"] = (
                f"not excited: its motion peaks at {snr:.0f}x the noise "
                f"(at least {EXCITATION_SNR:.0f}x needed)"
            )
        elif not np.isfinite(f) or rel > STIFFNESS_REL_STD:
            entry["reason"] = (
                "its own oscillation is not identified (the stiffness is not pinned: the axis "
                "moves mostly as the other axis drives it)"
            )
        elif duration * f < MIN_CYCLES:
            entry["reason"] = (
                f"the record holds {duration * f:.1f} cycles of its mode; at least "
                f"{MIN_CYCLES:.0f} are needed to tell a missing effect from the baseline"
            )
        else:
            entry["judged"] = True
        out[name] = entry
    return out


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


def _outliers(baseline, records):
    """Records with isolated wild samples set aside (NaN), and how many.

    A sample is wild when its residual stands more than OUTLIER_Z robust standard deviations
    (1.4826 MAD, of the residual over the record's sigma column) from the running median of
    its neighbours (OUTLIER_WINDOW samples): a missing effect leaves a smooth misfit that
    the running median follows, a tracker's wrong frame does not.
    """
    out, count = [], 0
    for record, res in zip(records, baseline.residuals, strict=True):
        measured = record.measured.copy()
        for c in range(2):
            v = res[:, c]
            ok = np.isfinite(v)
            if ok.sum() < 4 * OUTLIER_WINDOW:
                continue
            scale = record.sigma[:, c] if record.sigma is not None else np.ones(len(v))
            z = np.interp(record.t, record.t[ok], v[ok] / scale[ok])
            local = z - signal.medfilt(z, OUTLIER_WINDOW)
            mad = 1.4826 * np.median(np.abs(local[ok] - np.median(local[ok])))
            if not mad > 0:
                continue
            bad = ok & (np.abs(local) > OUTLIER_Z * mad)
            measured[bad, c] = np.nan
            count += int(bad.sum())
        out.append(replace(record, alpha=measured[:, 0], beta=measured[:, 1]))
    return out, count


def _measurement_budget(records):
    """Systematic measurement error the records' sigma columns allow [rad], or None."""
    sigmas = [
        r.sigma[np.isfinite(r.measured) & r.measured_axes[None, :]]
        for r in records
        if r.sigma is not None
    ]
    if len(sigmas) < len(records) or not sum(len(s) for s in sigmas):
        return None
    return float(BIAS_FRACTION * np.median(np.concatenate(sigmas)))


def _detection_threshold(extended, name, n_pool, level):
    """The size of effect ``name``'s primary parameter these records would detect (90 %)."""
    primary = EFFECTS[name].parameters[0].name
    i = extended.names.index(primary)
    std = extended.std[i]
    if not np.isfinite(std):
        return None
    z = np.sqrt(stats.chi2.isf(level / max(n_pool, 1), 1))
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
    records = _as_records(records)
    rig = as_rigs(rig, len(records))  # one per record

    def elapsed():
        return time.perf_counter() - started

    baseline, n_outliers = fit(records, rig), 0
    if baseline:
        cleaned, n_outliers = _outliers(baseline, records)
        if n_outliers:
            records = cleaned
            refit = fit(records, rig, initial=baseline)
            baseline = refit if refit else fit(records, rig)
    if not baseline:
        return Diagnosis(False, f"No verdict: the baseline fit failed ({baseline.message}).",
                         (), baseline, None, gain=_no_gain(baseline, holdout),
                         remaining=dict(_NOT_TESTED), outliers=n_outliers,
                         seconds=elapsed())  # fmt: skip
    axes = _axes_status(baseline, records)
    tests = _baseline_tests(baseline, records)
    if not any(a["judged"] for a in axes.values()):
        reasons = "; ".join(f"{n}: {a['reason']}" for n, a in axes.items())
        summary = f"No verdict: no axis can be judged ({reasons})."
        return Diagnosis(False, summary, (), baseline, baseline, tests,
                         gain=_no_gain(baseline, holdout),
                         remaining=characterise(baseline, _measurement_budget(records)),
                         axes=axes, outliers=n_outliers, seconds=elapsed())  # fmt: skip

    pool_all = [
        n
        for n in names
        if _searchable(n, axes, len(records)) and (n not in TRENDS or conditions(rig) > 1)
    ]
    # hold-out blocks a fraction of a period of the slower judged mode long
    period = HOLDOUT_BLOCK / min(a["frequency_hz"] for a in axes.values() if a["judged"])
    duration = max(r.t[-1] - r.t[0] for r in records)
    budget = _measurement_budget(records)
    current, selected, table = baseline, [], []
    holdout_cache = {}

    def holdout_errors(effects, start):
        key = tuple(effects)
        if key not in holdout_cache:
            holdout_cache[key] = _holdout_errors(records, rig, effects, holdout, start, period)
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
                seeds[name], statistic = _forcing_seed(current, effect.axis)
                search[name], dof[name] = max(n_samples / 2, 1.0), 2
            else:
                statistic, _ = score_test(records, selected + [name], current)
                search[name], dof[name] = 1.0, len(effect.parameters)
            threshold = stats.chi2.isf(level / (len(pool) * search[name]), dof[name])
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
            trial = _candidate_fit(records, rig, selected + [name], current, seeds.get(name))
            entry.update({"fitted": True, "converged": bool(trial), "screened_out": False})
            if trial:
                added = {p.name for p in EFFECTS[name].parameters}
                lr, lr_corrected, p, kappa = _score(current, trial, added, dof[name], search[name])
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
            # named only when its size reaches what these records detect 90 % of the time:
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
                z = _holdout_test(base_sq, ext_sq, baseline.noise_std)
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
            gain["holdout_rms_baseline_rad"] = _rms(base_sq)
        if ext_sq is not None:
            gain["holdout_rms_extended_rad"] = _rms(ext_sq)
        if effects and base_sq is not None and ext_sq is not None:
            gain["holdout_z"] = _holdout_test(base_sq, ext_sq, baseline.noise_std)
    return gain
