"""The spot-model fit's compiled kernels (numba): one window, one Levenberg-Marquardt fit.

:func:`tracking._detect.fit_spots` is the entry point and says what the model is; here are
its pieces: the erfc edge and the ellipse's rim distance, the model with its background
terms, the weighted normal equations, the damped passes, and :func:`fit_spots_kernel`, the
loop over spots (window placement, robust passes, the background refit, the covariance and
the status of each fit).
"""

import math

import numba
import numpy as np

#: Status codes of a spot fit.
OK, EDGE, NO_SPOT, BAD_FIT, FAR, CLUTTER = 0, 1, 2, 3, 4, 5
_N_PAR = 10  # centre, amplitude, background, radius, blur, harmonic (2), gradient (2)
_N_FIT = 8  # the parameters a frame fits; the gradients are measured over many frames
_MAX_PIX = 1024
FLAT_U = 2.0  # |rim distance| / (sqrt 2 s) beyond which the profile is flat (erfc < 0.5 %)
_MIN_FLAT = 24  # fewest flat pixels for the noise scale (else all residuals)
_MAX_RIM_LOST = 0.15  # share of rim pixels the robust passes may discard before CLUTTER
#: chi-square of 2 degrees of freedom at p = 0.001: a once-around background pattern beyond
#: this refits the spot with it; a fiducial's gradient beyond it over many frames is held
CHI2_2DOF = 13.8
_PROFILE_ALLOWANCE = 0.01  # rim misfit allowed for optics other than the model's [amplitude]
_MAX_RIM_MISFIT = 2.5  # rim RMS residual over noise-plus-allowance beyond which: CLUTTER
_SQRT2 = math.sqrt(2.0)
_SQRTPI = math.sqrt(math.pi)


@numba.njit(cache=True)
def _median(values, n):
    """Median of ``values[:n]``, as ``np.sort`` gives it (NaN last), without sorting.

    The order statistics by Wirth's selection (``np.sort`` costs ~1.3 s more to compile).
    """
    tmp = np.empty(n)
    m = 0
    for i in range(n):
        if not math.isnan(values[i]):
            tmp[m] = values[i]
            m += 1
    k = n // 2
    if k >= m:
        return np.nan  # the middle of the sorted values falls among the NaNs
    lo = 0
    hi = m - 1
    while lo < hi:
        x = tmp[k]
        i = lo
        j = hi
        while i <= j:
            while tmp[i] < x:
                i += 1
            while x < tmp[j]:
                j -= 1
            if i <= j:
                tmp[i], tmp[j] = tmp[j], tmp[i]
                i += 1
                j -= 1
        if j < k:
            lo = i
        if k < i:
            hi = j
    if n % 2:
        return tmp[k]
    # tmp[:k] now holds the k smallest values: the largest of them is the other middle one
    below = tmp[0]
    for i in range(1, k):
        if tmp[i] > below:
            below = tmp[i]
    return 0.5 * (below + tmp[k])


