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
"""

import contextlib
import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.linalg

from fitting._errors import InputError
from fitting._initial import equation_error, initial_state, smooth
from fitting._integrate import lagged_products
from fitting._model import build_model, canonical_effects
from fitting._records import Record, load_record
from fitting._result import FitResult
from fitting._rig import as_rigs, conditions, parameter_scales
from fitting._terms import STATE_NAMES, TRENDS
from fitting._terms import effect as lookup_effect
from fitting._uncertainty import sandwich_covariance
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

_log = logging.getLogger("fitting")

NOISE_MODES = ("auto", "estimate", "sigma")
# Residuals this small relative to the data are floating-point rounding: exact data.
NUMERICAL_FLOOR = 1e-9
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


class _Problem:
    """The data and the bookkeeping of one fit; owns no control flow."""

    def __init__(self, records, model, base_weights, fixed_weights, ends=None, scales=None):
        self.records = records
        self.model = model
        self.n_global = len(model.parameters)
        # per record, the factor from the shared parameters to the record's own (its rig)
        self.scales = np.ones((len(records), self.n_global)) if scales is None else scales
        self.varies = bool(np.any(self.scales != 1.0))
        self.n = self.n_global + 4 * len(records)
        self.z = [np.nan_to_num(r.measured) for r in records]
        # a locked axis of a one-axis release is not a measurement
        self.mask = [np.isfinite(r.measured) & r.measured_axes[None, :] for r in records]
        if ends is not None:
            # a window: each record's samples after its end time leave the objective
            self.mask = [m & (r.t <= end)[:, None] for m, r, end in zip(self.mask, records, ends,
                                                                        strict=True)]  # fmt: skip
        self.base_weights = base_weights
        self.base = [np.where(m, w, 0.0) for m, w in zip(self.mask, base_weights, strict=True)]
        self.fixed_weights = fixed_weights
        self.n_obs = np.array([sum(int(m[:, c].sum()) for m in self.mask) for c in (0, 1)])
        # per-channel RMS of the data, the yardstick of the numerical floor
        squares = sum(
            np.sum(np.where(m, z, 0.0) ** 2, axis=0) for m, z in zip(self.mask, self.z, strict=True)
        )
        self.scale = np.sqrt(squares / np.maximum(self.n_obs, 1))
        self.names = model.names + tuple(
            f"{r.name}.{state}" for r in records for state in STATE_NAMES
        )
        # unknowns not estimated: name -> why (a locked axis, a direction the data cannot pin)
        self.held = {}
        for r, record in enumerate(records):
            for axis in np.flatnonzero(~record.measured_axes):
                for k in (2 * axis, 2 * axis + 1):
                    self.held[self.names[self.n_global + 4 * r + k]] = "axis locked"
        for axis in np.flatnonzero(~np.any([r.measured_axes for r in records], axis=0)):
            for name in _axis_parameters(model, axis):
                self.held[name] = f"no record measures {('alpha', 'beta')[axis]}"
        # largest delta^2 of the data: the yardstick of the delta^2 terms' identifiability
        self.delta2_max = max(
            float(np.nanmax(np.where(m, r.measured, 0.0) ** 2 @ np.ones(2)))
            for r, m in zip(records, self.mask, strict=True)
        )
        # step plans of the automatic start's own integration (None: plan from scratch)
        self.start_plans = None

    def columns(self, r):
        """Indices of record r's unknowns: the global parameters, then its initial state."""
        return np.r_[np.arange(self.n_global), self.n_global + 4 * r + np.arange(4)]

    def free(self):
        """Boolean mask of the unknowns being estimated."""
        return np.array([n not in self.held for n in self.names])

    def unpack(self, p):
        theta = p[: self.n_global]
        x0 = [
            p[self.n_global + 4 * r : self.n_global + 4 * r + 4] for r in range(len(self.records))
        ]
        return theta, x0

    def record_scales(self):
        """The per-record factors, or None at one tunnel condition."""
        return self.scales if self.varies else None

    def chain(self, r):
        """d(record r's own unknowns)/d(its shared ones), diagonal; None at one condition."""
        return np.r_[self.scales[r], np.ones(4)] if self.varies else None

    def record_theta(self, theta, r):
        """Record r's own global parameters from the shared ones."""
        return theta * self.scales[r] if self.varies else theta

    def plan(self, p):
        """RK4 step plans of every record at unknowns p (see ``Model.plan``)."""
        theta, x0 = self.unpack(p)
        return [
            self.model.plan(rec.t, self.record_theta(theta, r), x0[r])
            for r, rec in enumerate(self.records)
        ]

    def evaluate(self, p, plans, sens):
        """Predictions, residuals and per-channel weighted SRSQ at parameters p.

        ``plans``: per record, a step plan or a longest step [s]. With ``sens`` the
        per-channel normal equations of each record are summed during the integration
        (``"normal"``: per record, (M_c, g_c) over its columns, see :meth:`columns`); the
        Jacobian itself is never stored.
        """
        theta, x0 = self.unpack(p)
        out = {"y": [], "v": [], "normal": [], "rows": [], "X": [], "ok": True}
        srsq = np.zeros(2)
        for r, record in enumerate(self.records):
            own = self.record_theta(theta, r)
            if sens:
                keep = len(record) <= KEEP_ROWS_SAMPLES
                rows = np.empty((len(record), 2, self.n_global + 4)) if keep else None
                X, _, Mc, gc, _, ok = self.model.normal(
                    record.t, own, x0[r], plans[r], self.z[r], self.base[r], rows=rows
                )
                d = self.chain(r)
                if d is not None:  # d(own)/d(shared) is diagonal: scale rows and columns
                    Mc, gc = Mc * d[:, None] * d[None, :], gc * d
                    if rows is not None:
                        rows *= d
                out["normal"].append((Mc, gc))
                out["rows"].append(rows)
            else:
                X, _, ok = self.model.simulate(record.t, own, x0[r], plans[r])
            y, _ = self.model.output(X, None, own, record.t)
            out["X"].append(X)
            if not ok or not np.all(np.isfinite(y)):
                out["ok"] = False
                return out
            v = np.where(self.mask[r], self.z[r] - y, 0.0)
            srsq += np.sum(self.base[r] * v * v, axis=0)
            out["y"].append(y)
            out["v"].append(v)
        out["srsq"] = srsq
        return out

    def noise_scale(self, srsq):
        """Per-channel variance scale R_c (1 when the weights are fixed)."""
        if self.fixed_weights:
            return np.ones(2)
        tiny = 1e-300 * np.maximum(self.n_obs, 1)
        return np.maximum(srsq, tiny) / np.maximum(self.n_obs, 1)

    def objective(self, srsq):
        if self.fixed_weights:
            return float(np.sum(srsq))
        return float(np.sum(self.n_obs * np.log(np.maximum(srsq, 1e-300))))

    def normal_equations(self, ev, R):
        """Information matrix, gradient and the whitened residuals at noise scale R.

        Each record fills only its own block (the global parameters and its initial
        state): the cost grows with the records, not with their square.

        Returns
        -------
        M, g, columns, whitened_v
            ``columns``: per record, the indices of its unknowns.
        """
        M = np.zeros((self.n, self.n))
        g = np.zeros(self.n)
        columns, whitened_v = [], []
        for r, ((Mc, gc), v) in enumerate(zip(ev["normal"], ev["v"], strict=True)):
            cols = self.columns(r)
            M[np.ix_(cols, cols)] += Mc[0] / R[0] + Mc[1] / R[1]
            g[cols] += gc[0] / R[0] + gc[1] / R[1]
            columns.append(cols)
            whitened_v.append(v * np.sqrt(self.base[r] / R))
        return M, g, columns, whitened_v

    def covariance(self, outcome, free, correct):
        """Covariance of the free unknowns at a converged outcome (see ``_uncertainty``).

        The middle of the coloured-residual sandwich needs products of the Jacobian at
        lags: from the rows a short record kept, or summed on the fly by one more
        integration of a long one.
        """
        theta, x0 = self.unpack(outcome.p)
        kept = outcome.evaluation.get("rows") or [None] * len(self.records)

        def middle(lag_weights):
            total = np.zeros((self.n, self.n))
            for r, record in enumerate(self.records):
                w = self.base[r] / outcome.R
                if kept[r] is not None:
                    lagged = lagged_products(kept[r], w, lag_weights)
                else:
                    *_, lagged, ok = self.model.normal(
                        record.t, self.record_theta(theta, r), x0[r], outcome.plans[r],
                        self.z[r], w, lag_weights,
                    )  # fmt: skip
                    if not ok:
                        return None
                    d = self.chain(r)
                    if d is not None:
                        lagged = lagged * d[:, None] * d[None, :]
                cols = self.columns(r)
                total[np.ix_(cols, cols)] += lagged
            return total[np.ix_(free, free)]

        information = outcome.M[np.ix_(free, free)]
        return sandwich_covariance(middle, outcome.whitened_v, self.mask, information, correct)


