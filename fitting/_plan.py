"""Experiment design: the Cramér-Rao bounds a schedule of releases will give, before the film.

For a schedule (releases from given initial angles, at given tunnel conditions, filmed at a
frame rate for a time), the motion is integrated at prior coefficients with the fit's own
sensitivity equations, and the information matrix of the output-error fit (white noise of a
given level on both channels, every sample measured) is inverted: the predicted 1-sigma
bound of every coefficient, and, with each vocabulary effect added at zero, its detection
threshold. No noise is drawn and nothing is fitted.

The threshold is the size the diagnosis names in 90 % of such records under its
likelihood-ratio and size rules: the estimate must pass the Bonferroni-corrected test (z
sigma) *and* reach the records' own threshold ``(z + 1.28) sigma``
(``fitting._diagnose._detection_threshold``), which an effect of true size
``(z + 2 x 1.28) sigma`` does in 90 % of records. The hold-out confirmation is not modelled:
it raises the measured thresholds further (docs/diagnosis.md, "Across tunnel conditions,
and planning").
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import special

# the diagnosis's selection level and the power of its detection threshold
from fitting._diagnose import DETECTION_POWER_Z, LEVEL
from fitting._errors import InputError
from fitting._model import DP5_COST, DP5_STEP_ACCURACY, RK4_STEP_ACCURACY, build_model
from fitting._problem import Problem
from fitting._records import record_from_arrays
from fitting._rig import (
    COEFFICIENT_K,
    COEFFICIENT_NAMES,
    K_NAMES,
    as_rigs,
    coefficients_to_K,
    parameter_scales,
)
from fitting._rig import conditions as n_conditions
from fitting._terms import EFFECTS, TRENDS

#: The delta^2 damping terms, the default target (the Note got 16-17 % error on them).
DELTA2_DAMPING = ("Cmq2", "Cnr2")
KINDS = ("combined", "single-axis")
#: The issues' reference measurement noise, 0.03 deg [rad], and a gimbal's usual largest safe
#: release, 35 deg [rad] (the detection benchmark releases from 20-35 deg).
DEFAULT_NOISE = float(np.radians(0.03))
DEFAULT_MAX_AMPLITUDE = float(np.radians(35.0))
#: The fewest frames of a release.
MIN_FRAMES = 10
#: Analysis-grid points per period of the fastest motion (the prior's fastest mode, or the
#: detection benchmark's 9 Hz forcing). A film with more frames than that is computed on
#: this grid, each point weighing the frames it stands for (:func:`_grid`): the bounds come
#: from the sensitivities, which the coarser grid resolves as well. The error of the
#: trapezoid rule falls as the grid step squared; at 32 points a period (288/s at Table 1)
#: every sigma is within 0.06 % and every threshold within 0.2 % of the sum over 5000
#: frames/s (tests/test_plan.py::test_analysis_grid_matches_every_frame).
GRID_PER_PERIOD = 32
#: Most analysis samples plus integration substeps one candidate may cost (the cost of a
#: plan is this times its 40-130 predictions: candidates, the Note's release and the
#: thresholds). At Table 1 (528 a second of film at 250 frames/s or more) that is a 380 s
#: film, which takes about 20 s on one core (40 s with releases up to 89°);
#: once the motion has decayed (about 5 s at Table 1) a longer film adds no information.
MAX_PLAN_STEPS = 200_000
#: Condition number of the (unit-diagonal) information matrix above which its inverse
#: keeps fewer than 3 digits (relative error ~ condition x 2.2e-16): such a schedule
#: pins nothing, and its sigma are inf rather than round-off (or a negative variance).
MAX_CONDITION = 1e13
#: The axes: name, inertia key, the damping K (the delta^2 damping, the stiffness and its
#: delta^2 term follow it in K_NAMES), and the coefficients of the damping and the stiffness.
_AXES = (("pitch", "Iy", "K1", "Cmq0", "Cma0"), ("yaw", "Iz", "K6", "Cnr0", "Cnb0"))


@dataclass(frozen=True)
class Release:
    """One release of a schedule.

    Attributes
    ----------
    alpha, beta : float
        Initial angles [rad]; None locks that axis (a one-axis release).
    duration : float
        Film length [s].
    condition : int
        Index of the tunnel condition (the rig) it is flown at.
    """

    alpha: float | None
    beta: float | None
    duration: float
    condition: int = 0


@dataclass(frozen=True)
class Schedule:
    """A named sequence of releases."""

    name: str
    releases: tuple

    @property
    def film_seconds(self):
        """Total film length [s]."""
        return float(sum(r.duration for r in self.releases))


@dataclass(frozen=True)
class Prediction:
    """Predicted bounds of one schedule.

    Attributes
    ----------
    schedule : Schedule
    sigma : dict
        Coefficient -> predicted Cramér-Rao 1 sigma (inf when the schedule cannot pin it).
    relative : dict
        Coefficient -> sigma / |prior| (inf for a zero prior).
    thresholds : dict
        Effect -> predicted detection threshold of its first parameter (parameter units),
        for the effects the diagnosis would search in these records.
    score : float
        The objective the recommendation minimises (RMS relative sigma of the target).
    """

    schedule: Schedule
    sigma: dict
    relative: dict
    thresholds: dict = field(default_factory=dict)
    score: float = np.inf


@dataclass(frozen=True)
class Plan:
    """Outcome of :func:`plan`: every candidate's prediction, and the recommended one."""

    predictions: tuple
    recommended: Prediction
    reference: Prediction | None
    target: tuple
    noise: float
    frame_rate: float
    rigs: tuple

    def report(self):
        """The candidate table (best first) and the recommendation, as text."""
        names = list(COEFFICIENT_NAMES)
        head = f"{'schedule':<34}{'film [s]':>9}" + "".join(f"{n:>9}" for n in names)
        lines = [
            f"Predicted Cramér-Rao 1σ (% of the prior), noise {np.degrees(self.noise):.3g} deg, "
            f"{self.frame_rate:g} frames/s; target {', '.join(self.target)}",
            head,
        ]
        ranked = sorted(self.predictions, key=lambda p: p.score)
        shown = ranked[:12] + ([self.reference] if self.reference is not None else [])
        seen = set()
        for p in shown:
            if id(p) in seen:
                continue
            seen.add(id(p))
            cells = "".join(f"{_pct(p.relative[n]):>9}" for n in names)
            mark = " *" if p is self.recommended else ""
            lines.append(f"{p.schedule.name:<34}{p.schedule.film_seconds:>9.3g}{cells}{mark}")
        best = self.recommended
        lines.append("")
        lines.append(f"recommended: {best.schedule.name} ({_describe(best.schedule)})")
        if self.reference is not None:
            for n in self.target:
                lines.append(
                    f"  {n}: σ {best.sigma[n]:.3g} against {self.reference.sigma[n]:.3g} for "
                    f"{self.reference.schedule.name} "
                    f"({best.sigma[n] / self.reference.sigma[n]:.2f}x)"
                )
        if best.thresholds:
            lines.append("detection thresholds of the recommended schedule (first parameter):")
            for name, value in best.thresholds.items():
                unit = _effect(name).parameters[0].unit
                lines.append(f"  {name:<32}{value:.3g} {unit}")
        return "\n".join(lines)

    def to_dict(self):
        """JSON-safe form (plan.json)."""
        from fitting._result import json_safe

        def one(p):
            return {
                "schedule": p.schedule.name,
                "film_seconds": p.schedule.film_seconds,
                "releases": [
                    {
                        "alpha_deg": None if r.alpha is None else float(np.degrees(r.alpha)),
                        "beta_deg": None if r.beta is None else float(np.degrees(r.beta)),
                        "duration_s": r.duration,
                        "speed": self.rigs[r.condition].speed,
                        "dynamic_pressure": self.rigs[r.condition].dynamic_pressure,
                    }
                    for r in p.schedule.releases
                ],
                "sigma": p.sigma,
                "relative_sigma": p.relative,
                "detection_thresholds": p.thresholds,
                "score": p.score,
            }

        return json_safe(
            {
                "schema": "stabfit.plan/1",
                "noise_std_rad": self.noise,
                "frame_rate": self.frame_rate,
                "target": list(self.target),
                "recommended": one(self.recommended),
                "reference": one(self.reference) if self.reference is not None else None,
                "candidates": [one(p) for p in self.predictions],
            }
        )