@numba.njit(cache=True)
def _solve(h, g, out, n):
    """Solve the symmetric positive n x n system h x = g by Cholesky; False if not positive."""
    low = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = h[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            if i == j:
                if acc <= 0.0:
                    return False
                low[i, i] = math.sqrt(acc)
            else:
                low[i, j] = acc / low[j, j]
    y = np.zeros(n)
    for i in range(n):
        acc = g[i]
        for k in range(i):
            acc -= low[i, k] * y[k]
        y[i] = acc / low[i, i]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= low[k, i] * out[k]
        out[i] = acc / low[i, i]
    return True


@numba.njit(cache=True)
def _centroid_at(img, kx, ky, r0, sign, rmask):
    """Background and local centroid in the window disc at integer (kx, ky).

    Returns (cx, cy, b, status).
    """
    h, w = img.shape
    half = int(math.ceil(rmask))
    if kx - half < 0 or ky - half < 0 or kx + half >= w or ky + half >= h:
        return float(kx), float(ky), 0.0, EDGE
    # background: the outer ring of the window disc
    acc = 0.0
    cnt = 0
    for j in range(-half, half + 1):
        for i in range(-half, half + 1):
            d2 = i * i + j * j
            if (rmask - 1.5) ** 2 <= d2 <= rmask * rmask:
                acc += img[ky + j, kx + i]
                cnt += 1
    b = acc / max(cnt, 1)
    r_in = r0 + 1.5
    sw = 0.0
    sx = 0.0
    sy = 0.0
    for j in range(-half, half + 1):
        for i in range(-half, half + 1):
            if i * i + j * j <= r_in * r_in:
                v = sign * (img[ky + j, kx + i] - b)
                if v > 0.0:
                    sw += v
                    sx += v * i
                    sy += v * j
    if sw <= 0.0:
        return float(kx), float(ky), b, NO_SPOT
    return kx + sx / sw, ky + sy / sw, b, OK


@numba.njit(cache=True)
def _locate(img, px, py, r0, sign, rmask):
    """Iterated local centroid from a prediction; returns (kx, ky, cx, cy, b, status)."""
    kx = int(round(px))
    ky = int(round(py))
    cx, cy, b, code = _centroid_at(img, kx, ky, r0, sign, rmask)
    for _ in range(6):
        if code != OK:
            return kx, ky, cx, cy, b, code
        nx = int(round(cx))
        ny = int(round(cy))
        if nx == kx and ny == ky:
            break
        kx = nx
        ky = ny
        cx, cy, b, code = _centroid_at(img, kx, ky, r0, sign, rmask)
    return kx, ky, cx, cy, b, code


@numba.njit(cache=True, inline="always")
def _edge(u):
    """``(erfc(u) / 2, exp(-u^2))``; erfc by Abramowitz & Stegun 7.1.26 (abs. error 1.5e-7)."""
    z = abs(u)
    ex = math.exp(-z * z)
    t = 1.0 / (1.0 + 0.3275911 * z)
    poly = t * (
        0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))
    )
    half = 0.5 * poly * ex
    if u < 0.0:
        half = 1.0 - half
    return half, ex


@numba.njit(cache=True, inline="always")
def _rim_distance(dx, dy, radius, q):
    """Signed distance [px] of offset (dx, dy) from the rim of the spot's ellipse.

    The ellipse is ``rho = sqrt(d^T Q d) = radius`` with ``Q`` (``q`` = q00, q01, q11) of
    unit determinant; the distance is the first-order (Sampson) one, ``(rho - R) rho /
    |Q d|``, exact for a circle. Returns (distance, rho, |Q d|, Q d).
    """
    qx = q[0] * dx + q[1] * dy
    qy = q[1] * dx + q[2] * dy
    rho = math.sqrt(max(dx * qx + dy * qy, 0.0))
    nq = math.sqrt(qx * qx + qy * qy)
    if nq < 1e-12:
        return -radius, rho, nq, qx, qy
    return (rho - radius) * rho / nq, rho, nq, qx, qy


# not inline="always" (numba's IR inlining): its four calls (fit_spots_kernel, _accumulate)
# then cost ~0.6 s more to compile, at the same speed; _edge and _rim_distance stay inlined
# (with none of the three inlined the tracker ran ~7 % slower)
@numba.njit(cache=True)
def _model(dx, dy, p, q, inv):
    """Spot model at offset (dx, dy): returns (level, e, u, rim distance, rho, |Qd|, Qd).

    ``level = b + a e + (h1 cos t + h2 sin t + g . d) (1 - e)``: the dot of amplitude
    ``a`` over a background whose level may vary once around the mark (``h1, h2``; 0 for
    a plain fit) and have a gradient across the window (``g = p[8:10]`` [grey levels /
    px], 0 unless given).
    """
    dist, rho, nq, qx, qy = _rim_distance(dx, dy, p[4], q)
    u = dist * inv
    e, ex = _edge(u)
    level = p[3] + p[2] * e
    if p[6] != 0.0 or p[7] != 0.0:
        rp = math.sqrt(dx * dx + dy * dy)
        if rp > 1e-9:
            level += (p[6] * dx + p[7] * dy) / rp * (1.0 - e)
    level += (p[8] * dx + p[9] * dy) * (1.0 - e)
    return level, e, ex, u, rho, nq, qx, qy


