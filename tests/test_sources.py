"""Frame sources: real camera files, synthetic folders / videos / raw files, faults, bad input."""

import re
import struct
import tracemalloc

import cv2
import numpy as np
import pytest
import tifffile

from conftest import TEST_DATA
from tracking._errors import InputError
from tracking._sources import open_source
from tracking._src_phantom import pack_p10, unpack_p10
from tracking._src_photron import pack_12bit, unpack_12bit

DATA = TEST_DATA
BALL = DATA / "photron" / "ball_12bit.cihx"
BEAM = DATA / "photron" / "data_showcase.cih"
CINE = DATA / "phantom" / "data_small_cine.cine"


def needs(path):
    return pytest.mark.skipif(
        not path.is_file(),
        reason=f"real test file {path} absent: set STABFIT_TEST_DATA to its folder (README.md)",
    )


def stripe_edges(profile):
    """Sub-pixel positions [px] where a 1-D profile crosses its mid level (linear interp)."""
    lo, hi = np.percentile(profile, [5, 95])
    d = profile - (lo + hi) / 2
    i = np.nonzero(d[:-1] * d[1:] < 0)[0]
    return i + d[i] / (d[i] - d[i + 1])


def packing_phase_steps(image, period):
    """Mean |step| between horizontal neighbours at each position within a packing group.

    Packed pixels come in groups (2 per 3 bytes for 12-bit, 4 per 5 bytes for P10). Decoded
    right, the image does not know where the groups start, so all phases have the same mean
    step; pixels swapped or bits misplaced within a group make one phase stand out (a swap
    doubles the step across group boundaries on the real files).
    """
    d = np.abs(np.diff(image.astype(float), axis=1))
    return np.array([d[:, k::period].mean() for k in range(period)])


# ---- real files ----------------------------------------------------------------------------


@needs(BALL)
def test_photron_ball_header_and_constant_speed():
    with open_source(BALL) as src:
        assert (src.kind, src.n_frames, src.width, src.height) == ("mraw", 15, 384, 384)
        assert (src.bit_depth, src.dtype, src.frame_rate) == (12, np.uint16, 30000.0)
        # .cihx: startFrame 52, skipFrame 1, recordRate 30000
        np.testing.assert_array_equal(src.frame_numbers, np.arange(52, 67))
        np.testing.assert_allclose(src.times, np.arange(52, 67) / 30000.0, rtol=1e-12)
        frames = list(src)
    assert all(f.ok for f in frames)
    # The over-exposed background sits exactly at the 12-bit ceiling: the unpacking puts the
    # nibbles in the right places (a nibble swap or 16-bit read would not give 4095 maxima).
    assert max(int(f.image.max()) for f in frames) == 4095
    phases = packing_phase_steps(frames[0].image, 2)
    assert phases.max() < 1.15 * phases.min()  # measured 37.3 vs 37.9 codes
    centroids = []
    for f in frames:
        dark = f.image[:300] < 1500  # the ball; rows >= 300 hold the static surface
        rows, cols = np.nonzero(dark)
        centroids.append((cols.mean(), rows.mean()))
    x, y = np.array(centroids).T
    t = np.arange(15)
    vy, y0 = np.polyfit(t, y, 1)
    # Measured: 2.65 px/frame down, straight-line residuals <= 0.05 px. A frame out of order
    # would leave a residual of >= 2.6 px; 0.2 px is 4x the measured centroid scatter.
    assert 2.0 < vy < 3.5
    assert np.abs(y - (y0 + vy * t)).max() < 0.2
    assert np.abs(np.diff(x)).max() < 0.2  # falls straight down


@needs(BEAM)
def test_photron_showcase_header_and_edges():
    with open_source(BEAM) as src:
        assert (src.n_frames, src.width, src.height, src.bit_depth) == (75, 640, 40, 8)
        assert src.dtype == np.uint8
        # .cih: 15000 fps, save step 100 -> 150 stored frames/s, dt = 6.667 ms
        assert src.frame_rate == pytest.approx(150.0)
        np.testing.assert_array_equal(src.frame_numbers, 100 * np.arange(75))
        np.testing.assert_allclose(np.diff(src.times), 100 / 15000.0, rtol=1e-12)
        images = np.array([f.image for f in src], dtype=float)
    edges = np.array([stripe_edges(im[:, 100:500].mean(axis=1)) for im in images])
    assert edges.shape == (75, 4)  # two bright bars, four sharp edges, in every frame
    motion = edges - edges.mean(axis=0)
    # The beam vibrates as one body: all four edges move together (measured r >= 0.93).
    corr = np.corrcoef(motion.T)
    assert corr.min() > 0.8
    common = motion.mean(axis=1)
    # Sub-pixel oscillation (measured peak-to-peak 0.65 px, steps <= 0.38 px) ...
    assert 0.1 < np.ptp(common) < 1.0
    assert np.abs(np.diff(motion, axis=0)).max() < 0.6
    # ... decaying after the excitation: frames out of order would not decay.
    assert np.std(common[:15]) > 3 * np.std(common[-15:])
    late = common[20:] - common[20:].mean()
    assert (late[1:] * late[:-1]).sum() / (late * late).sum() > 0.3  # smooth, not shuffled


