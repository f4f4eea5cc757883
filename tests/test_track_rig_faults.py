"""Rigs whose camera cannot see or measure their marks: refused in one line, before any frame.

Each case is the seed rig with one key wrong the way a user gets it wrong (a camera pose left
at the pivot or turned round, a mark radius typed in mm into a rig in ft), run through the
command line as a user would, on a short film that is never read.
"""

import re

import cv2
import numpy as np
import pytest

from stabfit.cli import main
from tracking import ArraySource, InputError, default_geometry, load_geometry, track


def _seed_rig_text():
    from synth._output import resolve_rig

    return resolve_rig(None).to_toml(header=("seed rig",))


def _with_tvec(text, tvec):
    out, n = re.subn(r"^tvec = \[[^\]]*\]", f"tvec = {tvec}", text, flags=re.M)
    assert n == 1
    return out


def _with_mark_radius(text, k, radius):
    """The rig text with the radius of its k-th mark (0: the first model mark) replaced."""
    lines = text.splitlines(keepends=True)
    at = [i for i, line in enumerate(lines) if line.startswith("radius = ")][k]
    lines[at] = f"radius = {radius!r} # [length]\n"
    return "".join(lines)


@pytest.fixture(scope="module")
def film(tmp_path_factory):
    """Two grainy frames of the seed camera's size: every refusal comes before a frame is read.

    (Grain, not a flat grey: a uniform frame is flagged unreadable and never reaches the
    mark search a wrong rig breaks.)
    """
    folder = tmp_path_factory.mktemp("rig_faults") / "film"
    folder.mkdir()
    rng = np.random.default_rng(11)
    for i in range(2):
        image = rng.normal(90.0, 4.0, (480, 640)).clip(0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"frame_{i:06d}.png"), image)
    return folder


# (rig variant, the words its one stderr line must hold besides the rig's path)
CASES = {
    # the camera at the pivot: the marks, 0.25 ft aft of it, are behind the camera
    "camera_at_pivot": (
        lambda t: _with_tvec(t, "[0.0, 0.0, 0.0]"),
        ["[camera] rvec, tvec", "'base_starboard'", "not in front of the camera"],
    ),
    # the camera 1.4 ft upstream of the model instead of downstream, looking the same way
    "camera_behind_model": (
        lambda t: _with_tvec(t, "[0.0, 0.0, -1.4]"),
        ["[camera] rvec, tvec", "not in front of the camera"],
    ),
    # 5 mm typed into a rig in ft: a mark of 5 ft images some 3500 px in radius
    "radius_in_mm": (
        lambda t: _with_mark_radius(t, 1, 5.0),
        ["marks.model entry 2: mark 'base_top' radius: 5 [length]", "rig's length unit"],
    ),
}


