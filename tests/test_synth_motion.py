"""Truth motions: against independent integrations, exact Coulomb stick-slip, motion files."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fitting
from synth import (
    EFFECT_DEFAULTS,
    TABLE1_EXPERIMENTAL,
    TABLE1_SIMULATION,
    load_motion,
    motion_from_arrays,
    scenario,
    scenario_names,
    simulate,
)
from synth._defaults import SEED_RELEASE
from synth._errors import InputError


def design_rhs(K, effects):
    """DESIGN.md's equations and effect table, written out independently of fitting/synth."""
    p = {k: v for spec in effects.values() for k, v in spec.items()}

    def rhs(t, x):
        a, ad, b, bd = x
        d2 = a * a + b * b
        q = 1.0 + p.get("dynamic_pressure_drift.r", 0.0) * t
        acc_a = q * ((K["K1"] + K["K2"] * d2) * ad + (K["K3"] + K["K4"] * d2) * a) + K["K5"]
        acc_b = q * ((K["K6"] + K["K7"] * d2) * bd + (K["K8"] + K["K9"] * d2) * b) + K["K10"]
        acc_a -= p.get("quadratic_damping_pitch.c", 0.0) * abs(ad) * ad
        acc_b -= p.get("quadratic_damping_yaw.c", 0.0) * abs(bd) * bd
        acc_a += p.get("cross_coupling_pitch_from_yaw.k_beta", 0.0) * b
        acc_a += p.get("cross_coupling_pitch_from_yaw.k_r", 0.0) * bd
        acc_b += p.get("cross_coupling_yaw_from_pitch.k_alpha", 0.0) * a
        acc_b += p.get("cross_coupling_yaw_from_pitch.k_q", 0.0) * ad
        acc_a += p.get("asymmetric_stiffness_pitch.a", 0.0) * a * abs(a)
        acc_b += p.get("asymmetric_stiffness_yaw.a", 0.0) * b * abs(b)
        return [ad, acc_a, bd, acc_b]

    return rhs


def reference(coefficients, effects, t, x0=SEED_RELEASE):
    K = fitting.coefficients_to_K(coefficients, fitting.default_rig())
    sol = solve_ivp(
        design_rhs(K, effects), (t[0], t[-1]), x0, method="LSODA", t_eval=t, rtol=1e-12, atol=1e-14
    )
    assert sol.success
    return sol.y.T


def rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("name", ["seed-table1-sim", "seed-experimental"])
def test_seed_scenarios_match_an_independent_integration(name):
    motion = scenario(name)
    coefficients = TABLE1_SIMULATION if name == "seed-table1-sim" else TABLE1_EXPERIMENTAL
    assert len(motion.t) == 750 and motion.t[1] == pytest.approx(0.004)
    truth = reference(coefficients, {}, motion.t)
    # Issue requirement: <= 1e-5 rad RMS. DOP853 at rtol 1e-11 and LSODA at 1e-12 agree
    # to ~1e-11 rad; 1e-9 asserts the integration, not just the requirement.
    assert rms(motion.states[:, [0, 2]], truth[:, [0, 2]]) < 1e-9
    np.testing.assert_allclose(motion.states[:, [1, 3]], truth[:, [1, 3]], atol=1e-7)


@pytest.mark.parametrize(
    "name",
    [
        "quadratic_damping_pitch",
        "quadratic_damping_yaw",
        "cross_coupling_pitch_from_yaw",
        "cross_coupling_yaw_from_pitch",
        "asymmetric_stiffness_pitch",
        "asymmetric_stiffness_yaw",
        "dynamic_pressure_drift",
    ],
)
def test_effect_scenarios_match_the_design_table(name):
    motion = scenario(name, duration=1.5)
    truth = reference(TABLE1_SIMULATION, {name: EFFECT_DEFAULTS[name]}, motion.t)
    assert rms(motion.states[:, [0, 2]], truth[:, [0, 2]]) < 1e-9
    # ... and the effect is there: it moves the motion well beyond the integration error.
    baseline = reference(TABLE1_SIMULATION, {}, motion.t)
    assert rms(motion.states[:, [0, 2]], baseline[:, [0, 2]]) > 1e-4


