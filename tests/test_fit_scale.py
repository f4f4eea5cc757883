"""The fit at any frame rate and length: normal equations summed in the kernel, the start on
a motion-set analysis grid, progress reported."""

import numpy as np
from test_integrate import ALL_DYNAMIC, table1_model

import fitting
from conftest import TABLE1, noisy_record, reference_motion


def test_kernel_normal_equations_match_the_stored_jacobian():
    """Sums formed during the integration equal those of the materialised Jacobian."""
    effects = tuple(e.split(".")[0] for e in ALL_DYNAMIC)  # friction, forcing, rotation: all
    model, theta = table1_model(effects, ALL_DYNAMIC)
    t = np.arange(300) / 250.0
    x0 = np.radians([20.0, 10.0, -15.0, 5.0])
    plan = model.plan(t, theta, x0)
    y, J, ok = model.predict(t, theta, x0, plan, sens=True)
    assert ok
    rng = np.random.default_rng(7)
    z = y + rng.normal(0.0, 1e-3, y.shape)
    w = rng.uniform(0.5, 2.0, y.shape)
    w[5, 1] = 0.0  # a missing value
    lags = rng.normal(0.0, 0.3, (5, 2, 2))
    lags[0] = lags[0] + lags[0].T  # lag 0 of a correlation is symmetric
    X, srsq, M, g, middle, ok = model.normal(t, theta, x0, plan, z, w, lags)
    assert ok
    v = np.where(w > 0, z - y, 0.0)
    M_ref = np.einsum("nc,ncp,ncq->cpq", w, J, J)
    g_ref = np.einsum("nc,ncp,nc->cp", w, J, v)
    # the same products summed in another order: rounding only (1e-12 of their size)
    assert np.allclose(srsq, np.sum(w * v * v, axis=0), rtol=1e-12, atol=0)
    assert np.max(np.abs(M - M_ref)) <= 1e-12 * np.max(np.abs(M_ref))
    assert np.max(np.abs(g - g_ref)) <= 1e-12 * np.max(np.abs(g_ref))
    # the lagged middle against the stored-Jacobian reference of the coloured correction
    Jw = J * np.sqrt(w)[:, :, None]
    ref = np.zeros_like(middle)
    for k in range(len(lags)):
        for a in range(2):
            for b in range(2):
                block = lags[k, a, b] * (Jw[: len(Jw) - k, a, :].T @ Jw[k:, b, :])
                ref += block if k == 0 else block + block.T
    assert np.max(np.abs(middle - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_start_and_fit_at_16000_frames_per_second():
    """The rate at which the start used to diverge: 1 s of the Table-1 release, 16 000 samples."""
    rate = 16_000
    t = np.arange(rate) / rate
    X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
    record = noisy_record(t, X, np.radians(0.03), seed=16)
    calls = []
    result = fitting.fit(record, fitting.default_rig(), progress=lambda i, c: calls.append(i))
    assert result, result.message
    # 3 sigma, as for every accuracy test of the fit
    for c, truth in TABLE1.items():
        value, std = result.coefficients[c]
        assert abs(value - truth) < 3 * std, c
    # one progress call per iteration but the last (converged before stepping)
    assert calls == list(range(1, result.iterations))
