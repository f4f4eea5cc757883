"""Output-error estimation: Gauss-Newton with Levenberg-Marquardt safeguarding.

Unknowns: the global model parameters (K1..K10 and effect parameters) shared by all
records, and four initial conditions per record. Records flown at different tunnel conditions
share the parameters of the first record's rig; each record's own are those times a diagonal
factor from its rig (``fitting._rig.parameter_scales``), so what they share is the
aerodynamic coefficients (and the torques, rates and angles of the other effects).
Per-channel noise variances are estimated from the residuals at every iteration
(relaxation); the objective is then the concentrated likelihood ``sum_c N_c ln SRSQ_c``,
whose Gauss-Newton step is the weighted least-squares step with weights 1/R_c. With
``noise="sigma"`` the records' sigma columns are the weights as given and the objective is
chi-square.

This module sets a fit up (options, records, weights, the automatic or warm start) and holds
the entry points :func:`fit`, :func:`score_test` and :func:`initial_guess`; the bookkeeping
of one fit is ``fitting._problem``, the loop that solves it ``fitting._solver``.
"""

import contextlib
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fitting._errors import InputError
from fitting._initial import equation_error, equation_errors, initial_state, smooth
from fitting._model import (
    RK4_STEP_ACCURACY,
    START_STEP_ACCURACY,
    build_model,
    canonical_effects,
)
from fitting._problem import Problem
from fitting._records import Record, load_record
from fitting._result import FitResult
from fitting._rig import as_rigs, conditions, parameter_scales
from fitting._solver import hold_unexcited, levenberg_marquardt, settle_stops, solve_damped
from fitting._terms import TRENDS
from fitting._terms import effect as lookup_effect
from stabfit_common import (
    a_callable,
    boolean,
    checked_options,
    none,
    number_mapping,
    one_of,
    positive,
    whole,
)

NOISE_MODES = ("auto", "estimate", "sigma")
# The Coulomb smooth-sign width relative to the record's peak angular rate (the fit itself
# integrates friction exactly; the smooth sign serves the starting regressions and screening).
COULOMB_WIDTH_FRACTION = 1e-4


@checked_options(
    InputError,
    max_iterations=whole(1),
    tolerance=positive(),
    noise=one_of(*NOISE_MODES),
    coloured=boolean(),
    hmax=positive() | none(),
    warm_start_new=one_of("zero", "equation_error") | number_mapping(),
    progress=a_callable() | none(),
)
@dataclass(frozen=True)
class Options:
    """Estimator settings (all have working defaults).

    Attributes
    ----------
    max_iterations : int
        Accepted-or-rejected LM iterations before giving up.
    tolerance : float
        Converged when the Gauss-Newton step would lower the objective by less than this
        (in chi-square units: the step is then under sqrt(tolerance) standard deviations).
    noise : {"auto", "estimate", "sigma"}
        "auto": sigma columns (when every record has them) as relative weights with a
        per-channel scale estimated from the residuals; "estimate": ignore sigma columns;
        "sigma": sigma columns as absolute weights.
    coloured : bool
        Apply the coloured-residual correction to the Cramer-Rao bounds.
    hmax : float or None
        Longest uniform RK4 substep [s]; None plans the steps from the model's local
        eigenvalues (see ``Model.plan``).
    warm_start_new : {"zero", "equation_error"} or dict
        With a warm start (``initial`` a FitResult of the same records), where the
        parameters the earlier fit did not have start: zero, their equation-error
        estimates, or given values by name (the rest at zero).
    progress : callable or None
        Called as ``progress(iteration, objective)`` after each Levenberg-Marquardt
        iteration (the command line drives a progress bar with it on long records; the
        same goes to the ``fitting`` logger at INFO level).
    """

    max_iterations: int = 60
    tolerance: float = 1e-6
    noise: str = "auto"
    coloured: bool = True
    hmax: float | None = None
    warm_start_new: str | dict = "zero"
    progress: Callable | None = None


_DEFAULT_OPTIONS = Options()