@numba.njit(cache=True)
def _accumulate_plain(xs, ys, vs, wt, n, p, q, h, g, inv, lev, edge, uu, weigh, full, floor):
    """:func:`_accumulate` with ``want`` for the plain six-parameter model (no background terms).

    The same sums in the same order, each in a scalar of its own rather than an element of
    ``h`` and ``g`` (which the compiler keeps in memory). Also keeps, for each pixel, what
    :func:`_model` gives at ``p`` (level, e and u, by the same arithmetic) in ``lev``,
    ``edge`` and ``uu``, so that the sweeps after the fit at the same ``p`` read them
    instead of evaluating the model again. With ``weigh``, each pixel's weight ``wt[k]``
    is first set from the model at ``p`` (the first pass's inverse-variance weights, as
    :func:`fit_spots_kernel` computes them), in the same sweep.
    """
    g0 = g1 = g2 = g3 = g4 = g5 = 0.0
    h00 = h10 = h11 = h20 = h21 = h22 = h30 = h31 = h32 = h33 = 0.0
    h40 = h41 = h42 = h43 = h44 = h50 = h51 = h52 = h53 = h54 = h55 = 0.0
    cost = 0.0
    for k in range(n):
        dx = xs[k] - p[0]
        dy = ys[k] - p[1]
        dist, rho, nq, qx, qy = _rim_distance(dx, dy, p[4], q)
        u = dist * inv
        e, ex = _edge(u)
        level = p[3] + p[2] * e
        lm = level + (p[8] * dx + p[9] * dy) * (1.0 - e)  # as _model (p[8:10] are 0)
        lev[k] = lm
        edge[k] = e
        uu[k] = u
        if weigh:
            wt[k] = 1.0 / (max(lm, 0.0) / full + floor)
        wk = wt[k]
        if u > 4.5 or u < -4.5:
            # flat part of the profile: erfc within 1e-10 of 0 or 2, no edge gradient
            e = 0.0 if u > 0.0 else 1.0
            r = vs[k] - (p[3] + p[2] * e)
            cost += wk * r * r
            g2 += wk * e * r
            g3 += wk * r
            h22 += wk * e * e
            h32 += wk * e
            h33 += wk
            continue
        r = vs[k] - level
        cost += wk * r * r
        dmdu = -(p[2] - 0.0) * ex / _SQRTPI
        if rho > 1e-9 and nq > 1e-12:
            c1 = (2.0 * rho - p[4]) / (rho * nq)
            c2 = (rho - p[4]) * rho / (nq * nq * nq)
            gx = c1 * qx - c2 * (q[0] * qx + q[1] * qy)
            gy = c1 * qy - c2 * (q[1] * qx + q[2] * qy)
            j0 = -dmdu * gx * inv
            j1 = -dmdu * gy * inv
            j4 = -dmdu * rho / nq * inv
        else:
            j0 = 0.0
            j1 = 0.0
            j4 = -dmdu * inv
        j2 = e
        j3 = 1.0
        j5 = -dmdu * u / p[5]
        w0 = wk * j0
        g0 += w0 * r
        h00 += w0 * j0
        w1 = wk * j1
        g1 += w1 * r
        h10 += w1 * j0
        h11 += w1 * j1
        w2 = wk * j2
        g2 += w2 * r
        h20 += w2 * j0
        h21 += w2 * j1
        h22 += w2 * j2
        w3 = wk * j3
        g3 += w3 * r
        h30 += w3 * j0
        h31 += w3 * j1
        h32 += w3 * j2
        h33 += w3 * j3
        w4 = wk * j4
        g4 += w4 * r
        h40 += w4 * j0
        h41 += w4 * j1
        h42 += w4 * j2
        h43 += w4 * j3
        h44 += w4 * j4
        w5 = wk * j5
        g5 += w5 * r
        h50 += w5 * j0
        h51 += w5 * j1
        h52 += w5 * j2
        h53 += w5 * j3
        h54 += w5 * j4
        h55 += w5 * j5
    for a in range(_N_PAR):
        g[a] = 0.0
        for c in range(_N_PAR):
            h[a, c] = 0.0
    g[0], g[1], g[2], g[3], g[4], g[5] = g0, g1, g2, g3, g4, g5
    h[0, 0] = h00
    h[1, 0], h[1, 1] = h10, h11
    h[2, 0], h[2, 1], h[2, 2] = h20, h21, h22
    h[3, 0], h[3, 1], h[3, 2], h[3, 3] = h30, h31, h32, h33
    h[4, 0], h[4, 1], h[4, 2], h[4, 3], h[4, 4] = h40, h41, h42, h43, h44
    h[5, 0], h[5, 1], h[5, 2], h[5, 3], h[5, 4], h[5, 5] = h50, h51, h52, h53, h54, h55
    for a in range(6):
        for c in range(a):
            h[c, a] = h[a, c]
    # parameters left out of this fit: an identity block (their step is 0)
    for a in range(6, _N_PAR):
        h[a, a] = 1.0
    return cost


