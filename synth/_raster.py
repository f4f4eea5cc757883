"""The renderer's pixel kernels (numba): what each pixel of a frame receives.

An analytic blurred-disc spot (bead marks), the covered fraction of sub-pixels by a
ray-traced flat disc and its binning to pixels, blending a coverage into a frame, a film
scratch, the finishing pass (vignetting, flicker, grain, quantisation) and the inward move of
a polygon's edges that undoes OpenCV's anti-aliased spread. ``synth._render`` composes them
into frames (docs/synth.md).
"""

import math

import numba
import numpy as np

from stabfit_common import key_caches

SHIFT = 4  # fractional bits for cv2 polygon coordinates
SCALE = 1 << SHIFT
AA_INSET = 0.7  # [px], see inset_polygon
_GRAIN_FLOOR = 0.05


@numba.njit(cache=True)
def draw_spot(img, ox, oy, cx, cy, radius, sigma, level):
    """Blend a blurred disc of ``level`` into ``img`` (whose pixel [0, 0] is at (ox, oy))."""
    h, w = img.shape
    reach = radius + 5.0 * sigma + 1.0
    x0 = max(int(math.floor(cx - reach)) - ox, 0)
    x1 = min(int(math.ceil(cx + reach)) - ox + 1, w)
    y0 = max(int(math.floor(cy - reach)) - oy, 0)
    y1 = min(int(math.ceil(cy + reach)) - oy + 1, h)
    inv = 1.0 / (sigma * math.sqrt(2.0))
    for j in range(y0, y1):
        dy = j + oy - cy
        for i in range(x0, x1):
            dx = i + ox - cx
            rho = math.sqrt(dx * dx + dy * dy)
            a = 0.5 * math.erfc((rho - radius) * inv)
            if a > 1e-9:
                img[j, i] += a * (level - img[j, i])


