"""Exact dry friction in the fitter: stick-slip events in the RK4 kernel (issue 10, item 1)."""

import numpy as np
import pytest

import fitting
import synth
from conftest import (
    TABLE1,  # the Note's Table 1, literal (not from the code under test)
    central_differences,
)

RIG = fitting.default_rig()
RELEASE = np.radians([25.0, 0.0, -25.0, 0.0])  # a ~35 deg release from rest [rad, rad/s]


def stick_phases(rate):
    """Runs of samples at exactly zero rate (a stuck axis): (count, total samples)."""
    stuck = (rate == 0.0).astype(int)
    return int(np.sum(np.diff(np.r_[0, stuck]) == 1)), int(stuck.sum())


def friction_model(name, F, effects=(), extra=None, trims=(0.0, 0.0)):
    model = fitting.build_model([name, *effects])
    params = fitting.coefficients_to_K(TABLE1, RIG, trims=trims)
    params[f"{name}.F"] = F
    params.update(extra or {})
    return model, model.vector(params, default=0.0)


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
@pytest.mark.parametrize("F", [0.1, 1.0, 1.5])
def test_trajectory_matches_synth_stick_slip(axis, F):
    name = f"coulomb_friction_{axis}"
    truth = synth.simulate(TABLE1, initial=RELEASE, effects={name: {"F": F}})
    model, theta = friction_model(name, F)
    t = truth.t
    X, _, ok = model.simulate(t, theta, RELEASE, model.plan(t, theta, RELEASE))
    assert ok
    rate = 1 if axis == "pitch" else 3
    phases, stuck = stick_phases(truth.states[:, rate])
    if F >= 1.0:
        # the regime the smooth sign could not follow: over a second at rest
        assert phases >= 1 and stuck >= 250
    # synth integrates by DOP853 at rtol 1e-11 with its own event location, so it is the
    # reference; the planned RK4 keeps |lambda| h <= 0.02, a phase error ~(0.02)^4/120 per
    # radian: ~1e-10 relative of the 0.44 rad release over 38 rad of phase is ~2e-9 rad
    # (measured 8e-10). An event located a time dt off adds only ~f dt^2 / 2 to the angle
    # (the rate is zero there), so the budget is RK4's: 2e-8 rad, and x ~13 rad/s for the
    # rates. A smooth sign stuck phase, or a stick one sample late, is off by >1e-5 rad.
    assert np.max(np.abs(X[:, [0, 2]] - truth.states[:, [0, 2]])) < 2e-8
    assert np.max(np.abs(X[:, [1, 3]] - truth.states[:, [1, 3]])) < 13 * 2e-8
    # the same samples are stuck, at exactly zero rate
    assert stick_phases(X[:, rate]) == (phases, stuck)


def test_smooth_sign_cannot_follow_the_stick():
    """The test above can fail: the smooth sign misses the stick phase by far more."""
    name = "coulomb_friction_pitch"
    truth = synth.simulate(TABLE1, initial=RELEASE, effects={name: {"F": 1.0}})
    model = fitting.build_model([name], coulomb_width=1e-2, exact_friction=False)
    params = fitting.coefficients_to_K(TABLE1, RIG)
    params[f"{name}.F"] = 1.0
    theta = model.vector(params, default=0.0)
    X, _, ok = model.simulate(truth.t, theta, RELEASE, 1e-3)
    assert ok
    # a smooth sign creeps through the stick (measured 5e-3 rad), far over 2e-8 rad
    assert np.max(np.abs(X[:, 0] - truth.states[:, 0])) > 1e-5


