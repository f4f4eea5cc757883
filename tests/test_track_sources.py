"""Tracking from camera files and video: the same footage through .mraw, .cine and MJPG AVI."""

import cv2
import numpy as np
import pytest
from test_sources import write_cine, write_mraw
from test_track_synth import truth_of

from synth import scenario
from synth._output import render
from tracking._geometry import load_geometry
from tracking._sources import open_source
from tracking._track import track


@pytest.fixture(scope="module")
def footage16(tmp_path_factory):
    out = tmp_path_factory.mktemp("src") / "run"
    render(scenario("seed-table1-sim", duration=0.16), out, defects="default", seed=4, bit_depth=16)
    with open_source(out) as src:
        images = np.stack([src.read(i).image for i in range(src.n_frames)])
    return out, images


def rms_deg(result, folder):
    """RMS error [deg], truth matched by position in the film (camera files renumber).

    Position i in the film is the folder's i-th file, whose number is its camera slot.
    """
    truth = truth_of(folder)
    with open_source(folder) as src:
        slots = np.asarray(src.frame_numbers)
    ref = np.array([truth.get(int(slots[i]), (np.nan, np.nan)) for i in result.index])
    ea, eb = result.alpha - ref[:, 0], result.beta - ref[:, 1]
    ok = result.tracked & np.isfinite(ea)
    return np.degrees(np.sqrt([np.mean(ea[ok] ** 2), np.mean(eb[ok] ** 2)]))


def test_mraw_12bit(footage16, tmp_path):
    folder, images = footage16
    write_mraw(tmp_path / "rec", images >> 4, color_bit=12, rate=500, step=2)
    result = track(tmp_path / "rec.mraw", load_geometry(folder / "rig.toml"))
    assert result.tracked.all()
    # 12 bits: quantisation is negligible against the grain; the grain-limited error is
    # ~0.0013 deg (measured), allow 4x
    assert np.all(rms_deg(result, folder) < 0.005)
    # the header's timing wins: 500 frames/s with save step 2 -> 4 ms a stored frame
    assert result.t_s[1] - result.t_s[0] == pytest.approx(0.004)


def test_cine_16bit(footage16, tmp_path):
    folder, images = footage16
    write_cine(tmp_path / "rec.cine", images, bits=16, packed=False, first_no=0, rate=250)
    result = track(tmp_path / "rec.cine", load_geometry(folder / "rig.toml"))
    assert result.tracked.all()
    assert np.all(rms_deg(result, folder) < 0.005)  # as for the .mraw


def test_mjpg_video(footage16, tmp_path):
    folder, images = footage16
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*"MJPG"), 250.0, (640, 480), isColor=False
    )
    assert writer.isOpened()
    for im in images:
        writer.write((im >> 8).astype(np.uint8))
    writer.release()
    result = track(path, load_geometry(folder / "rig.toml"), frame_rate=250.0)
    assert result.tracked.mean() >= 0.95
    # JPEG blocks distort the spots: ~0.0017 deg measured; allow 0.01 (half the limit)
    assert np.all(rms_deg(result, folder) < 0.01)


def test_the_summary_names_where_the_rate_came_from(footage16):
    # a path or frames in memory, timed by the rig or by the argument: the summary (the
    # header of angles.csv) says which (without frame_rate it said "frame_rate argument")
    folder, images = footage16
    geometry = load_geometry(folder / "rig.toml")
    few = images[:12]
    for source in (folder, few):
        by_rig = track(source, geometry, stop=12).source
        assert by_rig.endswith("frames/s from the rig's [camera] frame_rate"), by_rig
        given = track(source, geometry, frame_rate=500.0, stop=12).source
        assert given.endswith("500 frames/s from the frame_rate argument"), given


def test_12bit_data_unshifted_in_16bit_png(footage16, tmp_path):
    # 10- to 14-bit cameras store their levels unshifted in 16-bit files: read at a full scale
    # of 65535, the 12-bit film sat at 6 % of it, under the acquisition threshold's floor
    # (3 % of full scale), and no frame was tracked
    folder, images = footage16
    with open_source(folder) as src:
        assert src.bit_depth == 16  # the full-range film keeps its depth (peak > 2^14 - 1)
        names = [p.name for p in src.files]
    film = tmp_path / "cam12"
    film.mkdir()
    for name, im in zip(names, images, strict=True):
        assert cv2.imwrite(str(film / name), im >> 4)
    geometry = load_geometry(folder / "rig.toml")
    result = track(film, geometry)
    assert "12-bit (levels up to" in result.source
    assert result.tracked.all()
    # as the .mraw of the same 12-bit levels: grain-limited ~0.0013 deg, allow 4x
    assert np.all(rms_deg(result, folder) < 0.005)
