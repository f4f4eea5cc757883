import numpy as np
import pytest

import fitting
from fitting import InputError

GOOD = """
[units]
system = "imperial"
polynomial_angle = "rad"
[flow]
speed = 50.0
density = 0.002377
[model]
reference_length = 0.083333
Iy = 5.1e-4
Iz = 4.5e-4
[camera]
width = 640
"""


def write(tmp_path, text):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def test_seed_rig_matches_design(tmp_path):
    rig = fitting.load_rig(write(tmp_path, GOOD))
    # DESIGN.md: Q ~ 2.971 lbf/ft^2 from rho u^2 / 2
    assert rig.dynamic_pressure == pytest.approx(2.971, abs=5e-4)
    assert rig.reference_area == pytest.approx(np.pi * 0.083333**2 / 4)
    default = fitting.default_rig()
    assert default.dynamic_pressure == pytest.approx(rig.dynamic_pressure)


def test_seed_rig_modal_frequencies():
    # DESIGN.md: pitch ~ 2.0 Hz and yaw ~ 1.7 Hz with Table 1's inputs
    K = fitting.coefficients_to_K({"Cma0": -60, "Cnb0": 40}, fitting.default_rig())
    assert np.sqrt(-K["K3"]) / (2 * np.pi) == pytest.approx(2.0, abs=0.05)
    assert np.sqrt(-K["K8"]) / (2 * np.pi) == pytest.approx(1.75, abs=0.05)


def test_k_to_c_round_trip_with_covariance():
    rig = fitting.default_rig()
    C = {"Cma0": -60, "Cma2": 0.1, "Cmq0": -1500, "Cmq2": -2.5, "Cnb0": 40, "Cnb2": 0.05,
         "Cnr0": -1500, "Cnr2": 7}  # fmt: skip
    K = fitting.coefficients_to_K(C, rig, trims=(0.1, -0.2))
    assert K["K5"] == 0.1 and K["K10"] == -0.2
    assert K["K8"] < 0  # the yaw equation carries -Cnb
    cov = np.diag(np.arange(1.0, 11.0) ** 2) * 1e-6
    back, ccov = fitting.K_to_coefficients(K, rig, cov)
    for name, value in C.items():
        assert back[name] == pytest.approx(value, rel=1e-12)
    # sigma scales with 1/|factor|: Cma0 = K3 / (Q S d / Iy)
    factor = rig.dynamic_pressure * rig.reference_area * rig.reference_length / rig.Iy
    i = fitting.COEFFICIENT_NAMES.index("Cma0")
    assert np.sqrt(ccov[i, i]) == pytest.approx(3e-3 / factor, rel=1e-12)


def test_polynomial_angle_in_degrees(tmp_path):
    rig_deg = fitting.load_rig(write(tmp_path, GOOD.replace('"rad"', '"deg"')))
    rig_rad = fitting.default_rig()
    K_rad = fitting.coefficients_to_K({"Cma2": 0.1}, rig_rad)
    # the same physical K4 is a coefficient (pi/180)^2 times smaller per deg^2
    K_deg = fitting.coefficients_to_K({"Cma2": 0.1 * (np.pi / 180) ** 2}, rig_deg)
    assert K_deg["K4"] == pytest.approx(K_rad["K4"], rel=1e-4)


def test_si_and_dynamic_pressure_override(tmp_path):
    text = GOOD.replace('"imperial"', '"si"').replace(
        "density = 0.002377", "dynamic_pressure = 100.0"
    )
    rig = fitting.load_rig(write(tmp_path, text))
    assert rig.system == "si" and rig.dynamic_pressure == 100.0
    assert rig.units["torque"] == "N·m"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GOOD.replace("Iy = 5.1e-4\n", ""), "missing key 'Iy' in [model]"),
        (GOOD.replace("Iy = 5.1e-4", "Iy = -5.1e-4"), "[model] Iy = -0.00051 must be positive"),
        (GOOD.replace("Iy = 5.1e-4", "Iy = 0"), "[model] Iy = 0 must be positive"),
        (GOOD.replace("Iy = 5.1e-4", 'Iy = "big"'), "[model] Iy = 'big' is not a number"),
        (GOOD.replace("Iy = 5.1e-4", "Iyy = 5.1e-4"), "unknown key 'Iyy' in [model]"),
        (GOOD.replace("speed = 50.0\n", ""), "missing key 'speed' in [flow]"),
        (GOOD.replace("density = 0.002377", ""), "[flow] needs 'density' or 'dynamic_pressure'"),
        (GOOD.replace('"imperial"', '"metric"'), "system = 'metric'; use 'imperial' or 'si'"),
        (GOOD.replace('"rad"', '"grad"'), "polynomial_angle = 'grad'"),
        ("[flow\nspeed = 1", "not valid TOML"),
    ],
)
def test_bad_rig(tmp_path, text, message):
    with pytest.raises(InputError) as err:
        fitting.load_rig(write(tmp_path, text))
    assert message in str(err.value)
    assert str(tmp_path / "rig.toml") in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_rig_file(tmp_path):
    with pytest.raises(InputError, match="rig file not found"):
        fitting.load_rig(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"Iy": 5.1e14}, r"^Rig: Iy = 510000000000000\.0 slug·ft\^2 is outside 1e-12 to 1e\+12"),
        ({"dynamic_pressure": 3e-300}, r"^Rig: dynamic_pressure = 3e-300 lbf/ft\^2 is outside"),
        ({"reference_length": -0.08}, r"^Rig: reference_length = -0\.08 must be positive"),
        ({"speed": float("nan")}, r"^Rig: speed = nan is not a finite number"),
        ({"Iz": "4.5e-4"}, r"^Rig: Iz = '4\.5e-4' is not a number"),
        ({"system": "metric"}, r"^Rig: system = 'metric'; use 'imperial' or 'si'"),
        ({"polynomial_angle": "grad"}, r"^Rig: polynomial_angle = 'grad'; use 'rad' or 'deg'"),
    ],
)
def test_a_rig_built_in_python_is_checked_like_a_rig_file(change, message):
    # Rig(...) made in a script, not read from rig.toml: the same refusals (it was accepted,
    # and a fit on it gave coefficients off by the unit's factor)
    import dataclasses

    rig = fitting.default_rig()
    values = {f.name: getattr(rig, f.name) for f in dataclasses.fields(rig)}
    with pytest.raises(fitting.InputError, match=message):
        type(rig)(**(values | change))
