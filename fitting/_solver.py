"""The one loop of the estimator: Gauss-Newton with Levenberg-Marquardt safeguarding.

:func:`levenberg_marquardt` owns the control flow of a fit (test convergence, step,
accept or damp, renew the step plans, hold what the data cannot pin) and ends in an
:class:`_Outcome` with its status; :func:`settle_stops` refits a friction fit whose motion
comes to rest from a window before the stop. The problem it works on is
``fitting._problem.Problem``.
"""

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

from fitting._model import refine_plan
from fitting._problem import Problem, axis_parameters

_log = logging.getLogger("fitting")

# Residuals this small relative to the data are floating-point rounding: exact data.
NUMERICAL_FLOOR = 1e-9
# The delta^2 term of each baseline pair and the linear term it corrects.
_DELTA2_PAIRS = {"K2": "K1", "K4": "K3", "K7": "K6", "K9": "K8"}
# A scaled information matrix with an eigenvalue below this fraction of its largest has a
# direction the data do not pin (at double precision, steps along it are noise).
CONDITION_FLOOR = 1e-13
# A measured axis is excited when its model explains its records: the fit must beat a
# straight line through each record's samples of that axis (the motion of an axis whose
# own terms are all zero) by this much in N ln(SRSQ_line / SRSQ_fit), twice the gain in
# log-likelihood. Fitted to white noise, the best damped oscillator gains about what the
# largest of the N/2 periodogram ordinates gives plus its few other parameters,
# 2 ln(N/2) + ~7, under 40 up to N = 10^6 (with its frequency at 37 Hz a release's pure-noise
# yaw channel reported Cnb0 18182 +- 1 %, against 40); a released axis gains thousands.
EXCITATION_GAIN = 50.0
# After a failed fit: an axis whose records scatter about a straight line by less than this
# many times their noise variance has not moved (a motion of amplitude A adds ~A^2 / 4 to
# the noise's 1: below 2, the motion is under twice the noise).
NOISE_ONLY_RATIO = 2.0


@dataclass
class _Outcome:
    p: np.ndarray
    status: str
    message: str
    iterations: int
    evaluation: dict
    R: np.ndarray
    M: np.ndarray | None
    columns: list  # per record, the indices of its unknowns (see Problem.columns)
    whitened_v: list
    plans: list
    free: np.ndarray | None = None


def settle_stops(problem, outcome, options, smoothed):
    """Refit a friction fit whose motion comes to rest, from a window without the stop.

    Exact dry friction makes the likelihood multimodal: one basin per half-cycle at which
    the motion stops for good, a few percent of F apart, and a start whose F is a little
    low (the equation-error start's usually is) converges to a stop one reversal late.
    Before the stop the motion only slips, and there the likelihood is smooth: each record
    is first fitted up to a period before the model's first stick, and the whole record
    is then fitted from there. The better of the two outcomes is kept.
    """
    model = problem.model
    if not np.any(model.friction >= 0) or not outcome.evaluation.get("ok"):
        return outcome
    rates = [2 * axis + 1 for axis in range(2) if model.friction[axis] >= 0]
    ends, stops = [], False
    for record, X, s in zip(problem.records, outcome.evaluation["X"], smoothed, strict=True):
        stuck = np.flatnonzero(np.any(X[1:, rates] == 0.0, axis=1)) + 1
        period = 1.0 / s.dominant_hz if s.dominant_hz > 0 else np.inf
        end = record.t[stuck[0]] - period if len(stuck) else record.t[-1]
        # a window must hold a period and a half at least, or it pins too little
        if len(stuck) and end - record.t[0] >= 1.5 * period:
            stops = True
        else:
            end = record.t[-1]
        ends.append(end)
    if not stops:
        return outcome
    window = Problem(problem.records, model, problem.base_weights, problem.fixed_weights, ends,
                      problem.scales)  # fmt: skip
    window.held = dict(problem.held)
    if int(window.n_obs.sum()) < 2 * window.n:
        return outcome
    # each search starts where the last ended, on the plans renewed up to there
    early = levenberg_marquardt(window, outcome.p, options, outcome.plans)
    if early.status != "converged":
        return outcome
    again = levenberg_marquardt(problem, early.p, options, early.plans)
    return again if _better(problem, again, outcome) else outcome


