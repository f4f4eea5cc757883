"""The substeps of one sample interval and the friction events inside them, in numba.

:func:`derivative` is the right-hand side of the equations of motion with their
sensitivity equations; :func:`interval` advances the packed state over one sample interval
in its planned substeps (RK4, or fifth-order Dormand-Prince where the plan says so, both
written out in the hot loop), locating each stick or slip of Coulomb friction inside a
substep and applying the saltation jump of the sensitivities there (:func:`_switch`). The
record-level drivers that call them are ``fitting._integrate``.

The kernels pass three groups of arrays along as tuples:

- ``terms = (theta, dense, others, term_int, term_sign, term_width, drift, forcing,
  columns, signs)``, the model (:func:`model_terms`; ``others``: the indices of the terms
  outside ``dense``; ``columns`` and ``signs``: the polynomial terms' entries of the
  sensitivity equations, see :func:`dense_columns`);
- ``dry = (friction, friction_sign, modes, bounds)``, exact Coulomb friction and its modes;
- ``space = (A, B, kst, tmp, trial, kst4, tmp4, out4, work)``, work arrays.

They only read and write arrays their caller made, so they are compiled without numba's
reference counting (``_nrt=False``): with it, every call increfs and decrefs each array
argument atomically, which cost a plain substep more time than its equations did. Only the
drivers of ``fitting._integrate`` are called from Python; the kernels here have no Python
entry (``no_cpython_wrapper``: its boxing of every argument and result costs first-run
compile).
"""

import numba
import numpy as np

from fitting._terms import CONST, D2LIN, LIN, regressor
from stabfit_common import key_caches

_regressor = numba.njit(cache=True, inline="always")(regressor)


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def copy(dst, src, size):
    """Copy the first ``size`` entries of src into dst.

    A loop, not ``dst[:size] = src[:size]``: numba's slice assignment compiles its
    shape-error message (string formatting, seconds of first-run compile) into every caller.
    """
    for j in range(size):
        dst[j] = src[j]


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def dense_terms(theta, term_int, term_sign, drift, dense):
    """Sum the polynomial terms' coefficients into ``dense`` (2, 2, 9), once per integration.

    The CONST, LIN and D2LIN terms of an axis add ``c + L . x + delta^2 D . x`` to its
    acceleration, with ``dense[axis, scaled] = [c, L (4), D (4)]``: the terms that do not
    scale with the dynamic pressure in row 0, those that do (times q(t)) in row 1. The
    right-hand side then evaluates them as two fixed-size dot products per axis instead of
    one table lookup per term; the other kinds stay in the term loop of :func:`derivative`.
    """
    for axis in range(2):
        for scaled in range(2):
            for k in range(9):
                dense[axis, scaled, k] = 0.0
    for i in range(term_int.shape[0]):
        kind = term_int[i, 1]
        if kind > D2LIN:
            continue
        scaled = 1 if term_int[i, 4] != 0 and drift >= 0 else 0
        column = 0 if kind == CONST else (1 if kind == LIN else 5) + term_int[i, 2]
        dense[term_int[i, 0], scaled, column] += term_sign[i] * theta[term_int[i, 3]]


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def dense_columns(term_int, term_sign, drift, n_theta, columns, signs):
    """The polynomial terms' entries of the sensitivity equations' B, once per integration.

    Term k (one per CONST, LIN or D2LIN term) adds ``signs[k] q^scaled g`` to dS/dt of its
    axis's rate in the column of its parameter, g = 1, x_v or x_v delta^2 by its kind:
    ``columns[k] = [that entry's index in the packed dy, kind, v, scaled]`` (``scaled``: 1
    when the term scales with the dynamic pressure and the model has its drift). Written
    straight into dy (no pass through B) from a table of whole numbers: the right-hand
    side's B had been ~20 % of an integration with sensitivities.
    """
    m = n_theta + 4
    k = 0
    for i in range(term_int.shape[0]):
        kind = term_int[i, 1]
        if kind > D2LIN:
            continue
        columns[k, 0] = 4 + (2 * term_int[i, 0] + 1) * m + term_int[i, 3]
        columns[k, 1] = kind
        columns[k, 2] = term_int[i, 2]
        columns[k, 3] = 1 if term_int[i, 4] != 0 and drift >= 0 else 0
        signs[k] = term_sign[i]
        k += 1