@pytest.mark.parametrize("command", ["track", "run"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_unseeable_rig_is_one_line_exit_2_nothing_written(film, tmp_path, capsys, command, case):
    make, words = CASES[case]
    rig = tmp_path / "rig.toml"
    rig.write_text(make(_seed_rig_text()), encoding="utf-8")
    out = tmp_path / ("angles.csv" if command == "track" else "run_out")
    argv = [command, str(film), "--rig", str(rig), "--out", str(out)]
    if command == "track":
        argv.append("--quiet")
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    line = lines[0]
    assert line.startswith(f"stabfit {command}: error: {rig}: "), line
    assert line.count("error:") == 1, line
    for word in words:
        assert word in line, line
    assert captured.out == ""
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.toml"]  # no temporary left


def test_the_seed_rig_and_its_disc_variant_are_accepted(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text(_seed_rig_text(), encoding="utf-8")
    assert load_geometry(rig) == default_geometry()
    # a rig through a 1.75x longer lens (synth's telephoto test rig) still passes
    tele = _seed_rig_text().replace(
        "[[800.0, 0.0, 322.4], [0.0, 800.0,", "[[1400.0, 0.0, 322.4], [0.0, 1400.0,"
    )
    rig.write_text(tele, encoding="utf-8")
    load_geometry(rig)


def _radius_for_image_radius(geometry, pixels):
    """Radius [length] of the first model mark imaging ``pixels`` px in radius at zero incidence."""
    cam = geometry.camera
    depth = cam.to_camera(geometry.mark_positions_T(0.0, 0.0)[0])[2]
    return float(pixels * depth / cam.focal_length)


@pytest.mark.parametrize(
    ("pixels", "refused"),
    # the spot fit reads the pixels within 1.6 R0 + 0.2 of a mark (docs/tracking.md) and
    # refuses a window crossing the frame's edge: 2 ceil(1.6 R0 + 0.2) + 1 px must fit in
    # the 480 px of the seed camera's height, so R0 = 145 px fits (467 px) and 155 px (499)
    # does not, whatever the pose
    [(145.0, False), (155.0, True)],
)
def test_the_largest_mark_is_the_one_whose_window_fits_the_frame(tmp_path, pixels, refused):
    geometry = default_geometry()
    radius = _radius_for_image_radius(geometry, pixels)
    rig = tmp_path / "rig.toml"
    rig.write_text(_with_mark_radius(_seed_rig_text(), 0, radius), encoding="utf-8")
    if refused:
        with pytest.raises(InputError, match=r"marks.model entry 1: mark 'base_starboard' radius"):
            load_geometry(rig)
    else:
        load_geometry(rig)


def test_track_refuses_a_geometry_object_before_reading_a_frame():
    # a geometry built in code (no file to name) is checked by track itself
    geometry = default_geometry()
    bad = geometry.replace(camera=geometry.camera.replace(tvec=[0.0, 0.0, 0.0]))
    rng = np.random.default_rng(12)
    grain = rng.normal(90.0, 4.0, (2, 480, 640)).clip(0, 255).astype(np.uint8)
    frames = ArraySource(grain, 250.0)
    with pytest.raises(InputError, match=r"^rig: \[camera\] rvec, tvec: marks.model entry 1"):
        track(frames, bad)


def test_a_camera_larger_than_any_sensor_is_refused_before_synth_renders(tmp_path, capsys):
    # width = 1e11 px (a typing error): synth failed allocating 698 TiB with a traceback
    text = re.sub(r"(?m)^width = .*$", "width = 100000000000", _seed_rig_text(), count=1)
    rig = tmp_path / "rig.toml"
    rig.write_text(text, encoding="utf-8")
    out = tmp_path / "film"
    assert main(["synth", "--rig", str(rig), "--duration", "0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "[camera] width: 100000000000 px is more than any camera's 65536 px" in err
    assert not out.exists()


def test_a_mark_imaging_under_a_quarter_pixel_is_refused(tmp_path):
    # a radius (or tvec, or focal length) in the wrong unit can also shrink the marks to
    # nothing: the tracking then ended "no frame could be tracked", naming no key
    rig = tmp_path / "rig.toml"
    rig.write_text(_with_mark_radius(_seed_rig_text(), 0, 1e-5), encoding="utf-8")
    with pytest.raises(InputError, match=r"below the 0\.25 px a mark must span to be found"):
        load_geometry(rig)


def test_a_film_mirrored_against_the_rig_is_refused(tmp_path):
    # a film saved without the mirror's flip, tracked with the rig's mirrored = true: the
    # model's mirror image matched most marks, every frame was partial and beta came out
    # with its sign reversed (-0.474 rad for +0.489) at a sigma of 3e-5 rad, exit 0
    from synth import scenario
    from synth._output import render

    out = tmp_path / "run"
    render(scenario("seed-table1-sim", duration=0.06), out, defects="default", seed=5)
    frames = sorted((out / "frames").glob("*.png"))
    flipped = tmp_path / "flipped"
    flipped.mkdir()
    for f in frames:
        cv2.imwrite(str(flipped / f.name), cv2.imread(str(f), cv2.IMREAD_UNCHANGED)[:, ::-1])
    rig = load_geometry(out / "rig.toml")
    assert rig.camera.mirrored
    with pytest.raises(InputError, match="the film is the mirror image of what the rig says: "
                       r"with \[camera\] mirrored = false every mark is found"):  # fmt: skip
        track(flipped, rig)
    # the film as the rig says it is: tracked as before
    result = track(out, rig)
    assert (result.quality == "ok").mean() > 0.9


def test_a_negative_film_is_said_to_be_one(tmp_path):
    # light marks recorded dark on light (a negative, or the rig's polarity the other way):
    # no mark was found and the run ended with the generic "no frame could be tracked"
    from synth import scenario
    from synth._output import render

    out = tmp_path / "run"
    render(scenario("seed-table1-sim", duration=0.06), out, defects="default", seed=5)
    negative = tmp_path / "negative"
    negative.mkdir()
    for f in sorted((out / "frames").glob("*.png")):
        cv2.imwrite(str(negative / f.name), 255 - cv2.imread(str(f), cv2.IMREAD_UNCHANGED))
    with pytest.raises(InputError, match="no mark is found as the rig draws them, but with "
                       "every mark's polarity the other way"):  # fmt: skip
        track(negative, load_geometry(out / "rig.toml"))
