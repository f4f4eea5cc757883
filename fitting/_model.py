"""A model: the baseline terms plus chosen effects, compiled into term tables."""

import functools
from dataclasses import dataclass

import numpy as np

from fitting._errors import InputError
from fitting._integrate import integrate, integrate_normal, local_rates
from fitting._terms import BASELINE, EFFECTS, TANH, TRENDS, effect, regressor

# Smooth-sign width of Coulomb friction as a fraction of the record's peak angular rate: narrow
# enough that the smooth model stays within the noise of an exact sign(rate) friction.
DEFAULT_COULOMB_WIDTH = 1e-3  # rad/s, used when no record sets it
RK4_STEP_ACCURACY = 0.02  # largest |eigenvalue| * step; RK4 phase error ~ (that)^4 / 120
START_STEP_ACCURACY = 0.08  # the start's ranking integration: 4x the step, ~256x the error
REAL_ROOT_WEIGHT = 0.1  # a real root needs |lambda| h <= 0.2, not 0.02 (see local_rate)
# The fifth-order Dormand-Prince step (one entry -n of a plan: n such substeps) where it is
# cheaper than RK4 for the same error. Leading local errors per step: RK4 |z|^5/120, DP5
# |z|^6/3600 (its stability polynomial's z^6 coefficient is 1/600, against exp's 1/720),
# so DP5 matches RK4's error per step at |z| = (3600 0.02^5/120)^(1/6) = 0.068 on an
# oscillatory root and (3600 0.2^5/120)^(1/6) = 0.46 on a real one.
DP5_STEP_ACCURACY = 0.068
DP5_REAL_ROOT_WEIGHT = 0.068 / 0.46
DP5_COST = 1.5  # one DP5 substep's time in RK4 substeps (6 stages against 4, measured 1.46)
MAX_SUBSTEPS = 2000  # per sample interval: a bound on the work a runaway model can ask for