def test_axis_misalignment_rotates_the_recorded_angles_only():
    motion = scenario("axis_misalignment", duration=1.0)
    dynamic = reference(TABLE1_SIMULATION, {}, motion.t)
    phi = EFFECT_DEFAULTS["axis_misalignment"]["axis_misalignment.phi"]
    c, s = math.cos(phi), math.sin(phi)
    recorded = np.column_stack(
        [c * dynamic[:, 0] - s * dynamic[:, 2], s * dynamic[:, 0] + c * dynamic[:, 2]]
    )
    assert rms(motion.states[:, [0, 2]], recorded) < 1e-9
    assert rms(motion.dynamic_states[:, [0, 2]], dynamic[:, [0, 2]]) < 1e-9


def coulomb_reference(K1, K3, F, a0, t):
    """Exact piecewise solution of a'' = K1 a' + K3 a - F sign(a') from rest at a0.

    Each slip phase is a linear oscillator about the shifted equilibrium F s / K3 and lasts
    exactly pi / omega_d (the rate's zeros of a damped oscillator are evenly spaced); the
    motion sticks for good once |K3 a| <= F at a rate zero.
    """
    sigma = K1 / 2
    wd = math.sqrt(-K3 - sigma**2)
    half = math.pi / wd
    out = np.empty(len(t))
    start, a = 0.0, a0
    phases = []
    while start <= t[-1]:
        if abs(K3 * a) <= F:
            phases.append((start, math.inf, a, None))
            break
        s = 1.0 if K3 * a > 0 else -1.0
        eq = F * s / K3
        phases.append((start, start + half, a, eq))
        a = eq - (a - eq) * math.exp(sigma * half)
        start += half
    for t0, t1, a_start, eq in phases:
        sel = (t >= t0) & (t < t1)
        tau = t[sel] - t0
        if eq is None:
            out[sel] = a_start
        else:
            u0 = a_start - eq
            out[sel] = eq + np.exp(sigma * tau) * u0 * (
                np.cos(wd * tau) - sigma / wd * np.sin(wd * tau)
            )
    return out, phases


def test_coulomb_friction_stick_slip_is_exact():
    # Linear, decoupled axes (no delta^2 terms): each has the closed-form solution above.
    coefficients = {"Cma0": -60.0, "Cmq0": -1500.0, "Cnb0": 40.0, "Cnr0": -1500.0}
    K = fitting.coefficients_to_K(coefficients, fitting.default_rig())
    F_pitch, F_yaw = 2.0, 1.5
    motion = simulate(
        coefficients,
        initial=(0.4, 0.0, -0.3, 0.0),
        duration=3.0,
        effects={"coulomb_friction_pitch": F_pitch, "coulomb_friction_yaw": F_yaw},
    )
    t = motion.t
    alpha, phases_a = coulomb_reference(K["K1"], K["K3"], F_pitch, 0.4, t)
    beta, phases_b = coulomb_reference(K["K6"], K["K8"], F_yaw, -0.3, t)
    # Both axes come to rest within the record, and stay stuck (rate exactly zero).
    assert phases_a[-1][1] == math.inf and phases_a[-1][0] < 2.5
    assert phases_b[-1][1] == math.inf and phases_b[-1][0] < 2.5
    stuck = t > max(phases_a[-1][0], phases_b[-1][0]) + 0.01
    assert np.all(motion.states[stuck, 1] == 0.0) and np.all(motion.states[stuck, 3] == 0.0)
    # Issue requirement: <= 1e-5 rad RMS; event location and DOP853 give ~1e-11.
    assert rms(motion.states[:, 0], alpha) < 1e-8
    assert rms(motion.states[:, 2], beta) < 1e-8
    # A stuck axis is held within the friction band: |K3 a| <= F.
    assert abs(K["K3"] * motion.states[-1, 0]) <= F_pitch
    assert motion.settings["stick_phases"] >= 2


