"""Fixed-step RK4 of the equations of motion and their sensitivity equations, in numba.

These are the Note's parametric-differentiation equations.
State ``x = [alpha, alpha_dot, beta, beta_dot]``; sensitivities ``S = dx/d(theta, x0)`` of
shape (4, n_theta + 4) obey ``S' = A S + [B, 0]`` with ``A = df/dx``, ``B = df/dtheta`` and
``S(t0) = [0, I]``. Each interval between samples is split into its own number of equal
substeps (a step plan, see ``Model.plan``), so unevenly spaced samples (dropped frames) need
nothing special.

Coulomb friction is exact: each friction axis slips (friction ``-F sign(rate)`` with the
sign held) or sticks (angle frozen, rate zero), and the switches between these modes are
events located inside the substeps, where the sensitivities jump by the saltation matrix
(Hiskens & Pai 2000), so the Jacobian stays exact across stick-slip.

This module holds the record-level drivers (:func:`integrate`, :func:`integrate_normal`,
:func:`lagged_products_direct`, :func:`local_rates`); the substeps and the events inside them are
``fitting._rk4``.
"""

import numba
import numpy as np

from fitting._rk4 import derivative, interval, model_terms, start
from stabfit_common import key_caches


def integrate(times, substeps, x0, theta, term_int, term_sign, term_width, drift, forcing, sens,
              friction, friction_sign):  # fmt: skip
    """Integrate from ``times[0]`` and sample at every ``times[i]``.

    Parameters
    ----------
    times : ndarray of shape (N,) [s], strictly increasing
    substeps : ndarray of shape (N,) of int64
        RK4 steps from ``times[i - 1]`` to ``times[i]`` (``substeps[0]`` is unused).
    x0 : ndarray of shape (4,)
        State at ``times[0]`` [rad, rad/s, rad, rad/s].
    theta : ndarray of shape (n_theta,)
        Dynamic parameters, in the order the term table indexes them.
    term_int : ndarray of shape (n_terms, 5) of int64
        Per smooth term: axis, regressor kind, state index read, parameter index,
        scales-with-Q flag.
    term_sign, term_width : ndarray of shape (n_terms,)
    drift : int
        Index of the dynamic-pressure drift rate in ``theta``, or -1.
    forcing : ndarray of shape (2, 3) of int64
        Per axis, indices of the periodic forcing's (A, f, phi) in ``theta``, or -1.
    sens : bool
        Whether to integrate the sensitivities.
    friction : ndarray of shape (2,) of int64
        Per axis (pitch, yaw), the index in ``theta`` of its exact Coulomb friction
        parameter, or -1 for none.
    friction_sign : ndarray of shape (2,)
        Sign with which the parameter enters: the axis's acceleration in slip gets
        ``friction_sign * theta[friction] * sign(rate)``.

    Returns
    -------
    X : ndarray of shape (N, 4)
    S : ndarray of shape (N, 4, n_theta + 4) (zero-sized in the last axis when not ``sens``)
    ok : bool
        False if the solution stopped being finite (the rest of X is NaN), or if friction
        events stopped making progress.

    Notes
    -----
    Each friction axis is in one of three modes: slip with a positive or a negative rate,
    or stuck. After every RK4 substep the axes' event functions are checked (slip: the
    rate has reached zero; stick: the other torques exceed the friction bound); an event is
    located inside the substep by Illinois iterations on a re-taken RK4 step, the step is
    taken to it with the sensitivities, the mode switches (with the saltation of S) and the
    rest of the substep follows from there.
    """
    # one compiled stepping kernel serves every use (each compiled caller of the stepping
    # code costs its own seconds of first-run compile)
    n = times.shape[0]
    m = theta.shape[0] + 4 if sens else 0
    S = np.zeros((n, 4, m))
    X, _, _, _, _, ok = integrate_normal(
        times, substeps, x0, theta, term_int, term_sign, term_width, drift, forcing, friction,
        friction_sign, np.zeros((0, 2)), np.zeros((0, 2)), theta.shape[0], np.array([1.0, 0, -1]),
        np.zeros((0, 3), dtype=np.int64), np.zeros((0, 2, 2)), np.zeros((0, 2, m)),
        S if sens else np.zeros((0, 4, 0)),
    )  # fmt: skip
    return X, S, ok


