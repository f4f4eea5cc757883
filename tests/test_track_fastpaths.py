"""The tracker's compiled and prepared fast paths give the plain paths' numbers.

Bit for bit, except where the plain path's BLAS products fuse and reorder sums (to rounding).
"""

import numpy as np
from scipy.special import erfc

from tracking._detect import DetectOptions, ellipse_metrics, fit_prepared, fit_spots
from tracking._pose import _residual_scores
from tracking._register import Registration, _design
from tracking._spot_model import _accumulate, _model
from tracking._track import ArraySource, TrackOptions
from tracking._tracker import fiducial_gradients


def _spot_image(rng, centres, radius=3.5, blur=0.8, a=120.0, b=40.0, shape=(60, 80)):
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    img = np.full(shape, b)
    for cx, cy in centres:
        rho = np.hypot(xs - cx, ys - cy)
        img += a * 0.5 * erfc((rho - radius) / (np.sqrt(2) * blur))
    return np.clip(img + rng.normal(0, 2.0, shape), 0, 255).round().astype(np.uint8)


def test_fit_prepared_is_fit_spots():
    rng = np.random.default_rng(3)
    centres = [(20.3, 20.7), (55.6, 31.2)]
    img = _spot_image(rng, centres)
    pred = np.array(centres) + 0.6
    radii = np.array([3.5, 3.5])
    pol = np.array([1.0, 1.0])
    shapes = np.array([np.eye(2) * 3.5**2, [[13.0, 0.5], [0.5, 11.5]]])
    grads = np.array([[0.0, 0.0], [0.05, -0.02]])
    opt = DetectOptions()
    for kw in ({}, {"shapes": shapes}, {"shapes": shapes, "gradients": grads}):
        a = fit_spots(img, pred, radii, pol, 255.0, opt, **kw)
        qs = ellipse_metrics(kw["shapes"]) if "shapes" in kw else np.tile([1.0, 0.0, 1.0], (2, 1))
        g = kw.get("gradients", np.zeros((2, 2)))
        b = fit_prepared(img, pred, radii, pol, qs, g, False, "shapes" in kw, 255.0, opt)
        for name in ("centres", "cov", "status", "radius", "blur", "noise", "rim_misfit"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


def test_plain_accumulate_keeps_the_model_and_sets_weights():
    """The plain sweep's kept level/e/u are _model's, and its weights the first pass's."""
    rng = np.random.default_rng(4)
    n = 150
    xs = rng.uniform(-6, 6, n)
    ys = rng.uniform(-6, 6, n)
    vs = rng.uniform(30, 160, n)
    p = np.array([0.3, -0.2, 110.0, 40.0, 3.4, 0.8, 0.0, 0.0, 0.0, 0.0])
    q = np.array([1.02, 0.03, 0.98])
    full, floor = 255.0, 0.05
    lev, edge, uu = np.empty(n), np.empty(n), np.empty(n)
    wt = np.zeros(n)
    h, g = np.empty((10, 10)), np.empty(10)
    cost = _accumulate(xs, ys, vs, wt, n, p, q, h, g, True, 6, lev, edge, uu, True, full, floor)
    inv = 1.0 / (np.sqrt(2.0) * p[5])
    for k in range(n):
        m, e, _, u, *_ = _model(xs[k] - p[0], ys[k] - p[1], p, q, inv)
        assert (lev[k], edge[k], uu[k]) == (m, e, u)
        assert wt[k] == 1.0 / (max(m, 0.0) / full + floor)
    # given those weights, a sweep that does not set them finds the same sums
    h2, g2 = np.empty((10, 10)), np.empty(10)
    cost2 = _accumulate(xs, ys, vs, wt, n, p, q, h2, g2, True, 6, lev, edge, uu, False, 1.0, 1.0)
    assert cost2 == cost and np.array_equal(h, h2) and np.array_equal(g, g2)
    assert np.array_equal(h, h.T) and np.array_equal(h[6:, 6:], np.eye(4))


def test_registration_maps_as_the_column_formulas():
    rng = np.random.default_rng(5)
    params = np.array([1.0003, -0.0021, 0.37, -0.81])
    centre = np.array([319.5, 239.5])
    reg = Registration(params, np.diag([1e-8, 1e-8, 1e-4, 1e-4]), centre, 4, 0.1)
    pts = rng.uniform(0, 640, (9, 2))
    a, b, tx, ty = params
    rel = pts - centre
    want = np.empty_like(rel)
    want[:, 0] = a * rel[:, 0] - b * rel[:, 1] + centre[0] + tx
    want[:, 1] = b * rel[:, 0] + a * rel[:, 1] + centre[1] + ty
    mapped, cov = reg.apply(pts, np.tile(np.eye(2) * 1e-4, (9, 1, 1)))
    assert np.array_equal(mapped, want)
    assert np.array_equal(reg.apply(pts), want)
    g = _design(rel)
    rot = np.array([[a, -b], [b, a]])
    blocks = rot @ np.tile(np.eye(2) * 1e-4, (9, 1, 1)) @ rot.T
    bare = np.zeros((18, 18))
    for i in range(9):
        bare[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blocks[i]
    full = bare + g @ reg.cov @ g.T
    # summed in index order in the kernel, fused and reordered by BLAS: equal to rounding
    np.testing.assert_allclose(cov, full, rtol=1e-12, atol=1e-15 * np.abs(full).max())
    # a registration that fitted nothing (the identity) adds no uncertainty of its own
    _, cov0 = Registration(params, reg.cov, centre, 0, np.nan).apply(
        pts, np.tile(np.eye(2) * 1e-4, (9, 1, 1))
    )
    np.testing.assert_allclose(cov0, bare, rtol=1e-14, atol=1e-15 * np.abs(bare).max())
    rel = pts - centre - (tx, ty)
    det = a * a + b * b
    back = np.empty_like(rel)
    back[:, 0] = (a * rel[:, 0] + b * rel[:, 1]) / det + centre[0]
    back[:, 1] = (-b * rel[:, 0] + a * rel[:, 1]) / det + centre[1]
    assert np.array_equal(reg.inverse_apply(pts), back)
    assert np.allclose(reg.apply(reg.inverse_apply(pts)), pts, atol=1e-9)


def test_residual_scores_as_the_block_formula():
    rng = np.random.default_rng(6)
    n = 7
    x = rng.normal(size=(3 * n, 2 * n))
    c = x.T @ x / (3 * n)
    r = rng.normal(size=2 * n)
    v = r.reshape(-1, 2)
    blk = c.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n), :]
    a, b, cc, d = blk[:, 0, 0], blk[:, 0, 1], blk[:, 1, 0], blk[:, 1, 1]
    q = (d * v[:, 0] * v[:, 0] - (b + cc) * v[:, 0] * v[:, 1] + a * v[:, 1] * v[:, 1]) / (
        a * d - b * cc
    )
    z = np.empty(n)
    _residual_scores(r, c, n, z)
    assert np.array_equal(z, np.sqrt(q / 2.0))


def test_fiducial_gradients_keep_the_frames_they_read():
    import synth

    rig = synth.seed_rig()
    motion = synth.scenario("seed-table1-sim", duration=12 / 250.0)
    renderer = synth.Renderer(rig.geometry, rig.shape, defects=synth.defects_preset("default"))
    frames = np.stack([im for im, _, _ in synth.iter_frames(motion, renderer, 1) if im is not None])
    src = ArraySource(frames, rig.geometry.camera.frame_rate)
    kept = {}
    a = fiducial_gradients(src, rig.geometry, TrackOptions(), 0, len(frames), keep=kept)
    b = fiducial_gradients(src, rig.geometry, TrackOptions(), 0, len(frames))
    assert np.array_equal(a, b)
    assert sorted(kept) == list(range(len(frames)))
    for k, frame in kept.items():
        assert np.array_equal(frame.image, frames[k]) and frame.index == k
