"""A model: the baseline terms plus chosen effects, compiled into term tables."""

from dataclasses import dataclass

import numpy as np

from fitting._errors import InputError
from fitting._integrate import integrate
from fitting._terms import BASELINE, EFFECTS, TANH, effect, regressor

# Smooth-sign width of Coulomb friction as a fraction of the record's peak angular rate: narrow
# enough that the smooth model stays within the noise of an exact sign(rate) friction.
DEFAULT_COULOMB_WIDTH = 1e-3  # rad/s, used when no record sets it
RK4_STEP_ACCURACY = 0.02  # largest |eigenvalue| * step; RK4 phase error ~ (that)^4 / 120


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
        Smooth-sign width of Coulomb friction terms [rad/s].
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

    @property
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

    def simulate(self, t, theta, x0, hmax, sens=False):
        """Integrate the state at times ``t``.

        Parameters
        ----------
        t : ndarray of shape (N,) [s]
        theta : ndarray of shape (n_params,)
        x0 : ndarray of shape (4,)
            [alpha, alpha_dot, beta, beta_dot] at ``t[0]``.
        hmax : float
            Longest RK4 substep [s].
        sens : bool
            Also return dX/d(theta_dynamic, x0).

        Returns
        -------
        X : ndarray of shape (N, 4)
        S : ndarray of shape (N, 4, n_dynamic + 4)
        ok : bool
        """
        return integrate(
            np.ascontiguousarray(t, dtype=float),
            np.ascontiguousarray(x0, dtype=float),
            np.ascontiguousarray(theta[: self.n_dynamic], dtype=float),
            self.term_int,
            self.term_sign,
            self.term_width,
            self.drift,
            float(hmax),
            bool(sens),
        )

    def predict(self, t, theta, x0, hmax, sens=False):
        """Recorded angles and, with ``sens``, their Jacobian.

        Returns
        -------
        y : ndarray of shape (N, 2) [rad]
            Predicted measured (alpha, beta).
        J : ndarray of shape (N, 2, n_params + 4) or None
            d y / d(theta, x0).
        ok : bool
        """
        X, S, ok = self.simulate(t, theta, x0, hmax, sens)
        y = X[:, [0, 2]]
        J = None
        if sens:
            n_p, n_d = len(self.parameters), self.n_dynamic
            J = np.zeros((len(t), 2, n_p + 4))
            J[:, :, :n_d] = S[:, [0, 2], :n_d]
            J[:, :, n_p:] = S[:, [0, 2], n_d:]
        if self.misalignment >= 0:
            phi = theta[self.misalignment]
            c, s = np.cos(phi), np.sin(phi)
            R = np.array([[c, -s], [s, c]])
            dR = np.array([[-s, -c], [c, -s]])
            if sens:
                J = np.einsum("ab,nbp->nap", R, J)
                J[:, :, self.misalignment] = y @ dR.T
            y = y @ R.T
        return y, J, ok

    def accelerations(self, t, state, theta):
        """Alpha'' and beta'' [rad/s^2] for states of shape (..., 4) at times ``t``."""
        x = np.asarray(state, dtype=float)
        t = np.asarray(t, dtype=float)
        d2 = x[..., 0] ** 2 + x[..., 2] ** 2
        q = 1.0 + theta[self.drift] * t if self.drift >= 0 else 1.0
        acc = np.zeros(x.shape[:-1] + (2,))
        for (axis, kind, v, p, scaled), sign, width in zip(
            self.term_int, self.term_sign, self.term_width, strict=True
        ):
            g, _, _ = regressor(kind, x[..., v], d2, width)
            acc[..., axis] += sign * theta[p] * (q if scaled and self.drift >= 0 else 1.0) * g
        return acc

    def max_rate(self, t, X, theta):
        """Largest |eigenvalue| of df/dx along states X (N, 4) [1/s]: sets the RK4 step."""
        x = np.asarray(X, dtype=float)
        d2 = x[:, 0] ** 2 + x[:, 2] ** 2
        q = 1.0 + theta[self.drift] * np.asarray(t) if self.drift >= 0 else np.ones(len(x))
        F = np.zeros((len(x), 4, 4))
        F[:, 0, 1] = 1.0
        F[:, 2, 3] = 1.0
        for (axis, kind, v, p, scaled), sign, width in zip(
            self.term_int, self.term_sign, self.term_width, strict=True
        ):
            _, dg_dxv, dg_dd2 = regressor(kind, x[:, v], d2, width)
            c = sign * theta[p] * (q if scaled and self.drift >= 0 else 1.0)
            row = 2 * axis + 1
            F[:, row, v] += c * dg_dxv
            F[:, row, 0] += c * dg_dd2 * 2 * x[:, 0]
            F[:, row, 2] += c * dg_dd2 * 2 * x[:, 2]
        finite = np.all(np.isfinite(F), axis=(1, 2))
        if not np.any(finite):
            return np.inf
        return float(np.max(np.abs(np.linalg.eigvals(F[finite]))))

    def step_for(self, t, X, theta):
        """The RK4 substep [s] that keeps |eigenvalue| * step within the accuracy target."""
        rate = self.max_rate(t, X, theta)
        return RK4_STEP_ACCURACY / rate if np.isfinite(rate) and rate > 0 else np.inf


def canonical_effects(effects):
    """Validate effect names and put them in vocabulary order (duplicates removed)."""
    if isinstance(effects, str):
        effects = effects.split(",")
    names = {e.strip() for e in effects if e.strip()}
    for name in names:
        effect(name)
    return tuple(name for name in EFFECTS if name in names)


def build_model(effects=(), coulomb_width=DEFAULT_COULOMB_WIDTH):
    """Compile the baseline plus ``effects`` into a :class:`Model`.

    Parameters
    ----------
    effects : iterable of str or comma-separated str
        Names from the effect vocabulary (DESIGN.md).
    coulomb_width : float
        Smooth-sign width for Coulomb friction [rad/s].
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
    return Model(
        effects=names,
        parameters=parameters,
        n_dynamic=len(dynamic),
        term_int=np.array(rows, dtype=np.int64),
        term_sign=np.array(signs, dtype=float),
        term_width=np.array(widths, dtype=float),
        drift=index.get("dynamic_pressure_drift.r", -1),
        misalignment=index.get("axis_misalignment.phi", -1),
        coulomb_width=float(coulomb_width),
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
        Effect names; measurement-side effects (``axis_misalignment``) do not act here.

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