@numba.njit(cache=True, no_cpython_wrapper=True)
def _symmetric_sum(middle):
    """The sum of a square matrix and its transpose.

    A loop: broadcasting's shape-error path would cost seconds of first-run compile.
    """
    n = middle.shape[0]
    out = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            out[a, b] = middle[a, b] + middle[b, a]
    return out


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _add_lags(i, row, w, lag_weights, ring, h, middle):
    """Add sample i's Jacobian rows (2, nj) to the lagged sum of ``integrate_normal``.

    ``ring`` holds the whitened rows of the last L + 1 samples; ``middle`` collects half the
    lag-0 term and the lags' one-sided terms (the caller adds the transpose).
    """
    n_lags = lag_weights.shape[0]
    nj = row.shape[1]
    slot = i % n_lags
    for c in range(2):
        root = np.sqrt(w[c])
        for j in range(nj):
            ring[slot, c, j] = row[c, j] * root
    # h_b = sum over lags k and channels a of lag_weights[k, a, b] row_a(i - k)
    for b in range(2):
        for j in range(nj):
            h[b, j] = 0.0
        for k in range(min(n_lags, i + 1)):
            past = (i - k) % n_lags
            for a in range(2):
                c = lag_weights[k, a, b] * (0.5 if k == 0 else 1.0)
                if c != 0.0:
                    for j in range(nj):
                        h[b, j] += c * ring[past, a, j]
        for p in range(nj):
            hp = h[b, p]
            if hp != 0.0:
                for q in range(nj):
                    middle[p, q] += hp * ring[slot, b, q]


@numba.njit(cache=True)
def lagged_products_direct(rows, w, lag_weights):
    """The ``middle`` of :func:`integrate_normal` from Jacobian rows (N, 2, nj) kept earlier.

    ``fitting._uncertainty.lagged_products`` (its arguments and result) by direct sums, in
    time proportional to the lags; that one takes many lags by FFT.
    """
    nj = rows.shape[2]
    ring = np.zeros((lag_weights.shape[0], 2, nj))
    h = np.zeros((2, nj))
    middle = np.zeros((nj, nj))
    row = np.empty((2, nj))
    for i in range(rows.shape[0]):
        for c in range(2):
            for j in range(nj):
                row[c, j] = rows[i, c, j]
        _add_lags(i, row, w[i], lag_weights, ring, h, middle)
    return _symmetric_sum(middle)


