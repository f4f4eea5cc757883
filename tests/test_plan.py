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
