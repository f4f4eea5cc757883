"""The typed result of a fit, its text report and its fit.json form.

How its numbers print (units, estimates with bounds, the coefficient table) is
``fitting._tables``; where the data came from, ``fitting._provenance``.
"""

from dataclasses import dataclass, field

import numpy as np

from fitting._model import as_plan
from fitting._provenance import default_provenance
from fitting._rig import COEFFICIENT_K, COEFFICIENT_NAMES, K_NAMES, K_to_coefficients
from fitting._tables import fit_table, symmetric_unit
from fitting._terms import STATE_NAMES, TREND_K
from fitting._uncertainty import correlation

SCHEMA = "stabfit.fit/1"
_IC_KEYS = ("alpha_rad", "alpha_dot_rad_s", "beta_rad", "beta_dot_rad_s")


def _mean_weight(problem):
    """Per-channel mean of the base weights over measured samples (1 without sigmas)."""
    total = sum(np.sum(b, axis=0) for b in problem.base)
    return total / np.maximum(problem.n_obs, 1)


def json_safe(value):
    """A JSON-safe copy: numpy scalars to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _held_entry(held, name):
    return {"held": held[name]} if name in held else {}


# ---------------------------------------------------------------- numbers and units


# ---------------------------------------------------------------- numbers and units


class FailedFit(RuntimeError):
    """Raised when the estimates of a fit that did not converge are asked for."""


@dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of :func:`fitting.fit`.

    ``bool(result)`` is ``success``. The estimates of an unconverged fit cannot be read:
    ``parameters``, ``coefficients`` and ``to_dict()`` say it failed instead.

    Attributes
    ----------
    success : bool
    status : str
        "converged", "max_iterations", "stalled", "singular" or "diverged".
    message : str
    iterations : int
    seconds : float
        Wall time of the estimation alone [s].
    effects : tuple of str
    names : tuple of str
        Global parameter names (K1..K10 and effect parameters).
    values, std : ndarray of shape (n_params,)
        Estimates and their Cramer-Rao bounds (coloured-residual corrected).
    covariance, correlation : ndarray of shape (n, n) or None
        Of all unknowns: global parameters first, then 4 initial conditions per record.
    record_names : tuple of str
    initial_conditions : ndarray of shape (n_records, 4)
    initial_conditions_std : ndarray of shape (n_records, 4)
    coefficients_values : dict
    coefficients_std : dict
    coefficients_covariance : ndarray of shape (8, 8) or None
    times, predicted, residuals : list of ndarray
        Per record: t (N,), predicted (N, 2), measured minus predicted (N, 2), NaN where
        missing [s, rad].
    srsq : float
        Sum over both channels of squared residuals [rad^2].
    residual_rms : ndarray of shape (2,) [rad]
    noise_std : ndarray of shape (2,) [rad]
        The per-channel noise level the weights assumed (estimated or from sigma columns).
    n_samples, n_observations, n_unknowns : int
    aic, bic : float
        Gaussian information criteria from SRSQ (BIC = N ln(SRSQ/N) + p ln N).
    bandwidth : int
        Lags summed by the coloured-residual correction.
    colour_factor : float
        Mean ratio of the corrected to the uncorrected variances.
    plans : list of ndarray of shape (N,) of int
        Per record, the RK4 substeps of each sample interval.
    rig : Rig
        The reference rig: the first record's. ``values``, K1..K10 and the coefficients'
        K <-> C conversion refer to it.
    model : Model
        The compiled model (with its Coulomb smooth-sign width), to predict from the fit.
    white_covariance : ndarray of shape (n, n) or None
        The Cramer-Rao bound before the coloured-residual correction (M^-1).
    held : dict
        Unknowns not estimated -> why: an axis a one-axis release locks, or a direction the
        records cannot pin (held at its start value, delta^2 terms at zero). Their std is
        NaN and their covariance rows are zero.
    rigs : tuple of Rig
        One per record (all ``rig`` when the records share one tunnel condition).
    record_scales : ndarray of shape (n_records, n_params) or None
        Per record, the factor from ``values`` to the record's own parameters (None: all
        ones, one tunnel condition).
    """

    success: bool
    status: str
    message: str
    iterations: int
    seconds: float
    effects: tuple
    names: tuple
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray | None
    correlation: np.ndarray | None
    record_names: tuple
    initial_conditions: np.ndarray
    initial_conditions_std: np.ndarray
    coefficients_values: dict
    coefficients_std: dict
    coefficients_covariance: np.ndarray | None
    times: list
    predicted: list
    residuals: list
    srsq: float
    residual_rms: np.ndarray
    noise_std: np.ndarray
    n_samples: int
    n_observations: int
    n_unknowns: int
    aic: float
    bic: float
    bandwidth: int
    colour_factor: float
    plans: list
    rig: object = field(repr=False)
    model: object = field(repr=False, default=None)
    white_covariance: np.ndarray | None = field(repr=False, default=None)
    held: dict = field(default_factory=dict)
    rigs: tuple = field(repr=False, default=())
    record_scales: np.ndarray | None = field(repr=False, default=None)

    def __bool__(self):
        return self.success

    def _require(self):
        if not self.success:
            raise FailedFit(f"the fit did not converge ({self.status}): {self.message}")

    @property
    def parameters(self):
        """Name -> (value, std) of the global parameters."""
        self._require()
        return {
            n: (float(v), float(s))
            for n, v, s in zip(self.names, self.values, self.std, strict=True)
        }

    @property
    def coefficients(self):
        """Coefficient name -> (value, std)."""
        self._require()
        return {
            c: (self.coefficients_values[c], self.coefficients_std[c]) for c in COEFFICIENT_NAMES
        }

    @classmethod
    def build(cls, problem, rigs, outcome, seconds, coloured):
        """Assemble the result from the estimator's final state (internal)."""
        rig = rigs[0]
        model = problem.model
        n_g = problem.n_global
        ev = outcome.evaluation
        covariance = white_covariance = None
        bandwidth, colour = 0, np.nan
        free = outcome.free if outcome.free is not None else np.ones(problem.n, dtype=bool)
        n_free = int(free.sum())
        if outcome.M is not None and outcome.status == "converged":
            cov = problem.covariance(outcome, free, coloured)
            bandwidth, colour = cov.bandwidth, cov.colour_factor
            if cov.covariance is not None:
                # held unknowns are fixed: zero rows and columns (their std is reported NaN)
                covariance = np.zeros((problem.n, problem.n))
                covariance[np.ix_(free, free)] = cov.covariance
                white_covariance = np.zeros((problem.n, problem.n))
                white_covariance[np.ix_(free, free)] = cov.white
                if not problem.fixed_weights:
                    # R_c = SRSQ_c / N_c is the ML variance; undo its bias from the unknowns
                    n_obs = problem.n_obs.sum()
                    covariance = covariance * n_obs / max(n_obs - n_free, 1)
                    white_covariance = white_covariance * n_obs / max(n_obs - n_free, 1)
        std = np.sqrt(np.diag(covariance)) if covariance is not None else np.full(problem.n, np.nan)
        std = np.where(free, std, np.nan)
        success = outcome.status == "converged" and covariance is not None
        status, message = outcome.status, outcome.message
        if outcome.status == "converged" and covariance is None:
            status = "singular"
            message = "converged, but the information matrix is singular: no uncertainty"
        theta = outcome.p[:n_g]
        ics = outcome.p[n_g:].reshape(-1, 4)
        ics_std = std[n_g:].reshape(-1, 4)
        K = dict(zip(model.names[:10], theta[:10], strict=True))
        k_cov = covariance[:10, :10] if covariance is not None else None
        c_values, c_cov = K_to_coefficients(K, rig, k_cov)
        c_std = (
            dict(zip(COEFFICIENT_NAMES, np.sqrt(np.diag(c_cov)), strict=True))
            if c_cov is not None
            else dict.fromkeys(COEFFICIENT_NAMES, np.nan)
        )
        # the initial conditions under their fit.json names (<record>.beta_rad, ...), as in
        # unknown_names and the correlation block
        public = {
            f"{record.name}.{state}": f"{record.name}.{key}"
            for record in problem.records
            for state, key in zip(STATE_NAMES, _IC_KEYS, strict=True)
        }
        held = {public.get(n, n): why for n, why in problem.held.items()}
        for c in COEFFICIENT_NAMES:
            k = COEFFICIENT_K[c]
            if k in held:
                c_std[c] = np.nan
                if held[k].startswith("no record measures"):
                    c_values[c] = np.nan  # an axis no record measures has no coefficients
        times, predicted, residuals = [], [], []
        sq = np.zeros(2)
        for r, record in enumerate(problem.records):
            times.append(record.t)
            if ev.get("ok") and ev.get("y"):
                y = ev["y"][r]
                res = np.where(problem.mask[r], record.measured - y, np.nan)
                sq += np.nansum(res**2, axis=0)
            else:
                y = np.full((len(record), 2), np.nan)
                res = y.copy()
            predicted.append(y)
            residuals.append(res)
        n_obs = int(problem.n_obs.sum())
        srsq = float(sq.sum())
        p = n_free
        log_term = n_obs * np.log(max(srsq, 1e-300) / n_obs)
        return cls(
            success=success,
            status=status,
            message=message,
            iterations=outcome.iterations,
            seconds=seconds,
            effects=model.effects,
            names=model.names,
            values=theta.copy(),
            std=std[:n_g].copy(),
            covariance=covariance,
            correlation=correlation(covariance),
            white_covariance=white_covariance,
            held=held,
            record_names=tuple(r.name for r in problem.records),
            initial_conditions=ics.copy(),
            initial_conditions_std=ics_std.copy(),
            coefficients_values={k: float(v) for k, v in c_values.items()},
            coefficients_std={k: float(v) for k, v in c_std.items()},
            coefficients_covariance=c_cov,
            times=times,
            predicted=predicted,
            residuals=residuals,
            srsq=srsq,
            residual_rms=np.where(
                problem.n_obs > 0, np.sqrt(sq / np.maximum(problem.n_obs, 1)), np.nan
            ),
            noise_std=np.where(
                problem.n_obs > 0,
                np.sqrt(outcome.R / np.where(problem.n_obs > 0, _mean_weight(problem), 1.0)),
                np.nan,
            ),
            n_samples=int(sum(len(r) for r in problem.records)),
            n_observations=n_obs,
            n_unknowns=p,
            aic=float(log_term + 2 * p),
            bic=float(log_term + p * np.log(n_obs)),
            bandwidth=int(bandwidth),
            colour_factor=float(colour),
            plans=[
                as_plan(r.t, plan) for r, plan in zip(problem.records, outcome.plans, strict=True)
            ],
            rig=rig,
            model=model,
            rigs=tuple(rigs),
            record_scales=problem.scales.copy() if problem.varies else None,
        )

    def predict(self, record=0, t=None):
        """Predicted measured (alpha, beta) [rad], shape (N, 2), of one record of the fit.

        ``t`` may extend past the record (a prediction); the step plan is made for it.
        """
        t = self.times[record] if t is None else np.asarray(t, dtype=float)
        x0 = self.initial_conditions[record]
        theta = self.record_values(record)
        plan = self.model.plan(t, theta, x0)
        y, _, ok = self.model.predict(t, theta, x0, plan)
        return y if ok else np.full((len(t), 2), np.nan)

    def record_values(self, record):
        """Record ``record``'s own global parameters (its rig's K), shape (n_params,)."""
        if self.record_scales is None:
            return self.values
        return self.values * self.record_scales[record]

    def record_K(self, record):
        """Record ``record``'s own K1..K10 (trend effects included) and their covariance.

        Returns
        -------
        K : dict
        covariance : ndarray of shape (10, 10) or None
        """
        scale = self.record_scales[record] if self.record_scales is not None else None
        W = np.zeros((10, len(self.names)))
        for j in range(10):
            W[j, j] = 1.0 if scale is None else scale[j]
        for i, n in enumerate(self.names):
            if n in TREND_K:
                W[K_NAMES.index(TREND_K[n]), i] = scale[i] if scale is not None else 0.0
        K = dict(zip(K_NAMES, W @ self.values, strict=True))
        n = len(self.names)
        cov = W @ self.covariance[:n, :n] @ W.T if self.covariance is not None else None
        return K, cov

    def _conditions(self):
        """fit.json ``records``: each record's tunnel condition, own K and coefficients."""
        out = {}
        for r, name in enumerate(self.record_names):
            rig = self.rigs[r]
            K, cov = self.record_K(r)
            k_std = np.sqrt(np.diag(cov)) if cov is not None else np.full(10, np.nan)
            c_values, c_cov = K_to_coefficients(K, rig, cov)
            c_std = np.sqrt(np.diag(c_cov)) if c_cov is not None else np.full(8, np.nan)
            out[name] = {
                "speed": rig.speed,
                "dynamic_pressure": rig.dynamic_pressure,
                "Iy": rig.Iy,
                "Iz": rig.Iz,
                "K": {k: {"value": float(K[k]), "std": float(sd)}
                      for k, sd in zip(K_NAMES, k_std, strict=True)},  # fmt: skip
                "coefficients": {c: {"value": float(c_values[c]), "std": float(sd)}
                                 for c, sd in zip(COEFFICIENT_NAMES, c_std, strict=True)},
            }  # fmt: skip
        return out

    def integrator(self):
        """How the equations were integrated: the schemes, their substeps and lengths [s].

        A plan entry n > 0 is n RK4 substeps of its sample interval, n < 0 is -n fifth-order
        Dormand-Prince substeps (see ``Model.plan_from``).
        """
        intervals = [plan[1:] for plan in self.plans]
        steps = [np.diff(t) / np.abs(n) for t, n in zip(self.times, intervals, strict=True)]
        all_steps = np.concatenate(steps) if steps else np.array([np.nan])
        every = np.concatenate(intervals) if intervals else np.zeros(0, dtype=np.int64)
        rk4, dp5 = int(every[every > 0].sum()), int(-every[every < 0].sum())
        method = "+".join(name for name, n in (("RK4", rk4), ("DP5", dp5)) if n) or "RK4"
        return {
            "method": method,
            "substeps": rk4 + dp5,
            "rk4_substeps": rk4,
            "dp5_substeps": dp5,
            "min_step_s": float(np.min(all_steps)),
            "max_step_s": float(np.max(all_steps)),
        }

    @property
    def unknown_names(self):
        """Names of all unknowns, in the order of ``covariance`` and ``correlation``.

        The global parameters (``names``), then ``<record>.alpha_rad``,
        ``<record>.alpha_dot_rad_s``, ``<record>.beta_rad`` and ``<record>.beta_dot_rad_s``
        for each record.
        """
        ics = tuple(f"{r}.{key}" for r in self.record_names for key in _IC_KEYS)
        return tuple(self.names) + ics

    def to_dict(self, provenance=None):
        """The fit.json contract (docs/contracts.md), JSON-safe.

        Parameters
        ----------
        provenance : dict, optional
            The ``provenance`` block (:func:`fitting.provenance`); by default one with the
            stabfit version, the time and the record names only.
        """
        out = {
            "schema": SCHEMA,
            "model": {"effects": list(self.effects)},
            "converged": bool(self.success),
            "status": self.status,
            "message": self.message,
            "iterations": int(self.iterations),
            "seconds": float(self.seconds),
            "n_samples": int(self.n_samples),
            "n_observations": int(self.n_observations),
            "n_unknowns": int(self.n_unknowns),
        }
        if not self.success:
            return json_safe(out)
        out.update(
            {
                "srsq": self.srsq,
                "residual_rms_rad": {
                    "alpha": float(self.residual_rms[0]),
                    "beta": float(self.residual_rms[1]),
                },
                "noise_std_rad": {
                    "alpha": float(self.noise_std[0]),
                    "beta": float(self.noise_std[1]),
                },
                "aic": self.aic,
                "bic": self.bic,
                "parameters": {
                    n: {"value": float(v), "std": float(s)}
                    | ({"held": self.held[n]} if n in self.held else {})
                    for n, v, s in zip(self.names, self.values, self.std, strict=True)
                },
                "held": dict(self.held),
                "initial_conditions": {
                    name: {
                        key: {"value": float(v), "std": float(s)}
                        for key, v, s in zip(_IC_KEYS, ic, ic_std, strict=True)
                    }
                    for name, ic, ic_std in zip(
                        self.record_names,
                        self.initial_conditions,
                        self.initial_conditions_std,
                        strict=True,
                    )
                },
                "coefficients": {
                    c: {"value": self.coefficients_values[c], "std": self.coefficients_std[c]}
                    | _held_entry(self.held, COEFFICIENT_K[c])
                    for c in COEFFICIENT_NAMES
                },
                "uncertainty": {
                    "method": "Cramer-Rao bound, coloured-residual corrected (Morelli-Klein)",
                    "bandwidth_lags": self.bandwidth,
                    "colour_factor": self.colour_factor,
                },
                "rig": {
                    "system": self.rig.system,
                    "polynomial_angle": self.rig.polynomial_angle,
                    "dynamic_pressure": self.rig.dynamic_pressure,
                }
                | (
                    {"reference_record": self.record_names[0], "speed": self.rig.speed}
                    if self.record_scales is not None
                    else {}
                ),  # fmt: skip
                "integrator": self.integrator(),
                "correlation": {
                    "names": list(self.unknown_names),
                    "matrix": symmetric_unit(self.correlation).tolist(),
                },
                "provenance": provenance or default_provenance(self.record_names),
            }
        )
        if self.record_scales is not None:
            out["records"] = self._conditions()
        return json_safe(out)

    def report(self):
        """A readable summary."""
        lines = []
        if not self.success:
            lines.append(f"FIT FAILED ({self.status}): {self.message}")
            lines.append(f"after {self.iterations} iterations; no estimates are reported")
            return "\n".join(lines)
        model = "baseline" + "".join(f" + {e}" for e in self.effects)
        lines.append(f"Output-error fit of {model}: {self.message}")
        lines.append(
            f"{len(self.record_names)} record(s), {self.n_samples} samples, "
            f"{self.n_unknowns} unknowns, {self.iterations} iterations, {self.seconds * 1e3:.1f} ms"
        )
        degrees = np.degrees(self.residual_rms)
        rms = [f"{v:.4f} deg" if np.isfinite(v) else "not measured" for v in degrees]
        lines.append(f"residual RMS: alpha {rms[0]}, beta {rms[1]}")
        lines.append("")
        lines.append(fit_table(self.to_dict(), parameters="all"))
        for name, ic in zip(self.record_names, self.initial_conditions, strict=True):
            parts = ", ".join(
                f"{k} {np.degrees(v):.3f}" for k, v in zip(STATE_NAMES, ic, strict=True)
            )
            lines.append(f"initial state of {name} [deg, deg/s]: {parts}")
        return "\n".join(lines)