@numba.njit(cache=True)
def integrate_normal(times, substeps, x0, theta, term_int, term_sign, term_width, drift, forcing,
                     friction, friction_sign, z, w, n_params, rotation, readout, lag_weights,
                     rows, states):  # fmt: skip
    """Integrate with sensitivities and accumulate the normal equations sample by sample.

    The Jacobian is never stored: at each sample its two rows (the recorded angles'
    sensitivities) enter the per-channel sums directly, so memory is the state history
    alone, whatever the record's length.

    Parameters
    ----------
    times, substeps, x0, theta, term_int, term_sign, term_width, drift, forcing, friction, \
friction_sign
        As for :func:`integrate`.
    z : ndarray of shape (N, 2) [rad]
        Measured (alpha, beta), any finite value where ``w`` is zero.
    w : ndarray of shape (N, 2)
        Weight of each value [1/rad^2] (zero: not measured).
    n_params : int
        Columns of the Jacobian before the initial conditions (the dynamic parameters
        first, then output-only ones, whose columns are zero but for the rotation's).
    rotation : ndarray of shape (3,)
        Recorded axes' rotation (cos phi, sin phi, column of phi in the Jacobian, or -1 for
        none).
    readout : ndarray of shape (n_readout, 3) of int64
        Readout terms p t**power added to the recorded angles after the rotation: (axis,
        column of p, power). Their value is not added here: ``z`` comes without it.
    lag_weights : ndarray of shape (L + 1, 2, 2)
        For the coloured-residual correction (L >= 0): the lag window times the residual
        correlation between channels a (lag k earlier) and b; empty to skip it. The rows
        then enter whitened, by sqrt(w).
    rows : ndarray of shape (N, 2, n_params + 4) or (0, 2, n_params + 4)
        Filled with the Jacobian's rows when it has N of them (for a record small enough to
        keep them); left alone when empty.
    states : ndarray of shape (N, 4, n_theta + 4) or (0, 4, 0)
        Filled with the state sensitivities S when it has N rows; when it is (0, 4, 0) and
        ``w`` is empty, no sensitivities are integrated at all (a plain simulation).

    Returns
    -------
    X : ndarray of shape (N, 4)
    srsq : ndarray of shape (2,)
        Weighted sum of squared residuals per channel.
    M : ndarray of shape (2, n_params + 4, n_params + 4)
        Per channel, sum of w J^T J.
    g : ndarray of shape (2, n_params + 4)
        Per channel, sum of w J^T (z - y).
    middle : ndarray of shape (n_params + 4, n_params + 4)
        sum over lags k and channels a, b of lag_weights[k, a, b] J_a(i - k)^T J_b(i) (and
        its transpose for k > 0), in whitened rows: the middle of the sandwich covariance.
    ok : bool
    """
    n = times.shape[0]
    n_theta = theta.shape[0]
    accumulate = w.shape[0] == n
    sens = accumulate or states.shape[0] == n
    m = n_theta + 4 if sens else 0
    size = 4 + 4 * m
    nj = n_params + 4
    y = np.zeros(size)
    terms = model_terms(theta, term_int, term_sign, term_width, drift, forcing)
    dry = (friction, friction_sign, np.zeros(2, dtype=np.int64), np.zeros(2))  # with modes, bounds
    # A, B, kst, tmp, trial, kst4, tmp4, out4, work
    space = (np.zeros((2, 4)), np.zeros((2, n_theta)), np.empty((6, size)), np.empty(size),
             np.empty(size), np.empty((6, 4)), np.empty(4), np.empty(4), np.empty(4))  # fmt: skip
    X = np.full((n, 4), np.nan)
    srsq = np.zeros(2)
    M = np.zeros((2, nj, nj))
    g = np.zeros((2, nj))
    middle = np.zeros((nj, nj))
    n_lags = lag_weights.shape[0]
    ring = np.zeros((max(n_lags, 1), 2, nj))  # whitened rows of the last n_lags samples
    h = np.zeros((2, nj))
    row = np.zeros((2, nj))
    cos_phi, sin_phi, phi_col = rotation[0], rotation[1], int(rotation[2])
    has_friction = start(times[0], x0, terms, sens, dry, y, space)
    for i in range(n):
        if i > 0:
            ok = interval(times[i - 1], times[i] - times[i - 1], substeps[i], y, size, terms,
                          sens, has_friction, dry, space)  # fmt: skip
            if not ok:
                return X, srsq, M, g, middle, False
        for k in range(4):
            X[i, k] = y[k]
        if states.shape[0] == n:
            for k in range(4):
                for j in range(m):
                    states[i, k, j] = y[4 + k * m + j]
        if not accumulate:
            continue
        # the Jacobian's two rows at this sample: d(alpha, beta)/d(parameters, x0)
        for c in range(2):
            base = 4 + 2 * c * m
            for j in range(n_theta):
                row[c, j] = y[base + j]
            for j in range(n_theta, n_params):
                row[c, j] = 0.0
            for k in range(4):
                row[c, n_params + k] = y[base + n_theta + k]
        p0, p1 = y[0], y[2]
        if phi_col >= 0:
            for j in range(nj):
                r0, r1 = row[0, j], row[1, j]
                row[0, j] = cos_phi * r0 - sin_phi * r1
                row[1, j] = sin_phi * r0 + cos_phi * r1
            row[0, phi_col] = -sin_phi * p0 - cos_phi * p1
            row[1, phi_col] = cos_phi * p0 - sin_phi * p1
            p0, p1 = cos_phi * p0 - sin_phi * p1, sin_phi * p0 + cos_phi * p1
        for k in range(readout.shape[0]):
            row[readout[k, 0], readout[k, 1]] = times[i] ** readout[k, 2]
        if rows.shape[0] == n:
            for c in range(2):
                for j in range(nj):
                    rows[i, c, j] = row[c, j]
        for c in range(2):
            wc = w[i, c]
            if wc == 0.0:
                continue
            v = z[i, c] - (p0 if c == 0 else p1)
            srsq[c] += wc * v * v
            # the whole square, not the upper triangle: a loop of fixed length vectorises (the
            # lower half is overwritten by the upper at the end, so M is what it was)
            for a in range(nj):
                ra = wc * row[c, a]
                g[c, a] += ra * v
                for b in range(nj):
                    M[c, a, b] += ra * row[c, b]
        if n_lags > 0:
            _add_lags(i, row, w[i], lag_weights, ring, h, middle)
    for c in range(2):
        for a in range(nj):
            for b in range(a):
                M[c, a, b] = M[c, b, a]
    # the lag-0 half and the lags' transposes: middle + middle^T
    return X, srsq, M, g, _symmetric_sum(middle), True