@numba.njit(cache=True)
def _accumulate(xs, ys, vs, wt, n, p, q, h, g, want, npar, lev, edge, uu, weigh, full, floor):
    """Weighted cost at p; with ``want`` also J^T W J and J^T W r (first ``npar`` params).

    For the plain model (``npar`` 6, no gradient) ``lev``, ``edge``, ``uu`` receive the
    model's level, e and u at each pixel (:func:`_accumulate_plain`); else untouched.
    ``weigh`` (plain model only): set the weights from the model at p first.
    """
    jac = np.zeros(_N_PAR)
    if want:
        g[:] = 0.0
        h[:, :] = 0.0
    inv = 1.0 / (_SQRT2 * p[5])
    # the background terms (harmonic and gradient) in the model: the slow path
    background = npar > 6 or p[8] != 0.0 or p[9] != 0.0
    # a measurement of the gradient (``npar`` = _N_PAR) fits it instead of the harmonic
    measure = npar > _N_FIT
    if want and not background and npar == 6:
        return _accumulate_plain(
            xs, ys, vs, wt, n, p, q, h, g, inv, lev, edge, uu, weigh, full, floor
        )
    cost = 0.0
    for k in range(n):
        dx = xs[k] - p[0]
        dy = ys[k] - p[1]
        wk = wt[k]
        if not background:
            dist, rho, nq, qx, qy = _rim_distance(dx, dy, p[4], q)
            u = dist * inv
            if u > 4.5 or u < -4.5:
                # flat part of the profile: erfc within 1e-10 of 0 or 2, no edge gradient
                e = 0.0 if u > 0.0 else 1.0
                r = vs[k] - (p[3] + p[2] * e)
                cost += wk * r * r
                if want:
                    g[2] += wk * e * r
                    g[3] += wk * r
                    h[2, 2] += wk * e * e
                    h[3, 2] += wk * e
                    h[3, 3] += wk
                continue
            e, ex = _edge(u)
            level = p[3] + p[2] * e
            hb = 0.0
            cs = 0.0
            sn = 0.0
            rp = 1.0
        else:
            level, e, ex, u, rho, nq, qx, qy = _model(dx, dy, p, q, inv)
            rp = math.sqrt(dx * dx + dy * dy)
            cs = dx / rp if rp > 1e-9 else 0.0
            sn = dy / rp if rp > 1e-9 else 0.0
            hb = p[6] * cs + p[7] * sn + p[8] * dx + p[9] * dy
        r = vs[k] - level
        cost += wk * r * r
        if not want:
            continue
        dmdu = -(p[2] - hb) * ex / _SQRTPI
        if rho > 1e-9 and nq > 1e-12:
            # d dist / d (dx, dy) = (2 rho - R) Q d / (rho |Qd|) - (rho - R) rho Q Q d / |Qd|^3
            c1 = (2.0 * rho - p[4]) / (rho * nq)
            c2 = (rho - p[4]) * rho / (nq * nq * nq)
            gx = c1 * qx - c2 * (q[0] * qx + q[1] * qy)
            gy = c1 * qy - c2 * (q[1] * qx + q[2] * qy)
            jac[0] = -dmdu * gx * inv
            jac[1] = -dmdu * gy * inv
            jac[4] = -dmdu * rho / nq * inv
        else:
            jac[0] = 0.0
            jac[1] = 0.0
            jac[4] = -dmdu * inv
        jac[2] = e
        jac[3] = 1.0
        jac[5] = -dmdu * u / p[5]
        if background:
            if rp > 1e-9:
                # the background's angle around the centre moves with the centre
                r3 = rp * rp * rp
                out_w = 1.0 - e
                jac[0] += out_w * (-p[6] * dy * dy + p[7] * dx * dy) / r3
                jac[1] += out_w * (p[6] * dx * dy - p[7] * dx * dx) / r3
            # the gradient is about the centre, which moves
            jac[0] -= p[8] * (1.0 - e)
            jac[1] -= p[9] * (1.0 - e)
            jac[6] = cs * (1.0 - e)
            jac[7] = sn * (1.0 - e)
            jac[8] = dx * (1.0 - e)
            jac[9] = dy * (1.0 - e)
        if measure:
            jac[6] = 0.0  # the harmonic stays 0 while the gradients are measured
            jac[7] = 0.0
        for a in range(npar):
            wa = wk * jac[a]
            g[a] += wa * r
            for c in range(a + 1):
                h[a, c] += wa * jac[c]
    if want:
        for a in range(npar):
            for c in range(a):
                h[c, a] = h[a, c]
        # parameters left out of this fit: an identity block (their step is 0)
        for a in range(npar, _N_PAR):
            h[a, a] = 1.0
        if measure:
            h[6, 6] = 1.0
            h[7, 7] = 1.0
    return cost


