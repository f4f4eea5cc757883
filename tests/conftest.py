import os
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fitting
from synth import simulate

#: Real camera files and calibration photos made by others (README.md, "Real test data"):
#: the folder STABFIT_TEST_DATA names, else shared/data beside the checkout.
TEST_DATA = Path(
    os.environ.get("STABFIT_TEST_DATA")
    or Path(__file__).resolve().parents[1].parent / "shared" / "data"
)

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

# The Note's Table 1, simulation column (per rad^2), typed from the Note rather than taken
# from synth, so that a wrong table in the code cannot agree with itself in the tests.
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
TABLE1_SIMULATION = TABLE1


def literal_K(c, rig=None):
    """K1..K10 from the Note's Eqs. 4-7, written out here (not fitting's conversion).

    The rig gives only its physical constants: Q, S, d, u, Iy, Iz and the unit of delta.
    """
    rig = rig or fitting.default_rig()
    q, s, d, u = rig.dynamic_pressure, rig.reference_area, rig.reference_length, rig.speed
    per2 = 1.0 if rig.polynomial_angle == "rad" else (180.0 / np.pi) ** 2  # *2 per deg^2
    damp_y, stiff_y = q * s * d**2 / (2.0 * u * rig.Iy), q * s * d / rig.Iy
    damp_z, stiff_z = q * s * d**2 / (2.0 * u * rig.Iz), q * s * d / rig.Iz
    c = {name: float(c.get(name, 0.0)) for name in TABLE1}
    return {
        "K1": damp_y * c["Cmq0"],
        "K2": damp_y * c["Cmq2"] * per2,
        "K3": stiff_y * c["Cma0"],
        "K4": stiff_y * c["Cma2"] * per2,
        "K5": 0.0,
        "K6": damp_z * c["Cnr0"],
        "K7": damp_z * c["Cnr2"] * per2,
        # Yaw: beta'' = ... - (QSd/Iz) Cnb(delta) beta, the sign of the Note's Eq. 6.
        "K8": -stiff_z * c["Cnb0"],
        "K9": -stiff_z * c["Cnb2"] * per2,
        "K10": 0.0,
    }


def literal_accelerations(K, x):
    """The baseline equations of motion written out: [alpha'', beta''] [rad/s^2]."""
    a, da, b, db = x
    d2 = a * a + b * b
    return (
        (K["K1"] + K["K2"] * d2) * da + (K["K3"] + K["K4"] * d2) * a + K["K5"],
        (K["K6"] + K["K7"] * d2) * db + (K["K8"] + K["K9"] * d2) * b + K["K10"],
    )


def reference_motion(coefficients, t, x0, rig=None, extra=None):
    """Truth by DOP853 at rtol 1e-13 of the literal equations above, sampled at t.

    ``extra`` may set the trims ``K5`` and ``K10`` [rad/s^2].
    Returns (N, 4) states [alpha, alpha_dot, beta, beta_dot].
    """
    K = literal_K(coefficients, rig)
    unknown = set(extra or {}) - {"K5", "K10"}
    assert not unknown, f"reference_motion draws the baseline only, not {sorted(unknown)}"
    K.update(extra or {})

    def rhs(_t, x):
        a = literal_accelerations(K, x)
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


# Parameters that are not sizes keep fixed values: a 9 Hz forcing (between the modes' second
# and fifth harmonics, as buffet or shedding would be), phase 0.5 rad at the release.
FIXED = {
    "periodic_forcing_pitch": {"f": 9.0, "phi": 0.5},
    "periodic_forcing_yaw": {"f": 9.0, "phi": 0.5},
}
# Each effect's magnitude is the size of its first parameter; the other sizes keep the ratio
# of the effect's default in the registry (e.g. cross-coupling k_r = 0.04 k_beta).
PRIMARY = {
    name: effect.parameters[0].name.split(".", 1)[1] for name, effect in fitting.EFFECTS.items()
}
SECONDARY = {
    name: {
        p.name.split(".", 1)[1]: effect.default[p.name] / effect.default[effect.primary.name]
        for p in effect.parameters[1:]
        if p.name.split(".", 1)[1] not in FIXED.get(name, {})
    }
    for name, effect in fitting.EFFECTS.items()
    if len(effect.parameters) > 1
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
    motion = simulate(TABLE1, initial=random_release(rng), effects=spec or None,
                      duration=duration, frame_rate=frame_rate)  # fmt: skip
    n = len(motion.t)
    return fitting.record_from_arrays(
        motion.t,
        motion.alpha + rng.normal(0.0, noise, n),
        motion.beta + rng.normal(0.0, noise, n),
        name=f"seed{seed}",
    )


def central_differences(model, t, theta, x0, h):
    """Per unknown j of [theta, x0]: ``(j, plus, minus, fd)``, fd the central difference of
    ``model.predict`` between the unknowns ``plus`` and ``minus`` (steps of 1e-6 relative)."""
    p = np.r_[theta, x0]
    n = len(theta)
    for j in range(len(p)):
        step = 1e-6 * max(1.0, abs(p[j]))
        plus, minus = p.copy(), p.copy()
        plus[j] += step
        minus[j] -= step
        yp = model.predict(t, plus[:n], plus[n:], h)[0]
        ym = model.predict(t, minus[:n], minus[n:], h)[0]
        yield j, plus, minus, (yp - ym) / (2 * step)


def assert_sensitivities_match(model, t, theta, x0, h):
    """Check ``model.predict``'s sensitivities against central differences; returns them.

    Central differences at 1e-6 relative: truncation ~1e-12 and rounding ~1e-10/1e-6, far
    below 1e-5 of the sensitivity's size; a wrong term would be off by O(1).
    """
    y, J, ok = model.predict(t, theta, x0, h, sens=True)
    assert ok
    n = len(theta)
    for j, _, _, fd in central_differences(model, t, theta, x0, h):
        scale = np.max(np.abs(J[:, :, j]))
        assert np.max(np.abs(fd - J[:, :, j])) <= 1e-5 * scale + 1e-12, (
            model.names[j] if j < n else j
        )
    return J