def _pct(value):
    return "inf" if not np.isfinite(value) else f"{100 * value:.3g}"


def _effect(name):
    return EFFECTS.get(name) or TRENDS[name]


def _describe(schedule):
    parts = []
    for r in schedule.releases:
        a = "locked" if r.alpha is None else f"{np.degrees(r.alpha):.0f}°"
        b = "locked" if r.beta is None else f"{np.degrees(r.beta):.0f}°"
        parts.append(f"α {a}, β {b}, {r.duration:g} s at condition {r.condition + 1}")
    return "; ".join(parts)


def _grid(n, frame_rate, grid_rate):
    """Analysis times of a release of n frames and the frames each one stands for.

    The frames themselves (weight 1) unless ``grid_rate`` is below the frame rate; then
    evenly spaced times over the same span, each weighing the frames between it and its
    neighbours (the trapezoid rule: half at the ends, plus the half frame the frame sum
    counts there), so that the weights add up to n exactly and the weighted sum of J^T J
    is the frames' sum to the trapezoid rule's accuracy (see :data:`GRID_PER_PERIOD`).
    """
    if grid_rate is None or grid_rate >= frame_rate:
        return np.arange(n) / frame_rate, np.ones(n)
    m = max(MIN_FRAMES, int(np.ceil((n - 1) * grid_rate / frame_rate)) + 1)
    if m >= n:
        return np.arange(n) / frame_rate, np.ones(n)
    step = (n - 1) / (m - 1)  # frames per grid interval
    weights = np.full(m, step)
    weights[[0, -1]] = step / 2 + 0.5
    return np.linspace(0.0, (n - 1) / frame_rate, m), weights