@numba.njit(cache=True, no_cpython_wrapper=True)
def model_terms(theta, term_int, term_sign, term_width, drift, forcing):
    """The ``terms`` tuple of the kernels (see the module docstring) for parameters theta."""
    dense = np.empty((2, 2, 9))
    dense_terms(theta, term_int, term_sign, drift, dense)
    n_dense = 0
    for i in range(term_int.shape[0]):
        n_dense += term_int[i, 1] <= D2LIN
    columns = np.empty((n_dense, 4), dtype=np.int64)
    signs = np.empty(n_dense)
    dense_columns(term_int, term_sign, drift, theta.shape[0], columns, signs)
    others = np.empty(term_int.shape[0] - n_dense, dtype=np.int64)  # outside the dense sums
    n_others = 0
    for i in range(term_int.shape[0]):
        if term_int[i, 1] > D2LIN:
            others[n_others] = i
            n_others += 1
    return (theta, dense, others, term_int, term_sign, term_width, drift, forcing, columns,
            signs)  # fmt: skip


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def derivative(t, y, terms, n_theta, sens, A, B, dy):
    """dy/dt for the packed vector y = [x (4), S (4 x m) row-major]; m = n_theta + 4.

    ``A`` (2, 4) and ``B`` (2, n_theta) are work arrays. In ``terms``, ``dense`` holds the
    polynomial terms' coefficients (:func:`dense_terms` of its theta) and ``forcing[axis]``
    the indices of (A, f, phi) of a periodic forcing ``A sin(2 pi f t + phi)`` on that axis,
    or -1.
    """
    theta, dense, others, term_int, term_sign, term_width, drift, forcing, columns, signs = terms
    m = n_theta + 4
    a0, a2 = y[0], y[2]
    d2 = a0 * a0 + a2 * a2
    q = 1.0 + theta[drift] * t if drift >= 0 else 1.0
    # without the drift no term is in dense's scaled row (zero): it is left out
    n_rows = 2 if drift >= 0 else 1
    acc0 = 0.0
    acc1 = 0.0
    # A[axis, k] = d(acceleration of axis)/d x_k; B[axis, j] = d(acceleration)/d theta_j,
    # made only when the sensitivities to theta are integrated (A alone: the local rates).
    # B holds the drift's, the other terms' and the forcing's columns only; the polynomial
    # terms' own go straight into dy (see dense_columns)
    fill_b = sens and n_theta > 0
    fill_rest = fill_b and (drift >= 0 or others.shape[0] > 0 or forcing[0, 0] >= 0
                            or forcing[1, 0] >= 0)  # fmt: skip
    if fill_rest:
        B[:] = 0.0
    for axis in range(2):
        value = 0.0  # the polynomial terms' acceleration
        lean = 0.0  # the coefficient of their delta^2 factor, D . x
        for scaled in range(n_rows):
            lin = (dense[axis, scaled, 1] * y[0] + dense[axis, scaled, 2] * y[1]
                   + dense[axis, scaled, 3] * y[2] + dense[axis, scaled, 4] * y[3])  # fmt: skip
            quad = (dense[axis, scaled, 5] * y[0] + dense[axis, scaled, 6] * y[1]
                    + dense[axis, scaled, 7] * y[2] + dense[axis, scaled, 8] * y[3])  # fmt: skip
            part = dense[axis, scaled, 0] + lin + d2 * quad
            factor = q if scaled == 1 else 1.0
            value += factor * part
            lean += factor * quad
            if fill_b and scaled == 1:  # (the scaled row is there with the drift only)
                B[axis, drift] += t * part
        if axis == 0:
            acc0 = value
        else:
            acc1 = value
        if sens:
            for k in range(4):
                A[axis, k] = dense[axis, 0, 1 + k] + d2 * dense[axis, 0, 5 + k]
                if n_rows == 2:
                    A[axis, k] += q * (dense[axis, 1, 1 + k] + d2 * dense[axis, 1, 5 + k])
            A[axis, 0] += 2.0 * a0 * lean
            A[axis, 2] += 2.0 * a2 * lean
    for k in range(others.shape[0]):
        i = others[k]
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
        if fill_b:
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
            if fill_b:
                B[axis, forcing[axis, 0]] += sine
                B[axis, forcing[axis, 1]] += amplitude * cosine * 2.0 * np.pi * t
                B[axis, forcing[axis, 2]] += amplitude * cosine
    dy[0] = y[1]
    dy[1] = acc0
    dy[2] = y[3]
    dy[3] = acc1
    if sens:
        # S' = A S + [B, 0], row by row (branch-free loops, which the compiler vectorises)
        a00, a01, a02, a03 = A[0, 0], A[0, 1], A[0, 2], A[0, 3]
        a10, a11, a12, a13 = A[1, 0], A[1, 1], A[1, 2], A[1, 3]
        for j in range(m):
            s0 = y[4 + j]
            s1 = y[4 + m + j]
            s2 = y[4 + 2 * m + j]
            s3 = y[4 + 3 * m + j]
            dy[4 + j] = s1
            dy[4 + 2 * m + j] = s3
            dy[4 + m + j] = a00 * s0 + a01 * s1 + a02 * s2 + a03 * s3
            dy[4 + 3 * m + j] = a10 * s0 + a11 * s1 + a12 * s2 + a13 * s3
        if fill_b:
            for k in range(columns.shape[0]):
                kind = columns[k, 1]
                g = 1.0 if kind == CONST else y[columns[k, 2]] * (d2 if kind == D2LIN else 1.0)
                dy[columns[k, 0]] += signs[k] * (q if columns[k, 3] else 1.0) * g
        if fill_rest:
            for j in range(n_theta):
                dy[4 + m + j] += B[0, j]
                dy[4 + 3 * m + j] += B[1, j]


