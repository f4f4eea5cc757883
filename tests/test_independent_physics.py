"""The physics checked against numbers and formulas written here, not taken from the code.

Every other test builds its truth with the project's own K conversion or accelerations; a
factor error shared by both sides (say the damping scale QSd^2/(2uI) off by 2) would pass
them all. Here the Note's Table 1, the seed rig and the equations of motion are literal
(the table and the equations in tests/conftest.py, which every reference motion uses).
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fitting
import synth
from conftest import TABLE1 as TABLE1_LITERAL
from conftest import literal_accelerations, literal_K

# The seed rig's constants typed here: u [ft/s], rho [slug/ft^3], d [ft] (1 in), Iy, Iz.
U, RHO, D, IY, IZ = 50.0, 0.002377, 1.0 / 12.0, 5.1e-4, 4.5e-4


def literal_rhs(K):
    return lambda _t, x: [
        x[1],
        literal_accelerations(K, x)[0],
        x[3],
        literal_accelerations(K, x)[1],
    ]


def literal_motion(t, x0):
    sol = solve_ivp(
        literal_rhs(literal_K(TABLE1_LITERAL)), (t[0], t[-1]), x0, method="DOP853",
        t_eval=t, rtol=1e-13, atol=1e-15,
    )  # fmt: skip
    assert sol.success
    return sol.y.T


def test_table1_in_synth_is_the_notes_table():
    assert dict(synth.TABLE1_SIMULATION) == TABLE1_LITERAL


def test_seed_rig_is_the_documented_one():
    rig = fitting.default_rig()
    assert (rig.speed, rig.reference_length, rig.Iy, rig.Iz) == pytest.approx((U, D, IY, IZ))
    assert rig.dynamic_pressure == pytest.approx(0.5 * RHO * U**2, rel=1e-12)
    assert rig.reference_area == pytest.approx(math.pi * D**2 / 4.0, rel=1e-12)
    assert rig.polynomial_angle == "rad"


def test_K_conversion_matches_the_notes_equations():
    ours = fitting.coefficients_to_K(TABLE1_LITERAL, fitting.default_rig())
    expected = literal_K(TABLE1_LITERAL)
    for name, value in expected.items():
        # Both are a product of the same handful of doubles: agreement to rounding.
        assert ours[name] == pytest.approx(value, rel=1e-12, abs=1e-15), name
    values, _ = fitting.K_to_coefficients(expected, fitting.default_rig())
    for name, value in TABLE1_LITERAL.items():
        assert values[name] == pytest.approx(value, rel=1e-12), name


def test_seed_rig_gives_the_design_frequencies_and_damping():
    # DESIGN: pitch ~2.0 Hz, yaw ~1.7 Hz, damping ratios ~0.13-0.17 (small-angle modes).
    K = literal_K(TABLE1_LITERAL)
    for stiff, damp, hz in ((K["K3"], K["K1"], 2.0), (K["K8"], K["K6"], 1.7)):
        omega = math.sqrt(-stiff)
        zeta = -damp / (2.0 * omega)
        # The design text rounds to one decimal in Hz and to two in the ratio's band.
        assert round(omega / (2 * math.pi), 1) == hz
        assert 0.13 <= round(zeta, 2) <= 0.17


def test_synth_and_fitting_fly_the_notes_equations():
    t = np.arange(750) / 250.0
    x0 = np.radians([28.0, 0.0, 28.0, 0.0])
    truth = literal_motion(t, x0)
    flown = synth.simulate(TABLE1_LITERAL, initial=x0, duration=3.0, frame_rate=250.0)
    # synth integrates with its own adaptive solver at tight tolerances: 1e-8 rad is far
    # below any measurement yet a factor error anywhere in the physics would show at 1e-2.
    assert np.max(np.abs(flown.alpha - truth[:, 0])) < 1e-8
    assert np.max(np.abs(flown.beta - truth[:, 2])) < 1e-8

    # A noise-free fit of the literal truth must return Table 1 itself.
    record = fitting.record_from_arrays(t, truth[:, 0], truth[:, 2], name="literal")
    result = fitting.fit(record, fitting.default_rig())
    assert result.success
    for name, value in TABLE1_LITERAL.items():
        # Noise-free: only the RK4 step and the solver's tolerance separate fit from truth;
        # the *2 terms are the least determined (docs/benchmarks.md: <= 2.5e-8 relative).
        assert result.coefficients_values[name] == pytest.approx(value, rel=1e-5), name


def test_a_doubled_damping_scale_would_be_caught():
    # The check above can fail: the same motion with the damping scale doubled differs
    # from the truth by far more than the 1e-8 rad tolerance.
    t = np.arange(750) / 250.0
    x0 = np.radians([28.0, 0.0, 28.0, 0.0])
    wrong = dict(TABLE1_LITERAL, Cmq0=2 * TABLE1_LITERAL["Cmq0"])
    sol = solve_ivp(literal_rhs(literal_K(wrong)), (0, 3), x0, t_eval=t, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(sol.y[0] - literal_motion(t, x0)[:, 0])) > 1e-2
