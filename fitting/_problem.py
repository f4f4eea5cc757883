"""The data and the bookkeeping of one output-error fit (no control flow of its own).

:class:`Problem` holds the records, the model and the weights of one fit and answers the
estimator's questions: the free unknowns and the held ones, the integration of every record
with sensitivities, the residuals and the per-channel noise, the normal equations, the
objective, the RK4 step plans and the coloured-residual correction. The loop that uses them
is ``fitting._solver``; the set-up and the public entry points are ``fitting._estimate``.
"""

import math

import numpy as np

from fitting._terms import STATE_NAMES
from fitting._uncertainty import lagged_products, sandwich_covariance

# Records up to this many samples keep their Jacobian rows (N x 2 x (n_params + 4) doubles,
# 2 MB for a 3 s record at 3000 frames/s) for the coloured-residual correction; longer ones
# are integrated once more to sum its lagged products, so memory stays ~50 bytes a sample.
KEEP_ROWS_SAMPLES = 10_000


class Problem:
    """The data and the bookkeeping of one fit; owns no control flow."""

    def __init__(self, records, model, base_weights, fixed_weights, ends=None, scales=None):
        self.records = records
        self.model = model
        self.n_global = len(model.parameters)
        # per record, the factor from the shared parameters to the record's own (its rig)
        self.scales = np.ones((len(records), self.n_global)) if scales is None else scales
        self.varies = bool(np.any(self.scales != 1.0))
        self.n = self.n_global + 4 * len(records)
        measured = [r.measured for r in records]
        self.z = [np.nan_to_num(m) for m in measured]
        # a locked axis of a one-axis release is not a measurement
        self.mask = [
            np.isfinite(m) & r.measured_axes[None, :]
            for m, r in zip(measured, records, strict=True)
        ]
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
            for name in axis_parameters(model, axis):
                self.held[name] = f"no record measures {('alpha', 'beta')[axis]}"
        # largest delta^2 of the data: the yardstick of the delta^2 terms' identifiability
        self.delta2_max = max(
            float(np.nanmax(np.where(m, values, 0.0) ** 2 @ np.ones(2)))
            for values, m in zip(measured, self.mask, strict=True)
        )
        self._columns = [
            np.r_[np.arange(self.n_global), self.n_global + 4 * r + np.arange(4)]
            for r in range(len(records))
        ]
        # step plans of the automatic start's own integration (None: plan from scratch)
        self.start_plans = None

    def columns(self, r):
        """Indices of record r's unknowns: the global parameters, then its initial state."""
        return self._columns[r]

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
            if not ok or not np.isfinite(y).all():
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
        # two channels: scalar arithmetic (numpy's per-call cost is most of this otherwise)
        if self.fixed_weights:
            return float(srsq[0]) + float(srsq[1])
        n0, n1 = int(self.n_obs[0]), int(self.n_obs[1])
        return n0 * math.log(max(float(srsq[0]), 1e-300)) + n1 * math.log(
            max(float(srsq[1]), 1e-300)
        )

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


def axis_parameters(model, axis):
    """Names of the parameters that act on ``axis`` only (held when it is not measured)."""
    names = set()
    for i in range(len(model.term_int)):
        if model.term_int[i, 0] == axis:
            names.add(model.names[model.term_int[i, 3]])
    for a, f, phi in model.forcing[axis : axis + 1]:
        if a >= 0:
            names.update(model.names[j] for j in (a, f, phi))
    return sorted(names)