def test_coulomb_with_coupled_axes_sticks_physically():
    motion = simulate(TABLE1_SIMULATION, duration=3.0, effects={"coulomb_friction_pitch": 3.0})
    model = fitting.build_model()
    K = fitting.coefficients_to_K(TABLE1_SIMULATION, fitting.default_rig())
    other = model.accelerations(motion.t, motion.states, model.vector(K, default=0.0))[:, 0]
    stuck = motion.states[:, 1] == 0.0
    stuck[0] = False  # the release instant
    assert stuck.sum() > 10
    # Stuck samples: the other accelerations on pitch never exceed the friction.
    assert np.all(np.abs(other[stuck]) <= 3.0 + 1e-9)
    # Slipping samples just before a stick have the friction opposing the motion.
    energy = 0.5 * motion.states[:, 1] ** 2 - 0.5 * K["K3"] * motion.states[:, 0] ** 2
    assert energy[-1] < 0.01 * energy[0]


def test_scenario_catalogue():
    names = scenario_names()
    assert {"seed-table1-sim", "seed-experimental", "null", "still"} <= set(names)
    assert set(fitting.EFFECTS) <= set(names)
    null = scenario("null", duration=0.2)
    assert null.source == "null" and null.settings["effects"] == {}
    np.testing.assert_array_equal(null.states, scenario("seed-table1-sim", duration=0.2).states)
    still = scenario("still", duration=0.2)
    assert len(still.t) == 50 and np.all(still.states == 0.0)
    friction = scenario("coulomb_friction_pitch", duration=0.5)
    assert friction.settings["effects"] == {
        "coulomb_friction_pitch": {"coulomb_friction_pitch.F": 0.1}
    }
    bigger = scenario(
        "coulomb_friction_pitch", duration=0.5, effects={"coulomb_friction_pitch": 2.0}
    )
    assert bigger.settings["effects"]["coulomb_friction_pitch"]["coulomb_friction_pitch.F"] == 2.0


