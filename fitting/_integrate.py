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


@numba.njit(cache=True, inline="always")
def _add_friction(theta, n_theta, sens, friction, friction_sign, modes, dy):
    """Exact Coulomb friction in the current modes, added to dy/dt of the smooth terms.

    Per axis, ``friction[axis]`` is the index of its friction parameter in ``theta`` (or -1)
    and ``modes[axis]`` is +1/-1 (slip with that sign of the rate) or 0 (stuck).
    """
    m = n_theta + 4
    for axis in range(2):
        p = friction[axis]
        if p < 0:
            continue
        rate = 2 * axis + 1
        if modes[axis] == 0:
            # stuck: angle frozen, rate zero, and so are their sensitivities' derivatives
            dy[2 * axis] = 0.0
            dy[rate] = 0.0
            if sens:
                for j in range(m):
                    dy[4 + 2 * axis * m + j] = 0.0
                    dy[4 + rate * m + j] = 0.0
        else:
            dy[rate] += friction_sign[axis] * theta[p] * modes[axis]
            if sens:
                dy[4 + rate * m + p] += friction_sign[axis] * modes[axis]


@numba.njit(cache=True)
def _rk4(t, h, y, size, theta, term_int, term_sign, term_width, drift, forcing, n_theta, sens,
         has_friction, friction, friction_sign, modes, A, B, kst, tmp):  # fmt: skip
    """One classical RK4 step of the first ``size`` entries of y, in place."""
    for stage in range(4):
        if stage == 0:
            tmp[:size] = y[:size]
        else:
            c = 1.0 if stage == 3 else 0.5
            for j in range(size):
                tmp[j] = y[j] + c * h * kst[stage - 1, j]
        tt = t + (0.0 if stage == 0 else (h if stage == 3 else 0.5 * h))
        _derivative(
            tt, tmp, theta, term_int, term_sign, term_width, drift, forcing, n_theta, sens, A, B,
            kst[stage],
        )  # fmt: skip
        if has_friction:
            _add_friction(theta, n_theta, sens, friction, friction_sign, modes, kst[stage])
    for j in range(size):
        y[j] += h / 6.0 * (kst[0, j] + 2.0 * kst[1, j] + 2.0 * kst[2, j] + kst[3, j])


@numba.njit(cache=True)
def _other(t, x, axis, theta, term_int, term_sign, term_width, drift, forcing, A, B, work):
    """The smooth (non-friction) acceleration of ``axis`` at state x [rad/s^2]."""
    _derivative(t, x, theta, term_int, term_sign, term_width, drift, forcing, 0, False, A, B, work)
    return work[2 * axis + 1]


@numba.njit(cache=True)
def _guard(
    t, x, axis, mode, bound, theta, term_int, term_sign, term_width, drift, forcing, A, B, work
):
    """Event function of an axis: positive while its mode holds, crossing zero at the event.

    Slip: the rate times its sign. Stick: the friction bound minus |other torques|.
    """
    if mode != 0:
        return mode * x[2 * axis + 1]
    a = _other(t, x, axis, theta, term_int, term_sign, term_width, drift, forcing, A, B, work)
    return bound - abs(a)


@numba.njit(cache=True)
def _locate(t, h, y, axis, g0, g1, theta, term_int, term_sign, term_width, drift, forcing, friction,
            friction_sign, modes, A, B, kst4, tmp4, out4, work):  # fmt: skip
    """Substep length in (0, h] at which the axis's event function of the RK4 step vanishes.

    Illinois (safeguarded regula falsi) on the state-only RK4 step of the trial length, so
    the event is a root of the very map the integrator follows; returns the end of the final
    bracket, where the event has happened.
    """
    bound = -friction_sign[axis] * theta[friction[axis]]
    lo, hi, g_lo, g_hi = 0.0, h, g0, g1
    side = 0
    for _ in range(100):
        if hi - lo <= 1e-14 * h or g_hi == 0.0:
            break
        tau = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
        if not lo < tau < hi:
            tau = 0.5 * (lo + hi)
        out4[:] = y[:4]
        _rk4(
            t, tau, out4, 4, theta, term_int, term_sign, term_width, drift, forcing, 0, False, True,
            friction, friction_sign, modes, A, B, kst4, tmp4,
        )  # fmt: skip
        g = _guard(t + tau, out4, axis, modes[axis], bound, theta, term_int, term_sign,
                   term_width, drift, forcing, A, B, work)  # fmt: skip
        if g > 0.0:
            lo, g_lo = tau, g
            if side == 1:
                g_hi *= 0.5
            side = 1
        else:
            hi, g_hi = tau, g
            if side == -1:
                g_lo *= 0.5
            side = -1
    return hi


