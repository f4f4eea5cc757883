from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fitting

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

# The Note's Table 1, simulation column.
TABLE1 = {
    "Cma0": -60.0,
    "Cma2": 0.1,
    "Cmq0": -1500.0,
    "Cmq2": -2.5,
    "Cnb0": 40.0,
    "Cnb2": 0.05,
    "Cnr0": -1500.0,
    "Cnr2": 7.0,
}


def reference_motion(coefficients, t, x0, rig=None, effects=(), extra=None):
    """Truth by DOP853 at rtol 1e-13 (independent of our RK4), sampled at t.

    Returns (N, 4) states [alpha, alpha_dot, beta, beta_dot].
    """
    rig = rig or fitting.default_rig()
    params = fitting.coefficients_to_K(coefficients, rig)
    params.update(extra or {})
    model = fitting.build_model(effects)
    theta = model.vector(params, default=0.0)

    def rhs(tt, x):
        a = model.accelerations(tt, x, theta)
        return [x[1], a[0], x[3], a[1]]

    sol = solve_ivp(rhs, (t[0], t[-1]), x0, method="DOP853", t_eval=t, rtol=1e-13, atol=1e-15)
    assert sol.success
    return sol.y.T


@pytest.fixture(scope="session")
def table1_truth():
    """A 3 s release at 250 frames/s from alpha = beta = 28 deg (delta ~ 40 deg)."""
    t = np.arange(750) / 250.0
    x0 = np.radians([28.0, 0.0, 28.0, 0.0])
    return t, reference_motion(TABLE1, t, x0)


def noisy_record(t, X, sigma, seed, name="record"):
    rng = np.random.default_rng(seed)
    return fitting.record_from_arrays(
        t,
        X[:, 0] + rng.normal(0.0, sigma, len(t)),
        X[:, 2] + rng.normal(0.0, sigma, len(t)),
        name=name,
    )