@numba.njit(cache=True)
def _lm_pass(xs, ys, vs, wt, n, p, q, max_iter, jtj, npar, lev, edge, uu, weigh, full, floor):
    """Levenberg-Marquardt on fixed weights; p updated in place.

    ``jtj`` receives J^T W J at the solution (for the covariance). Returns (cost,
    converged, slot): for the plain model, ``lev[slot]``, ``edge[slot]``, ``uu[slot]`` (2,
    n) hold the model's level, e and u at the solution (see :func:`_accumulate_plain`);
    slot is -1 otherwise. ``weigh`` (plain model only): the weights are set from the model
    at the starting p in the first sweep (see :func:`_accumulate_plain`).
    """
    plain = npar == 6 and p[8] == 0.0 and p[9] == 0.0
    cur = 0
    g = np.empty(_N_PAR)
    # the parameters left out (npar..) have an identity block in J^T W J and no gradient:
    # their step is exactly 0, and the first npar steps are the npar x npar system's
    step = np.zeros(_N_PAR)
    damped = np.empty((_N_PAR, _N_PAR))
    h_new = np.empty((_N_PAR, _N_PAR))
    g_new = np.empty(_N_PAR)
    best = p.copy()
    lam = 1e-4
    cost = _accumulate(
        xs, ys, vs, wt, n, p, q, jtj, g, True, npar, lev[0], edge[0], uu[0], weigh, full, floor
    )
    converged = False
    fails = 0
    for _ in range(max_iter):
        for a in range(_N_PAR):
            for c in range(_N_PAR):
                damped[a, c] = jtj[a, c]
            damped[a, a] *= 1.0 + lam
        if not _solve(damped, g, step, npar):
            lam *= 10.0
            fails += 1
            if fails > 4:
                break
            continue
        # element loops rather than slice assignments (best[:] = p): numba compiles an
        # array-to-array slice assignment with its shape-mismatch message, ~1.5 s each
        for a in range(_N_PAR):
            best[a] = p[a]
            p[a] += step[a]
        p[5] = max(p[5], 0.15)
        p[4] = max(p[4], 0.3)
        nxt = 1 - cur
        c_new = _accumulate(
            xs, ys, vs, wt, n, p, q, h_new, g_new, True, npar, lev[nxt], edge[nxt], uu[nxt],
            False, full, floor,
        )  # fmt: skip
        if c_new <= cost:
            cost = c_new
            cur = nxt
            for a in range(_N_PAR):
                g[a] = g_new[a]
                for c in range(_N_PAR):
                    jtj[a, c] = h_new[a, c]
            lam = max(lam * 0.1, 1e-7)
            fails = 0
            if abs(step[0]) < 1e-4 and abs(step[1]) < 1e-4:
                converged = True
                break
        else:
            for a in range(_N_PAR):
                p[a] = best[a]
            lam *= 10.0
            fails += 1
            if fails > 4:
                # no step lowers the cost: p is at the minimum to rounding
                converged = True
                break
    return cost, converged, cur if plain else -1