@needs(CINE)
def test_phantom_cine_header_range_and_smoothness():
    with open_source(CINE) as src:
        assert (src.kind, src.n_frames, src.width, src.height) == ("cine", 235, 256, 32)
        assert (src.bit_depth, src.dtype) == (10, np.uint16)
        assert src.frame_rate == 100.0
        np.testing.assert_array_equal(src.frame_numbers, np.arange(235))
        assert src.header["biCompression"] == 256  # P10 packed
        frames = list(src)
    # The sample's last image is empty (every pixel 1012, and its time stamp is garbage):
    # flagged, naming the file, not passed on as a picture.
    assert [f.index for f in frames if not f.ok] == [234]
    assert frames[234].error == (
        "data_small_cine.cine frame 234 (number 234): every pixel is 1012; the camera recorded"
        " no picture"
    )
    images = np.array([f.image for f in frames[:234]], dtype=float)
    # 10-bit codes: beyond 8 bits, within 10.
    assert 255 < images.max() <= 1023
    phases = packing_phase_steps(images[0], 4)
    assert phases.max() < 1.15 * phases.min()  # measured 13.4 .. 13.9 codes
    steps = np.abs(np.diff(images, axis=0)).mean(axis=(1, 2))
    # Frame-to-frame change is noise-sized (measured 8.2 +- 0.24 codes against a 470-code
    # stripe contrast) and the same for every pair: a misplaced or misunpacked frame would
    # spike it to hundreds.
    assert steps.max() < 20
    assert steps.max() < 1.5 * np.median(steps)
    edges = [stripe_edges(im[:, :100].mean(axis=1)) for im in images]
    assert {len(e) for e in edges} == {8}  # eight stripe edges in every frame
    assert np.std(np.array(edges), axis=0).max() < 0.1  # they stay put to 0.1 px


@needs(CINE)
def test_cine_streams_with_bounded_memory():
    tracemalloc.start()
    try:
        with open_source(CINE) as src:
            for frame in src:
                assert frame.index >= 0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # The film is 2.4 MB on disk and 3.85 MB decoded; one frame is 16 KB. Reading it all must
    # not hold more than a few frames at once.
    assert peak < 600_000


@needs(CINE)
def test_truncated_cine_flags_missing_frames(tmp_path):
    cut = tmp_path / "cut.cine"
    data = CINE.read_bytes()
    cut.write_bytes(data[: len(data) - 3 * 10248 - 100])  # images are 10248 bytes apart
    with open_source(cut) as src:
        assert src.n_frames == 235
        flagged = [f for f in src if not f.ok]
    assert [f.index for f in flagged] == [231, 232, 233, 234]
    assert flagged[0].error == (
        "cut.cine frame 231 (number 231): the file ends 10140 bytes into this image of 10240"
        " bytes (truncated cine)"
    )
    assert "lies outside" in flagged[-1].error


# ---- synthetic camera files ------------------------------------------------------------------


def write_cine(path, images, *, bits, packed, first_no=-3, rate=2000, real_bpp=None):
    """Minimal Phantom cine: header, bitmap header, SETUP (FrameRate, RealBPP), offsets."""
    n, h, w = images.shape
    if packed:
        blobs = [pack_p10(im) for im in images]
        bit_count, compression = 16, 256
    else:
        bit_count, compression = bits, 0
        dtype = "<u2" if bits == 16 else np.uint8
        blobs = [np.ascontiguousarray(im[::-1]).astype(dtype).tobytes() for im in images]
    setup = bytearray(1000)
    struct.pack_into("<H", setup, 142, len(setup))
    struct.pack_into("<I", setup, 768, rate)
    struct.pack_into("<I", setup, 896, real_bpp or bits)
    off_setup, off_offsets = 84, 84 + len(setup)
    first_image = off_offsets + 8 * n
    annotation = struct.pack("<I", 8) + struct.pack("<I", len(blobs[0]))
    offsets = [first_image + k * (len(annotation) + len(blobs[0])) for k in range(n)]
    head = (
        struct.pack(
            "<2sHHHiIiIIII", b"CI", 44, 0, 1, first_no, n, first_no, n, 44, off_setup, off_offsets
        )
        + b"\0" * 8
    )
    bitmap = struct.pack(
        "<IiiHHIIiiII", 40, w, h, 1, bit_count, compression, len(blobs[0]), 0, 0, 0, 0
    )
    with open(path, "wb") as f:
        f.write(head[:44] + bitmap + bytes(setup) + np.asarray(offsets, "<i8").tobytes())
        for blob in blobs:
            f.write(annotation + blob)