@numba.njit(cache=True, inline="always")
def _add_friction(theta, n_theta, sens, dry, dy):
    """Exact Coulomb friction in the current modes, added to dy/dt of the smooth terms.

    Per axis, ``friction[axis]`` is the index of its friction parameter in ``theta`` (or -1)
    and ``modes[axis]`` is +1/-1 (slip with that sign of the rate) or 0 (stuck).
    """
    friction, friction_sign, modes, _ = dry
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


# Dormand-Prince 5(4): the nodes, stage weights and fifth-order weights of its first six
# stages (the seventh serves only its error estimate, which a fixed plan does not need)
_DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_DP_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])  # fmt: skip
_DP_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_RK4_C = np.array([0.0, 0.5, 0.5, 1.0])  # classical RK4's nodes

# the right-hand side inlined into the substep, its one hot call site (the event logic and
# the local rates call the compiled ``derivative``); inlined at every call it would double
# the integrator's first-run compile
_derivative_inline = numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True,
                                inline="always")(derivative.py_func)  # fmt: skip


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _step(fifth, t, h, y, size, terms, n_theta, sens, has_friction, dry, A, B, kst, tmp):
    """One substep of the first ``size`` entries of y, in place (``kst`` (6, size)).

    Fifth-order Dormand-Prince when ``fifth``, else classical RK4, both written out.
    """
    n_stages = 6 if fifth else 4
    for stage in range(n_stages):
        if fifth:
            copy(tmp, y, size)
            for r in range(stage):
                c = h * _DP_A[stage, r]
                for j in range(size):
                    tmp[j] += c * kst[r, j]
        elif stage == 0:
            copy(tmp, y, size)
        else:
            c = 1.0 if stage == 3 else 0.5
            for j in range(size):
                tmp[j] = y[j] + c * h * kst[stage - 1, j]
        node = _DP_C[stage] if fifth else _RK4_C[stage]
        _derivative_inline(t + node * h, tmp, terms, n_theta, sens, A, B, kst[stage])
        if has_friction:
            _add_friction(terms[0], n_theta, sens, dry, kst[stage])
    if fifth:
        for r in range(6):
            if _DP_B[r] != 0.0:
                c = h * _DP_B[r]
                for j in range(size):
                    y[j] += c * kst[r, j]
    else:
        for j in range(size):
            y[j] += h / 6.0 * (kst[0, j] + 2.0 * kst[1, j] + 2.0 * kst[2, j] + kst[3, j])


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _other(t, x, axis, terms, A, B, work):
    """The smooth (non-friction) acceleration of ``axis`` at state x [rad/s^2]."""
    # typed (not literal) 0 and False: the RK4 loop's compiled version serves here too
    derivative(t, x, terms, np.int64(0), np.bool_(False), A, B, work)
    return work[2 * axis + 1]


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _guard(t, x, axis, mode, bound, terms, A, B, work):
    """Event function of an axis: positive while its mode holds, crossing zero at the event.

    Slip: the rate times its sign. Stick: the friction bound minus |other torques|.
    """
    if mode != 0:
        return mode * x[2 * axis + 1]
    a = _other(t, x, axis, terms, A, B, work)
    return bound - abs(a)


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _locate(fifth, t, h, y, axis, g0, g1, terms, dry, space):
    """Substep length in (0, h] at which the axis's event function of the substep vanishes.

    Illinois (safeguarded regula falsi) on the state-only substep (RK4, or DP5 when
    ``fifth``) of the trial length, so the event is a root of the very map the integrator
    follows; returns the end of the final bracket, where the event has happened.
    """
    friction, friction_sign, modes, _ = dry
    A, B, _, _, _, kst4, tmp4, out4, work = space
    bound = -friction_sign[axis] * terms[0][friction[axis]]
    lo, hi, g_lo, g_hi = 0.0, h, g0, g1
    side = 0
    for _ in range(100):
        if hi - lo <= 1e-14 * h or g_hi == 0.0:
            break
        tau = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
        if not lo < tau < hi:
            tau = 0.5 * (lo + hi)
        copy(out4, y, 4)
        _step(fifth, t, tau, out4, np.int64(4), terms, np.int64(0), np.bool_(False),
              np.bool_(True), dry, A, B, kst4, tmp4)  # fmt: skip
        g = _guard(t + tau, out4, axis, modes[axis], bound, terms, A, B, work)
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


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _first_event(fifth, t, h, y, trial, terms, dry, space):
    """The earliest event within the substep of length h from y to ``trial``.

    Returns the axis (-1 for none) and the substep length to the event.
    """
    friction, _, modes, bounds = dry
    A, B, work = space[0], space[1], space[8]
    first, tau_first = -1, h
    for axis in range(2):
        if friction[axis] < 0:
            continue
        g0 = _guard(t, y, axis, modes[axis], bounds[axis], terms, A, B, work)
        g1 = _guard(t + h, trial, axis, modes[axis], bounds[axis], terms, A, B, work)
        if g1 < 0.0 or (g1 == 0.0 and g0 > 0.0):
            tau = _locate(fifth, t, h, y, axis, max(g0, 0.0), g1, terms, dry, space)
            if first < 0 or tau < tau_first:
                first, tau_first = axis, tau
    return first, tau_first


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _switch(t, y, axis, m, terms, sens, dry, space):
    """Apply the event of ``axis`` at state y (time t): new mode, and the saltation of S.

    Slip -> stick or reversal (the rate reached zero): with f-/f+ the rate's derivative
    before/after, the event time moves by dt_e/dtheta = -S_rate / f- and the saltation
    S+ = S- - (f+ - f-) dt_e/dtheta changes only the rate row: S+_rate = S-_rate f+ / f-
    (zero when it sticks). The angle rows are continuous (the rate is zero on both sides).
    Stick -> slip (|other torques| reached F): the friction balances the other torques
    exactly there, so f+ = f- and S is continuous.
    """
    friction, friction_sign, modes, _ = dry
    theta = terms[0]
    rate = 2 * axis + 1
    p = friction[axis]
    bound = -friction_sign[axis] * theta[p]
    mode = modes[axis]
    y[rate] = 0.0
    a = _other(t, y, axis, terms, space[0], space[1], space[8])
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


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def start(times0, x0, terms, sens, dry, y, space):
    """Initial packed state y, friction modes and bounds; returns whether any axis has friction."""
    friction, friction_sign, modes, bounds = dry
    theta = terms[0]
    n_theta = theta.shape[0]
    m = n_theta + 4 if sens else 0
    y[:] = 0.0
    copy(y, x0, 4)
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
            a = _other(times0, y, axis, terms, space[0], space[1], space[8])
            modes[axis] = 0 if abs(a) <= bounds[axis] else (1 if a > 0.0 else -1)
            if modes[axis] == 0 and sens:
                # held at rest: a small initial rate dies within the first instant
                for j in range(m):
                    y[4 + (2 * axis + 1) * m + j] = 0.0
    return has_friction


