"""Fixed-step RK4 of the equations of motion and their sensitivity equations, in numba.

These are the Note's parametric-differentiation equations.
State ``x = [alpha, alpha_dot, beta, beta_dot]``; sensitivities ``S = dx/d(theta, x0)`` of
shape (4, n_theta + 4) obey ``S' = A S + [B, 0]`` with ``A = df/dx``, ``B = df/dtheta`` and
``S(t0) = [0, I]``. Each interval between samples is split into its own number of equal
substeps (a step plan, see ``Model.plan``), so unevenly spaced samples (dropped frames) and
locally fast dynamics (the smooth sign of dry friction near a velocity reversal) need nothing
special.
"""

import numba
import numpy as np

from fitting._terms import regressor

_regressor = numba.njit(cache=True, inline="always")(regressor)


@numba.njit(cache=True)
def _derivative(
    t, y, theta, term_int, term_sign, term_width, drift, forcing, n_theta, sens, A, B, dy
):
    """dy/dt for the packed vector y = [x (4), S (4 x m) row-major]; m = n_theta + 4.

    ``A`` (2, 4) and ``B`` (2, n_theta) are work arrays. ``forcing[axis]`` holds the
    indices of (A, f, phi) of a periodic forcing ``A sin(2 pi f t + phi)`` on that axis,
    or -1.
    """
    m = n_theta + 4
    a0, a2 = y[0], y[2]
    d2 = a0 * a0 + a2 * a2
    q = 1.0 + theta[drift] * t if drift >= 0 else 1.0
    acc0 = 0.0
    acc1 = 0.0
    # A[axis, k] = d(acceleration of axis)/d x_k; B[axis, j] = d(acceleration)/d theta_j.
    A[:] = 0.0
    B[:] = 0.0
    for i in range(term_int.shape[0]):
        axis = term_int[i, 0]
        kind = term_int[i, 1]
        v = term_int[i, 2]
        p = term_int[i, 3]
        scaled = term_int[i, 4] != 0 and drift >= 0
        g, dg_dxv, dg_dd2 = _regressor(kind, y[v], d2, term_width[i])
        s = term_sign[i] * (q if scaled else 1.0)
        c = s * theta[p]
        if axis == 0:
            acc0 += c * g
        else:
            acc1 += c * g
        if sens:
            A[axis, v] += c * dg_dxv
            A[axis, 0] += c * dg_dd2 * 2.0 * a0
            A[axis, 2] += c * dg_dd2 * 2.0 * a2
            B[axis, p] += s * g
            if scaled:
                B[axis, drift] += term_sign[i] * theta[p] * t * g
    for axis in range(2):
        if forcing[axis, 0] >= 0:
            amplitude = theta[forcing[axis, 0]]
            omega = 2.0 * np.pi * theta[forcing[axis, 1]]
            phase = omega * t + theta[forcing[axis, 2]]
            sine, cosine = np.sin(phase), np.cos(phase)
            if axis == 0:
                acc0 += amplitude * sine
            else:
                acc1 += amplitude * sine
            if sens:
                B[axis, forcing[axis, 0]] += sine
                B[axis, forcing[axis, 1]] += amplitude * cosine * 2.0 * np.pi * t
                B[axis, forcing[axis, 2]] += amplitude * cosine
    dy[0] = y[1]
    dy[1] = acc0
    dy[2] = y[3]
    dy[3] = acc1
    if sens:
        for j in range(m):
            s0 = y[4 + j]
            s1 = y[4 + m + j]
            s2 = y[4 + 2 * m + j]
            s3 = y[4 + 3 * m + j]
            dy[4 + j] = s1
            dy[4 + 2 * m + j] = s3
            r0 = A[0, 0] * s0 + A[0, 1] * s1 + A[0, 2] * s2 + A[0, 3] * s3
            r1 = A[1, 0] * s0 + A[1, 1] * s1 + A[1, 2] * s2 + A[1, 3] * s3
            if j < n_theta:
                r0 += B[0, j]
                r1 += B[1, j]
            dy[4 + m + j] = r0
            dy[4 + 3 * m + j] = r1


@numba.njit(cache=True)
def integrate(times, substeps, x0, theta, term_int, term_sign, term_width, drift, forcing, sens):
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
        Per term: axis, regressor kind, state index read, parameter index, scales-with-Q flag.
    term_sign, term_width : ndarray of shape (n_terms,)
    drift : int
        Index of the dynamic-pressure drift rate in ``theta``, or -1.
    forcing : ndarray of shape (2, 3) of int64
        Per axis, indices of the periodic forcing's (A, f, phi) in ``theta``, or -1.
    sens : bool
        Whether to integrate the sensitivities.

    Returns
    -------
    X : ndarray of shape (N, 4)
    S : ndarray of shape (N, 4, n_theta + 4) (zero-sized in the last axis when not ``sens``)
    ok : bool
        False if the solution stopped being finite (the rest of X is NaN).
    """
    n = times.shape[0]
    n_theta = theta.shape[0]
    m = n_theta + 4 if sens else 0
    size = 4 + 4 * m
    y = np.zeros(size)
    y[:4] = x0
    if sens:
        for k in range(4):
            y[4 + k * m + n_theta + k] = 1.0
    kst = np.empty((4, size))  # the four RK4 stage derivatives
    tmp = np.empty(size)
    A = np.zeros((2, 4))
    B = np.zeros((2, n_theta))
    X = np.full((n, 4), np.nan)
    S = np.zeros((n, 4, m))
    for i in range(n):
        if i > 0:
            span = times[i] - times[i - 1]
            steps = max(1, substeps[i])
            h = span / steps
            for step in range(steps):
                t = times[i - 1] + step * h
                for stage in range(4):
                    if stage == 0:
                        tmp[:] = y
                    else:
                        c = 1.0 if stage == 3 else 0.5
                        for j in range(size):
                            tmp[j] = y[j] + c * h * kst[stage - 1, j]
                    tt = t + (0.0 if stage == 0 else (h if stage == 3 else 0.5 * h))
                    _derivative(
                        tt, tmp, theta, term_int, term_sign, term_width, drift, forcing,
                        n_theta, sens, A, B, kst[stage],
                    )  # fmt: skip
                for j in range(size):
                    y[j] += h / 6.0 * (kst[0, j] + 2.0 * kst[1, j] + 2.0 * kst[2, j] + kst[3, j])
            finite = True
            for j in range(size):
                if not np.isfinite(y[j]) or abs(y[j]) > 1e150:
                    finite = False
                    break
            if not finite:
                return X, S, False
        for k in range(4):
            X[i, k] = y[k]
        if sens:
            for k in range(4):
                for j in range(m):
                    S[i, k, j] = y[4 + k * m + j]
    return X, S, True