@numba.njit(cache=True)
def fit_spots_kernel(
    img,
    pred,
    r0s,
    signs,
    qs,
    grads,
    fit_grad,
    check_rim,
    full,
    floor,
    min_snr,
    max_shift,
    huber,
    tukey,
    outlier,
    max_iter,
    out,
    cov,
):
    """Fit every spot; out[k] = cx, cy, a, b, R, s, noise, status, misfit, gradient (2).

    ``grads[k]``: the background gradient held in spot k's fit (0 for none); with
    ``fit_grad`` it is fitted in every spot. cov[k] = 2x2.
    """
    n_spots = pred.shape[0]
    xs = np.empty(_MAX_PIX)
    ys = np.empty(_MAX_PIX)
    vs = np.empty(_MAX_PIX)
    wt = np.empty(_MAX_PIX)
    res = np.empty(_MAX_PIX)
    rws = np.empty(_MAX_PIX)
    p = np.empty(_N_PAR)
    jtj = np.empty((_N_PAR, _N_PAR))
    inv6 = np.empty(_N_PAR)
    unit = np.empty(_N_PAR)
    # the model at the last fit's solution, pixel by pixel (see _lm_pass); slot -1: not kept
    lev = np.empty((2, _MAX_PIX))
    edge = np.empty((2, _MAX_PIX))
    uu = np.empty((2, _MAX_PIX))
    for s_i in range(n_spots):
        for q in range(out.shape[1]):
            out[s_i, q] = np.nan
        cov[s_i, :, :] = np.nan
        r0 = r0s[s_i]
        sign = signs[s_i]
        qm = qs[s_i]
        rmask = 1.6 * r0 + 0.2
        kx, ky, cx, cy, b, code = _locate(img, pred[s_i, 0], pred[s_i, 1], r0, sign, rmask)
        if code != OK:
            out[s_i, 7] = code
            continue
        # The window is the disc around the integer pixel nearest the fitted centre: if the
        # fit lands nearer another pixel than the one the centroid chose, fit again there, so
        # the result does not depend on which side the search came from. A centre within
        # rounding of a half pixel can flip between two windows; the lexicographically
        # smaller one is then taken, whichever was tried first.
        good = True
        visited = np.empty((6, 2), np.int64)
        n_visited = 1
        visited[0, 0] = kx
        visited[0, 1] = ky
        last = False
        # The window is the predicted ellipse's shape (a circle for beads) scaled to the
        # mask radius: along a foreshortened mark's minor axis it keeps to the mark's own
        # surround instead of reaching the model or the wall behind it.
        tr = qm[0] + qm[2]
        q_min = 0.5 * (tr - math.sqrt(max(tr * tr - 4.0, 0.0)))
        half = int(math.ceil(rmask / math.sqrt(max(q_min, 1e-6))))
        h_img, w_img = img.shape
        for _attempt in range(6):
            if kx - half < 0 or ky - half < 0 or kx + half >= w_img or ky + half >= h_img:
                good = False
                break
            # typed int64 from the start: a literal 0 would have numba compile every callee
            # taking n twice (once for Literal[int](0) while it infers the loop), ~3 s more
            n = np.int64(0)
            peak = 0.0
            for j in range(-half, half + 1):
                for i in range(-half, half + 1):
                    inside = qm[0] * i * i + 2.0 * qm[1] * i * j + qm[2] * j * j
                    if inside <= rmask * rmask and n < _MAX_PIX:
                        xs[n] = kx + i
                        ys[n] = ky + j
                        v = float(img[ky + j, kx + i])
                        vs[n] = v
                        dxc = kx + i - cx
                        dyc = ky + j - cy
                        if dxc * dxc + dyc * dyc <= (0.5 * r0) ** 2:
                            if sign * (v - b) > peak:
                                peak = sign * (v - b)
                        n += 1
            p[0] = cx
            p[1] = cy
            p[2] = sign * max(peak, 1e-3 * full)
            p[3] = b
            p[4] = r0
            p[5] = 0.8
            p[6] = 0.0
            p[7] = 0.0
            p[8] = grads[s_i, 0]
            p[9] = grads[s_i, 1]
            scale = 0.0
            scale_cov = 0.0
            n_rim = 0
            n_rim_lost = 0
            n_pass = 4
            npar = _N_PAR if fit_grad else 6
            slot = -1
            for stage in range(2):
                for pas in range(n_pass):
                    # weights: inverse variance shape from the current model; robust passes then
                    # multiply by Huber (pass 1) and Tukey biweight (passes 2, 3) weights on the
                    # median-absolute-deviation scale of the previous residuals
                    inv = 1.0 / (_SQRT2 * p[5])
                    n_eff = 0.0
                    # the first pass of the plain model: its weights are set in the LM's
                    # first sweep (the same numbers, one sweep fewer); robust weights 1
                    weigh = slot < 0 and pas == 0 and npar == 6 and p[8] == 0.0 and p[9] == 0.0
                    for k in range(n):
                        if weigh:
                            rws[k] = 1.0
                            n_eff += 1.0
                            continue
                        dx = xs[k] - p[0]
                        dy = ys[k] - p[1]
                        if slot >= 0:
                            m = lev[slot, k]
                        else:
                            m = _model(dx, dy, p, qm, inv)[0]
                        wt[k] = 1.0 / (max(m, 0.0) / full + floor)
                        rw = 1.0
                        if pas >= 1:
                            z = abs(vs[k] - m) * math.sqrt(wt[k]) / scale
                            if pas == 1:
                                if z > huber:
                                    rw = huber / z
                            else:
                                q = z / tukey
                                rw = (1.0 - q * q) ** 2 if q < 1.0 else 0.0
                        wt[k] *= rw
                        rws[k] = rw
                        n_eff += rw
                    cost, conv, slot = _lm_pass(
                        xs, ys, vs, wt, n, p, qm, max_iter, jtj, npar, lev, edge, uu, weigh,
                        full, floor,
                    )  # fmt: skip
                    if not (np.isfinite(cost) and p[5] > 0):
                        good = False
                        break
                    scale = max(math.sqrt(cost / max(n_eff - npar, 1.0)), 1e-12)
                    # The noise scale from the flat pixels alone (inside the dot and outside its
                    # blurred rim): there the model is exact whatever the optics' profile, so an
                    # edge profile other than erfc, or a slightly wrong ellipse, does not pass
                    # for noise and inflate the centre's sigma.
                    # Their RMS under the robust weights (a pixel the robust passes threw out as
                    # clutter or dust does not count).
                    inv = 1.0 / (_SQRT2 * p[5])
                    n_flat = 0
                    flat_cost = 0.0
                    flat_n = 0.0
                    n_rim = 0
                    n_rim_lost = 0
                    rim_cost = 0.0
                    # (one sweep also gives the standardised residuals: an outlying pixel,
                    # dust or a scratch, calls for the robust passes)
                    worst = 0.0
                    for k in range(n):
                        dx = xs[k] - p[0]
                        dy = ys[k] - p[1]
                        if slot >= 0:
                            m = lev[slot, k]
                            u = uu[slot, k]
                        else:
                            m, _, _, u, _, _, _, _ = _model(dx, dy, p, qm, inv)
                        r = vs[k] - m
                        res[k] = abs(r) * math.sqrt(1.0 / (max(m, 0.0) / full + floor))
                        worst = max(worst, res[k])
                        if abs(u) > FLAT_U:
                            flat_cost += wt[k] * r * r
                            flat_n += rws[k]
                            n_flat += 1
                        else:
                            rim_cost += r * r / (max(m, 0.0) / full + floor)
                            n_rim += 1
                            if rws[k] < 0.5:
                                n_rim_lost += 1
                    scale_cov = scale
                    if n_flat > _MIN_FLAT and flat_n > 2.0 + 0.5 * n_flat:
                        scale_cov = max(math.sqrt(flat_cost / (flat_n - 2.0)), 1e-12)
                    if pas == n_pass - 1:
                        break
                    if pas == 0 and worst <= outlier * scale:
                        break
                    scale = max(1.4826 * _median(res, n) * math.sqrt(n / max(n - npar, 1)), 1e-12)
                if not good or stage == 1 or not check_rim or fit_grad:
                    break
                # A background that differs on one side of the mark (a fin, the model's
                # edge, the wall) leaves a once-around pattern in the residuals beyond the
                # rim; if it is significant, fit again with that pattern in the model.
                inv = 1.0 / (_SQRT2 * p[5])
                sc = 0.0
                ss = 0.0
                cc = 0.0
                nn = 0.0
                for k in range(n):
                    dx = xs[k] - p[0]
                    dy = ys[k] - p[1]
                    if slot >= 0:
                        m = lev[slot, k]
                        e = edge[slot, k]
                        u = uu[slot, k]
                    else:
                        m, e, _, u, _, _, _, _ = _model(dx, dy, p, qm, inv)
                    rp = math.sqrt(dx * dx + dy * dy)
                    if u > 1.0 and rp > 1e-9:
                        wk = wt[k] * (1.0 - e) ** 2
                        sc += wt[k] * (vs[k] - m) * (1.0 - e) * dx / rp
                        ss += wt[k] * (vs[k] - m) * (1.0 - e) * dy / rp
                        cc += wk * dx * dx / (rp * rp)
                        nn += wk * dy * dy / (rp * rp)
                z2 = 0.0
                if cc > 0.0 and nn > 0.0:
                    z2 = (sc * sc / cc + ss * ss / nn) / (scale_cov * scale_cov)
                if z2 <= CHI2_2DOF:
                    break
                npar = 8
            if not good:
                break
            nkx = int(round(p[0]))
            nky = int(round(p[1]))
            if last or (nkx == kx and nky == ky):
                break
            seen = False
            for v in range(n_visited):
                if visited[v, 0] == nkx and visited[v, 1] == nky:
                    seen = True
            if seen or n_visited == 6:
                # a cycle: settle on the smaller of the two windows
                if (nkx, nky) > (kx, ky):
                    break
                last = True
            else:
                visited[n_visited, 0] = nkx
                visited[n_visited, 1] = nky
                n_visited += 1
            kx = nkx
            ky = nky
            cx, cy, b, code = _centroid_at(img, kx, ky, r0, sign, rmask)
            if code != OK:
                good = False
                break
        if not good:
            out[s_i, 7] = BAD_FIT
            continue
        # covariance of the centre: scale^2 (J^T W J)^-1, first two columns of the inverse
        ok_cov = True
        for a in range(2):
            for c in range(_N_PAR):
                unit[c] = 1.0 if c == a else 0.0
            # (npar x npar: the parameters left out have an identity block, see _lm_pass)
            if not _solve(jtj, unit, inv6, npar):
                ok_cov = False
                break
            cov[s_i, a, 0] = inv6[0] * scale_cov * scale_cov
            cov[s_i, a, 1] = inv6[1] * scale_cov * scale_cov
        out[s_i, 0] = p[0]
        out[s_i, 1] = p[1]
        out[s_i, 2] = p[2]
        out[s_i, 3] = p[3]
        out[s_i, 4] = p[4]
        out[s_i, 5] = p[5]
        # pixel-noise standard deviation at the background level [grey levels]
        out[s_i, 6] = scale_cov * math.sqrt(max(p[3], 0.0) / full + floor)
        status = OK
        shift = math.hypot(p[0] - pred[s_i, 0], p[1] - pred[s_i, 1])
        if not ok_cov:
            status = BAD_FIT
        elif sign * p[2] < min_snr * out[s_i, 6]:
            status = NO_SPOT
        elif not (0.4 * r0 < p[4] < 2.0 * r0 and p[5] < 0.8 * r0 + 1.0):
            status = BAD_FIT
        elif shift > max_shift * r0:
            status = FAR
        # the rim's RMS residual against the noise and a 1 % allowance for optics whose
        # profile is not the model's
        mid = 1.0 / (0.5 * abs(p[2] + 2.0 * p[3]) / full + floor)
        allowance = _PROFILE_ALLOWANCE * abs(p[2])
        rim_rms = math.sqrt(rim_cost / max(n_rim, 1))
        misfit = rim_rms / math.sqrt(scale_cov * scale_cov + allowance * allowance * mid)
        out[s_i, 8] = misfit
        out[s_i, 9] = p[8]
        out[s_i, 10] = p[9]
        if status != OK:
            pass
        elif check_rim and (n_rim_lost > _MAX_RIM_LOST * max(n_rim, 1) or misfit > _MAX_RIM_MISFIT):
            # the robust passes threw out much of the rim itself: an edge crosses the mark
            # or something hides part of it; its centre would be biased, so it is dropped
            status = CLUTTER
        out[s_i, 7] = status
    return out
