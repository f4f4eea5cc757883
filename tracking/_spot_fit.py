"""The spot-model fit's compiled kernels (numba): one window, one Levenberg-Marquardt fit.

:func:`tracking._detect.fit_spots` is the entry point and says what the model is; here are
its pieces (the model of a spot and its weighted normal equations are
``tracking._spot_model``): the order statistics and the small solve, the window's first
location, the damped passes, and :func:`fit_spots_kernel`, the loop over spots (window
placement, robust passes, the background refit, the covariance and the status of each fit).
"""

import math

import numba
import numpy as np

from stabfit_common import key_caches
from tracking._spot_model import (
    _N_PAR,
    _SQRT2,
    _accumulate,
    _model,
)

#: Status codes of a spot fit.
OK, EDGE, NO_SPOT, BAD_FIT, FAR, CLUTTER = 0, 1, 2, 3, 4, 5
_MAX_PIX = 1024
FLAT_U = 2.0  # |rim distance| / (sqrt 2 s) beyond which the profile is flat (erfc < 0.5 %)
_MIN_FLAT = 24  # fewest flat pixels for the noise scale (else all residuals)
_MAX_RIM_LOST = 0.15  # share of rim pixels the robust passes may discard before CLUTTER
#: chi-square of 2 degrees of freedom at p = 0.001: a once-around background pattern beyond
#: this refits the spot with it; a fiducial's gradient beyond it over many frames is held
CHI2_2DOF = 13.8
_PROFILE_ALLOWANCE = 0.01  # rim misfit allowed for optics other than the model's [amplitude]
_MAX_RIM_MISFIT = 2.5  # rim RMS residual over noise-plus-allowance beyond which: CLUTTER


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
        # typed False, as ``weigh`` is: a literal would compile a second _accumulate
        c_new = _accumulate(
            xs, ys, vs, wt, n, p, q, h_new, g_new, True, npar, lev[nxt], edge[nxt], uu[nxt],
            np.bool_(False), full, floor,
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


# nogil: while a frame's spots are fit, the thread reading the next frames
# (tracking._read_ahead) can take the GIL it needs between its decoding calls
@numba.njit(cache=True, nogil=True)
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


# the cached kernels above recompile when any module they are made from changes
key_caches(globals(), "tracking._spot_model")