@numba.njit(cache=True)
def _first_event(t, h, y, trial, theta, term_int, term_sign, term_width, drift, forcing, friction,
                 friction_sign, modes, bounds, A, B, kst4, tmp4, out4, work):  # fmt: skip
    """The earliest event within the substep of length h from y to ``trial``.

    Returns the axis (-1 for none) and the substep length to the event.
    """
    first, tau_first = -1, h
    for axis in range(2):
        if friction[axis] < 0:
            continue
        g0 = _guard(t, y, axis, modes[axis], bounds[axis], theta, term_int, term_sign,
                    term_width, drift, forcing, A, B, work)  # fmt: skip
        g1 = _guard(t + h, trial, axis, modes[axis], bounds[axis], theta, term_int, term_sign,
                    term_width, drift, forcing, A, B, work)  # fmt: skip
        if g1 < 0.0 or (g1 == 0.0 and g0 > 0.0):
            tau = _locate(t, h, y, axis, max(g0, 0.0), g1, theta, term_int, term_sign,
                          term_width,
                          drift, forcing, friction, friction_sign, modes, A, B, kst4, tmp4,
                          out4, work)  # fmt: skip
            if first < 0 or tau < tau_first:
                first, tau_first = axis, tau
    return first, tau_first


@numba.njit(cache=True)
def _switch(t, y, axis, m, theta, term_int, term_sign, term_width, drift, forcing, sens, friction,
            friction_sign, modes, A, B, work):  # fmt: skip
    """Apply the event of ``axis`` at state y (time t): new mode, and the saltation of S.

    Slip -> stick or reversal (the rate reached zero): with f-/f+ the rate's derivative
    before/after, the event time moves by dt_e/dtheta = -S_rate / f- and the saltation
    S+ = S- - (f+ - f-) dt_e/dtheta changes only the rate row: S+_rate = S-_rate f+ / f-
    (zero when it sticks). The angle rows are continuous (the rate is zero on both sides).
    Stick -> slip (|other torques| reached F): the friction balances the other torques
    exactly there, so f+ = f- and S is continuous.
    """
    rate = 2 * axis + 1
    p = friction[axis]
    bound = -friction_sign[axis] * theta[p]
    mode = modes[axis]
    y[rate] = 0.0
    a = _other(t, y, axis, theta, term_int, term_sign, term_width, drift, forcing, A, B, work)
    if mode == 0:
        modes[axis] = 1 if a > 0.0 else -1
        return
    f_minus = a + friction_sign[axis] * theta[p] * mode
    if abs(a) <= bound:
        new = 0
        f_plus = 0.0
    else:
        new = -mode
        f_plus = a + friction_sign[axis] * theta[p] * new
    modes[axis] = new
    if sens:
        ratio = f_plus / f_minus if f_minus != 0.0 else 0.0
        for j in range(m):
            y[4 + rate * m + j] *= ratio


