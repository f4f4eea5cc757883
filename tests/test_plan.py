"""Experiment design (issue 13): predicted bounds and the recommended schedule."""

import json

import numpy as np
import pytest

import fitting
from conftest import TABLE1  # the Note's Table 1, written out in the tests
from fitting import Release, Schedule
from stabfit.cli import main
from synth import simulate

NOISE = np.radians(0.03)
RIG_TOML = (
    '[units]\nsystem = "imperial"\n[flow]\nspeed = 50.0\ndensity = 0.002377\n'
    f"[model]\nreference_length = {1.0 / 12.0!r}\nIy = 5.1e-4\nIz = 4.5e-4\n"
)


def test_prediction_matches_the_bound_of_a_fit():
    """The predicted sigma is the fit's own Cramer-Rao bound for that release."""
    rig = fitting.default_rig()
    a = np.radians(30.0)
    schedule = Schedule("one", (Release(a, a, 3.0),))
    predicted = fitting.predict(schedule, (rig,), TABLE1, NOISE, 250.0)
    m = simulate(TABLE1, rig=rig, initial=[a, 0.0, a, 0.0], duration=3.0)
    rng = np.random.default_rng(4)
    n = len(m.t)
    record = fitting.record_from_arrays(m.t, m.alpha + rng.normal(0, NOISE, n),
                                        m.beta + rng.normal(0, NOISE, n))  # fmt: skip
    result = fitting.fit(record, rig)
    assert result
    for c in fitting.COEFFICIENT_NAMES:
        reported = result.coefficients[c][1]
        # the fit's bound uses the noise it estimates (1/sqrt(2N) ~ 2 % per channel) and the
        # coloured-residual correction (a few % on white noise), at the estimate rather than
        # the truth: 15 % covers them; the scatter itself is checked against the prediction
        # by Monte Carlo in benchmarks/plan_check.py
        assert reported == pytest.approx(predicted.sigma[c], rel=0.15), c


def test_recommendation_beats_the_notes_release():
    result = fitting.plan(fitting.default_rig(), TABLE1, film_seconds=3.0, thresholds=False)
    best, note = result.recommended, result.reference
    assert best.schedule.film_seconds == pytest.approx(note.schedule.film_seconds)
    for c in ("Cmq2", "Cnr2"):
        assert best.sigma[c] < note.sigma[c], c
    # the recommendation is the best candidate by its own score
    assert best.score == min(p.score for p in result.predictions)
    # larger releases pin the delta^2 terms better: sigma falls with amplitude
    combined = sorted(
        (p for p in result.predictions if p.schedule.name.startswith("1 x combined")),
        key=lambda p: p.schedule.releases[0].alpha,
    )
    sigmas = [p.sigma["Cmq2"] for p in combined]
    assert sigmas == sorted(sigmas, reverse=True)
    ax = fitting.plot_plan(result)
    assert ax.get_ylabel() == "predicted σ of Cmq2"