@numba.njit(cache=True, inline="always")
def _plane_rho(xr, yr, rays, ainv, c, n, nc):
    """Distance [length] from the disc centre ``c`` of the ray-plane hit at recorded (xr, yr)."""
    h, w = rays.shape[0], rays.shape[1]
    px = ainv[0, 0] * xr + ainv[0, 1] * yr + ainv[0, 2]
    py = ainv[1, 0] * xr + ainv[1, 1] * yr + ainv[1, 2]
    ix = min(max(int(math.floor(px)), 0), w - 2)
    iy = min(max(int(math.floor(py)), 0), h - 2)
    fx = px - ix
    fy = py - iy
    dx = (1 - fy) * ((1 - fx) * rays[iy, ix, 0] + fx * rays[iy, ix + 1, 0]) + fy * (
        (1 - fx) * rays[iy + 1, ix, 0] + fx * rays[iy + 1, ix + 1, 0]
    )
    dy = (1 - fy) * ((1 - fx) * rays[iy, ix, 1] + fx * rays[iy, ix + 1, 1]) + fy * (
        (1 - fx) * rays[iy + 1, ix, 1] + fx * rays[iy + 1, ix + 1, 1]
    )
    den = n[0] * dx + n[1] * dy + n[2]
    if abs(den) < 1e-12:
        return 1e30
    t = nc / den
    ex = t * dx - c[0]
    ey = t * dy - c[1]
    ez = t - c[2]
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@numba.njit(cache=True)
def disc_covers(x0, y0, sub, rays, ainv, c, n, radii, weight, acc):
    """Add ``weight`` x the covered fraction of each sub-pixel for discs of ``radii``.

    ``acc[q]`` (sub-pixel grid, sub-pixel (jj, ii) at recorded x = x0 - 0.5 + (ii + 0.5) /
    sub) receives the disc of radius ``radii[q]`` centred on ``c`` in the plane of normal
    ``n``. The distances ``rho`` are taken at the pixel corners first: a pixel whose rho
    range, widened by its own spread, keeps clear of a rim is wholly in or out of that disc
    (every sub-pixel's cover is then exactly 0 or 1, as the sub-pixel sums would give);
    only pixels that a rim crosses are split into sub-pixels, each sub-pixel's rim taken as
    straight with the distance and normal of the local gradient of rho (the covered area of
    the square is then exact; curvature leaves ~(sub-pixel)^2 / radius).
    """
    n_disc, hs, ws = acc.shape
    ny, nx = hs // sub, ws // sub
    nc = n[0] * c[0] + n[1] * c[1] + n[2] * c[2]
    inv = 1.0 / sub
    corner = np.empty((ny + 1, nx + 1))
    for j in range(ny + 1):
        for i in range(nx + 1):
            corner[j, i] = _plane_rho(x0 - 0.5 + i, y0 - 0.5 + j, rays, ainv, c, n, nc)
    patch = np.empty((sub + 2, sub + 2))
    for j in range(ny):
        for i in range(nx):
            r00, r01 = corner[j, i], corner[j, i + 1]
            r10, r11 = corner[j + 1, i], corner[j + 1, i + 1]
            lo = min(min(r00, r01), min(r10, r11))
            hi = max(max(r00, r01), max(r10, r11))
            spread = hi - lo
            # rho is smooth across a pixel (it bends by ~spread^2 / rho): the spread itself
            # is a wide margin
            lo -= spread
            hi += spread
            split = hi > 1e29
            for q in range(n_disc):
                if not (hi < radii[q] or lo > radii[q]):
                    split = True
            if not split:
                for q in range(n_disc):
                    if hi < radii[q]:
                        for jj in range(j * sub, j * sub + sub):
                            for ii in range(i * sub, i * sub + sub):
                                acc[q, jj, ii] += weight
                continue
            for pj in range(sub + 2):
                yr = y0 - 0.5 + j + (pj - 0.5) * inv
                for pi in range(sub + 2):
                    xr = x0 - 0.5 + i + (pi - 0.5) * inv
                    patch[pj, pi] = _plane_rho(xr, yr, rays, ainv, c, n, nc)
            for sj in range(sub):
                for si in range(sub):
                    r0 = patch[sj + 1, si + 1]
                    gx = 0.5 * (patch[sj + 1, si + 2] - patch[sj + 1, si])
                    gy = 0.5 * (patch[sj + 2, si + 1] - patch[sj, si + 1])
                    g = math.sqrt(gx * gx + gy * gy)
                    for q in range(n_disc):
                        if g > 0.0:
                            a = _square_cover(-(r0 - radii[q]) / g, abs(gx) / g, abs(gy) / g)
                        else:
                            a = 1.0 if r0 <= radii[q] else 0.0
                        acc[q, j * sub + sj, i * sub + si] += weight * a


@numba.njit(cache=True, inline="always")
def _square_cover(t, a, b):
    """Area of the unit square (centred on 0) where ``n . x < t``, ``|n_x| = a``, ``|n_y| = b``.

    Exact for a straight edge of unit normal ``n`` (``a^2 + b^2 = 1``): a quadratic ramp
    at the square's corners and a linear one across its middle.
    """
    if a < b:
        a, b = b, a
    if t <= 0.0:
        return 1.0 - _square_cover_upper(-t, a, b)
    return _square_cover_upper(t, a, b)


@numba.njit(cache=True, inline="always")
def _square_cover_upper(t, a, b):
    """``_square_cover`` for ``t >= 0`` and ``a >= b``."""
    half = 0.5 * (a + b)
    if t >= half:
        return 1.0
    mid = 0.5 * (a - b)
    if t <= mid or b < 1e-9:
        return min(0.5 + t / a, 1.0)
    rest = half - t
    return 1.0 - rest * rest / (2.0 * a * b)


@numba.njit(cache=True)
def bin_rows(cover, kernel, sub, lead):
    """Convolve each row with ``kernel`` and keep every ``sub``-th sample: (ny, nx / sub).

    ``out[r, X] = sum_u kernel[u] cover[r, X sub + lead - u]``, zero beyond the grid.
    """
    hs, ws = cover.shape
    nx = ws // sub
    nk = kernel.shape[0]
    out = np.zeros((hs, nx))
    for r in range(hs):
        for x in range(nx):
            top = x * sub + lead
            acc = 0.0
            for u in range(max(top - ws + 1, 0), min(nk, top + 1)):
                acc += kernel[u] * cover[r, top - u]
            out[r, x] = acc
    return out


