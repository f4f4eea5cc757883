from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fitting
from synth import TABLE1_SIMULATION, simulate

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

# The physics tables of the seed rig (docs/contracts.md), as a user's rig.toml would give them.
PHYSICS_RIG_TOML = """[units]
system = "imperial"
[flow]
speed = 50.0
density = 0.002377
[model]
reference_length = 0.0833333
Iy = 5.1e-4
Iz = 4.5e-4
"""

# The Note's Table 1, simulation column (synth flies it as seed-table1-sim).
TABLE1 = dict(TABLE1_SIMULATION)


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


# Each effect's magnitude is the size of its first parameter; the others keep this ratio.
SECONDARY = {
    "cross_coupling_pitch_from_yaw": {"k_r": 0.04},
    "cross_coupling_yaw_from_pitch": {"k_q": 0.04},
}
PRIMARY = {
    name: effect.parameters[0].name.split(".", 1)[1] for name, effect in fitting.EFFECTS.items()
}


# Parameters that are not sizes keep fixed values: a 9 Hz forcing (between the modes' second
# and fifth harmonics, as buffet or shedding would be), phase 0.5 rad at the release.
FIXED = {
    "periodic_forcing_pitch": {"f": 9.0, "phi": 0.5},
    "periodic_forcing_yaw": {"f": 9.0, "phi": 0.5},
}


def effect_spec(name, magnitude):
    """The synth effect spec of one effect at a magnitude (secondary parameters in ratio)."""
    spec = {PRIMARY[name]: float(magnitude)}
    for key, ratio in SECONDARY.get(name, {}).items():
        spec[key] = float(magnitude * ratio)
    spec.update(FIXED.get(name, {}))
    return spec


def random_release(rng):
    """A release from 20-35 deg in each axis, random signs, at rest [rad, rad/s]."""
    alpha, beta = rng.uniform(20.0, 35.0, 2) * rng.choice([-1.0, 1.0], 2)
    return np.radians([alpha, 0.0, beta, 0.0])


NOISE_003 = np.radians(0.03)  # the issues' reference measurement noise [rad]


def hidden_record(effects, seed, noise=NOISE_003, duration=3.0, frame_rate=250.0):
    """A Table-1 release with hidden effects ({name: magnitude}), a random release and noise."""
    rng = np.random.default_rng(seed)
    spec = {name: effect_spec(name, m) for name, m in effects.items()}
    motion = simulate(TABLE1_SIMULATION, initial=random_release(rng), effects=spec or None,
                      duration=duration, frame_rate=frame_rate)  # fmt: skip
    n = len(motion.t)
    return fitting.record_from_arrays(
        motion.t,
        motion.alpha + rng.normal(0.0, noise, n),
        motion.beta + rng.normal(0.0, noise, n),
        name=f"seed{seed}",
    )