def hold_unexcited(problem, outcome, options, start):
    """Hold the parameters of each measured axis the records do not excite, and fit again.

    On a converged outcome the test is EXCITATION_GAIN's. A fit that failed (a record of
    noise alone can drive the search to a model that no longer integrates) is tested
    without a model: an axis whose records scatter about a straight line by less than
    NOISE_ONLY_RATIO times their noise (from the spread of successive differences) has
    not moved. An axis that fails keeps its initial conditions (a straight line through its
    noise) and its own parameters are held at zero with the reason, as for an axis no
    record measures; the records are fitted again without them, from the converged
    estimate or, after a failure, from ``start``.
    """
    converged = outcome.status == "converged" and "srsq" in outcome.evaluation
    newly = []
    for axis, name in enumerate(("alpha", "beta")):
        n = int(problem.n_obs[axis])
        own = [p for p in axis_parameters(problem.model, axis) if p not in problem.held]
        if n == 0 or not own:
            continue
        records = zip(problem.records, problem.z, problem.base, strict=True)
        line = sum(_line_srsq(r.t, z[:, axis], w[:, axis]) for r, z, w in records)
        if converged:
            fit = float(outcome.evaluation["srsq"][axis])
            gain = n * math.log(max(line, 1e-300) / max(fit, 1e-300))
            still = gain < EXCITATION_GAIN
            why = (f"the fit gains {gain:.0f} over a straight line, N ln SRSQ ratio; "
                   f"{EXCITATION_GAIN:.0f} needed")  # fmt: skip
        else:
            # (a channel that never changes has no noise to compare with: the failed fit
            # says so itself, see _still_axes)
            variance = _noise_variance(problem, axis)
            ratio = line / (n * variance) if variance > 0 else np.inf
            still = ratio < NOISE_ONLY_RATIO
            why = (f"it scatters about a straight line {ratio:.2f} times its noise variance; "
                   f"{NOISE_ONLY_RATIO:g} needed")  # fmt: skip
        if still:
            reason = f"not excited: the records' {name} does not move above its noise ({why})"
            newly += [(p, reason) for p in own]
    if not newly:
        return outcome
    p = (outcome.p if converged else start).copy()
    for name, reason in newly:
        problem.held[name] = reason
        p[problem.names.index(name)] = 0.0
    return levenberg_marquardt(problem, p, options)


def _noise_variance(problem, axis):
    """The records' noise variance on ``axis`` from successive differences (robust: MAD).

    For white noise the difference of two samples has twice its variance; a motion sampled
    many times a period adds little to it.
    """
    steps = []
    for z, w in zip(problem.z, problem.base, strict=True):
        ok = w[:, axis] > 0
        both = ok[1:] & ok[:-1]
        steps.append(np.diff(z[:, axis])[both] * np.sqrt(w[1:, axis][both]))
    steps = np.concatenate(steps) if steps else np.zeros(0)
    if len(steps) < 2:
        return 0.0
    mad = 1.4826 * float(np.median(np.abs(steps - np.median(steps))))
    return mad * mad / 2.0


def _still_axes(problem):
    """A hint for a singular fit: the measured axes whose every sample is the same value."""
    still = []
    for axis, name in enumerate(("alpha", "beta")):
        values = [z[m[:, axis], axis] for z, m in zip(problem.z, problem.mask, strict=True)]
        values = [v for v in values if len(v)]
        if values and all(np.ptp(v) == 0 for v in values):
            still.append(name)
    if not still:
        return ""
    if len(still) == 2:
        return " (alpha and beta never change: the records hold no motion)"
    return (
        f" ({still[0]} never changes: a locked axis is left out of the file, its columns "
        "absent, for a one-axis release)"
    )


def _line_srsq(t, z, w):
    """Weighted sum of squares of z about its weighted least-squares line in t."""
    sw = float(np.sum(w))
    if sw <= 0:
        return 0.0
    tc = t - float(np.sum(w * t)) / sw
    zc = z - float(np.sum(w * z)) / sw
    stt = float(np.sum(w * tc * tc))
    slope = float(np.sum(w * tc * zc)) / stt if stt > 0 else 0.0
    e = zc - slope * tc
    return float(np.sum(w * e * e))


def _better(problem, a, b):
    """Whether outcome a beats b: converged first, then the lower objective."""
    if (a.status == "converged") != (b.status == "converged"):
        return a.status == "converged"
    cost_a = problem.objective(a.evaluation["srsq"]) if "srsq" in a.evaluation else np.inf
    cost_b = problem.objective(b.evaluation["srsq"]) if "srsq" in b.evaluation else np.inf
    return cost_a < cost_b