# The delta^2 term of each baseline pair and the linear term it corrects.
_DELTA2_PAIRS = {"K2": "K1", "K4": "K3", "K7": "K6", "K9": "K8"}
# Records up to this many samples keep their Jacobian rows (N x 2 x (n_params + 4) doubles,
# 2 MB for a 3 s record at 3000 frames/s) for the coloured-residual correction; longer ones
# are integrated once more to sum its lagged products, so memory stays ~50 bytes a sample.
KEEP_ROWS_SAMPLES = 10_000
# A scaled information matrix with an eigenvalue below this fraction of its largest has a
# direction the data do not pin (at double precision, steps along it are noise).
CONDITION_FLOOR = 1e-13


def _axis_parameters(model, axis):
    """Names of the parameters that act on ``axis`` only (held when it is not measured)."""
    names = set()
    for i in range(len(model.term_int)):
        if model.term_int[i, 0] == axis:
            names.add(model.names[model.term_int[i, 3]])
    for a, f, phi in model.forcing[axis : axis + 1]:
        if a >= 0:
            names.update(model.names[j] for j in (a, f, phi))
    return sorted(names)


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


def _as_records(records):
    if isinstance(records, Record | str | Path):
        records = [records]
    out = []
    for r in records:
        out.append(r if isinstance(r, Record) else load_record(r))
    if not out:
        raise InputError("no records to fit")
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
    for linear_only in (False, True):
        theta = equation_error(model, smoothed, linear_only, problem.record_scales())
        p = np.r_[theta, x0]
        steps = [
            hmax or model.step_for(s.t, s.X, problem.record_theta(theta, r))
            for r, s in enumerate(smoothed)
        ]
        ev = problem.evaluate(p, steps, sens=False)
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
        # after every accepted step (see _levenberg_marquardt)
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
    problem = _Problem(records, model, base, fixed, scales=scales)
    if _warm(initial, records):
        problem.held.update({n: why for n, why in initial.held.items() if n in problem.names})
    n_unknowns -= len(problem.held)
    n_obs = int(problem.n_obs.sum())
    if n_obs < 2 * n_unknowns:
        raise InputError(
            f"{n_obs} measured values for {n_unknowns} unknowns; a record this short cannot "
            "be fitted (give at least twice as many samples as unknowns)"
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


def _serial_blas(records):
    """BLAS and LAPACK on one thread for the duration of a fit of several records.

    A combined fit's matrices have tens of unknowns; OpenBLAS's threads, woken and spinning
    for each such call, doubled the CPU time of a 16-release fit on 2 cores and made its
    cost grow faster than the records (benchmarks/fit_scale.py). With one or two records
    (at most 22 unknowns) the calls stay on one thread anyway, and switching the pool costs
    more than the fit's linear algebra (measured: +30 % of a Table-1 fit).
    """
    if len(records) <= 2:
        return contextlib.nullcontext()
    return _blas().limit(limits=1, user_api="blas")


def _options(options, kwargs):
    unknown = sorted(set(kwargs) - set(Options.__dataclass_fields__))
    if unknown:
        raise InputError(
            f"unknown fit option(s) {', '.join(unknown)}; "
            f"choose from {', '.join(Options.__dataclass_fields__)}"
        )
    return replace(options or Options(), **kwargs)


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
    records = _as_records(records)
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
    step = _solve(M / np.outer(d, d), g / d, 1e-12)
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
    problem, p, _ = _setup(_as_records(records), effects, Options(noise="estimate"), None)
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
    records = _as_records(records)
    rigs = as_rigs(rig, len(records))
    started = time.perf_counter()
    with _serial_blas(records):
        problem, p, smoothed = _setup(records, effects, options, initial, rigs)
        outcome = _levenberg_marquardt(problem, p, options, problem.start_plans)
        outcome = _settle_stops(problem, outcome, options, smoothed)
        seconds = time.perf_counter() - started
        return FitResult.build(problem, rigs, outcome, seconds, options.coloured)


@dataclass
class _Outcome:
    p: np.ndarray
    status: str
    message: str
    iterations: int
    evaluation: dict
    R: np.ndarray
    M: np.ndarray | None
    columns: list  # per record, the indices of its unknowns (see _Problem.columns)
    whitened_v: list
    plans: list
    free: np.ndarray | None = None


def _settle_stops(problem, outcome, options, smoothed):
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
    window = _Problem(problem.records, model, problem.base_weights, problem.fixed_weights, ends,
                      problem.scales)  # fmt: skip
    window.held = dict(problem.held)
    if int(window.n_obs.sum()) < 2 * window.n:
        return outcome
    # each search starts where the last ended, on the plans renewed up to there
    early = _levenberg_marquardt(window, outcome.p, options, outcome.plans)
    if early.status != "converged":
        return outcome
    again = _levenberg_marquardt(problem, early.p, options, early.plans)
    return again if _better(problem, again, outcome) else outcome


def _better(problem, a, b):
    """Whether outcome a beats b: converged first, then the lower objective."""
    if (a.status == "converged") != (b.status == "converged"):
        return a.status == "converged"
    cost_a = problem.objective(a.evaluation["srsq"]) if "srsq" in a.evaluation else np.inf
    cost_b = problem.objective(b.evaluation["srsq"]) if "srsq" in b.evaluation else np.inf
    return cost_a < cost_b


def _solve(Ms, gs, lam):
    """Scaled LM step (Ms + lam I) step = gs, or None when the matrix is not positive."""
    try:
        factor = scipy.linalg.cho_factor(Ms + lam * np.eye(len(Ms)))
    except np.linalg.LinAlgError:
        return None
    return scipy.linalg.cho_solve(factor, gs)


def _stalled(problem, p, iteration, ev, R, M, Jw, vw, plans, free):
    """No step lowers the objective: converged if the residual is at rounding level."""
    rms = np.sqrt(ev["srsq"] / np.maximum(problem.n_obs, 1))
    if np.all(rms <= NUMERICAL_FLOOR * problem.scale):
        message = f"converged to the numerical floor (residual RMS {rms.max():.1e} rad)"
        return _Outcome(p, "converged", message, iteration, ev, R, M, Jw, vw, plans, free)
    message = "stalled: no step lowers the objective (damping exhausted)"
    return _Outcome(p, "stalled", message, iteration, ev, R, M, Jw, vw, plans, free)


def _hold_unpinned(problem, p, M, free):
    """Hold the unknowns the data cannot pin; True when any was newly held.

    Two tests (a parameter with no information at all makes the fit singular instead): a
    direction of the scaled information matrix below CONDITION_FLOOR (the global parameter
    leading it is held at its current value); a delta^2 term whose Cramer-Rao bound times
    the largest delta^2 of the data exceeds the linear term it corrects (the records cannot
    tell the correction from zero at any amplitude they reach: held at zero, its prior).
    """
    names = [n for n, f in zip(problem.names, free, strict=True) if f]
    Mf = M[np.ix_(free, free)]
    d = np.sqrt(np.clip(np.diag(Mf), 0.0, None))
    if not np.all(d > 0):
        return False  # no information at all: the loop reports the fit singular
    Ms = Mf / np.outer(d, d)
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


def _levenberg_marquardt(problem, p, options, plans=None):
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
        while free.any() and _hold_unpinned(problem, p, M, free):
            free = problem.free()
            ev = problem.evaluate(p, plans, sens=True)
            if not ev["ok"]:
                return _Outcome(p, "diverged", "the model stopped integrating", iteration,
                                ev, R, None, Jw, vw, plans, free)  # fmt: skip
            R = problem.noise_scale(ev["srsq"])
            M, g, Jw, vw = problem.normal_equations(ev, R)
            cost = problem.objective(ev["srsq"])
        Mf, gf = M[np.ix_(free, free)], g[free]
        d = np.sqrt(np.diag(Mf))
        if not np.all(d > 0):
            names = [n for n, f in zip(problem.names, free, strict=True) if f]
            blind = [n for n, di in zip(names, d, strict=True) if not di > 0]
            what = ", ".join(n for n in blind if n in problem.model.names) or "an initial condition"
            return _Outcome(p, "singular", f"the data carry no information on {what}",
                            iteration, ev, R, None, Jw, vw, plans, free)  # fmt: skip
        Ms, gs = Mf / np.outer(d, d), gf / d
        # Convergence: the undamped Gauss-Newton step would hardly lower the objective.
        gn = _solve(Ms, gs, 1e-12)
        predicted = float(gs @ gn) if gn is not None else np.inf
        if predicted < options.tolerance:
            message = f"converged: a Gauss-Newton step would lower chi-square by {gs @ gn:.1e}"
            return _Outcome(p, "converged", message, iteration, ev, R, M, Jw, vw, plans, free)
        while True:
            step = _solve(Ms, gs, lam) if lam > 0 else gn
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
                np.maximum(problem.model.plan_from(r.t, X, problem.record_theta(theta, i)), plan)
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