@pytest.mark.parametrize(
    ("name", "F", "coupling", "x0"),
    [
        # the axis sticks twice: the other axis's motion, through the cross-coupling, breaks
        # it away in between (long sticks at F = 1-1.5 rad/s^2)
        ("coulomb_friction_pitch", 1.0, ("cross_coupling_pitch_from_yaw.k_beta", 5.0),
         [8.0, 5.0, 25.0, 0.0]),
        ("coulomb_friction_yaw", 1.5, ("cross_coupling_yaw_from_pitch.k_alpha", 8.0),
         [25.0, 0.0, 8.0, 5.0]),
    ],
)  # fmt: skip
def test_sensitivities_match_finite_differences_across_events(name, F, coupling, x0):
    model, theta = friction_model(
        name,
        F,
        (coupling[0].split(".")[0], "dynamic_pressure_drift", "axis_misalignment"),
        {coupling[0]: coupling[1], "dynamic_pressure_drift.r": -0.02,
         "axis_misalignment.phi": 0.01},
        trims=(0.3, -0.2),
    )  # fmt: skip
    t = np.arange(750) / 250.0
    # the friction axis starts moving: a release exactly from rest would start on an event
    # (the flow is not differentiable in the initial rate there)
    x0 = np.radians(x0)
    plan = model.plan(t, theta, x0)
    y, J, ok = model.predict(t, theta, x0, plan, sens=True)
    assert ok
    rate = 1 if name.endswith("pitch") else 3
    X = model.simulate(t, theta, x0, plan)[0]
    phases = stick_phases(X[:, rate])
    assert phases[0] >= 2  # stick, break away, slip, stick again: every kind of event
    n = len(theta)
    # central differences at 1e-6 relative move an event by ~1e-6 of its sensitivity, far
    # less than a sample interval, so both sides cross the same events (checked)
    for j, plus, minus, fd in central_differences(model, t, theta, x0, plan):
        for q in (plus, minus):
            Xq = model.simulate(t, q[:n], q[n:], plan)[0]
            assert stick_phases(Xq[:, rate]) == phases
        scale = np.max(np.abs(J[:, :, j]))
        # FD truncation ~1e-12 and rounding ~1e-10 of the sensitivity's size; the saltation
        # uses the exact vector field f-/f+ where the discrete RK4 map has its own, equal to
        # RK4's order ((|lambda| h)^4 ~ 1e-7 per event, a few events): 1e-5 leaves room
        # (measured <= 1.6e-6). Without the saltation the error is 1.5-60 % (measured).
        assert np.max(np.abs(fd - J[:, :, j])) <= 1e-5 * scale + 1e-12, (
            model.names[j] if j < n else f"x0[{j - n}]"
        )


def test_stuck_sensitivities_are_held():
    """While stuck the rate's sensitivities are zero and the angle's keep their value."""
    name = "coulomb_friction_pitch"
    model, theta = friction_model(name, 1.0)
    t = np.arange(750) / 250.0
    X, S, ok = model.simulate(t, theta, RELEASE, model.plan(t, theta, RELEASE), sens=True)
    assert ok
    stuck = 1 + np.flatnonzero(X[1:, 1] == 0.0)  # (the release from rest slips at once)
    assert len(stuck) > 250
    assert np.all(S[stuck, 1, :] == 0.0)
    assert np.all(S[stuck, 0, :] == S[stuck[0], 0, :])
    assert np.all(X[stuck, 0] == X[stuck[0], 0])


NOISE = np.radians(0.03)  # the reference white measurement noise [rad]


def noisy(motion, seed, sigma=NOISE):
    rng = np.random.default_rng(seed)
    n = len(motion.t)
    return fitting.record_from_arrays(
        motion.t, motion.alpha + rng.normal(0.0, sigma, n), motion.beta + rng.normal(0.0, sigma, n)
    )


@pytest.mark.parametrize(("seed", "axis"), [(21, "pitch"), (22, "yaw")])
def test_fit_recovers_strong_friction_with_long_sticks(seed, axis):
    rng = np.random.default_rng(seed)
    name = f"coulomb_friction_{axis}"
    release = np.radians([rng.uniform(22.0, 28.0), 0.0, -rng.uniform(22.0, 28.0), 0.0])
    motion = synth.simulate(TABLE1, initial=release, effects={name: {"F": 1.0}})
    rate = 1 if axis == "pitch" else 3
    assert stick_phases(motion.states[:, rate])[1] >= 250  # over a second at rest
    result = fitting.fit(noisy(motion, seed), RIG, [name])
    assert result, result.message
    assert result.iterations <= 15
    # estimates within 3 sigma of truth (Cramer-Rao bounds, coloured-residual corrected):
    # with white noise each z is standard normal, so |z| > 3 has odds ~0.3 % per value
    F, std = result.parameters[f"{name}.F"]
    assert abs(F - 1.0) < 3 * std
    assert std < 0.02  # and friction is measured, not merely bounded
    for key, truth in TABLE1.items():
        value, std = result.coefficients[key]
        assert abs(value - truth) < 3 * std, key


def test_friction_fit_from_a_friction_free_fit_finds_the_right_stop():
    """A warm start from the baseline fit (damping inflated by the friction) finds the true stop."""
    name = "coulomb_friction_pitch"
    motion = synth.simulate(TABLE1, initial=RELEASE, effects={name: {"F": 1.0}})
    record = noisy(motion, 23)
    baseline = fitting.fit(record, RIG)
    cold = fitting.fit(record, RIG, [name])
    warm = fitting.fit(record, RIG, [name], initial=baseline, warm_start_new="equation_error")
    assert cold and warm
    # the same optimum: SRSQ equal to 1e-6 relative (the convergence tolerance is 1e-6 in
    # chi-square units on ~1500 values); another basin differs by whole percents
    assert warm.srsq == pytest.approx(cold.srsq, rel=1e-6)