def solve_damped(Ms, gs, lam):
    """Scaled LM step (Ms + lam I) step = gs, or None when the matrix is not positive.

    LAPACK's Cholesky factor and solve called directly (what ``scipy.linalg.cho_factor`` and
    ``cho_solve`` call, without their per-call checks: a fit makes a few per iteration).
    """
    damped = Ms + lam * np.eye(len(Ms))
    if not np.all(np.isfinite(damped)):
        return None
    factor, info = dpotrf(damped, lower=False, clean=False)
    if info != 0:
        return None
    step, info = dpotrs(factor, gs, lower=False)
    return step if info == 0 else None


def _stalled(problem, p, iteration, ev, R, M, Jw, vw, plans, free):
    """No step lowers the objective: converged if the residual is at rounding level."""
    rms = np.sqrt(ev["srsq"] / np.maximum(problem.n_obs, 1))
    if np.all(rms <= NUMERICAL_FLOOR * problem.scale):
        message = f"converged to the numerical floor (residual RMS {rms.max():.1e} rad)"
        return _Outcome(p, "converged", message, iteration, ev, R, M, Jw, vw, plans, free)
    message = "stalled: no step lowers the objective (damping exhausted)"
    return _Outcome(p, "stalled", message, iteration, ev, R, M, Jw, vw, plans, free)


def _scaled(M, g, free):
    """The free unknowns' normal equations scaled to a unit diagonal: (Ms, gs, d).

    ``d`` is the square root of the diagonal; where it is zero (no information at all)
    Ms and gs are not finite and the caller reports the fit singular.
    """
    Mf = M[np.ix_(free, free)]
    d = np.sqrt(np.maximum(np.diag(Mf), 0.0))
    if d.all():
        return Mf / np.outer(d, d), g[free] / d, d
    with np.errstate(divide="ignore", invalid="ignore"):
        return Mf / np.outer(d, d), g[free] / d, d


def _hold_unpinned(problem, p, Ms, d, free):
    """Hold the unknowns the data cannot pin; True when any was newly held.

    ``Ms`` and ``d``: the free block of the information matrix scaled by ``d``, the root
    of its diagonal (see :func:`_scaled`). Two tests (a parameter with no information at
    all makes the fit singular instead): a direction of the scaled information matrix below
    CONDITION_FLOOR (the global parameter leading it is held at its current value); a
    delta^2 term whose Cramer-Rao bound times the largest delta^2 of the data exceeds the
    linear term it corrects (the records cannot tell the correction from zero at any
    amplitude they reach: held at zero, its prior).
    """
    if not np.all(d > 0):
        return False  # no information at all: the loop reports the fit singular
    names = [n for n, f in zip(problem.names, free, strict=True) if f]
    w, V = np.linalg.eigh(Ms)
    if w[0] < CONDITION_FLOOR * w[-1]:
        weights = np.abs(V[:, 0]) * np.array([n in problem.model.names for n in names])
        if weights.max() > 0:
            problem.held[names[int(np.argmax(weights))]] = (
                "not identified: the records cannot separate it from the other parameters"
            )
            return True
    # diag(Mf^-1) from the eigen-decomposition of the scaled matrix: Mf^-1 = D^-1 Ms^-1 D^-1
    crb = (V**2 @ (1.0 / w)) / d**2
    values = dict(zip(problem.names, p, strict=True))
    position = {n: i for i, n in enumerate(names)}
    newly = False
    for quad, linear in _DELTA2_PAIRS.items():
        if quad not in position or linear not in values:
            continue
        spread = np.sqrt(max(crb[position[quad]], 0.0)) * problem.delta2_max
        if spread > abs(values[linear]):
            problem.held[quad] = (
                f"delta^2 term not identified: its bound over the records' largest delta^2 "
                f"({np.degrees(np.sqrt(problem.delta2_max)):.2g} deg) exceeds {linear}"
            )
            p[problem.names.index(quad)] = 0.0
            newly = True
    return newly