def test_motion_file_is_reproduced_exactly(tmp_path):
    rng = np.random.default_rng(30)
    t = np.arange(40) / 250.0 + 0.1
    alpha, beta = rng.uniform(-0.5, 0.5, 40), rng.uniform(-0.5, 0.5, 40)
    path = tmp_path / "m.csv"
    lines = ["# a comment", "t_s,alpha_rad,beta_rad"]
    lines += [
        f"{a!r},{b!r},{c!r}"
        for a, b, c in zip(t.tolist(), alpha.tolist(), beta.tolist(), strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    motion = load_motion(path)
    np.testing.assert_array_equal(motion.t, t)
    np.testing.assert_array_equal(motion.alpha, alpha)
    np.testing.assert_array_equal(motion.beta, beta)
    # Between samples (sub-exposures) the interpolant passes through them; at the last node
    # it is evaluated from the left interval's polynomial, so allow rounding (1e-15 rad).
    np.testing.assert_allclose(
        motion.evaluate(t)[:, [0, 2]], np.column_stack([alpha, beta]), rtol=0, atol=1e-15
    )
    # Degrees and given rates.
    deg = tmp_path / "d.csv"
    deg.write_text(
        "t_s,alpha_deg,beta_deg,alpha_dot_deg_s,beta_dot_deg_s\n0,10,20,1,2\n0.004,11,21,3,4\n"
    )
    m = load_motion(deg)
    np.testing.assert_allclose(m.states[1], np.radians([11, 3, 21, 4]), rtol=1e-15)
    mid = m.evaluate([0.002])[0]
    assert 10 < math.degrees(mid[0]) < 11


def test_motion_between_samples_is_smooth():
    t = np.arange(100) / 250.0
    a = 0.3 * np.sin(2 * np.pi * 2.0 * t)
    motion = motion_from_arrays(t, a, 0.5 * a)
    tt = np.linspace(0.01, 0.38, 300)
    # A not-a-knot spline through 125 samples per cycle: error ~ (h w)^4 A / 384 ~ 1e-9 rad.
    np.testing.assert_allclose(motion.evaluate(tt)[:, 0], 0.3 * np.sin(4 * np.pi * tt), atol=1e-7)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no header row"),
        ("time,alpha_rad,beta_rad\n0,0,0\n1,0,0\n", "missing column 't_s'"),
        ("t_s,alpha_rad\n0,0\n1,0\n", "missing column 'beta_rad' (or 'beta_deg')"),
        ("t_s,alpha_rad,beta_rad,alpha_deg\n0,0,0,0\n", "both alpha_rad and alpha_deg given"),
        ("t_s,alpha_rad,beta_rad\n0,0,0\n", "1 data rows; a motion needs at least 2"),
        ("t_s,alpha_rad,beta_rad\n0,0,0\n0.004,x,0\n", "line 3, column 'alpha_rad': 'x' is not"),
        ("t_s,alpha_rad,beta_rad\n0,0,0\n0.004,,0\n", "line 3, column 'alpha_rad': empty"),
        ("t_s,alpha_rad,beta_rad\n0,0,0\n0.004,0\n", "line 3 has 2 cells, the header has 3"),
        (
            "t_s,alpha_rad,beta_rad\n0,0,0\n0.004,0,0\n0.004,0,0\n",
            "line 4: time 0.004 s does not increase (previous 0.004 s)",
        ),
        (
            "t_s,alpha_rad,beta_rad,alpha_dot_rad_s\n0,0,0,0\n1,0,0,0\n",
            "give both rate columns",
        ),
        ("t_s,alpha_rad,beta_rad\n0,0,0\n0.004,inf,0\n", "column 'alpha_rad': not finite"),
    ],
)
def test_bad_motion_files(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_motion(path)
    assert message in str(info.value)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_unreadable_motion_files(tmp_path):
    with pytest.raises(InputError, match="motion file not found"):
        load_motion(tmp_path / "missing.csv")
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InputError, match="not a text CSV file"):
        load_motion(binary)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"effects": {"coulomb_friction": 1.0}}, "unknown effect 'coulomb_friction'"),
        ({"effects": {"coulomb_friction_pitch": -1.0}}, "a magnitude must be >= 0, got -1.0"),
        ({"effects": {"quadratic_damping_yaw": {"c": -0.2}}}, "a magnitude must be >= 0"),
        ({"effects": {"cross_coupling_pitch_from_yaw": 1.0}}, "give them as a dict"),
        ({"effects": {"cross_coupling_pitch_from_yaw": {"k": 1.0}}}, "unknown parameter 'k'"),
        ({"effects": {"asymmetric_stiffness_yaw": "big"}}, "expected a number, got 'big'"),
        ({"initial": (0.1, 0.0)}, "simulate initial: expected [alpha, alpha_dot, beta, beta_dot]"),
        ({"frame_rate": 0.0}, "simulate frame_rate: expected a positive finite number"),
        ({"duration": -1.0}, "simulate duration: expected a positive finite number"),
        ({"coefficients": {"Cmb0": 1.0}}, "unknown coefficient(s) ['Cmb0']"),
    ],
)
def test_bad_simulation_settings(kwargs, message):
    with pytest.raises(InputError) as info:
        simulate(**kwargs)
    assert message in str(info.value)


def test_unknown_scenario():
    with pytest.raises(InputError, match="unknown scenario 'seed'; choose from seed-table1-sim"):
        scenario("seed")
    with pytest.raises(InputError, match="scenario still holds the model still"):
        scenario("still", effects={"coulomb_friction_pitch": 1.0})