def _check_axes(records, model):
    """Refuse effects that act on, or read, an axis that no record measures."""
    measured = np.any([r.measured_axes for r in records], axis=0)
    if measured.all():
        return
    quiet = ("alpha", "beta")[int(np.flatnonzero(~measured)[0])]
    for name in model.effects:
        effect = lookup_effect(name)
        axes = {t.axis for t in effect.terms} | {t.variable // 2 for t in effect.terms}
        if effect.axis is not None:
            axes.add(effect.axis)
        if effect.kind == "output" or any(not measured[a] for a in axes):
            raise InputError(
                f"effect {name!r} needs both axes, but no record measures {quiet} "
                "(one-axis releases)"
            )


def as_records(records):
    """The records of a fit or diagnosis: loaded, each release once, with distinct names.

    Parameters
    ----------
    records : Record, path, or sequence of them

    Returns
    -------
    list of Record
        Records that share a name are told apart by their position (``run_1``, ``run_2``).

    Raises
    ------
    InputError
        No records, or one release given twice: the same file, or records identical in
        time and angles under other names (it would count twice, every sigma too small by
        sqrt 2).
    """
    if isinstance(records, Record | str | Path):
        records = [records]
    out, labels, files = [], [], []
    for r in records:
        out.append(r if isinstance(r, Record) else load_record(r))
        labels.append(f"record {r.name!r}" if isinstance(r, Record) else str(r))
        files.append(None if isinstance(r, Record) else Path(r).resolve())
    if not out:
        raise InputError("no records to fit")
    # a cheap key groups the records that may be equal; only those are compared in full
    groups = {}
    for i, r in enumerate(out):
        key = (len(r), r.t[:1].tobytes(), r.t[-1:].tobytes())
        for j in groups.setdefault(key, []):
            pairs = ((r.t, out[j].t), (r.alpha, out[j].alpha), (r.beta, out[j].beta))
            if not all(np.array_equal(a, b, equal_nan=True) for a, b in pairs):
                continue
            first, second = labels[j], labels[i]
            if first == second:
                first, second = f"{first} (input {j + 1})", f"{second} (input {i + 1})"
            same_file = files[i] is not None and files[i] == files[j]
            what = (
                "are the same file"
                if same_file
                else "hold the same release (identical times and angles)"
            )
            raise InputError(
                f"{first} and {second} {what}: fitted twice it would count double, every "
                "sigma too small by sqrt 2; give each release once"
            )
        groups[key].append(i)
    names = [r.name for r in out]
    if len(set(names)) != len(names):
        out = [replace(r, name=f"{r.name}_{i + 1}") for i, r in enumerate(out)]
    return out


def _weights(records, noise):
    have = all(r.sigma is not None for r in records)
    if noise == "sigma" and not have:
        missing = next(r.name for r in records if r.sigma is None)
        raise InputError(
            f"{missing}: noise='sigma' needs sigma_alpha and sigma_beta columns in every record"
        )
    if noise in ("auto", "sigma") and have:
        return [1.0 / np.nan_to_num(r.sigma, nan=1.0) ** 2 for r in records], noise == "sigma"
    return [np.ones((len(r), 2)) for r in records], False


def _start(model, smoothed, problem, hmax):
    """Pick the better of the full and the linear-only equation-error starts.

    Each candidate is integrated at the step its own local rate asks for along the
    smoothed motion (or ``hmax``), whatever the sampling rate. Returns the start and the
    step plans for its integrated motion (None with ``hmax``).
    """
    x0 = np.concatenate([initial_state(s) for s in smoothed])
    best = None
    # the full and the linear-only regressions
    for theta in equation_errors(model, smoothed, (False, True), problem.record_scales()):
        p = np.r_[theta, x0]
        # coarse first: this integration only ranks the candidates and plans the search,
        # and its error (~(4 x)^4 that of the fit's step) is orders below any record's noise;
        # the fit's own step only if that one fails (made only then)
        tries = ([hmax] * len(smoothed),) if hmax else (
            [model.step_for(s.t, s.X, problem.record_theta(theta, r), accuracy)
             for r, s in enumerate(smoothed)]
            for accuracy in (START_STEP_ACCURACY, RK4_STEP_ACCURACY)
        )  # fmt: skip
        for steps in tries:
            ev = problem.evaluate(p, steps, sens=False)
            if ev["ok"]:
                break
        if ev["ok"]:
            cost = problem.objective(ev["srsq"])
            if best is None or cost < best[0]:
                best = (cost, p, ev["X"])
    if best is None:
        raise InputError(
            "could not find a starting point: the equation-error model diverges; "
            "check that the record is a free oscillation in radians"
        )
    _, p, motions = best
    if hmax:
        return p, None
    theta = p[: problem.n_global]
    plans = [
        model.plan_from(r.t, X, problem.record_theta(theta, i))
        for i, (r, X) in enumerate(zip(problem.records, motions, strict=True))
    ]
    return p, plans


def _starting_point(problem, smoothed, initial, hmax, new_parameters="zero"):
    """Starting unknowns: global parameters, then the initial conditions of each record."""
    model, records = problem.model, problem.records
    if _warm(initial, records):
        # an earlier fit of the same records: its optimum, with the new parameters at zero
        # or at their equation-error estimates (nonconvex terms such as dry friction with
        # stick phases are better started near their size than at zero)
        new = dict.fromkeys(model.names, 0.0)
        if isinstance(new_parameters, dict):
            new |= {k: float(v) for k, v in new_parameters.items() if k in new}
        elif new_parameters == "equation_error":
            theta = equation_error(model, smoothed, scales=problem.record_scales())
            new = dict(zip(model.names, theta, strict=True))
        values = new | dict(zip(initial.names, initial.values, strict=True))
        # its step plans still hold: they were renewed along its own search up to its
        # optimum, where the new terms start (at zero, or small), and the search renews them
        # after every accepted step (see levenberg_marquardt)
        problem.start_plans = [np.asarray(plan, dtype=np.int64) for plan in initial.plans]
        return np.r_[model.vector(values), initial.initial_conditions.ravel()]
    p = _automatic_start(problem, smoothed, hmax)
    if isinstance(initial, FitResult):
        initial = dict(zip(initial.names, initial.values, strict=True))
    if initial:
        theta = model.vector(dict(initial), default=np.nan)
        p[: len(theta)] = np.where(np.isnan(theta), p[: len(theta)], theta)
        problem.start_plans = None  # the start's motion is no longer this one
    return p


def _automatic_start(problem, smoothed, hmax):
    """The equation-error start of every unknown (see :func:`_start`)."""
    p, plans = _start(problem.model, smoothed, problem, hmax)
    problem.start_plans = plans
    return _zero_held(problem, p)


def _warm(initial, records):
    """Whether ``initial`` is a fit of these very records to start from."""
    return (
        isinstance(initial, FitResult)
        and initial.model is not None
        and initial.initial_conditions.shape == (len(records), 4)
        and all(
            len(t) == len(r.t) and np.array_equal(t, r.t)
            for t, r in zip(initial.times, records, strict=True)
        )
    )


def _setup(records, effects, options, initial, rigs=None):
    """The problem to solve and its starting unknowns (``rigs``: one per record, or None)."""
    smoothed = [smooth(r) for r in records]
    if _warm(initial, records):
        width = initial.model.coulomb_width
    else:
        peak_rate = max(float(np.max(np.abs(s.X[:, [1, 3]]))) for s in smoothed)
        width = max(COULOMB_WIDTH_FRACTION * peak_rate, 1e-9)
    model = build_model(effects, coulomb_width=width)
    n_unknowns = len(model.parameters) + 4 * len(records)
    _check_axes(records, model)
    trends = [e for e in model.effects if e in TRENDS]
    if trends and (rigs is None or conditions(rigs) < 2):
        raise InputError(
            f"effect {trends[0]!r} needs records at two or more dynamic pressures (a rig per "
            "record); at one tunnel condition it is the coefficient itself"
        )
    scales = parameter_scales(model.parameters, rigs) if rigs is not None else None
    base, fixed = _weights(records, options.noise)
    problem = Problem(records, model, base, fixed, scales=scales)
    if _warm(initial, records):
        problem.held.update({n: why for n, why in initial.held.items() if n in problem.names})
    n_unknowns -= len(problem.held)
    n_obs = int(problem.n_obs.sum())
    if n_obs < 2 * n_unknowns:
        names = ("record " if len(records) == 1 else "records ") + ", ".join(
            repr(r.name) for r in records
        )
        raise InputError(
            f"{names}: {n_obs} measured values for {n_unknowns} unknowns; a record "
            "this short cannot be fitted (give at least twice as many samples as unknowns)"
        )
    p = _starting_point(problem, smoothed, initial, options.hmax, options.warm_start_new)
    return problem, _zero_held(problem, p), smoothed


def _zero_held(problem, p):
    """Unknowns held at zero (locked axes, their prior) set so in a start vector."""
    for i, name in enumerate(problem.names):
        if problem.held.get(name) == "axis locked" or name in _held_at_zero(problem):
            p[i] = 0.0
    return p


def _held_at_zero(problem):
    """Held parameters whose value is their prior, zero (delta^2 terms, unmeasured axes)."""
    return {
        n
        for n, why in problem.held.items()
        if why.startswith(("no record measures", "delta^2 term"))
    }


@functools.cache
def _blas():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


#: Records of this many samples in all run their linear algebra on one BLAS thread too.
SERIAL_BLAS_SAMPLES = 6000


def _serial_blas(records):
    """BLAS and LAPACK on one thread for the duration of a fit of several records or a long one.

    A combined fit's matrices have tens of unknowns; OpenBLAS's threads, woken and spinning
    for each such call, doubled the CPU time of a 16-release fit on 2 cores and made its
    cost grow faster than the records (benchmarks/fit_scale.py). With one or two records
    (at most 22 unknowns) the calls stay on one thread anyway, and switching the pool costs
    more than the fit's linear algebra (measured: +30 % of a Table-1 fit). A long record's
    tall least-squares problems (the equation-error start's) wake them too: at 12 000
    samples and more the fit took twice the CPU of its wall time.
    """
    if len(records) <= 2 and sum(len(r) for r in records) < SERIAL_BLAS_SAMPLES:
        return contextlib.nullcontext()
    return _blas().limit(limits=1, user_api="blas")


def _options(options, kwargs):
    unknown = sorted(set(kwargs) - set(Options.__dataclass_fields__))
    if unknown:
        raise InputError(
            f"unknown fit option(s) {', '.join(unknown)}; "
            f"choose from {', '.join(Options.__dataclass_fields__)}"
        )
    options = options or _DEFAULT_OPTIONS
    # Options is frozen and checks itself at construction: no copy without overrides
    return replace(options, **kwargs) if kwargs else options


def score_test(records, effects, current, options=None, **kwargs):
    """Lagrange-multiplier (score) statistic for adding effects to a converged fit.

    The score g^T M^-1 g of the extended model at the current optimum (new parameters at
    zero) is asymptotically the likelihood-ratio statistic, at the cost of one integration.

    Parameters
    ----------
    records : sequence of Record
        The records ``current`` was fitted to.
    effects : iterable of str
        The extended model's effects (``current``'s plus the candidates).
    current : FitResult

    Returns
    -------
    statistic : float
    step : dict
        One Gauss-Newton step of the new parameters from zero (a first estimate).
    """
    options = _options(options, kwargs)
    records = as_records(records)
    with _serial_blas(records):
        return _score_test(records, effects, current, options)


def _score_test(records, effects, current, options):
    problem, p, _ = _setup(records, effects, options, current, current.rigs or None)
    # the new terms are zero at the start: the motion, hence its step plan, is current's
    plans = [options.hmax] * len(records) if options.hmax else current.plans
    ev = problem.evaluate(p, plans, sens=True)
    if not ev["ok"]:
        return float("nan"), {}
    M, g, _, _ = problem.normal_equations(ev, problem.noise_scale(ev["srsq"]))
    free = problem.free()
    M, g = M[np.ix_(free, free)], g[free]
    d = np.sqrt(np.diag(M))
    if not np.all(d > 0):
        return float("nan"), {}
    step = solve_damped(M / np.outer(d, d), g / d, 1e-12)
    if step is None:
        return float("nan"), {}
    names = [n for n, f in zip(problem.names, free, strict=True) if f]
    values = step / d
    new = {
        n: float(v)
        for n, v in zip(names, values, strict=True)
        if n in problem.model.names and n not in current.names
    }
    return float((g / d) @ step), new


def initial_guess(records, effects=()):
    """The automatic start of :func:`fit`: ``(names, p0)``.

    ``p0`` holds the global parameters in ``names`` order, then [alpha, alpha_dot, beta,
    beta_dot] at the first sample of each record. For comparisons with other estimators.
    """
    problem, p, _ = _setup(as_records(records), effects, Options(noise="estimate"), None)
    return problem.model.names, p


def fit(records, rig, effects=(), *, initial=None, options=None, **kwargs):
    """Fit the equations of motion to one or more records by output error.

    Parameters
    ----------
    records : Record, path, or sequence of them
        Releases sharing one set of aerodynamic coefficients (each has its own initial
        conditions).
    rig : Rig or path, or a sequence of them
        The rig physics: one for all records, or one per record (releases at several tunnel
        conditions: speed, density or dynamic pressure, model inertia). The shared
        parameters, ``values`` and K1..K10, are those of the first record's rig; each
        record's own are its rig's scale times the shared coefficients (``record_scales``).
    effects : iterable of str or comma-separated str
        Effects added to the baseline model (the vocabulary of docs/contracts.md).
    initial : mapping or FitResult, optional
        Starting values of parameters by name (the rest from the automatic start), or an
        earlier fit of the same records to start from (a warm start: its optimum, with
        the parameters it did not have at zero).
    options : Options, optional
    **kwargs
        Overrides of :class:`Options` fields.

    Returns
    -------
    FitResult
        ``bool(result)`` is False unless the estimate converged.
    """
    options = _options(options, kwargs)
    effects = canonical_effects(effects)  # names checked before any work on the records
    records = as_records(records)
    rigs = as_rigs(rig, len(records))
    started = time.perf_counter()
    with _serial_blas(records):
        problem, p, smoothed = _setup(records, effects, options, initial, rigs)
        outcome = levenberg_marquardt(problem, p, options, problem.start_plans)
        outcome = settle_stops(problem, outcome, options, smoothed)
        outcome = hold_unexcited(problem, outcome, options, p)
        seconds = time.perf_counter() - started
        return FitResult.build(problem, rigs, outcome, seconds, options.coloured)