def levenberg_marquardt(problem, p, options, plans=None):
    """The one loop of the estimator: test convergence, step, accept or damp.

    With automatic steps the RK4 step plan follows the parameters: it is renewed after
    every accepted step (terms that grow during the fit, such as a friction term started
    at zero, can make the motion locally faster). Unknowns the data cannot pin are held
    (``_hold_unpinned``) and the search goes on without them. ``plans``: step plans
    already made for the motion at p (the automatic start's), or None to make them.
    """
    fixed_step = options.hmax is not None
    given = plans is not None and not fixed_step
    if fixed_step:
        plans = [options.hmax] * len(problem.records)
    elif plans is None:
        plans = problem.plan(p)
    ev = problem.evaluate(p, plans, sens=True)
    if not ev["ok"] and given:
        # plans made for a nearby motion (a warm start's) can be too coarse for this one
        plans = problem.plan(p)
        ev = problem.evaluate(p, plans, sens=True)
    if not ev["ok"]:
        return _Outcome(p, "diverged", "the starting point does not integrate", 0, ev,
                        np.ones(2), None, [], [], plans, problem.free())  # fmt: skip
    lam = 1e-4
    cost = problem.objective(ev["srsq"])
    for iteration in range(1, options.max_iterations + 1):
        R = problem.noise_scale(ev["srsq"])
        M, g, Jw, vw = problem.normal_equations(ev, R)
        free = problem.free()
        Ms, gs, d = _scaled(M, g, free)
        while free.any() and _hold_unpinned(problem, p, Ms, d, free):
            free = problem.free()
            ev = problem.evaluate(p, plans, sens=True)
            if not ev["ok"]:
                return _Outcome(p, "diverged", "the model stopped integrating", iteration,
                                ev, R, None, Jw, vw, plans, free)  # fmt: skip
            R = problem.noise_scale(ev["srsq"])
            M, g, Jw, vw = problem.normal_equations(ev, R)
            cost = problem.objective(ev["srsq"])
            Ms, gs, d = _scaled(M, g, free)
        if not np.all(d > 0):
            names = [n for n, f in zip(problem.names, free, strict=True) if f]
            blind = [n for n, di in zip(names, d, strict=True) if not di > 0]
            what = ", ".join(n for n in blind if n in problem.model.names) or "an initial condition"
            message = f"the data carry no information on {what}" + _still_axes(problem)
            return _Outcome(p, "singular", message, iteration, ev, R, None, Jw, vw, plans,
                            free)  # fmt: skip
        # Convergence: the undamped Gauss-Newton step would hardly lower the objective.
        gn = solve_damped(Ms, gs, 1e-12)
        predicted = float(gs @ gn) if gn is not None else np.inf
        if predicted < options.tolerance:
            message = f"converged: a Gauss-Newton step would lower chi-square by {gs @ gn:.1e}"
            return _Outcome(p, "converged", message, iteration, ev, R, M, Jw, vw, plans, free)
        while True:
            step = solve_damped(Ms, gs, lam) if lam > 0 else gn
            if step is not None:
                trial = p.copy()
                trial[free] += step / d
                ev_trial = problem.evaluate(trial, plans, sens=True)
                if ev_trial["ok"] and problem.objective(ev_trial["srsq"]) < cost:
                    p, ev = trial, ev_trial
                    lam = lam / 10 if lam > 1e-9 else 0.0
                    break
            lam = max(lam * 10, 1e-6)
            if lam > 1e10:
                return _stalled(problem, p, iteration, ev, R, M, Jw, vw, plans, free)
        if not fixed_step:
            # Plans only ever refine within a fit: a plan that could also coarsen can
            # flip between two states as the parameters move, and the search never settles.
            theta = p[: problem.n_global]
            renewed = [
                refine_plan(problem.model.plan_from(r.t, X, problem.record_theta(theta, i)), plan)
                for i, (r, X, plan) in enumerate(zip(problem.records, ev["X"], plans, strict=True))
            ]
            if any(not np.array_equal(a, b) for a, b in zip(renewed, plans, strict=True)):
                plans = renewed
                ev = problem.evaluate(p, plans, sens=True)
                if not ev["ok"]:
                    return _Outcome(p, "diverged", "the model stopped integrating", iteration,
                                    ev, R, None, Jw, vw, plans, free)  # fmt: skip
        cost = problem.objective(ev["srsq"])
        _log.info("iteration %d: objective %.9g, damping %.1e", iteration, cost, lam)
        if options.progress is not None:
            options.progress(iteration, cost)
    R = problem.noise_scale(ev["srsq"])
    M, g, Jw, vw = problem.normal_equations(ev, R)
    message = f"not converged after {options.max_iterations} iterations"
    return _Outcome(p, "max_iterations", message, options.max_iterations, ev, R, M, Jw, vw,
                    plans, problem.free())  # fmt: skip