def test_zero_friction_is_the_smooth_model():
    """F = 0 adds nothing: the exact friction model is then the baseline, sensitivity and all."""
    name = "coulomb_friction_yaw"
    model, theta = friction_model(name, 0.0)
    base = fitting.build_model()
    t = np.arange(500) / 250.0
    plan = base.plan(t, theta[:10], RELEASE)
    X, S, ok = model.simulate(t, theta, RELEASE, plan, sens=True)
    Xb, Sb, okb = base.simulate(t, theta[:10], RELEASE, plan, sens=True)
    assert ok and okb
    # the same equations but for the reversal events, which cut a substep in two: the two
    # differ by RK4's local error on those substeps, well inside its 2e-9 rad global error
    # (test_trajectory_matches_synth_stick_slip); the sensitivities likewise, relative to
    # their O(1) size
    assert np.max(np.abs(X - Xb)) < 1e-9
    assert np.max(np.abs(S[:, :, :10] - Sb[:, :, :10])) < 1e-7
    # the score of F: the rate's sensitivity to F is -sign(rate) integrated, never zero
    assert np.max(np.abs(S[:, 2, 10])) > 1e-3


@pytest.mark.parametrize(("seed", "name", "F"), [(31, "coulomb_friction_pitch", 1.0),
                                                 (32, "coulomb_friction_yaw", 1.5)])  # fmt: skip
def test_diagnosis_names_strong_friction_alone(seed, name, F):
    """The case the smooth sign failed: long sticks named alone, nothing left over."""
    rng = np.random.default_rng(seed)
    release = np.radians([rng.uniform(20.0, 30.0), 0.0, -rng.uniform(20.0, 30.0), 0.0])
    motion = synth.simulate(TABLE1, initial=release, effects={name: {"F": F}})
    rate = 1 if name.endswith("pitch") else 3
    assert stick_phases(motion.states[:, rate])[1] >= 250
    d = fitting.diagnose(noisy(motion, seed), RIG)
    assert d.effects == (name,), d.report()
    assert d.remaining["white"], d.report()
    value, std = d.extended.parameters[f"{name}.F"]
    assert abs(value - F) < 3 * std  # 3 sigma, as for the fit itself


@pytest.mark.parametrize(("seed", "F"), [(3005, 1.5), (3001, 0.4)])
def test_fit_finds_the_true_stop_from_a_late_one(seed, F):
    """Records whose automatic start converges to a stop one reversal late are recovered."""
    from conftest import hidden_record
    from fitting import _estimate

    name = "coulomb_friction_pitch"
    record = hidden_record({name: F}, seed)  # Table 1, random 20-35 deg release, 0.03 deg
    problem, p, _ = _estimate._setup([record], [name], _estimate.Options(), None)
    single = _estimate.levenberg_marquardt(problem, p, _estimate.Options())
    index = problem.model.names.index(f"{name}.F")
    # one pass from the automatic start stops late: F several percent low (basins are
    # 6-8 % of F apart), far outside its ~0.5 % sigma
    assert single.p[index] < 0.95 * F
    result = fitting.fit(record, RIG, [name])
    assert result, result.message
    value, std = result.parameters[f"{name}.F"]
    assert abs(value - F) < 3 * std  # as in test_fit_recovers_strong_friction_with_long_sticks
    for key, truth in TABLE1.items():
        value, std = result.coefficients[key]
        assert abs(value - truth) < 3 * std, key


def test_accelerations_follow_coulombs_law():
    model, theta = friction_model("coulomb_friction_pitch", 1.0)
    F = 1.0
    alpha = np.array([0.002, 0.002, 0.002, 0.02])  # |K3 alpha| ~ 0.32, 0.32, 0.32, 3.2 rad/s^2
    rates = np.array([0.5, -0.5, 0.0, 0.0])
    states = np.column_stack([alpha, rates, np.zeros(4), np.zeros(4)])
    acc = model.accelerations(0.0, states, theta)[:, 0]
    smooth = fitting.build_model().accelerations(0.0, states, theta[:10])[:, 0]
    # slipping: -F sign(rate); at rest, held (|other| <= F) or breaking away by |other| - F
    np.testing.assert_allclose(acc[:2], smooth[:2] - F * np.sign(rates[:2]), rtol=1e-15)
    assert acc[2] == 0.0
    assert acc[3] == pytest.approx(smooth[3] + F, rel=1e-15)  # smooth[3] < -F: pulled back
