import numpy as np
import pytest

import fitting
from conftest import TABLE1, assert_sensitivities_match, reference_motion


def table1_model(effects=(), extra=None):
    model = fitting.build_model(effects)
    params = fitting.coefficients_to_K(TABLE1, fitting.default_rig(), trims=(0.3, -0.2))
    params.update(extra or {})
    return model, model.vector(params, default=0.0)


def test_rk4_matches_dop853(table1_truth):
    t, X = table1_truth
    model, theta = table1_model()
    theta[4] = theta[9] = 0.0
    hmax = model.step_for(t, X, theta)
    Y, _, ok = model.simulate(t, theta, X[0], hmax)
    assert ok
    # DOP853 at rtol 1e-13 is the reference; the automatic RK4 step keeps |lambda| h <= 0.02,
    # a phase error ~ (0.02)^4 / 120 per radian of motion: 1e-10 relative of the 0.49 rad
    # release over 38 rad of phase is ~1e-8 rad.
    assert np.max(np.abs(Y - X)) < 1e-10 * 0.49 * 38 * 10
    # and it converges at fourth order: halving the step divides the error by ~16
    e1 = np.max(np.abs(model.simulate(t, theta, X[0], 2e-3)[0] - X))
    e2 = np.max(np.abs(model.simulate(t, theta, X[0], 1e-3)[0] - X))
    assert 12 < e1 / e2 < 20


ALL_DYNAMIC = {
    "coulomb_friction_pitch.F": 0.8,
    "quadratic_damping_yaw.c": 0.05,
    "cross_coupling_pitch_from_yaw.k_beta": 3.0,
    "cross_coupling_pitch_from_yaw.k_r": 0.1,
    "cross_coupling_yaw_from_pitch.k_alpha": -2.0,
    "cross_coupling_yaw_from_pitch.k_q": 0.05,
    "asymmetric_stiffness_pitch.a": 5.0,
    "dynamic_pressure_drift.r": -0.02,
    "axis_misalignment.phi": 0.01,
    "periodic_forcing_yaw.A": 1.5,
    "periodic_forcing_yaw.f": 9.0,
    "periodic_forcing_yaw.phi": 0.4,
}


def test_dp5_steps_match_dop853_at_fifth_order(table1_truth):
    t, X = table1_truth
    model, theta = table1_model()
    theta[4] = theta[9] = 0.0
    # at 250 frames/s RK4 needs three substeps an interval (|lambda| dt ~ 0.04-0.06 against
    # 0.02), one DP5 substep (<= 0.068) costs 1.5 of them: the plan takes DP5 throughout
    plan = model.plan_from(t, X, theta)
    rk4 = model.plan_from(t, X, theta, fifth_order=False)
    assert np.all(plan[1:] == -1) and np.all(rk4[1:] == 3)
    error = {}
    for name, steps in (("dp5", plan), ("rk4", rk4), ("dp5/2", np.where(plan < 0, -2, 1))):
        Y, _, ok = model.simulate(t, theta, X[0], steps)
        assert ok
        error[name] = np.max(np.abs(Y - X))
    # as accurate as the RK4 plan it replaces (DOP853 at rtol 1e-13 the reference; measured
    # 1.3e-10 against 9.2e-10 rad)
    assert error["dp5"] <= error["rk4"]
    # and fifth order: halving the step divides the error by ~32
    assert 24 < error["dp5"] / error["dp5/2"] < 40


def test_plans_take_rk4_where_dp5_would_not_pay_or_a_smooth_sign_reverses(table1_truth):
    t, X = table1_truth
    model, theta = table1_model()
    # sampled four times faster: one RK4 substep an interval is enough, and cheaper
    fine = np.arange(3000) / 1000.0
    Xf = reference_motion(TABLE1, fine, X[0])
    assert np.all(model.plan_from(fine, Xf, theta)[1:] > 0)
    # the smooth sign of dry friction: its velocity reversals keep RK4
    theta_f = np.r_[theta, 0.5]
    smooth = fitting.build_model(["coulomb_friction_pitch"], exact_friction=False)
    plan = smooth.plan_from(t, X, theta_f)
    reversal = np.r_[False, np.signbit(X[1:, 1]) != np.signbit(X[:-1, 1])]
    assert np.all(plan[reversal] > 0) and np.any(plan[~reversal] < 0)


def test_plans_refine_across_the_two_schemes():
    # one DP5 substep resolves like 3.4 RK4 ones: finer than 3, coarser than 4
    old = np.array([1, -1, -1, 3, 3, -2])
    new = np.array([1, 3, 4, -1, 4, -1])
    assert np.array_equal(fitting._model.refine_plan(new, old), [1, -1, 4, -1, 4, -2])


@pytest.mark.parametrize("effects", [(), tuple(e.split(".")[0] for e in ALL_DYNAMIC)])
def test_dp5_sensitivities_match_finite_differences(effects):
    # with every dynamic effect, exact friction's stick-slip events included (their
    # saltation of S is the same for either scheme)
    model, theta = table1_model(effects, ALL_DYNAMIC)
    t = np.arange(300) / 250.0
    x0 = np.radians([20.0, 10.0, -15.0, 5.0])
    assert_sensitivities_match(model, t, theta, x0, np.full(len(t), -2))


@pytest.mark.parametrize("effects", [(), tuple(e.split(".")[0] for e in ALL_DYNAMIC)])
def test_sensitivities_match_finite_differences(effects):
    model, theta = table1_model(effects, ALL_DYNAMIC)
    t = np.arange(300) / 250.0
    x0 = np.radians([20.0, 10.0, -15.0, 5.0])
    h = 5e-4
    assert_sensitivities_match(model, t, theta, x0, h)


def test_uneven_sampling_and_accelerations():
    model, theta = table1_model()
    t = np.sort(np.r_[np.arange(0, 1, 0.004), 0.5011])
    x0 = np.radians([10.0, 0.0, 5.0, 0.0])
    Y = model.simulate(t, theta, x0, 1e-3)[0]
    ref = reference_motion(TABLE1, t, x0, extra={"K5": 0.3, "K10": -0.2})
    # RK4 at h <= 1 ms measured 4e-9 rad on a larger 28 deg release; an off-grid sample
    # (0.5011 s) handled wrongly would be off by ~rate * 1 ms ~ 1e-3 rad.
    assert np.max(np.abs(Y - ref)) < 1e-8
    acc = fitting.accelerations(0.0, x0, dict(zip(model.names, theta, strict=True)))
    assert acc[0] == pytest.approx(
        theta[2] * x0[0] + theta[3] * (x0[0] ** 2 + x0[2] ** 2) * x0[0] + 0.3
    )


def test_unknown_effect_is_named():
    with pytest.raises(fitting.InputError, match="unknown effect 'bearing_wear'; choose from"):
        fitting.build_model(["bearing_wear"])