@numba.njit(cache=True)
def _start(times0, x0, theta, term_int, term_sign, term_width, drift, forcing, sens, friction,
           friction_sign, y, modes, bounds, A, B, work):  # fmt: skip
    """Initial packed state y, friction modes and bounds; returns whether any axis has friction."""
    n_theta = theta.shape[0]
    m = n_theta + 4 if sens else 0
    y[:] = 0.0
    y[:4] = x0
    if sens:
        for k in range(4):
            y[4 + k * m + n_theta + k] = 1.0
    modes[:] = 0
    bounds[:] = 0.0
    has_friction = False
    for axis in range(2):
        if friction[axis] < 0:
            continue
        has_friction = True
        bounds[axis] = -friction_sign[axis] * theta[friction[axis]]
        rate = y[2 * axis + 1]
        if rate != 0.0:
            modes[axis] = 1 if rate > 0.0 else -1
        else:
            a = _other(times0, y, axis, theta, term_int, term_sign, term_width,
                       drift, forcing, A, B, work)  # fmt: skip
            modes[axis] = 0 if abs(a) <= bounds[axis] else (1 if a > 0.0 else -1)
            if modes[axis] == 0 and sens:
                # held at rest: a small initial rate dies within the first instant
                for j in range(m):
                    y[4 + (2 * axis + 1) * m + j] = 0.0
    return has_friction


@numba.njit(cache=True)
def _interval(t0, span, steps, y, size, theta, term_int, term_sign, term_width, drift, forcing,
              sens, has_friction, friction, friction_sign, modes, bounds, A, B, kst, tmp, trial,
              kst4, tmp4, out4, work):  # fmt: skip
    """Advance the packed state y over one sample interval of ``steps`` RK4 substeps, in place.

    Friction events are located inside the substeps. Returns False if the events stopped
    making progress or the state stopped being finite.
    """
    n_theta = theta.shape[0]
    m = n_theta + 4 if sens else 0
    steps = max(1, steps)
    h = span / steps
    for step in range(steps):
        t = t0 + step * h
        left = h
        stalls = 0
        while left > 0.0:
            # the RK4 step, written out here (the hot loop: no call per substep);
            # with friction it goes to a trial copy that the events may reject
            target = y
            if has_friction:
                trial[:] = y
                target = trial
            for stage in range(4):
                if stage == 0:
                    tmp[:] = target
                else:
                    c = 1.0 if stage == 3 else 0.5
                    for j in range(size):
                        tmp[j] = target[j] + c * left * kst[stage - 1, j]
                tt = t + (0.0 if stage == 0 else (left if stage == 3 else 0.5 * left))
                _derivative(
                    tt, tmp, theta, term_int, term_sign, term_width,
                    drift, forcing, n_theta,
                    sens, A, B, kst[stage],
                )  # fmt: skip
                if has_friction:
                    _add_friction(theta, n_theta, sens, friction, friction_sign, modes,
                                  kst[stage])  # fmt: skip
            for j in range(size):
                target[j] += (
                    left / 6.0 * (kst[0, j] + 2.0 * kst[1, j] + 2.0 * kst[2, j] + kst[3, j])
                )
            if not has_friction:
                break
            # a slipping axis can only have had an event if its rate reached zero
            # (checked here, without a call); a stuck one needs its torques
            suspect = False
            for axis in range(2):
                if friction[axis] >= 0:
                    suspect |= modes[axis] == 0 or modes[axis] * trial[2 * axis + 1] <= 0.0
            first, tau = -1, left
            if suspect:
                first, tau = _first_event(t, left, y, trial, theta, term_int, term_sign,
                                          term_width, drift, forcing, friction,
                                          friction_sign, modes, bounds, A, B, kst4, tmp4,
                                          out4, work)  # fmt: skip
            if first < 0:
                y[:] = trial
                break
            if tau < left:
                trial[:] = y
                _rk4(
                    t, tau, trial, size, theta, term_int, term_sign, term_width,
                    drift, forcing,
                    n_theta, sens, True, friction, friction_sign, modes, A, B, kst, tmp,
                )  # fmt: skip
            y[:] = trial
            _switch(t + tau, y, first, m, theta, term_int, term_sign, term_width,
                    drift, forcing,
                    sens, friction, friction_sign, modes, A, B, work)  # fmt: skip
            stalls = stalls + 1 if tau <= 1e-12 * h else 0
            if stalls > 8:
                return False
            t += tau
            left -= tau
    for j in range(size):
        if not np.isfinite(y[j]) or abs(y[j]) > 1e150:
            return False
    return True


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