@dataclass(frozen=True, eq=False)
class Model:
    """The equations of motion with a set of effects, ready to integrate.

    Attributes
    ----------
    effects : tuple of str
        Effect names beyond the baseline, in a canonical order.
    parameters : tuple of Parameter
        Global parameters: K1..K10, then the effects' (dynamic first, output last).
    n_dynamic : int
        How many leading parameters enter the equations of motion.
    coulomb_width : float
        Smooth-sign width of Coulomb friction terms [rad/s] (the smooth model only).
    exact_friction : bool
        Whether Coulomb friction is integrated exactly (stick-slip events, the default) or
        through the smooth sign tanh(rate / coulomb_width).
    readout : ndarray of shape (n_readout, 3) of int64
        Readout terms of output effects: (recorded axis, parameter index, power); each adds
        ``theta[index] * t**power`` to that recorded angle, t from the record's first sample.
    """

    effects: tuple
    parameters: tuple
    n_dynamic: int
    term_int: np.ndarray
    term_sign: np.ndarray
    term_width: np.ndarray
    drift: int
    misalignment: int
    coulomb_width: float
    forcing: np.ndarray
    exact_friction: bool
    kernel_int: np.ndarray
    kernel_sign: np.ndarray
    kernel_width: np.ndarray
    friction: np.ndarray
    friction_sign: np.ndarray
    readout: np.ndarray

    @functools.cached_property
    def names(self):
        """Parameter names in vector order."""
        return tuple(p.name for p in self.parameters)

    def vector(self, values, default=None):
        """Parameter vector from a name -> value mapping (``default`` for absent names)."""
        out = np.empty(len(self.parameters))
        for i, p in enumerate(self.parameters):
            if p.name in values:
                out[i] = float(values[p.name])
            elif default is not None:
                out[i] = default
            else:
                raise InputError(f"parameter {p.name!r} is missing")
        return out

    def simulate(self, t, theta, x0, steps, sens=False):
        """Integrate the state at times ``t``.

        Parameters
        ----------
        t : ndarray of shape (N,) [s]
        theta : ndarray of shape (n_params,)
        x0 : ndarray of shape (4,)
            [alpha, alpha_dot, beta, beta_dot] at ``t[0]``.
        steps : float or ndarray of shape (N,) of int
            Longest RK4 substep [s], or a step plan (substeps per interval, see :meth:`plan`).
        sens : bool
            Also return dX/d(theta_dynamic, x0).

        Returns
        -------
        X : ndarray of shape (N, 4)
        S : ndarray of shape (N, 4, n_dynamic + 4)
        ok : bool
        """
        return integrate(
            *self._kernel_arguments(t, theta, x0, steps),
            bool(sens),
            self.friction,
            self.friction_sign,
        )

    def _kernel_arguments(self, t, theta, x0, steps):
        """The arguments both stepping kernels begin with: times, plan, state, terms."""
        t = np.ascontiguousarray(t, dtype=float)
        # time in the equations runs from the record's first sample (the drift's origin)
        return (
            t - t[0],
            as_plan(t, steps),
            np.ascontiguousarray(x0, dtype=float),
            *self._term_arguments(theta),
        )

    def _term_arguments(self, theta):
        """The model's terms as every compiled kernel takes them, after its times and state."""
        return (
            np.ascontiguousarray(theta[: self.n_dynamic], dtype=float),
            self.kernel_int,
            self.kernel_sign,
            self.kernel_width,
            self.drift,
            self.forcing,
        )

    def normal(self, t, theta, x0, steps, z, w, lag_weights=None, rows=None):
        """Integrate with sensitivities and sum the normal equations along the way.

        The Jacobian of the recorded angles is never stored (see
        :func:`fitting._integrate.integrate_normal`): memory is the state history alone.

        Parameters
        ----------
        t, theta, x0, steps
            As for :meth:`simulate`.
        z : ndarray of shape (N, 2) [rad]
            Measured (alpha, beta), finite (any value where ``w`` is zero).
        w : ndarray of shape (N, 2) [1/rad^2]
            Weights; zero where a value is not measured.
        lag_weights : ndarray of shape (L + 1, 2, 2), optional
            Lag window times residual correlations, for the middle of the coloured-residual
            sandwich (rows whitened by sqrt(w)).
        rows : ndarray of shape (N, 2, n_params + 4), optional
            Filled with the Jacobian d(alpha, beta)/d(parameters, x0) when given.

        Returns
        -------
        X : ndarray of shape (N, 4)
        srsq : ndarray of shape (2,)
        M : ndarray of shape (2, n_params + 4, n_params + 4)
        g : ndarray of shape (2, n_params + 4)
        middle : ndarray of shape (n_params + 4, n_params + 4)
        ok : bool
        """
        if self.misalignment >= 0:
            phi = float(theta[self.misalignment])
            rotation = np.array([np.cos(phi), np.sin(phi), self.misalignment])
        else:
            rotation = np.array([1.0, 0.0, -1.0])
        lags = np.zeros((0, 2, 2)) if lag_weights is None else np.ascontiguousarray(lag_weights)
        if rows is None:
            rows = np.zeros((0, 2, len(self.parameters) + 4))
        # readout terms do not depend on the state: the kernel compares z minus them
        z = np.asarray(z, dtype=float)
        if len(self.readout):
            z = z - self.readout_offsets(t, theta)
        return integrate_normal(
            *self._kernel_arguments(t, theta, x0, steps),
            self.friction,
            self.friction_sign,
            np.ascontiguousarray(z, dtype=float),
            np.ascontiguousarray(w, dtype=float),
            len(self.parameters),
            rotation,
            self.readout,
            lags,
            rows,
            np.zeros((0, 4, 0)),
        )

    def plan(self, t, theta, x0, steps=None):
        """A step plan: RK4 substeps per sample interval for |lambda| h <= RK4_STEP_ACCURACY.

        The local rate comes from df/dx along a first integration of the motion. With the
        smooth sign of dry friction, intervals over which its argument changes sign (a
        velocity reversal) take the smooth sign's peak slope; exact friction needs nothing
        there (its events are located inside the substeps). Two passes, so that a coarse
        first pass cannot hide the fast part.

        Returns
        -------
        ndarray of shape (N,) of int64
        """
        t = np.asarray(t, dtype=float)
        plan = as_plan(t, steps if steps is not None else (t[-1] - t[0]) / (len(t) - 1) / 4)
        for _ in range(2):
            X, _, ok = self.simulate(t, theta, x0, plan)
            if not ok:
                return plan
            new = self.plan_from(t, X, theta)
            if np.array_equal(new, plan):
                break
            plan = new
        return plan

    def plan_from(self, t, X, theta, fifth_order=True):
        """The step plan (see :meth:`plan`) for a motion X (N, 4) already integrated.

        Without ``fifth_order``, RK4 substeps only.
        """
        rate = self.local_rate(t, X, theta, both=True)
        interval = np.maximum(rate[1:], rate[:-1])
        rk4, dp5 = interval[:, 0], interval[:, 1]
        smooth_signs = () if self.exact_friction else np.flatnonzero(self.term_int[:, 1] == TANH)
        crossed = np.zeros(len(rk4), dtype=bool)
        for i in smooth_signs:
            _, _, v, p, _ = self.term_int[i]
            crossing = np.signbit(X[1:, v]) != np.signbit(X[:-1, v])
            peak = abs(theta[p] * self.term_sign[i]) / self.term_width[i]
            rk4 = np.where(crossing, np.maximum(rk4, peak), rk4)
            crossed |= crossing
        span = np.diff(np.asarray(t, dtype=float))
        n4 = np.minimum(np.maximum(1, np.ceil(span * rk4 / RK4_STEP_ACCURACY)), MAX_SUBSTEPS)
        n5 = np.minimum(np.maximum(1, np.ceil(span * dp5 / DP5_STEP_ACCURACY)), MAX_SUBSTEPS)
        # DP5 where it is cheaper, but not across a smooth sign's reversal (a peak the rate
        # above leaves out)
        fifth = (DP5_COST * n5 < n4) & ~crossed & fifth_order
        plan = np.empty(len(t), dtype=np.int64)
        plan[0] = 1
        plan[1:] = np.where(fifth, -n5, n4)
        return plan

    def predict(self, t, theta, x0, steps, sens=False):
        """Recorded angles and, with ``sens``, their Jacobian.

        Returns
        -------
        y : ndarray of shape (N, 2) [rad]
            Predicted measured (alpha, beta).
        J : ndarray of shape (N, 2, n_params + 4) or None
            d y / d(theta, x0).
        ok : bool
        """
        X, S, ok = self.simulate(t, theta, x0, steps, sens)
        y, J = self.output(X, S if sens else None, theta, t)
        return y, J, ok

    def readout_offsets(self, t, theta):
        """What the readout terms add to the recorded angles at times t, shape (N, 2) [rad]."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((len(t), 2))
        for axis, p, power in self.readout:
            out[:, axis] += theta[p] * (t - t[0]) ** power
        return out

    def output(self, X, S, theta, t=None):
        """Recorded angles (N, 2) from states X (N, 4), and their Jacobian from S (or None).

        The measurement-side effects: the rotation of the recorded axes, then the readout
        terms, which need the sample times ``t`` [s].
        """
        y = X[:, [0, 2]]
        J = None
        if S is not None:
            n_p, n_d = len(self.parameters), self.n_dynamic
            J = np.zeros((len(X), 2, n_p + 4))
            J[:, :, :n_d] = S[:, [0, 2], :n_d]
            J[:, :, n_p:] = S[:, [0, 2], n_d:]
        if self.misalignment >= 0:
            phi = theta[self.misalignment]
            c, s = np.cos(phi), np.sin(phi)
            R = np.array([[c, -s], [s, c]])
            dR = np.array([[-s, -c], [c, -s]])
            if J is not None:
                J = np.einsum("ab,nbp->nap", R, J)
                J[:, :, self.misalignment] = y @ dR.T
            y = y @ R.T
        if len(self.readout):
            if t is None:
                raise ValueError("a model with readout terms needs the sample times")
            y = y + self.readout_offsets(t, theta)
            if J is not None:
                elapsed = np.asarray(t, dtype=float) - t[0]
                for axis, p, power in self.readout:
                    J[:, axis, p] += elapsed**power
        return y, J

    def accelerations(self, t, state, theta):
        """Alpha'' and beta'' [rad/s^2] for states of shape (..., 4) at times ``t``.

        Exact friction follows Coulomb's law: ``-F sign(rate)`` while the axis moves; at
        zero rate it cancels the other torques up to F (a stuck axis has no acceleration).
        """
        x = np.asarray(state, dtype=float)
        t = np.asarray(t, dtype=float)
        d2 = x[..., 0] ** 2 + x[..., 2] ** 2
        q = 1.0 + theta[self.drift] * t if self.drift >= 0 else 1.0
        acc = np.zeros(x.shape[:-1] + (2,))
        friction = []
        for (axis, kind, v, p, scaled), sign, width in zip(
            self.term_int, self.term_sign, self.term_width, strict=True
        ):
            if kind == TANH and self.exact_friction:
                friction.append((axis, v, sign * theta[p]))
                continue
            g, _, _ = regressor(kind, x[..., v], d2, width)
            acc[..., axis] += sign * theta[p] * (q if scaled and self.drift >= 0 else 1.0) * g
        for axis, (a, f, phi) in enumerate(self.forcing):
            if a >= 0:
                acc[..., axis] += theta[a] * np.sin(2 * np.pi * theta[f] * t + theta[phi])
        for axis, v, c in friction:
            rate, other = x[..., v], acc[..., axis]
            at_rest = -np.sign(other) * np.minimum(np.abs(other), abs(c))
            acc[..., axis] = other + np.where(rate != 0, c * np.sign(rate), at_rest)
        return acc

    def jacobian(self, t, X, theta):
        """df/dx of shape (N, 4, 4) along states X (N, 4) at times t (from the first)."""
        x = np.asarray(X, dtype=float)
        d2 = x[:, 0] ** 2 + x[:, 2] ** 2
        elapsed = np.asarray(t, dtype=float) - np.asarray(t, dtype=float).ravel()[0]
        q = 1.0 + theta[self.drift] * elapsed if self.drift >= 0 else np.ones(len(x))
        F = np.zeros((len(x), 4, 4))
        F[:, 0, 1] = 1.0
        F[:, 2, 3] = 1.0
        for (axis, kind, v, p, scaled), sign, width in zip(
            self.term_int, self.term_sign, self.term_width, strict=True
        ):
            if kind == TANH and self.exact_friction:
                continue  # exact friction is piecewise constant in the state
            _, dg_dxv, dg_dd2 = regressor(kind, x[:, v], d2, width)
            c = sign * theta[p] * (q if scaled and self.drift >= 0 else 1.0)
            row = 2 * axis + 1
            F[:, row, v] += c * dg_dxv
            F[:, row, 0] += c * dg_dd2 * 2 * x[:, 0]
            F[:, row, 2] += c * dg_dd2 * 2 * x[:, 2]
        return F

    def local_rate(self, t, X, theta, both=False):
        """The rate [1/s] that sets the RK4 step at each state, shape (N,).

        From the eigenvalues of each axis's second-order block [[0, 1], [k, c]] plus the
        cross-axis terms as a perturbation bound. An oscillatory pair counts with its
        modulus; a real (non-oscillatory) root counts a tenth: only its decay must be
        followed, which RK4 does to ~(0.2)^4/120 per step at |lambda| h = 0.2. That keeps
        a stuck bearing (the stiff smooth sign at rest) from costing a hundredfold. With
        ``both``, shape (N, 2): the RK4 rate, then the DP5 rate (a real root counted at
        DP5_REAL_ROOT_WEIGHT, for the same error per step as RK4's).
        """
        # compiled: the same eigenvalue bound as from :meth:`jacobian`, without its (N, 4, 4)
        t = np.ascontiguousarray(t, dtype=float)
        rate = local_rates(
            t - t.ravel()[0],
            np.ascontiguousarray(X, dtype=float),
            *self._term_arguments(theta),
            np.array([REAL_ROOT_WEIGHT, DP5_REAL_ROOT_WEIGHT] if both else [REAL_ROOT_WEIGHT]),
        )
        rate = rate if both else rate[:, 0]
        for a, f, _ in self.forcing:
            if a >= 0:
                # the forcing's own period must be followed as well as the motion's
                rate = np.maximum(rate, 2 * np.pi * abs(theta[f]))
        return np.where(np.isfinite(rate), rate, np.inf)

    def step_for(self, t, X, theta, accuracy=RK4_STEP_ACCURACY):
        """The longest RK4 substep [s] that keeps the local rate * step within ``accuracy``."""
        rate = float(np.max(self.local_rate(t, X, theta)))
        return accuracy / rate if np.isfinite(rate) and rate > 0 else np.inf


def refine_plan(new, old):
    """Per interval, the finer of two plans (the old one where they resolve alike).

    An RK4 substep counts once, a DP5 substep DP5_STEP_ACCURACY / RK4_STEP_ACCURACY times
    (the RK4 substeps of the same error).
    """
    new, old = np.asarray(new, dtype=np.int64), np.asarray(old, dtype=np.int64)
    ratio = DP5_STEP_ACCURACY / RK4_STEP_ACCURACY
    finer = np.where(new < 0, -new * ratio, new) > np.where(old < 0, -old * ratio, old)
    return np.where(finer, new, old)


def as_plan(t, steps):
    """A step plan from a plan or from a longest step [s]."""
    if np.ndim(steps) == 0:
        span = np.diff(t)
        plan = np.r_[1, np.maximum(1, np.ceil(span / float(steps) - 1e-9))]
        return np.minimum(plan, MAX_SUBSTEPS).astype(np.int64)
    plan = np.ascontiguousarray(steps, dtype=np.int64)
    if plan.shape != np.shape(t):
        raise ValueError("a step plan needs one entry per sample")
    return plan


def canonical_effects(effects):
    """Validate effect names and put them in vocabulary order (duplicates removed)."""
    if isinstance(effects, str):
        effects = effects.split(",")
    names = {e.strip() for e in effects if e.strip()}
    for name in names:
        effect(name)
    return tuple(name for name in (*EFFECTS, *TRENDS) if name in names)


def build_model(effects=(), coulomb_width=DEFAULT_COULOMB_WIDTH, exact_friction=True):
    """Compile the baseline plus ``effects`` into a :class:`Model`.

    Parameters
    ----------
    effects : iterable of str or comma-separated str
        Names from the effect vocabulary (docs/contracts.md).
    coulomb_width : float
        Smooth-sign width for Coulomb friction [rad/s] (used by the smooth model, and by
        the equation-error start of either).
    exact_friction : bool
        Integrate Coulomb friction exactly, with stick-slip events (default), rather than
        through the smooth sign.
    """
    if not coulomb_width > 0:
        raise InputError(f"coulomb_width = {coulomb_width!r} must be positive")
    names = canonical_effects(effects)
    chosen = [BASELINE] + [effect(n) for n in names]
    dynamic = [p for e in chosen if e.kind != "output" for p in e.parameters]
    output = [p for e in chosen if e.kind == "output" for p in e.parameters]
    parameters = tuple(dynamic + output)
    index = {p.name: i for i, p in enumerate(parameters)}
    rows, signs, widths = [], [], []
    for e in chosen:
        for term in e.terms:
            rows.append(
                (term.axis, term.kind, term.variable, index[term.parameter], term.dynamic_pressure)
            )
            signs.append(term.sign)
            widths.append(coulomb_width if term.kind == TANH else 1.0)
    forcing = np.full((2, 3), -1, dtype=np.int64)
    for e in chosen:
        if e.kind == "forcing":
            forcing[e.axis] = [index[p.name] for p in e.parameters]
    term_int = np.array(rows, dtype=np.int64)
    term_sign = np.array(signs, dtype=float)
    term_width = np.array(widths, dtype=float)
    # Exact friction leaves the term table for the kernel's event logic: per axis the
    # index of its friction parameter and the sign it enters with.
    friction = np.full(2, -1, dtype=np.int64)
    friction_sign = np.zeros(2)
    smooth = np.ones(len(rows), dtype=bool)
    if exact_friction:
        for i, (axis, kind, v, p, _) in enumerate(term_int):
            if kind == TANH:
                if v != 2 * axis + 1 or friction[axis] >= 0:
                    raise InputError("exact friction needs one sign(rate) term per axis")
                friction[axis], friction_sign[axis] = p, term_sign[i]
                smooth[i] = False
    return Model(
        effects=names,
        parameters=parameters,
        n_dynamic=len(dynamic),
        term_int=term_int,
        term_sign=term_sign,
        term_width=term_width,
        drift=next((index[e.parameters[0].name] for e in chosen if e.kind == "drift"), -1),
        misalignment=next((index[e.parameters[0].name] for e in chosen if e.rotation), -1),
        coulomb_width=float(coulomb_width),
        forcing=forcing,
        exact_friction=bool(exact_friction),
        kernel_int=np.ascontiguousarray(term_int[smooth]),
        kernel_sign=np.ascontiguousarray(term_sign[smooth]),
        kernel_width=np.ascontiguousarray(term_width[smooth]),
        friction=friction,
        friction_sign=friction_sign,
        readout=np.array(
            [(r.axis, index[r.parameter], r.power) for e in chosen for r in e.readout],
            dtype=np.int64,
        ).reshape(-1, 3),
    )


def accelerations(t, state, parameters, effects=(), coulomb_width=DEFAULT_COULOMB_WIDTH):
    """Alpha'' and beta'' of the model with ``effects``.

    Parameters
    ----------
    t : float or ndarray [s]
        Time (enters through ``dynamic_pressure_drift``).
    state : ndarray of shape (..., 4)
        [alpha, alpha_dot, beta, beta_dot] [rad, rad/s].
    parameters : mapping
        ``K1`` .. ``K10`` and ``"<effect>.<name>"`` values; absent effect parameters are zero.
    effects : iterable of str
        Effect names; measurement-side effects (``output`` kind) do not act here.

    Returns
    -------
    ndarray of shape (..., 2) [rad/s^2]
    """
    model = build_model(effects, coulomb_width)
    theta = model.vector(parameters, default=0.0)
    for k in ("K1", "K3", "K6", "K8"):
        if k not in parameters:
            raise InputError(f"parameter {k!r} is missing")
    return model.accelerations(t, state, theta)