def _records_and_state(schedule, rigs, model, theta_ref, frame_rate, grid_rate=None):
    """Placeholder records (every sample measured, values unused), weights and start vector."""
    records, weights, x0 = [], [], []
    for i, rel in enumerate(schedule.releases):
        n = int(round(rel.duration * frame_rate))
        if n < MIN_FRAMES:
            raise InputError(
                f"release {i + 1} of {schedule.name!r}: {rel.duration} s at {frame_rate} "
                f"frames/s is under {MIN_FRAMES} frames"
            )
        t, w = _grid(n, frame_rate, grid_rate)
        weights.append(np.repeat(w[:, None], 2, axis=1))
        zeros = np.zeros(len(t))
        records.append(
            record_from_arrays(
                t,
                None if rel.alpha is None else zeros,
                None if rel.beta is None else zeros,
                name=f"release{i + 1}",
            )
        )
        x0 += [rel.alpha or 0.0, 0.0, rel.beta or 0.0, 0.0]
    chosen = [rigs[r.condition] for r in schedule.releases]
    problem = Problem(records, model, weights, True,
                       scales=parameter_scales(model.parameters, chosen))  # fmt: skip
    return problem, np.r_[theta_ref, x0], chosen


def _covariance(schedule, rigs, effects, values, noise, frame_rate, grid_rate=None):
    """Cramér-Rao covariance of the global parameters (n_global, n_global), and the model.

    Unknowns the schedule gives no information on have infinite variance; so have all of
    them when the information matrix is singular to round-off (:data:`MAX_CONDITION`).
    """
    model = build_model(effects)
    theta = model.vector(values, default=0.0)
    problem, p, _ = _records_and_state(schedule, rigs, model, theta, frame_rate, grid_rate)
    plans = problem.plan(p)
    ev = problem.evaluate(p, plans, sens=True)
    if not ev["ok"] or max(np.abs(X[:, [0, 2]]).max() for X in ev["X"]) >= np.pi / 2:
        # a release the gimbal cannot follow: the bounds of such a motion mean nothing
        growing = [f"{k} = {values[k]:+.3g} 1/s is negative {axis} damping"
                   for axis, _, k, _, _ in _AXES if values[k] > 0]  # fmt: skip
        raise InputError(
            f"schedule {schedule.name!r}: the motion at the prior coefficients diverges (it "
            f"leaves ±90° within the film{''.join('; ' + g for g in growing)}); check the "
            "prior coefficients"
        )
    M, _, _, _ = problem.normal_equations(ev, np.full(2, noise**2))
    free = problem.free() & (np.diag(M) > 0)
    cov = np.full((problem.n, problem.n), np.nan)
    Mf = M[np.ix_(free, free)]
    d = np.sqrt(np.diag(Mf))
    scaled = Mf / np.outer(d, d)
    if scaled.size and np.linalg.cond(scaled) > MAX_CONDITION:
        inv = np.full(Mf.shape, np.inf)
    else:
        inv = np.linalg.inv(scaled) / np.outer(d, d)
    cov[np.ix_(free, free)] = inv
    n = problem.n_global
    cov = cov[:n, :n]
    cov[~free[:n], :] = 0.0
    cov[:, ~free[:n]] = 0.0
    cov[~free[:n], ~free[:n]] = np.inf
    return cov, model