def test_two_speeds_and_trend_thresholds():
    rigs = [fitting.default_rig(), fitting.rig_from_dict(
        {"flow": {"speed": 70.0, "density": 0.002377},
         "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4}})]  # fmt: skip
    a = np.radians(30.0)
    one = Schedule("one speed", (Release(a, a, 1.5, 0), Release(a, a, 1.5, 0)))
    two = Schedule("two speeds", (Release(a, a, 1.5, 0), Release(a, a, 1.5, 1)))
    p1 = fitting.predict(one, rigs, TABLE1, NOISE, 250.0, thresholds=True)
    p2 = fitting.predict(two, rigs, TABLE1, NOISE, 250.0, thresholds=True)
    # a trend can only be sought across conditions; forcing not across several releases
    assert "cmq_varies_with_q" not in p1.thresholds and "cmq_varies_with_q" in p2.thresholds
    assert "periodic_forcing_pitch" not in p2.thresholds
    assert np.isfinite(p2.thresholds["cmq_varies_with_q"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"target": ("Cmq3",)}, "target Cmq3: choose from Cma0"),
        ({"noise": -1.0}, "noise = -1.0 must be a positive number"),
        ({"max_amplitude": np.radians(95.0)}, "max_amplitude = 95 deg"),
    ],
)
def test_bad_plans(kwargs, message):
    with pytest.raises(fitting.InputError) as info:
        fitting.plan(fitting.default_rig(), TABLE1, thresholds=False, **kwargs)
    assert message in str(info.value)


def test_bad_prior():
    with pytest.raises(fitting.InputError, match=r"prior: unknown coefficient\(s\) \['Cxx'\]"):
        fitting.plan(fitting.default_rig(), {"Cxx": 1.0})


def test_cli_plan(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG_TOML, encoding="utf-8")
    bad = tmp_path / "fit.json"
    bad.write_text(json.dumps({"converged": False}), encoding="utf-8")
    out = tmp_path / "plan.json"
    assert main(["plan", "--rig", str(rig), "--prior", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == (
        f"stabfit plan: error: {bad}: no 'coefficients' (a fit that converged writes them); "
        "use --prior table1 or another fit.json"
    )
    assert not out.exists()
    angles = tmp_path / "angles.csv"
    rows = "".join(f"{i * 0.004},0.1,0.1\n" for i in range(20))
    angles.write_text("t_s,alpha_rad,beta_rad\n" + rows, encoding="utf-8")
    assert main(["plan", "--rig", str(rig), "--noise-from", str(angles)]) == 2
    assert "no sigma_alpha/sigma_beta columns" in capsys.readouterr().err
    png = tmp_path / "sigma.png"
    argv = ["plan", "--rig", str(rig), "--film-seconds", "2", "--target", "Cnr2",
            "--out", str(out), "--plot", str(png)]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "recommended:" in text and "Cnr2: σ" in text
    d = json.loads(out.read_text(encoding="utf-8"))
    assert d["schema"] == "stabfit.plan/1" and d["target"] == ["Cnr2"]
    assert d["recommended"]["film_seconds"] == pytest.approx(2.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(argv) == 2  # no overwrite without --force
    assert "already exists" in capsys.readouterr().err


def _rig_file(tmp_path, name="rig.toml", **model):
    """RIG_TOML with [model] values replaced (Iy, Iz) or [units] polynomial_angle added."""
    text = RIG_TOML
    for key, value in model.items():
        if key == "polynomial_angle":
            text = text.replace("[units]\n", f'[units]\npolynomial_angle = "{value}"\n')
        else:
            text = "\n".join(f"{key} = {value!r}" if line.startswith(f"{key} =") else line
                             for line in text.splitlines()) + "\n"  # fmt: skip
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _fit_json(path, coefficients, rig=None):
    """A fit.json's coefficients block (and its rig block, unless None)."""
    data = {"coefficients": {k: {"value": v, "std": 1.0} for k, v in coefficients.items()}}
    if rig is not None:
        data["rig"] = rig
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def _one_line(capsys):
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_analysis_grid_matches_every_frame():
    """A film faster than the analysis grid is computed on it, the information scaled."""
    rig = fitting.default_rig()
    a = np.radians(35.0)
    schedule = Schedule("one", (Release(a, a, 3.0),))
    grid = fitting._plan.analysis_rate((rig,), TABLE1, a)
    assert grid == pytest.approx(32 * 9.0)  # the 9 Hz forcing of the thresholds is fastest
    every = fitting.predict(schedule, (rig,), TABLE1, NOISE, 5000.0, thresholds=True)
    coarse = fitting.predict(schedule, (rig,), TABLE1, NOISE, 5000.0, thresholds=True,
                             grid_rate=grid)  # fmt: skip
    # measured: 5.5e-4 in sigma, 9.6e-4 in the thresholds (the trapezoid rule at 288/s, its
    # error falling as the step squared: 2.2e-3 and 3.8e-3 at 144/s); twice that allowed
    for c in fitting.COEFFICIENT_NAMES:
        assert coarse.sigma[c] == pytest.approx(every.sigma[c], rel=1.1e-3), c
    for name, value in every.thresholds.items():
        assert coarse.thresholds[name] == pytest.approx(value, rel=2e-3), name


def test_fast_camera_is_planned_on_the_analysis_grid(monkeypatch):
    """10 million frames/s: no release is integrated frame by frame (it took > 10 min)."""
    lengths = []
    original = fitting._plan.record_from_arrays

    def counted(t, *args, **kwargs):
        lengths.append(len(t))
        if len(t) > 10_000:  # stop at once: frame by frame, a release has 7.5e6 to 3e7
            raise AssertionError(f"a release of {len(t)} samples")
        return original(t, *args, **kwargs)

    monkeypatch.setattr(fitting._plan, "record_from_arrays", counted)
    rig = fitting.default_rig()
    fast = fitting.plan(rig, TABLE1, frame_rate=1e7, film_seconds=3.0, thresholds=False)
    slow = fitting.plan(rig, TABLE1, frame_rate=250.0, film_seconds=3.0, thresholds=False)
    assert max(lengths) <= 3.0 * 32 * 9.0 + 1  # the 288/s analysis grid
    # sigma falls as 1/sqrt(frames), but the sum over 250 frames/s is itself not the
    # integral: it counts about half a frame more at each release's ends, where most of the
    # information of a short release is (measured 1.9 % at most, for 4 x 0.75 s)
    for p, q in zip(fast.predictions, slow.predictions, strict=True):
        for c in fitting.COEFFICIENT_NAMES:
            assert p.sigma[c] == pytest.approx(q.sigma[c] * np.sqrt(250.0 / 1e7), rel=0.025)


def test_cli_plan_refuses_a_film_over_its_cost_before_any_work(tmp_path, capsys, monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("integrated a candidate")

    monkeypatch.setattr(fitting._plan, "_covariance", no_work)
    rig = _rig_file(tmp_path)
    assert main(["plan", "--rig", str(rig), "--film-seconds", "1e9"]) == 2
    # 250 frames/s and the seed rig's 278 integration steps a second of film
    assert _one_line(capsys) == (
        "stabfit plan: error: a film of 1e+09 s: a candidate would cost 5.28e+11 samples and "
        "integration steps (528 a second of film), over the plan's limit 2e+05; plan at most "
        "379 s (film_seconds, --film-seconds)"
    )


def test_cli_prior_in_degrees_is_converted(tmp_path, capsys):
    """A fit.json with polynomial_angle = "deg" states its *2 coefficients per deg^2."""
    rad, deg = _rig_file(tmp_path), _rig_file(tmp_path, "deg.toml", polynomial_angle="deg")
    per_deg2 = {k: v * (np.pi / 180.0) ** 2 if k.endswith("2") else v for k, v in TABLE1.items()}
    prior = _fit_json(tmp_path / "fit_deg.json", per_deg2, {"polynomial_angle": "deg"})
    runs = {}
    for label, rig, spec in (("table1", rad, "table1"), ("deg prior", rad, prior),
                             ("deg rig", deg, "table1")):  # fmt: skip
        out = tmp_path / f"{label}.json"
        argv = ["plan", "--rig", str(rig), "--prior", str(spec), "--film-seconds", "2"]
        assert main([*argv, "--out", str(out)]) == 0, label
        runs[label] = json.loads(out.read_text(encoding="utf-8"))["reference"]
    capsys.readouterr()
    # the same physics in other units: equal to the rounding of the conversion (~1e-15);
    # before, the deg prior's Cma2 was read per rad^2 and its relative sigma was 3e3x
    for label in ("deg prior", "deg rig"):
        for c, value in runs["table1"]["relative_sigma"].items():
            assert runs[label]["relative_sigma"][c] == pytest.approx(value, rel=1e-9), (label, c)
    # a fit.json that does not say its unit is refused when a *2 coefficient needs it
    bare = _fit_json(tmp_path / "bare.json", TABLE1)
    assert main(["plan", "--rig", str(rad), "--prior", str(bare)]) == 2
    assert _one_line(capsys) == (
        f"stabfit plan: error: {bare}: no rig.polynomial_angle, the unit of δ in its *2 "
        "coefficients (a fit.json records it); add 'rad' or 'deg'"
    )


UNSTABLE = {"Cma0": 60.0, "Cma2": 0.0, "Cmq0": 1500.0, "Cmq2": 0.0, "Cnb0": -40.0, "Cnb2": 0.0,
            "Cnr0": 1500.0, "Cnr2": 0.0}  # fmt: skip


@pytest.mark.filterwarnings("error")  # no numpy warning either
@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("unstable", "prior: Cma0 = 60 gives no restoring moment in pitch at δ = 0° ({rig}: "
                     "stiffness +159 1/s²): a release would diverge, not oscillate; give a "
                     "prior of a stable model"),
        ("missing", "{prior}: no coefficients.Cma2, coefficients.Cnr0 (a fit.json has all of "
                    "Cma0, Cma2, Cmq0, Cmq2, Cnb0, Cnb2, Cnr0, Cnr2); use a complete fit.json "
                    "or --prior table1"),
        ("heavy", "{rig}: the pitch mode at the prior (0.0453 Hz) completes 0.14 of a cycle in "
                  "the 3 s film: too little motion to tell stiffness from damping; film at "
                  "least 22.1 s or check Iy = 1 slug·ft²"),
    ],
)  # fmt: skip
def test_cli_plan_refuses_a_prior_or_rig_without_usable_bounds(tmp_path, capsys, case, message):
    rig = _rig_file(tmp_path, Iy=1.0, Iz=1.0) if case == "heavy" else _rig_file(tmp_path)
    coefficients = {
        "unstable": UNSTABLE,
        "heavy": TABLE1,
        "missing": {k: v for k, v in TABLE1.items() if k not in ("Cma2", "Cnr0")},
    }
    prior = _fit_json(tmp_path / "prior.json", coefficients[case], {"polynomial_angle": "rad"})
    assert main(["plan", "--rig", str(rig), "--prior", str(prior)]) == 2
    assert _one_line(capsys) == "stabfit plan: error: " + message.format(rig=rig, prior=prior)


@pytest.mark.filterwarnings("error")
def test_bounds_singular_to_round_off_are_inf_not_nan():
    """0.14 of a cycle in 3 s: the information is singular to round-off (condition 2e17)."""
    model = {"reference_length": 1.0 / 12.0, "Iy": 1.0, "Iz": 1.0}
    rig = fitting.rig_from_dict({"flow": {"speed": 50.0, "density": 0.002377}, "model": model})
    a = np.radians(10.0)
    pair = (Release(a, None, 0.75), Release(None, a, 0.75))
    four = Schedule("4 x single-axis", pair + pair)
    p = fitting.predict(four, (rig,), TABLE1, NOISE, 250.0)
    assert all(v == np.inf for v in p.sigma.values())
    # negative damping: named, not "does not integrate"
    with pytest.raises(fitting.InputError, match=r"K1 = \+3\.31 1/s is negative pitch damping"):
        fitting.plan(fitting.default_rig(), TABLE1 | {"Cmq0": 1500.0}, thresholds=False)


def test_cli_plan_names_a_rig_faster_than_the_frames(tmp_path, capsys):
    """Iy = 5.1e-8: the pitch motion's fast rate, not the prior, is the cause."""
    rig = _rig_file(tmp_path, Iy=5.1e-8)
    assert main(["plan", "--rig", str(rig)]) == 2
    assert _one_line(capsys) == (
        f"stabfit plan: error: {rig}: the pitch motion at the prior is faster than the frames: "
        "rate 3.31e+04 1/s (5.26e+03 Hz) against the Nyquist frequency 125 Hz of 250 frames/s "
        "(Iy = 5.1e-08 slug·ft²); check Iy or film faster"
    )
