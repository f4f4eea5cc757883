"""The spot model and its weighted normal equations, in numba (the spot fit's inner sums).

:func:`_model` is a mark's image at a pixel offset: an erfc-edged ellipse of amplitude a over
a background with a once-around pattern and a gradient; :func:`_accumulate` (and its plain
six-parameter form :func:`_accumulate_plain`) sum its weighted normal equations over a
window's pixels. The loop that fits them is ``tracking._spot_fit``.
"""

import math

import numba
import numpy as np

from stabfit_common import key_caches

_N_PAR = 10  # centre, amplitude, background, radius, blur, harmonic (2), gradient (2)
_N_FIT = 8  # the parameters a frame fits; the gradients are measured over many frames
_SQRT2 = math.sqrt(2.0)
_SQRTPI = math.sqrt(math.pi)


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


# the cached kernels above recompile when any module they are made from changes
key_caches(globals())
