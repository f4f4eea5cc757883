"""The one TOML writer and editor (stabfit_common): values read back exactly, bad ones refused."""

import math
import tomllib

import numpy as np
import pytest

from stabfit_common import replace_toml_tables, toml_document, toml_table, toml_value
from tracking import default_geometry, geometry_to_toml, load_geometry, rig_toml_with_geometry

AWKWARD_STRINGS = [
    'say "hi"',
    "C:\\frames\\run 1\\",
    "two\nlines\r\nand a tab\t",
    "ünïcödé α β — 風洞",
    "control \x01 \x1f \x7f",
    '\'single\' and """triple"""',
    "",
]


@pytest.mark.parametrize("text", AWKWARD_STRINGS)
def test_strings_read_back_to_the_same_characters(text):
    assert tomllib.loads(f"s = {toml_value(text)}\n")["s"] == text
    doc = toml_document([("t", toml_table({"s": text}, notes={"s": 'α — 風洞 "quoted"'}))])
    assert tomllib.loads(doc)["t"]["s"] == text


def test_floats_and_numpy_values_read_back_to_the_same_bits():
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.normal(0, 1, 50), 10.0 ** rng.uniform(-300, 300, 50)])
    values = np.concatenate([values, [0.0, -0.0, 5e-324, 1.7976931348623157e308, 1 / 3]])
    back = tomllib.loads(f"v = {toml_value(values)}\n")["v"]
    assert np.array_equal(np.array(back).view(np.int64), values.view(np.int64))  # every bit
    scalars = {"i": np.int64(7), "b": np.bool_(True), "f": np.float32(0.5), "m": np.eye(2)}
    doc = tomllib.loads(toml_document([("t", toml_table(scalars))]))["t"]
    assert doc == {"i": 7, "b": True, "f": 0.5, "m": [[1.0, 0.0], [0.0, 1.0]]}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, np.float64("nan")])
def test_non_finite_numbers_are_refused_naming_the_key(bad):
    with pytest.raises(ValueError, match=r"^x: cannot write the non-finite number"):
        toml_value(bad, key="x")
    with pytest.raises(ValueError, match=r"^pivot\[1\]: cannot write the non-finite number"):
        toml_table({"order": "yaw-pitch", "pivot": [0.0, bad, 0.0]})
    with pytest.raises(ValueError, match=r"^m\[1\]\[0\]: cannot write"):
        toml_value([[1.0], [bad]], key="m")


def test_unsupported_types_are_refused():
    with pytest.raises(TypeError, match="x: cannot write dict to TOML"):
        toml_value({"a": 1}, key="x")
    with pytest.raises(TypeError, match="x: cannot write NoneType"):
        toml_value(None, key="x")


def test_arrays_of_tables_and_sub_tables_nest_under_their_dotted_names():
    text = toml_document(
        [
            ("camera", toml_table({"width": 640}, note="a note")),
            ("camera.calibration", toml_table({"rms_px": 0.25})),
            ("camera.calibration.images", [toml_table({"file": f"{i}.png"}) for i in range(3)]),
            ("marks.model", [toml_table({"name": "a"}), toml_table({"name": "b"})]),
        ],
        header=["first line", "second line"],
    )
    assert text.startswith("# first line\n# second line\n")
    assert tomllib.loads(text) == {
        "camera": {
            "width": 640,
            "calibration": {"rms_px": 0.25, "images": [{"file": f"{i}.png"} for i in range(3)]},
        },
        "marks": {"model": [{"name": "a"}, {"name": "b"}]},
    }


USER_RIG = """\
# my tunnel, my notes
[flow]   # measured on the day
speed = 50.0  # pitot, not the dial
density = 0.002377

[camera]
# an old camera comment that goes with the old camera
width = 320
height = 240

[extra]
name = "quote \\" and backslash \\\\"  # keep me

[camera.calibration]
rms_px = 0.3

[[marks.model]]
name = "old"
"""


def test_the_editor_keeps_the_users_comments_and_replaces_only_the_named_tables():
    new = toml_document([("camera", toml_table({"width": 640, "height": 480}))])
    out = replace_toml_tables(USER_RIG, ("camera", "marks"), new, note=["recalibrated"])
    for kept in ("# my tunnel, my notes", "# measured on the day", "# pitot, not the dial"):
        assert kept in out
    assert "# keep me" in out and "# recalibrated\n" in out
    assert "old camera comment" not in out and "rms_px" not in out and '"old"' not in out
    data = tomllib.loads(out)
    original = tomllib.loads(USER_RIG)
    assert data["flow"] == original["flow"] and data["extra"] == original["extra"]
    assert data["camera"] == {"width": 640, "height": 480} and "marks" not in data


def test_a_rig_rewritten_twice_keeps_one_geometry_and_reads_back_exactly():
    g = default_geometry().replace(zero_alpha=0.0123456789012345, pivot=[1e-3, -2e-4, 1 / 3])
    text = USER_RIG.replace("[[marks.model]]", "[shape]  # synth only\nbase_x = -0.25\n[[x]]")
    once = rig_toml_with_geometry(text, default_geometry(), note=("first",))
    twice = rig_toml_with_geometry(once, g, note=("second",))
    assert twice.count("---- geometry") == 1 and twice.count("[camera]") == 1
    assert "# measured on the day" in twice and "# synth only" in twice
    assert load_geometry(tomllib.loads(twice)) == g
    assert tomllib.loads(twice)["shape"] == {"base_x": -0.25}
    assert tomllib.loads(twice)["x"] == [{"name": "old"}]  # a table of the user's, kept
    geometry_tables = tomllib.loads(geometry_to_toml(g))
    assert {k: tomllib.loads(twice)[k] for k in geometry_tables} == geometry_tables