@numba.njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def interval(t0, span, steps, y, size, terms, sens, has_friction, dry, space):
    """Advance the packed state y over one sample interval, in place.

    ``steps`` > 0 RK4 substeps, < 0 -steps DP5 ones. Friction events are located inside the
    substeps. Returns False if the events stopped making progress or the state stopped
    being finite.
    """
    A, B, kst, tmp, trial = space[0], space[1], space[2], space[3], space[4]
    friction, modes = dry[0], dry[2]
    n_theta = terms[0].shape[0]
    m = n_theta + 4 if sens else 0
    fifth = steps < 0
    steps = max(1, abs(steps))
    h = span / steps
    for step in range(steps):
        t = t0 + step * h
        left = h
        stalls = 0
        while left > 0.0:
            # the substep; with friction it goes to a trial copy that the events may reject
            target = y
            if has_friction:
                copy(trial, y, size)
                target = trial
            _step(fifth, t, left, target, size, terms, n_theta, sens, has_friction, dry, A, B,
                  kst, tmp)  # fmt: skip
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
                first, tau = _first_event(fifth, t, left, y, trial, terms, dry, space)
            if first < 0:
                copy(y, trial, size)
                break
            if tau < left:
                copy(trial, y, size)
                _step(fifth, t, tau, trial, size, terms, n_theta, sens, np.bool_(True), dry, A,
                      B, kst, tmp)  # fmt: skip
            copy(y, trial, size)
            _switch(t + tau, y, first, m, terms, sens, dry, space)
            stalls = stalls + 1 if tau <= 1e-12 * h else 0
            if stalls > 8:
                return False
            t += tau
            left -= tau
    for j in range(size):
        if not np.isfinite(y[j]) or abs(y[j]) > 1e150:
            return False
    return True


# the cached kernels above recompile when any module they are made from changes
key_caches(globals(), "fitting._terms", "fitting.effects", "fitting.effects._declare")