def _searched(schedule, rigs):
    """The effects the diagnosis would search in a schedule's records."""
    measured = [any(getattr(r, axis) is not None for r in schedule.releases)
                for axis in ("alpha", "beta")]  # fmt: skip
    excited = [any(getattr(r, axis) for r in schedule.releases) for axis in ("alpha", "beta")]
    several = len(schedule.releases) > 1
    spans = n_conditions([rigs[r.condition] for r in schedule.releases]) > 1
    out = []
    for name, e in {**EFFECTS, **TRENDS}.items():
        acts = {t.axis for t in e.terms} | ({e.axis} if e.axis is not None else set())
        reads = {t.variable // 2 for t in e.terms}
        if e.kind in ("drift", "output"):
            acts = reads = {0, 1}
        if e.kind == "forcing" and several:
            continue  # one phase for several releases: the diagnosis does not search it
        if name in TRENDS and not spans:
            continue
        if e.kind == "output" and not all(measured):
            continue
        if all(measured[a] and excited[a] for a in acts | reads):
            out.append(name)
    return out


def predict(schedule, rigs, prior, noise, frame_rate, thresholds=False, grid_rate=None):
    """Predicted bounds of one schedule (see :func:`plan` for the arguments).

    ``grid_rate`` [1/s]: integrate on an analysis grid that coarse when it is below the
    frame rate, the information scaled to the frames (:func:`analysis_rate`); None
    integrates every frame.

    Returns
    -------
    Prediction
    """
    # the reference rig is the first release's; the coefficients are rig-independent
    ref = rigs[schedule.releases[0].condition]
    values = coefficients_to_K(prior, ref)
    cov, _ = _covariance(schedule, rigs, (), values, noise, frame_rate, grid_rate)
    scales = ref.k_scales()
    sigma = {
        c: float(np.sqrt(cov[i, i]) / abs(scales[c]))
        for c in COEFFICIENT_NAMES
        for i in [K_NAMES.index(COEFFICIENT_K[c])]
    }
    relative = {c: sigma[c] / abs(prior[c]) if prior.get(c) else np.inf for c in sigma}
    found = {}
    if thresholds:
        pool = _searched(schedule, rigs)
        # the test's z, then the records' own threshold 1.28 sigma above it, then 1.28 sigma
        # more for the estimate to reach that threshold in 90 % of records
        z = np.sqrt(special.chdtri(1, LEVEL / max(len(pool), 1))) + 2 * DETECTION_POWER_Z
        for name in pool:
            effect = _effect(name)
            # the parameters that are not sizes at the detection benchmark's values
            extra = effect.detection.fixed if effect.detection else {}
            cov_e, model = _covariance(schedule, rigs, (name,), values | extra, noise,
                                       frame_rate, grid_rate)  # fmt: skip
            i = model.names.index(effect.parameters[0].name)
            found[name] = float(z * np.sqrt(cov_e[i, i]))
    return Prediction(schedule, sigma, relative, found)


def _modes(rig, prior, max_amplitude):
    """The linear motion of each axis at the prior, at delta = 0 and at the largest release.

    Returns
    -------
    list of (axis, delta2, damping, stiffness, rates)
        ``damping`` [1/s] and ``stiffness`` [1/s^2] the K of ``x'' = c x' + k x`` at
        ``delta2`` [rad^2] (0, or both angles at ``max_amplitude``), ``rates`` its two
        eigenvalues [1/s].
    """
    K = coefficients_to_K(prior, rig)
    out = []
    for axis, _, first, _, _ in _AXES:
        i = K_NAMES.index(first)
        for delta2 in (0.0, 2.0 * max_amplitude**2):
            c = K[K_NAMES[i]] + K[K_NAMES[i + 1]] * delta2
            k = K[K_NAMES[i + 2]] + K[K_NAMES[i + 3]] * delta2
            out.append((axis, delta2, c, k, np.roots([1.0, -c, -k])))
    return out


def _fastest_rate(rigs, prior, max_amplitude):
    """Largest |eigenvalue| [1/s] of the prior's motion over the rigs and the release range."""
    return max(float(np.max(np.abs(m[4]))) for r in rigs for m in _modes(r, prior, max_amplitude))


def analysis_rate(rigs, prior, max_amplitude=DEFAULT_MAX_AMPLITUDE):
    """Samples per second that resolve the sensitivities: :data:`GRID_PER_PERIOD` a period.

    The period is that of the fastest motion: the prior's fastest mode (its largest
    |eigenvalue| / 2 pi, over the rigs and the release range) or the detection
    benchmark's forcing frequency.
    """
    forcing = [v for e in EFFECTS.values() if e.detection
               for k, v in e.detection.fixed.items() if k.endswith(".f")]  # fmt: skip
    fastest = max([_fastest_rate(rigs, prior, max_amplitude) / (2 * np.pi), *forcing])
    return GRID_PER_PERIOD * fastest


def _rig_name(rig, i):
    return rig.source or f"rig {i + 1}"


def _inertia(rig, key):
    """``Iy = 0.00051 slug·ft²``: the inertia ``key`` of the rig, with its unit."""
    u = rig.units
    return f"{key} = {getattr(rig, key):.3g} {u['mass']}·{u['length']}²"


def _check_motion(rigs, prior, frame_rate, film_seconds, max_amplitude):
    """Refuse a prior and rig whose releases give no usable bounds, naming the cause.

    A bound needs a motion the film follows: one that oscillates about zero (a restoring
    moment over the release range), is slower than the frames' Nyquist frequency, and
    completes a cycle within the film (over a fraction of a cycle the sensitivities to
    stiffness, damping and the initial state are nearly proportional, and the information
    matrix singular to round-off).
    """
    for i, rig in enumerate(rigs):
        name = _rig_name(rig, i)
        for axis, delta2, _, k, rates in _modes(rig, prior, max_amplitude):
            _, inertia, _, _, stiffness = next(a for a in _AXES if a[0] == axis)
            if k >= 0:
                given = (stiffness, stiffness[:-1] + "2")[: 1 + bool(delta2)]
                verb = "give" if delta2 else "gives"
                given = ", ".join(f"{c} = {prior.get(c, 0.0):g}" for c in given)
                raise InputError(
                    f"prior: {given} {verb} no restoring moment in {axis} at δ = "
                    f"{np.degrees(np.sqrt(delta2)):.0f}° ({name}: stiffness {k:+.3g} 1/s²): a "
                    "release would diverge, not oscillate; give a prior of a stable model"
                )
            fastest = float(np.max(np.abs(rates)))
            nyquist = frame_rate / 2
            if fastest / (2 * np.pi) > nyquist:
                raise InputError(
                    f"{name}: the {axis} motion at the prior is faster than the frames: rate "
                    f"{fastest:.3g} 1/s ({fastest / (2 * np.pi):.3g} Hz) against the Nyquist "
                    f"frequency {nyquist:.3g} Hz of {frame_rate:g} frames/s "
                    f"({_inertia(rig, inertia)}); check {inertia} or film faster"
                )
            cycles = film_seconds * np.sqrt(-k) / (2 * np.pi)
            if delta2 == 0.0 and cycles < 1.0:
                raise InputError(
                    f"{name}: the {axis} mode at the prior ({np.sqrt(-k) / (2 * np.pi):.3g} "
                    f"Hz) completes {cycles:.2g} of a cycle in the {film_seconds:g} s film: "
                    "too little motion to tell stiffness from damping; film at least "
                    f"{2 * np.pi / np.sqrt(-k):.3g} s or check {_inertia(rig, inertia)}"
                )


def _check_cost(rigs, prior, frame_rate, grid_rate, max_amplitude, film_seconds):
    """Refuse, before any work, a film whose candidates would cost over MAX_PLAN_STEPS each.

    A candidate integrates its film on the analysis grid (the frames, or the coarser
    :func:`analysis_rate` grid) with the integrator's substeps, which the fastest mode
    sets (``fitting._model``: the cheaper of RK4 and DP5 at their step accuracies).
    """
    fastest = _fastest_rate(rigs, prior, max_amplitude)
    substeps = fastest * min(1.0 / RK4_STEP_ACCURACY, DP5_COST / DP5_STEP_ACCURACY)
    rate = min(frame_rate, grid_rate) + substeps
    steps = film_seconds * rate
    if steps > MAX_PLAN_STEPS:
        raise InputError(
            f"a film of {film_seconds:g} s: a candidate would cost {steps:.3g} samples and "
            f"integration steps ({rate:.3g} a second of film), over the plan's limit "
            f"{MAX_PLAN_STEPS:.3g}; plan at most {MAX_PLAN_STEPS / rate:.3g} s (film_seconds, "
            "--film-seconds)"
        )


def _score(prediction, target):
    rel = [prediction.relative[c] for c in target]
    return float(np.sqrt(np.mean(np.square(rel)))) if np.all(np.isfinite(rel)) else np.inf


def note_schedule(film_seconds, condition=0):
    """The Note's own releases: one, from 28 deg in both axes, over the whole film."""
    a = np.radians(28.0)
    return Schedule("Note: 1 x (28°, 28°)", (Release(a, a, film_seconds, condition),))


def candidate_schedules(n_conditions_, film_seconds, max_amplitude, amplitudes=None,
                        releases=(1, 2, 3, 4)):  # fmt: skip
    """Candidate schedules at one total film length.

    Per amplitude A (default 10 deg up to ``max_amplitude`` in 5 deg steps, and the maximum
    itself) and number of releases n: "combined" releases from (A, A) and "single-axis"
    pairs (alpha from A with beta locked, then beta from A with alpha locked), each release
    ``film_seconds / n`` long, spread over the tunnel conditions in turn.
    """
    if amplitudes is None:
        top = float(np.degrees(max_amplitude))
        amplitudes = sorted({*np.arange(10.0, top, 5.0), top})
        amplitudes = [np.radians(a) for a in amplitudes]
    out = []
    for a in amplitudes:
        for n in releases:
            for kind in KINDS:
                if kind == "single-axis" and n % 2:
                    continue
                length = film_seconds / n
                rel = []
                for i in range(n):
                    c = i % n_conditions_ if n >= n_conditions_ else 0
                    if kind == "combined":
                        rel.append(Release(a, a, length, c))
                    else:
                        # alternate the axes, and the conditions pair by pair
                        c = (i // 2) % n_conditions_ if n >= 2 * n_conditions_ else 0
                        rel.append(Release(a, None, length, c) if i % 2 == 0
                                   else Release(None, a, length, c))  # fmt: skip
                name = f"{n} x {kind} {np.degrees(a):.0f}°"
                out.append(Schedule(name, tuple(rel)))
    return out


def plan(rig, prior, *, noise=DEFAULT_NOISE, frame_rate=250.0, film_seconds=3.0,
         max_amplitude=DEFAULT_MAX_AMPLITUDE, target=DELTA2_DAMPING, schedules=None,
         thresholds=True):  # fmt: skip
    """Predict the bounds of candidate release schedules and recommend one.

    Parameters
    ----------
    rig : Rig or path, or a sequence of them
        The tunnel conditions available (one rig each); coefficients refer to the first.
    prior : mapping
        Prior coefficients (``Cma0`` ... ``Cnr2``; missing ones are zero): Table 1's
        simulation column (``synth.TABLE1_SIMULATION``) or a fit's ``coefficients_values``.
    noise : float
        Measurement noise, 1 sigma, on alpha and beta [rad].
    frame_rate : float
        [frames/s].
    film_seconds : float
        Total film length of a schedule [s] (the budget every candidate shares).
    max_amplitude : float
        Largest safe initial angle of the rig [rad].
    target : sequence of str
        Coefficients whose relative sigma (RMS over them) the recommendation minimises.
    schedules : sequence of Schedule, optional
        The candidates (default :func:`candidate_schedules`).
    thresholds : bool
        Also predict the effects' detection thresholds for the recommended schedule and the
        Note's.

    Returns
    -------
    Plan

    Raises
    ------
    InputError
        Bad noise, frame rate, film length, amplitude, prior or target; a prior and rig
        whose releases give no usable bounds (no restoring moment, a motion faster than the
        frames' Nyquist frequency, under a cycle in the film, a divergent motion, no
        candidate that pins the target); a film whose candidates would cost over
        :data:`MAX_PLAN_STEPS` each (checked before any work).
    """
    rigs = tuple(as_rigs(rig, 1) if not isinstance(rig, list | tuple) else as_rigs(rig, len(rig)))
    prior = dict(prior)
    unknown = sorted(set(prior) - set(COEFFICIENT_NAMES))
    if unknown:
        raise InputError(f"prior: unknown coefficient(s) {unknown}; expected "
                         f"{', '.join(COEFFICIENT_NAMES)}")  # fmt: skip
    for name, value in prior.items():
        if not np.isfinite(value):
            raise InputError(f"prior: {name} = {value!r} is not a finite number")
    for label, value in (
        ("noise", noise),
        ("frame_rate", frame_rate),
        ("film_seconds", film_seconds),
        ("max_amplitude", max_amplitude),
    ):
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"{label} = {value!r} must be a positive number")  # fmt: skip
    if max_amplitude >= np.radians(90.0):
        raise InputError(
            f"max_amplitude = {np.degrees(max_amplitude):.3g} deg: a gimbal release is below 90"
        )
    target = tuple(target)
    bad = [t for t in target if t not in COEFFICIENT_NAMES]
    if bad or not target:
        raise InputError(
            f"target {', '.join(bad) or '(empty)'}: choose from {', '.join(COEFFICIENT_NAMES)}"
        )
    _check_motion(rigs, prior, frame_rate, film_seconds, max_amplitude)
    zero = [t for t in target if not prior.get(t)]
    if zero:
        raise InputError(
            f"target {', '.join(zero)}: the prior is 0, so the relative σ the recommendation "
            "minimises is undefined; give a prior with it or choose another target"
        )
    if schedules is None:
        schedules = candidate_schedules(len(rigs), film_seconds, max_amplitude)
    grid_rate = analysis_rate(rigs, prior, max_amplitude)
    _check_cost(rigs, prior, frame_rate, grid_rate, max_amplitude,
                max([film_seconds, *(s.film_seconds for s in schedules)]))  # fmt: skip
    predictions = []
    for s in schedules:
        p = predict(s, rigs, prior, noise, frame_rate, grid_rate=grid_rate)
        predictions.append(Prediction(s, p.sigma, p.relative, {}, _score(p, target)))
    best = min(predictions, key=lambda p: p.score)
    if not np.isfinite(best.score):
        raise InputError(
            f"prior and rig: no candidate schedule of {film_seconds:g} s pins "
            f"{', '.join(target)} (the information on them is zero or singular to "
            "round-off); check the prior coefficients, or film longer"
        )
    reference = note_schedule(film_seconds)
    ref = predict(reference, rigs, prior, noise, frame_rate, thresholds, grid_rate)
    ref = Prediction(reference, ref.sigma, ref.relative, ref.thresholds, _score(ref, target))
    if thresholds:
        full = predict(best.schedule, rigs, prior, noise, frame_rate, True, grid_rate)
        best = Prediction(best.schedule, best.sigma, best.relative, full.thresholds, best.score)
        predictions = [best if p.schedule is best.schedule else p for p in predictions]
    return Plan(tuple(predictions), best, ref, target, float(noise), float(frame_rate), rigs)


def plot_plan(result, coefficient=None, ax=None):
    """Predicted sigma of ``coefficient`` (default the first target) against amplitude.

    One line per kind and number of releases of the candidate schedules (the ``n x kind A°``
    names of :func:`candidate_schedules`); the Note's schedule as a marker.

    Returns
    -------
    matplotlib.axes.Axes
    """
    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.4, 4.2))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    coefficient = coefficient or result.target[0]
    lines = {}
    for p in result.predictions:
        label, _, amplitude = p.schedule.name.rpartition(" ")
        try:
            a = float(amplitude.rstrip("°"))
        except ValueError:
            continue
        lines.setdefault(label, []).append((a, p.sigma[coefficient]))
    for label, points in lines.items():
        points.sort()
        ax.plot(*zip(*points, strict=True), marker="o", markersize=3, label=label)
    if result.reference is not None:
        ax.plot([28.0], [result.reference.sigma[coefficient]], "k*", markersize=10,
                label=result.reference.schedule.name)  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel("release amplitude [deg]")
    ax.set_ylabel(f"predicted σ of {coefficient}")
    ax.set_title(f"{coefficient}: Cramér-Rao bound against amplitude")
    ax.legend(fontsize="small")
    return ax