@pytest.mark.parametrize("bits, packed", [(10, True), (8, False), (16, False)])
def test_synthetic_cine_round_trip(tmp_path, bits, packed):
    rng = np.random.default_rng(11)
    top = (1 << min(bits, 12)) - 1
    images = rng.integers(0, top + 1, size=(5, 6, 8)).astype(np.uint16 if bits > 8 else np.uint8)
    images[:, 0, :] = 0  # a dark top row: unpacked cines are stored bottom-up and get flipped
    write_cine(
        tmp_path / "s.cine", images, bits=bits, packed=packed, real_bpp=12 if bits == 16 else None
    )
    with open_source(tmp_path / "s.cine") as src:
        assert (src.n_frames, src.width, src.height) == (5, 8, 6)
        assert src.bit_depth == (12 if bits == 16 else bits)
        np.testing.assert_array_equal(src.frame_numbers, np.arange(-3, 2))
        np.testing.assert_allclose(src.times, np.arange(-3, 2) / 2000)  # 0 = trigger
        for k in (4, 0, -2):  # random access in any order
            np.testing.assert_array_equal(src.read(k).image, images[k])


def test_p10_and_12bit_packing_round_trip():
    rng = np.random.default_rng(5)
    ten = rng.integers(0, 1024, size=(4, 12)).astype(np.uint16)
    np.testing.assert_array_equal(unpack_p10(pack_p10(ten), 4, 12), ten)
    twelve = rng.integers(0, 4096, size=(3, 10)).astype(np.uint16)
    np.testing.assert_array_equal(unpack_12bit(pack_12bit(twelve), 3, 10), twelve)
    # Bit order pinned on a known word: pixels 0xABC, 0x123 -> bytes AB C1 23.
    assert pack_12bit(np.array([[0xABC, 0x123]])) == bytes([0xAB, 0xC1, 0x23])
    assert pack_p10(np.array([[0x3FF, 0, 0x155, 1]])) == bytes([0xFF, 0xC0, 0x05, 0x54, 0x01])


def write_mraw(stem, images, *, color_bit, effective=12, side="Lower", rate=5000, step=2):
    stem.with_suffix(".cih").write_text(
        "#Camera Information Header\n"
        f"Record Rate(fps) : {rate}\nTotal Frame : {len(images)}\nStart Frame : 10\n"
        f"Save Step : {step}\nImage Width : {images.shape[2]}\n"
        f"Image Height : {images.shape[1]}\nColor Type : Mono\nColor Bit : {color_bit}\n"
        f"File Format : MRaw\nEffectiveBit Depth : {effective}\nEffectiveBit Side : {side}\n\n"
        "#Other section\nNot Use : \nEND\n"
    )
    with open(stem.with_suffix(".mraw"), "wb") as f:
        for im in images:
            if color_bit == 12:
                f.write(pack_12bit(im))
            elif color_bit == 16:
                shifted = im.astype(np.uint16) << (16 - effective if side == "Higher" else 0)
                f.write(shifted.astype("<u2").tobytes())
            else:
                f.write(im.astype(np.uint8).tobytes())


@pytest.mark.parametrize(
    "color_bit, side, depth",
    [(8, "Higher", 8), (12, "Lower", 12), (16, "Higher", 12), (16, "Lower", 12)],
)
def test_synthetic_mraw_round_trip(tmp_path, color_bit, side, depth):
    rng = np.random.default_rng(3)
    images = rng.integers(0, 1 << depth, size=(4, 6, 10)).astype(np.uint16)
    write_mraw(tmp_path / "rec", images, color_bit=color_bit, side=side)
    for opened in ("rec.mraw", "rec.cih"):  # either file of the pair opens the recording
        with open_source(tmp_path / opened) as src:
            assert (src.n_frames, src.width, src.height, src.bit_depth) == (4, 10, 6, depth)
            assert src.frame_rate == 2500.0  # 5000 fps, save step 2
            np.testing.assert_array_equal(src.frame_numbers, [10, 12, 14, 16])
            np.testing.assert_allclose(src.times, np.array([10, 12, 14, 16]) / 5000)
            got = np.array([f.image for f in src])
        np.testing.assert_array_equal(got, images)