@numba.njit(cache=True)
def blend(img, ox, oy, cover, level):
    """img[window] += cover (level - img), cover's pixel [0, 0] at (ox, oy) of img."""
    h, w = img.shape
    ch, cw = cover.shape
    for j in range(ch):
        y = oy + j
        if y < 0 or y >= h:
            continue
        for i in range(cw):
            x = ox + i
            if x < 0 or x >= w:
                continue
            a = cover[j, i]
            if a > 1e-9:
                img[y, x] += a * (level - img[y, x])


@numba.njit(cache=True)
def draw_scratch(img, x_top, slope, half_width, strength, level, y0, y1):
    """Blend a thin near-vertical line (Gaussian cross-section) from row y0 to y1."""
    h, w = img.shape
    for j in range(max(y0, 0), min(y1, h)):
        xc = x_top + slope * j
        for i in range(max(int(xc) - 3, 0), min(int(xc) + 4, w)):
            d = (i - xc) / half_width
            a = strength * math.exp(-0.5 * d * d)
            img[j, i] += a * (level - img[j, i])


@numba.njit(cache=True)
def finish_frame(img, r2, vignetting, gain, noise, table, grain, scale, out):
    """Gain, grain, clipping and quantisation in one pass: out = round(clip(...) * scale).

    ``r2`` is the squared distance from the image centre relative to the corner's.
    """
    h, w = img.shape
    k = 0
    for j in range(h):
        for i in range(w):
            v = img[j, i] * gain
            if vignetting > 0.0:
                v *= 1.0 - vignetting * r2[j, i]
            if grain > 0.0:
                s = v if v > 0.0 else 0.0
                v += grain * math.sqrt((s + _GRAIN_FLOOR) / (1.0 + _GRAIN_FLOOR)) * table[noise[k]]
                k += 1
            if v < 0.0:
                v = 0.0
            elif v > 1.0:
                v = 1.0
            out[j, i] = int(v * scale + 0.5)


@numba.njit(cache=True)
def _inset_kernel(p, delta):
    n = p.shape[0]
    area2 = 0.0
    for i in range(n):
        k = (i + 1) % n
        area2 += p[i, 0] * p[k, 1] - p[k, 0] * p[i, 1]
    out = p.copy()
    if n < 3 or abs(area2) < 1e-9:
        return out
    sign = 1.0 if area2 > 0 else -1.0
    normals = np.empty((n, 2))
    for i in range(n):
        k = (i + 1) % n
        ex, ey = p[k, 0] - p[i, 0], p[k, 1] - p[i, 1]
        length = math.sqrt(ex * ex + ey * ey)
        if length < 1e-9:
            return p.copy()  # repeated vertex: leave the polygon as it is
        normals[i, 0], normals[i, 1] = -ey / length * sign, ex / length * sign
    for i in range(n):
        a, b = normals[i - 1], normals[i]  # edges into and out of vertex i
        denom = max(1.0 + a[0] * b[0] + a[1] * b[1], 0.2)
        out[i, 0] = p[i, 0] + delta * (a[0] + b[0]) / denom
        out[i, 1] = p[i, 1] + delta * (a[1] + b[1]) / denom
    inner = 0.0
    for i in range(n):
        k = (i + 1) % n
        inner += out[i, 0] * out[k, 1] - out[k, 0] * out[i, 1]
    if inner * area2 <= 0 or abs(inner) < 0.25 * abs(area2):
        return p.copy()  # too thin to inset
    return out


def inset_polygon(polygon, delta):
    """Move every edge of a convex polygon inward by ``delta`` [px].

    OpenCV's anti-aliased fill spreads each edge ~0.7 px outward; insetting by as much puts
    the edges' half-coverage where the geometry is (area / perimeter right to ~0.04 px).
    Polygons too thin to inset, or with repeated vertices, are returned unchanged.

    Parameters
    ----------
    polygon : array_like of shape (K, 2)
        Vertices of a convex polygon, in order [px].
    delta : float
        Inset [px].

    Returns
    -------
    ndarray of shape (K, 2)
    """
    return _inset_kernel(np.ascontiguousarray(polygon, dtype=np.float64), float(delta))


# the cached kernels above recompile when any module they are made from changes
key_caches(globals())