@numba.njit(cache=True)
def local_rates(times, X, theta, term_int, term_sign, term_width, drift, forcing,
                real_root_weights):  # fmt: skip
    """The rates [1/s] that set the step at each state (see ``Model.local_rate``).

    Per axis, the eigenvalues of its second-order block [[0, 1], [k, c]] of df/dx (a real
    root counted at ``real_root_weights[s]`` for scheme s), plus the cross-axis terms as a
    perturbation bound; the largest over the axes. Exact friction is piecewise constant in
    the state and does not enter. Returns shape (N, len(real_root_weights)).
    """
    n = times.shape[0]
    n_theta = theta.shape[0]
    n_schemes = real_root_weights.shape[0]
    terms = model_terms(theta, term_int, term_sign, term_width, drift, forcing)
    A = np.zeros((2, 4))
    B = np.zeros((2, n_theta))
    dy = np.empty(4 + 4 * 4)
    y = np.zeros(4 + 4 * 4)
    out = np.empty((n, n_schemes))
    for i in range(n):
        for k in range(4):
            y[k] = X[i, k]
        # df/dx (A) comes with any sensitivities: those to the initial state alone (n_theta
        # 0) cost least; typed (not literal) 0 and True, so the compiled version serves
        derivative(times[i], y, terms, np.int64(0), np.bool_(True), A, B, dy)
        for s in range(n_schemes):
            out[i, s] = 0.0
        for axis in range(2):
            angle, speed = 2 * axis, 2 * axis + 1
            other_angle, other_speed = 2 - 2 * axis, 3 - 2 * axis
            k, c = A[axis, angle], A[axis, speed]
            discriminant = c * c / 4 + k
            real = discriminant > 0
            # the largest real root, or |lambda| of the pair c/2 +- i sqrt(-discriminant)
            root = abs(c / 2) + np.sqrt(discriminant) if real else np.sqrt(abs(k))
            cross = abs(A[axis, other_speed]) + np.sqrt(abs(A[axis, other_angle]))
            for s in range(n_schemes):
                block = (real_root_weights[s] * root if real else root) + cross
                out[i, s] = max(out[i, s], block) if np.isfinite(block) else np.inf
    return out


# the cached kernels above recompile when any module they are made from changes
key_caches(
    globals(),
    "fitting._rk4",
    "fitting._terms",
    "fitting.effects",
    "fitting.effects._declare",
)