@numba.njit(cache=True)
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
def lagged_products(rows, w, lag_weights):
    """The ``middle`` of :func:`integrate_normal` from Jacobian rows kept earlier.

    Parameters
    ----------
    rows : ndarray of shape (N, 2, nj)
    w : ndarray of shape (N, 2)
    lag_weights : ndarray of shape (L + 1, 2, 2)

    Returns
    -------
    ndarray of shape (nj, nj)
    """
    nj = rows.shape[2]
    ring = np.zeros((lag_weights.shape[0], 2, nj))
    h = np.zeros((2, nj))
    middle = np.zeros((nj, nj))
    row = np.empty((2, nj))
    for i in range(rows.shape[0]):
        row[:, :] = rows[i]
        _add_lags(i, row, w[i], lag_weights, ring, h, middle)
    return middle + middle.T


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
    kst = np.empty((4, size))
    tmp = np.empty(size)
    trial = np.empty(size)
    kst4 = np.empty((4, 4))
    tmp4 = np.empty(4)
    out4 = np.empty(4)
    work = np.empty(4)
    A = np.zeros((2, 4))
    B = np.zeros((2, n_theta))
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
    modes = np.zeros(2, dtype=np.int64)
    bounds = np.zeros(2)
    has_friction = _start(times[0], x0, theta, term_int, term_sign, term_width, drift, forcing,
                          sens, friction, friction_sign, y, modes, bounds, A, B, work)  # fmt: skip
    for i in range(n):
        if i > 0:
            ok = _interval(times[i - 1], times[i] - times[i - 1], substeps[i], y, size, theta,
                           term_int, term_sign, term_width, drift, forcing, sens, has_friction,
                           friction, friction_sign, modes, bounds, A, B, kst, tmp, trial, kst4,
                           tmp4, out4, work)  # fmt: skip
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
            for a in range(nj):
                ra = wc * row[c, a]
                g[c, a] += ra * v
                for b in range(a, nj):
                    M[c, a, b] += ra * row[c, b]
        if n_lags > 0:
            _add_lags(i, row, w[i], lag_weights, ring, h, middle)
    for c in range(2):
        for a in range(nj):
            for b in range(a):
                M[c, a, b] = M[c, b, a]
    # the lag-0 half and the lags' transposes: middle + middle^T
    out = middle + middle.T
    return X, srsq, M, g, out, True


@numba.njit(cache=True)
def local_rates(times, X, theta, term_int, term_sign, term_width, drift, forcing,
                real_root_weight):  # fmt: skip
    """The rate [1/s] that sets the RK4 step at each state (see ``Model.local_rate``).

    Per axis, the eigenvalues of its second-order block [[0, 1], [k, c]] of df/dx (a real
    root counted at ``real_root_weight``), plus the cross-axis terms as a perturbation
    bound; the largest over the axes. Exact friction is piecewise constant in the state
    and does not enter.
    """
    n = times.shape[0]
    n_theta = theta.shape[0]
    A = np.zeros((2, 4))
    B = np.zeros((2, n_theta))
    dy = np.empty(4 + 4 * (n_theta + 4))
    y = np.zeros(4 + 4 * (n_theta + 4))
    out = np.empty(n)
    for i in range(n):
        for k in range(4):
            y[k] = X[i, k]
        _derivative(times[i], y, theta, term_int, term_sign, term_width, drift, forcing,
                    n_theta, True, A, B, dy)  # fmt: skip
        rate = 0.0
        for axis in range(2):
            angle, speed = 2 * axis, 2 * axis + 1
            other_angle, other_speed = 2 - 2 * axis, 3 - 2 * axis
            k, c = A[axis, angle], A[axis, speed]
            discriminant = c * c / 4 + k
            if discriminant > 0:
                block = real_root_weight * (abs(c / 2) + np.sqrt(discriminant))
            else:
                block = np.sqrt(abs(k))  # |lambda| of the pair c/2 +- i sqrt(-discriminant)
            block += abs(A[axis, other_speed]) + np.sqrt(abs(A[axis, other_angle]))
            rate = max(rate, block) if np.isfinite(block) else np.inf
        out[i] = rate
    return out