def test_truncated_mraw_flags_the_missing_frames(tmp_path):
    rng = np.random.default_rng(4)
    images = rng.integers(0, 4096, size=(5, 6, 10)).astype(np.uint16)
    write_mraw(tmp_path / "rec", images, color_bit=12)
    mraw = tmp_path / "rec.mraw"
    mraw.write_bytes(mraw.read_bytes()[: 3 * 90 + 40])  # 90 bytes a frame; 3 whole frames
    with open_source(mraw) as src:
        frames = list(src)
    assert [f.ok for f in frames] == [True, True, True, False, False]
    np.testing.assert_array_equal(frames[2].image, images[2])
    assert frames[3].error == (
        "rec.mraw frame 3 (number 16): the file ends 40 bytes into this frame of 90 bytes"
        " (truncated recording)"
    )


# ---- folders ---------------------------------------------------------------------------------


def ramp_image(number, h=24, w=32, top=255):
    """A frame that says which frame it is: a bright column at x = number."""
    im = np.full((h, w), top // 5, dtype=np.uint16 if top > 255 else np.uint8)
    im[:, number % w] = top
    im[number % h, :] = top // 2
    return im


def test_folder_natural_sort_numbers_and_times(tmp_path):
    for n in (10, 2, 1, 33):
        cv2.imwrite(str(tmp_path / f"frame{n}.png"), ramp_image(n))
    (tmp_path / "notes.txt").write_text("not a frame, ignored")
    (tmp_path / "._frame1.png").write_bytes(b"\0\5\26\7")  # macOS resource fork, ignored
    with open_source(tmp_path, frame_rate=250.0) as src:
        assert [p.name for p in src.files] == [
            "frame1.png",
            "frame2.png",
            "frame10.png",
            "frame33.png",
        ]
        np.testing.assert_array_equal(src.frame_numbers, [1, 2, 10, 33])
        np.testing.assert_allclose(src.times, np.array([1, 2, 10, 33]) / 250.0)  # gaps kept
        assert (src.width, src.height, src.bit_depth, src.dtype) == (32, 24, 8, np.uint8)
        for f in src:
            np.testing.assert_array_equal(f.image, ramp_image(f.number))


def test_folder_numbers_from_the_varying_digit_run(tmp_path):
    for n in (12, 3, 100):
        cv2.imwrite(str(tmp_path / f"run7_img_{n:04d}_8bit.png"), ramp_image(n))
    with open_source(tmp_path, frame_rate=1000) as src:
        np.testing.assert_array_equal(src.frame_numbers, [3, 12, 100])
        assert [f.image[0, f.number % 32] for f in src] == [255, 255, 255]


@pytest.mark.parametrize(
    "names, numbers",
    [
        # a sign: the names differ by it, or it doubles a separator
        (["run_0000", "run_+0001", "run_+0002"], [0, 1, 2]),
        (["Cine1_+00000", "Cine1_+00001", "Cine1_+00002"], [0, 1, 2]),
        (["-12", "-11", "-10"], [-12, -11, -10]),
        # a separator: in every name, after a letter or digit
        (["frame-0012", "frame-0013", "frame-0100"], [12, 13, 100]),
        (["take-3_0012", "take-3_0013", "take-3_0014"], [12, 13, 14]),  # before another run
        (["a-b-1", "a-b-2", "a-b-3"], [1, 2, 3]),
    ],
)
def test_folder_sign_or_separator_before_the_number(tmp_path, names, numbers):
    for k, name in enumerate(names):
        cv2.imwrite(str(tmp_path / f"{name}.png"), ramp_image(k))
    if min(numbers) < 0:  # read as signed, then refused (angles.csv has no negative frames)
        with pytest.raises(InputError, match="signed frame numbers"):
            open_source(tmp_path, frame_rate=10)
        return
    with open_source(tmp_path, frame_rate=10) as src:
        np.testing.assert_array_equal(src.frame_numbers, numbers)
        assert [p.stem for p in src.files] == names


def test_folder_12bit_data_in_16bit_files_set_the_full_scale(tmp_path):
    # 10-, 12- and 14-bit cameras store unshifted levels in 16-bit files; the tracker's
    # thresholds are fractions of full_scale, which must be the data's range
    for top, bits in ((1023, 10), (1000, 10), (4095, 12), (4096, 14), (16383, 14), (16384, 16)):
        folder = tmp_path / str(top)
        folder.mkdir()
        for n in range(3):
            cv2.imwrite(str(folder / f"f_{n}.png"), ramp_image(n, top=top))
        with open_source(folder, frame_rate=10) as src:
            assert (src.bit_depth, src.full_scale, src.dtype) == (bits, 2**bits - 1, np.uint16)
            assert src.header["file_bit_depth"] == 16
            if bits < 16:
                assert f"{bits}-bit (levels up to {top} in 16-bit PNG files)" in src.summary()
            else:
                assert ", 16-bit, " in src.summary()
            np.testing.assert_array_equal(src.read(1).image, ramp_image(1, top=top))  # kept


def test_folder_level_above_the_sampled_range_warns_once(tmp_path, caplog):
    # 40 frames, 16 sampled (0, 3, 5, 8, ...): frame 1 is not, and exceeds 12 bits
    for n in range(40):
        cv2.imwrite(
            str(tmp_path / f"f_{n:02d}.png"), ramp_image(n, top=5000 if n in (1, 2) else 4095)
        )
    with open_source(tmp_path, frame_rate=10) as src:
        assert src.bit_depth == 12
        with caplog.at_level("WARNING", logger="tracking.sources"):
            frames = list(src)
    assert all(f.ok for f in frames)  # tracked as they are
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 1 and "levels up to 5000, above the 12-bit range (0..4095)" in warned[0]


def test_folder_without_numbers_uses_natural_order(tmp_path):
    for k, name in enumerate(["b.png", "a.png", "c.png"]):
        cv2.imwrite(str(tmp_path / name), ramp_image(k))
    with open_source(tmp_path, frame_rate=10) as src:
        assert [p.name for p in src.files] == ["a.png", "b.png", "c.png"]
        np.testing.assert_array_equal(src.frame_numbers, [0, 1, 2])


def _write_tifffile(path, im):
    tifffile.imwrite(path, im)


def _write_cv2(path, im):
    assert cv2.imwrite(str(path), im)


@pytest.mark.parametrize(
    "suffix, top, writer, lossless",
    [
        (".png", 255, _write_cv2, True),
        (".png", 65535, _write_cv2, True),
        (".tif", 255, _write_cv2, True),
        (".tiff", 4095, _write_tifffile, True),  # 12-bit camera data in a 16-bit TIFF
        (".tif", 65535, _write_tifffile, True),
        (".bmp", 255, _write_cv2, True),
        (".jpg", 255, _write_cv2, False),
    ],
)
def test_folder_formats_and_bit_depths(tmp_path, suffix, top, writer, lossless):
    for n in range(3):
        writer(tmp_path / f"img_{n:04d}{suffix}", ramp_image(n, top=top))
    with open_source(tmp_path, frame_rate=100) as src:
        # the significant depth: 12-bit data stored unshifted in 16-bit files say 12
        assert src.bit_depth == {255: 8, 4095: 12, 65535: 16}[top]
        assert src.full_scale == top
        assert src.dtype == (np.uint8 if top == 255 else np.uint16)
        for f in src:
            expected = ramp_image(f.number, top=top).astype(float)
            if lossless:
                np.testing.assert_array_equal(f.image, expected)
            else:
                # JPEG at OpenCV's default quality 95 keeps an 8-bit ramp frame within a few
                # codes on average (ringing at the sharp lines is the worst case).
                assert np.abs(f.image - expected).mean() < 4


def test_colour_frames_become_grey(tmp_path):
    bgr = np.zeros((8, 10, 3), np.uint8)
    bgr[..., 0], bgr[..., 1], bgr[..., 2] = 200, 100, 50
    bgr[0, 0] = 0  # not uniform (a uniform frame would be flagged as empty)
    cv2.imwrite(str(tmp_path / "f_1.png"), bgr)
    with open_source(tmp_path, frame_rate=1) as src:
        image = src.read(0).image
    assert image.shape == (8, 10) and image.dtype == np.uint8
    # BT.601 luma: 0.114 B + 0.587 G + 0.299 R
    assert image[1, 1] == round(0.114 * 200 + 0.587 * 100 + 0.299 * 50)


def test_synth_output_folder_reads_frames_and_rig_rate(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for n in range(3):
        cv2.imwrite(str(frames / f"frame_{n:06d}.png"), ramp_image(n))
    (tmp_path / "truth.csv").write_text("t_s,alpha_rad,beta_rad\n")
    (tmp_path / "rig.toml").write_text("[camera]\nframe_rate = 250.0\n")
    with open_source(tmp_path) as src:
        assert src.path == frames and src.n_frames == 3
        assert src.frame_rate == 250.0 and src.time_source.endswith("rig.toml frame_rate")
        np.testing.assert_allclose(src.times, [0.0, 0.004, 0.008])
    with open_source(tmp_path, frame_rate=500) as src:  # an explicit rate wins
        assert src.frame_rate == 500.0


def test_folder_faults_flag_frames_and_the_run_completes(tmp_path):
    for n in range(6):
        cv2.imwrite(str(tmp_path / f"frame_{n:03d}.png"), ramp_image(n))
    good = (tmp_path / "frame_002.png").read_bytes()
    (tmp_path / "frame_002.png").write_bytes(good[: len(good) // 2])  # truncated
    (tmp_path / "frame_004.png").write_text("this is not a picture\n")  # not an image
    (tmp_path / "frame_005.png").write_bytes(good[:20])  # header cut off
    with open_source(tmp_path, frame_rate=50) as src:
        frames = list(src)
    assert [f.ok for f in frames] == [True, True, False, True, False, False]
    np.testing.assert_array_equal(frames[3].image, ramp_image(3))
    assert frames[2].error == (
        f"{tmp_path / 'frame_002.png'} (frame 2): PNG data do not decode ({len(good) // 2}"
        " bytes; truncated or corrupt file)"
    )
    assert frames[4].error == (
        f"{tmp_path / 'frame_004.png'} (frame 4): not a PNG image (no PNG signature)"
    )
    assert frames[5].error == (
        f"{tmp_path / 'frame_005.png'} (frame 5): PNG header incomplete (truncated file)"
    )
    assert all(f.image is None for f in frames if not f.ok)
    assert [f.time_s for f in frames] == pytest.approx(np.arange(6) / 50)


# ---- video -----------------------------------------------------------------------------------


def write_avi(path, n=12, fps=25.0):
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 48), isColor=False
    )
    assert writer.isOpened()
    for i in range(n):
        im = np.full((48, 64), 40, np.uint8)
        im[10:20, 5 + 3 * i : 15 + 3 * i] = 220  # a square moving 3 px a frame
        writer.write(im)
    writer.release()


def test_video_reads_back_frame_count_and_motion(tmp_path):
    write_avi(tmp_path / "clip.avi")
    with open_source(tmp_path / "clip.avi", frame_rate=2000) as src:
        assert (src.kind, src.n_frames, src.width, src.height) == ("video", 12, 64, 48)
        assert (src.bit_depth, src.frame_rate, src.time_source) == (
            8,
            2000.0,
            "frame_rate argument",
        )
        frames = list(src)
        again = src.read(5)  # random access after iteration seeks back
    assert all(f.ok and f.image.shape == (48, 64) for f in frames)
    left = [int(np.nonzero(f.image[15] > 128)[0][0]) for f in frames]
    # MJPG blurs the square's edge by at most a pixel.
    assert np.abs(np.array(left) - (5 + 3 * np.arange(12))).max() <= 1
    np.testing.assert_array_equal(again.image, frames[5].image)
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(12) / 2000)


def test_video_without_frame_rate_falls_back_to_container_rate(tmp_path):
    write_avi(tmp_path / "clip.avi", n=3, fps=30.0)
    with open_source(tmp_path / "clip.avi") as src:
        assert src.frame_rate == 30.0
        assert src.time_source == "video container (playback rate)"


# ---- interface -------------------------------------------------------------------------------


def test_read_index_rules_and_close(tmp_path):
    for n in range(3):
        cv2.imwrite(str(tmp_path / f"f{n}.png"), ramp_image(n))
    src = open_source(tmp_path, frame_rate=10)
    assert src.read(-1).number == 2 and len(src) == 3
    with pytest.raises(IndexError, match=r"frame index 3 outside 0\.\.2"):
        src.read(3)
    src.close()
    with pytest.raises(ValueError, match="frame source is closed"):
        src.read(0)


def test_constant_frames_flagged_and_a_single_differing_pixel_not():
    from tracking._src_array import ArraySource

    frames = np.full((3, 120, 160), 37, np.uint8)
    frames[1, 0, 0] = 38  # on the sparse sample's grid
    frames[2, 61, 95] = 36  # off it: only the whole frame shows it
    src = ArraySource(frames, 10.0)
    first = src.read(0)
    assert (
        first.image is None and "every pixel is 37; the camera recorded no picture" in first.error
    )
    for i in (1, 2):
        frame = src.read(i)
        assert frame.ok and np.array_equal(frame.image, frames[i])


# ---- bad input catalogue ---------------------------------------------------------------------


def _mixed_sizes(d):
    for n in range(3):
        cv2.imwrite(str(d / f"f{n}.png"), ramp_image(n))
    cv2.imwrite(str(d / "f3.png"), ramp_image(3, h=20))


def _mixed_depths(d):
    for n in range(2):
        cv2.imwrite(str(d / f"f{n}.png"), ramp_image(n))
    cv2.imwrite(str(d / "f2.png"), ramp_image(2, top=4095))


def _mixed_formats(d):
    cv2.imwrite(str(d / "f0.png"), ramp_image(0))
    cv2.imwrite(str(d / "f1.tif"), ramp_image(1))


def _duplicate_numbers(d):  # two cameras' frames in one folder
    for cam in (1, 2):
        for n in (7, 8):
            cv2.imwrite(str(d / f"cam{cam}_{n:04d}.png"), ramp_image(n))


def _phantom_pre_trigger(d):  # Phantom numbers its images from the trigger: -3 .. 0
    for n in range(-3, 1):
        cv2.imwrite(str(d / f"run_{n}.png"), ramp_image(n + 3))


def _phantom_around_trigger(d):  # "%+05d" with an unsigned zero: -0002 .. 00000 .. +0002
    for n in range(-2, 3):
        name = f"run_{n:+05d}.png" if n else "run_00000.png"
        cv2.imwrite(str(d / name), ramp_image(n + 2))


def _tiff_stack(d):  # ImageJ saves a film as one TIFF of many pages
    tifffile.imwrite(d / "stack.tif", np.stack([ramp_image(n) for n in range(5)]), imagej=True)


def _unnumbered(d):
    cv2.imwrite(str(d / "f1.png"), ramp_image(0))
    cv2.imwrite(str(d / "f2.png"), ramp_image(1))
    cv2.imwrite(str(d / "background.png"), ramp_image(2))


def _all_broken(d):
    (d / "a1.png").write_text("x")
    (d / "a2.png").write_text("y")


def _cih_missing_key(d):
    write_mraw(d / "rec", np.ones((2, 4, 4), np.uint16), color_bit=8)
    text = (d / "rec.cih").read_text().replace("Image Width : 4\n", "")
    (d / "rec.cih").write_text(text)


def _cih_not_mraw(d):
    write_mraw(d / "rec", np.ones((2, 4, 4), np.uint16), color_bit=8)
    text = (d / "rec.cih").read_text().replace("File Format : MRaw", "File Format : TIFF")
    (d / "rec.cih").write_text(text)


def _short_mraw(d):
    write_mraw(d / "rec", np.ones((2, 4, 4), np.uint16), color_bit=8)
    (d / "rec.mraw").write_bytes(b"\0" * 10)


BAD_INPUTS = [
    # (name, make(d) -> None, path relative to d, frame_rate, message with {d} for the folder)
    ("missing path", None, "nothere", 100, "{d}/nothere: no such file or folder; check the path"),
    (
        "empty folder",
        None,
        ".",
        100,
        "{d}: folder holds no frames (no .png, .tif, .tiff, .jpg, .jpeg or .bmp files); point at"
        " the folder of frames",
    ),
    (
        "mixed frame sizes",
        _mixed_sizes,
        ".",
        100,
        "{d}: f3.png is 32x20 px but 3 other frames are 32x24 px; every frame must have one size"
        " (re-export the sequence at one size)",
    ),
    (
        "mixed bit depths",
        _mixed_depths,
        ".",
        100,
        "{d}: f2.png is 16-bit but 2 other frames are 8-bit; every frame must have one bit depth",
    ),
    (
        "mixed formats",
        _mixed_formats,
        ".",
        100,
        "{d}: holds PNG and TIFF frames; keep one image format per folder",
    ),
    (
        "duplicate frame numbers",
        _duplicate_numbers,
        ".",
        100,
        "{d}: cam1_0007.png and cam2_0007.png both carry frame number 7; keep one recording per"
        " folder",
    ),
    (
        # the signs are read (the film was tracked backwards: run_0 was frame 0), but
        # angles.csv writes no negative frame number: the files are to be renamed
        "signed numbers before the trigger",
        _phantom_pre_trigger,
        ".",
        100,
        "{d}: the names carry signed frame numbers (-3 .. 0, numbered from the trigger) and"
        " angles.csv holds none below 0; rename the files to count from 0 (add 3 to each:"
        " run_-3.png -> run_0.png)",
    ),
    (
        # was "run_+0001.png and run_-0001.png both carry frame number 1"
        "signed numbers around the trigger",
        _phantom_around_trigger,
        ".",
        100,
        "{d}: the names carry signed frame numbers (-2 .. 2, numbered from the trigger) and"
        " angles.csv holds none below 0; rename the files to count from 0 (add 2 to each:"
        " run_-0002.png -> run_0000.png)",
    ),
    (
        # was a film of one frame (OpenCV decodes the first page)
        "TIFF stack",
        _tiff_stack,
        ".",
        100,
        "{d}/stack.tif: holds 5 pages: a stack, not a frame; export one file per frame"
        " (ImageJ: File > Save As > Image Sequence)",
    ),
    (
        "unnumbered frame among numbered",
        _unnumbered,
        ".",
        100,
        "{d}: background.png has no frame number in its name but 2 other frames do; move it out"
        " of the folder",
    ),
    (
        "no readable frame",
        _all_broken,
        ".",
        100,
        "{d}: none of its 2 PNG files is a readable image (a1.png: not a PNG image (no PNG"
        " signature)); check the export",
    ),
    (
        "folder without timing",
        _mixed_formats,
        ".",
        None,
        "{d}: a folder of frames carries no timing; pass frame_rate (the rig's [camera]"
        " frame_rate)",
    ),
    (
        "negative frame rate",
        None,
        ".",
        -5,
        "frame_rate must be a positive number of frames per second, got -5",
    ),
    (
        "single image",
        lambda d: cv2.imwrite(str(d / "one.png"), ramp_image(1)),
        "one.png",
        100,
        "{d}/one.png: a single image is not a film; pass the folder that holds the frames",
    ),
    (
        "unknown type",
        lambda d: (d / "film.xyz").write_text("?"),
        "film.xyz",
        100,
        "{d}/film.xyz: unknown film type '.xyz'; give a folder of PNG/TIFF/JPEG/BMP frames, a"
        " video (.avi, .mp4, .mov, .mkv, .m4v, .wmv, .mpg, .mpeg, .webm), a .cine or a"
        " .mraw/.cih/.cihx",
    ),
    (
        "not a video",
        lambda d: (d / "clip.avi").write_text("not a video"),
        "clip.avi",
        100,
        "{d}/clip.avi: OpenCV cannot open this video (unknown codec or not a video); convert it"
        " to MJPG .avi or export its frames to a folder",
    ),
    (
        "not a cine",
        lambda d: (d / "run.cine").write_bytes(b"XX" + b"\0" * 100),
        "run.cine",
        100,
        "{d}/run.cine: not a Phantom cine file (it does not start with 'CI'); check the file or"
        " re-save it from PCC as a .cine",
    ),
    (
        "mraw without header",
        lambda d: (d / "rec.mraw").write_bytes(b"\0" * 32),
        "rec.mraw",
        None,
        "{d}/rec.mraw: no rec.cih or rec.cihx header beside it; Photron raw frames cannot be"
        " decoded without their header (copy it from the camera export)",
    ),
    (
        "cih without mraw",
        lambda d: (d / "rec.cih").write_text("Total Frame : 3\n"),
        "rec.cih",
        None,
        "{d}/rec.cih: no rec.mraw beside this header; only MRAW recordings are read (save the"
        " recording as MRAW in PFV, or export its frames as TIFF and pass the folder)",
    ),
    (
        "cih missing a field",
        _cih_missing_key,
        "rec.cih",
        None,
        "{d}/rec.cih: header has no 'Image Width' field; re-save the recording's header from PFV",
    ),
    (
        "cih of a TIFF export",
        _cih_not_mraw,
        "rec.cih",
        None,
        "{d}/rec.cih: file format is 'TIFF'; only MRAW recordings are read (export TIFF frames to"
        " a folder and pass the folder instead)",
    ),
    (
        "mraw shorter than a frame",
        _short_mraw,
        "rec.mraw",
        None,
        "{d}/rec.mraw: holds 10 bytes, less than one 4x4 8-bit frame (16 bytes); the recording"
        " was not copied completely",
    ),
]


@pytest.mark.parametrize(
    "name, make, rel, rate, message", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS]
)
def test_bad_input_catalogue(tmp_path, name, make, rel, rate, message):
    if make is not None:
        make(tmp_path)
    path = tmp_path if rel == "." else tmp_path / rel
    with pytest.raises(InputError) as info:
        open_source(path, frame_rate=rate)
    text = str(info.value)
    assert text == message.format(d=tmp_path), name
    assert "\n" not in text


@needs(CINE)
def test_damaged_cine_offset_table_is_an_input_error(tmp_path):
    head = CINE.read_bytes()[: 12264 + 100]  # cut inside the 235-entry offset table
    (tmp_path / "cut.cine").write_bytes(head)
    with pytest.raises(
        InputError,
        match=re.escape(
            "cut.cine: file ends inside its image-offset table (truncated cine; 235 images stated)"
        ),
    ):
        open_source(tmp_path / "cut.cine")
