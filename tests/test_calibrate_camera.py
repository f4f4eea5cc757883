"""Camera intrinsics: real OpenCV photos, synthetic round trips, and a bad-input catalogue."""

import dataclasses
import shutil
import struct
import tomllib

import cv2
import numpy as np
import pytest

from conftest import TEST_DATA
from stabfit.cli import main
from synth import calibration_poses, render_board
from tracking._board_detect import board_pose, detect_board, detect_markers, load_image
from tracking._calibrate import calibrate_camera, calibrate_points
from tracking._calibration_board import BoardSpec
from tracking._errors import InputError
from tracking._sources import open_source

DATA = TEST_DATA
# how to get it: README.md, "Real test data"
ABSENT = "real test data absent: set STABFIT_TEST_DATA to its folder (README.md, Real test data)"
CHESS = DATA / "opencv-chessboard"
CHARUCO = DATA / "opencv-charuco"
needs_chess = pytest.mark.skipif(not CHESS.is_dir(), reason=ABSENT)
needs_charuco = pytest.mark.skipif(not CHARUCO.is_dir(), reason=ABSENT)

CHESS_BOARD = BoardSpec.chessboard(9, 6, 0.025)
CHARUCO_BOARD = BoardSpec.charuco(5, 7, 0.04, 0.02, "DICT_6X6_250")

# A 640x480 camera like the one behind OpenCV's left*.jpg (its left_intrinsics.yml).
TRUE_K = np.array([[536.0, 0.0, 342.0], [0.0, 536.0, 235.6], [0.0, 0.0, 1.0]])
TRUE_D = np.array([-0.266, -0.0386, 0.00178, -0.00028, 0.238])
SIZE = (640, 480)


def read_yml(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    out = {
        "K": fs.getNode("camera_matrix").mat(),
        "D": fs.getNode("distortion_coefficients").mat().ravel(),
    }
    node = fs.getNode("per_view_reprojection_errors")
    out["per_view"] = None if node.empty() else node.mat().ravel()
    node = fs.getNode("avg_reprojection_error")
    out["rms"] = None if node.empty() else node.real()
    fs.release()
    return out


def chess_files():
    return sorted(CHESS.glob("left*.jpg"))


def distortion_field(K, D, points):
    """Pixel displacement of the distortion model at the given pixels: (M, 2) [px]."""
    rays = cv2.undistortPoints(points.reshape(-1, 1, 2), K, np.zeros(5)).reshape(-1, 2)
    rays3 = np.column_stack([rays, np.ones(len(rays))])
    proj, _ = cv2.projectPoints(rays3, np.zeros(3), np.zeros(3), K, D)
    return proj.reshape(-1, 2) - points


def covered_pixels(corner_sets, step=10):
    """Grid pixels inside the convex hull of every corner seen: (M, 2) [px]."""
    hull = cv2.convexHull(np.concatenate(corner_sets).astype(np.float32))
    u, v = np.meshgrid(np.arange(0, SIZE[0], step), np.arange(0, SIZE[1], step))
    grid = np.column_stack([u.ravel(), v.ravel()]).astype(float)
    inside = [cv2.pointPolygonTest(hull, (float(x), float(y)), False) >= 0 for x, y in grid]
    return grid[np.array(inside)]


# ------------------------------------------------------------------------------------------
# real photos


@needs_chess
def test_real_chessboard_with_opencv_sample_settings_matches_left_intrinsics():
    # left_intrinsics.yml was made by OpenCV's calibration sample: cornerSubPix 11x11 half
    # window, FIX_ASPECT_RATIO, k3 free, every view kept. With the same settings our pipeline
    # must land on OpenCV's answer: the brief's tolerances (f 1.5 px, c 1 px, rms 0.45 px).
    ref = read_yml(CHESS / "left_intrinsics.yml")
    cal = calibrate_camera(
        chess_files(), CHESS_BOARD, fix_aspect_ratio=True, k3="free", subpix_half_window=11
    )
    assert cal.n_images == 13 and cal.rejected == ()
    assert cal.image_size == (640, 480)
    assert abs(cal.matrix[0, 0] - ref["K"][0, 0]) <= 1.5
    assert abs(cal.matrix[1, 1] - ref["K"][1, 1]) <= 1.5
    assert abs(cal.matrix[0, 2] - ref["K"][0, 2]) <= 1.0
    assert abs(cal.matrix[1, 2] - ref["K"][1, 2]) <= 1.0
    assert cal.matrix[0, 0] == cal.matrix[1, 1]  # aspect ratio held at 1
    assert cal.rms_px <= 0.45
    # Per-view errors match OpenCV's within 0.1 px: versions differ in cornerSubPix
    # termination (the sample stops at eps 1e-4 after 30 iterations).
    per_view = np.array([v.rms_px for v in cal.views])
    np.testing.assert_allclose(per_view, ref["per_view"], atol=0.1)
    assert abs(cal.rms_px - ref["rms"]) < 0.05


@needs_chess
def test_real_chessboard_default_detection_is_tighter_than_opencv_sample():
    # Our default cornerSubPix window (a third of the corner spacing) removes the bias the 11 px
    # window leaves on left02.jpg (corner spacing 22 px; OpenCV's own per-view error there is
    # 1.18 px). The fit tightens to under half of OpenCV's rms and f, c move by the bias that
    # left02 put into the reference (dropping left02 from the reference settings alone moves
    # f by -1.8 px and cy by -1.9 px). So against left_intrinsics.yml we allow 4 px on f and
    # 2 px on c (measured -2.7, -0.1, -1.5 px). What must hold instead is that the answer does
    # not depend on the window once it is small enough: half-windows of 5 and 8 px must agree
    # with the default within one reported standard deviation (an 11 px window moves f by 3).
    ref = read_yml(CHESS / "left_intrinsics.yml")
    cal = calibrate_camera(chess_files(), CHESS_BOARD, fix_aspect_ratio=True)
    assert cal.n_images == 13 and cal.rejected == ()
    assert cal.rms_px <= 0.45
    assert cal.rms_px < 0.5 * ref["rms"]
    assert max(v.rms_px for v in cal.views) < 0.3
    assert abs(cal.matrix[0, 0] - ref["K"][0, 0]) <= 4.0
    assert np.all(np.abs(cal.matrix[:2, 2] - ref["K"][:2, 2]) <= 2.0)
    std = cal.std_matrix
    for half in (5, 8):
        other = calibrate_camera(
            chess_files(), CHESS_BOARD, fix_aspect_ratio=True, subpix_half_window=half
        )
        assert abs(other.matrix[0, 0] - cal.matrix[0, 0]) <= std[0, 0]
        assert abs(other.matrix[0, 2] - cal.matrix[0, 2]) <= std[0, 2]
        assert abs(other.matrix[1, 2] - cal.matrix[1, 2]) <= std[1, 2]
    # A 9x6 chessboard over 13 views pins f and c to about half a pixel.
    assert 0.1 < std[1, 1] < 1.0 and 0.1 < std[0, 2] < 1.0
    assert std[0, 0] == pytest.approx(std[1, 1])


@needs_charuco
def test_real_charuco_photo_markers_corners_and_pose():
    image = load_image(CHARUCO / "choriginal.jpg")
    det = detect_board(image, CHARUCO_BOARD)
    assert sorted(det.marker_ids.tolist()) == list(range(17))
    assert sorted(det.ids.tolist()) == list(range(24))
    np.testing.assert_allclose(det.object_points, CHARUCO_BOARD.object_points[det.ids])
    cam = read_yml(CHARUCO / "tutorial_camera_charuco.yml")
    _, tvec, errors = board_pose(det, cam["K"], cam["D"])
    assert np.sqrt(np.mean(errors**2)) <= 0.3  # the brief's bound; measured 0.22 px
    assert 0.1 < tvec[2] < 2.0  # in front of the camera, at a hand-held distance [m]
    # Interpolating through the known camera finds the same corners.
    det_cam = detect_board(image, CHARUCO_BOARD, cam["K"], cam["D"])
    assert sorted(det_cam.ids.tolist()) == list(range(24))


@needs_charuco
def test_real_single_markers_photo():
    ids, corners = detect_markers(load_image(CHARUCO / "singlemarkersoriginal.jpg"), "DICT_6X6_250")
    assert sorted(ids.tolist()) == [23, 40, 62, 98, 124, 203]
    assert corners.shape == (6, 4, 2)


@needs_chess
def test_high_bit_depth_and_colour_images_detect_like_8_bit():
    grey = load_image(CHESS / "left01.jpg")
    det8 = detect_board(grey, CHESS_BOARD)
    det16 = detect_board(grey.astype(np.uint16) * 16 + 5, CHESS_BOARD)  # 12-bit-like frame
    det_bgr = detect_board(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), CHESS_BOARD)
    assert det8.n_corners == 54
    # The 16-bit frame is stretched back to 8 bits with a percentile clip, which changes grey
    # levels slightly, hence 0.05 px rather than equality.
    np.testing.assert_allclose(det16.corners, det8.corners, atol=0.05)
    np.testing.assert_allclose(det_bgr.corners, det8.corners, atol=1e-6)


# ------------------------------------------------------------------------------------------
# synthetic round trips


@pytest.fixture(scope="module")
def synthetic_views():
    rng = np.random.default_rng(20261212)
    poses = calibration_poses(CHESS_BOARD, TRUE_K, TRUE_D, SIZE, 15, rng)
    images = [
        render_board(CHESS_BOARD, TRUE_K, TRUE_D, r, t, SIZE, blur_px=0.8, noise=2.0, rng=rng)
        for r, t in poses
    ]
    return poses, images


def test_synthetic_chessboard_round_trip(synthetic_views):
    poses, images = synthetic_views
    assert len(poses) == 15
    for image, (rvec, tvec) in zip(images[:3], poses[:3], strict=True):
        det = detect_board(image, CHESS_BOARD)
        truth, _ = cv2.projectPoints(CHESS_BOARD.object_points, rvec, tvec, TRUE_K, TRUE_D)
        err = np.linalg.norm(det.corners - truth.reshape(-1, 2), axis=1)
        # Anti-aliased rendering with 2 grey-level noise: corners land within 0.15 px.
        assert err.max() < 0.15
    cal = calibrate_camera(images, CHESS_BOARD, k3="free")
    assert cal.n_images == 15 and cal.rejected == ()
    # The brief's 0.5 %; the reported standard deviations must also cover the errors (4 sigma).
    for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(cal.matrix[i, j] - TRUE_K[i, j]) <= 0.005 * TRUE_K[i, j]
        assert abs(cal.matrix[i, j] - TRUE_K[i, j]) <= 4 * cal.std_matrix[i, j] + 0.02
    # Coefficients trade off against each other; the distortion they describe must match to
    # 0.1 px wherever the board was seen (it reaches ~20 px there; outside, it is extrapolated).
    seen = [
        cv2.projectPoints(CHESS_BOARD.object_points, r, t, TRUE_K, TRUE_D)[0].reshape(-1, 2)
        for r, t in poses
    ]
    pixels = covered_pixels(seen)
    assert len(pixels) > 0.6 * (SIZE[0] // 10) * (SIZE[1] // 10)  # the views cover the image
    truth = distortion_field(TRUE_K, TRUE_D, pixels)
    diff = distortion_field(cal.matrix, cal.distortion, pixels) - truth
    assert np.abs(truth).max() > 10
    assert np.abs(diff).max() < 0.1
    assert cal.rms_px < 0.1  # sub-pixel corners of clean renders
    # Recovered poses: the board distance within 0.5 %.
    for view, (_, tvec) in zip(cal.views, poses, strict=True):
        assert abs(view.tvec[2] - tvec[2]) <= 0.005 * tvec[2]


def test_mirrored_images_give_the_virtual_camera(synthetic_views):
    # Images recorded through the mirror are the virtual camera's images flipped left-right
    # (docs/rig.md): with mirrored=True we must recover the virtual camera's intrinsics.
    _, images = synthetic_views
    flipped = [im[:, ::-1].copy() for im in images[:10]]
    cal = calibrate_camera(flipped, CHESS_BOARD, mirrored=True, k3="free")
    assert cal.mirrored
    np.testing.assert_allclose(cal.matrix, TRUE_K, rtol=0.005)
    # Without the flag the same images give the flipped camera: cx -> w - 1 - cx, p2 -> -p2.
    raw = calibrate_camera(flipped, CHESS_BOARD, k3="free")
    assert raw.matrix[0, 2] == pytest.approx(SIZE[0] - 1 - cal.matrix[0, 2], abs=0.05)
    assert raw.distortion[3] == pytest.approx(-cal.distortion[3], abs=5e-5)
    assert raw.distortion[2] == pytest.approx(cal.distortion[2], abs=5e-5)


def test_rejected_images_keep_input_order_with_their_reasons(synthetic_views):
    poses, images = synthetic_views
    rvec, tvec = poses[7]
    # The same board seen through a lens without distortion: up to ~20 px off the others'
    # model, so an outlier once the absolute floor is lowered below its 0.4 px rms.
    odd = render_board(CHESS_BOARD, TRUE_K, np.zeros(5), rvec, tvec, SIZE, blur_px=0.8)
    blank = np.full(images[0].shape, 128, np.uint8)
    cal = calibrate_camera([blank, *images[:7], odd, blank], CHESS_BOARD, outlier_floor_px=0.2)
    assert [(r.name, r.reason.split(":")[0]) for r in cal.rejected] == [
        ("image[0]", "no board found"),
        ("image[8]", "outlier"),
        ("image[9]", "no board found"),
    ]
    assert [v.name for v in cal.views] == [f"image[{i}]" for i in range(1, 8)]


def test_synthetic_charuco_round_trip():
    rng = np.random.default_rng(7)
    K = np.array([[620.0, 0.0, 322.0], [0.0, 618.0, 238.0], [0.0, 0.0, 1.0]])
    D = np.array([-0.15, 0.04, 0.0008, -0.0004, 0.0])
    # Bigger in the frame than a chessboard (2 cm markers must show their 8 cells at > 2 px),
    # so aimed nearer the centre.
    poses = calibration_poses(
        CHARUCO_BOARD, K, D, SIZE, 10, rng, max_tilt=0.5, fill=(0.6, 0.9), spread=0.4
    )
    images = [render_board(CHARUCO_BOARD, K, D, r, t, SIZE, blur_px=0.6) for r, t in poses]
    cal = calibrate_camera(images, CHARUCO_BOARD, k3="fixed")
    assert cal.n_images >= 8  # partial views count when they show >= 6 corners
    assert cal.rms_px < 0.1
    for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(cal.matrix[i, j] - K[i, j]) <= 0.005 * K[i, j]  # the brief's 0.5 %
        assert abs(cal.matrix[i, j] - K[i, j]) <= 4 * cal.std_matrix[i, j]


def make_points(K, D, n_views, rng, sigma, board=CHESS_BOARD, max_tilt=0.6):
    poses = calibration_poses(board, K, D, SIZE, n_views, rng, max_tilt=max_tilt)
    obj = board.object_points
    images = []
    for rvec, tvec in poses:
        p, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
        images.append(p.reshape(-1, 2) + rng.normal(0.0, sigma, (len(obj), 2)))
    return [obj] * n_views, images


@pytest.mark.parametrize(
    ("options", "distortion"),
    [
        ({"k3": "free"}, TRUE_D),
        # Held parameters: their truth must be the held value, or the scatter test is biased.
        ({"k3": "fixed", "fix_aspect_ratio": True, "zero_tangent": True}, [-0.266, 0.03, 0, 0, 0]),
    ],
)
def test_reported_standard_deviations_match_the_scatter(options, distortion):
    # 40 seeded repeats of 8 views with 0.2 px corner noise: the scatter of the estimates must
    # match the mean reported sigma. With 40 samples the sample std has ~11 % relative error,
    # so the ratio must fall within [0.7, 1.4] (about 3 sigma either way).
    distortion = np.asarray(distortion, dtype=float)
    rng = np.random.default_rng(11)
    poses = calibration_poses(CHESS_BOARD, TRUE_K, distortion, SIZE, 8, rng)
    obj = [CHESS_BOARD.object_points] * 8
    clean = [
        cv2.projectPoints(CHESS_BOARD.object_points, r, t, TRUE_K, distortion)[0].reshape(-1, 2)
        for r, t in poses
    ]
    values, sigmas = [], []
    for _ in range(40):
        noisy = [c + rng.normal(0.0, 0.2, c.shape) for c in clean]
        cal = calibrate_points(obj, noisy, SIZE, **options)
        values.append([cal.matrix[0, 0], cal.matrix[0, 2], cal.matrix[1, 2], cal.distortion[0]])
        sigmas.append(
            [
                cal.std_matrix[0, 0],
                cal.std_matrix[0, 2],
                cal.std_matrix[1, 2],
                cal.std_distortion[0],
            ]
        )
    ratio = np.std(values, axis=0, ddof=1) / np.mean(sigmas, axis=0)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    if options.get("fix_aspect_ratio"):
        assert cal.matrix[0, 0] == cal.matrix[1, 1] and cal.std_matrix[0, 0] == cal.std_matrix[1, 1]
        assert np.all(cal.distortion[2:] == 0) and np.all(cal.std_distortion[2:] == 0)


def test_k3_auto_fixes_k3_for_a_long_lens_and_keeps_it_for_a_wide_one():
    rng = np.random.default_rng(5)
    # Long lens: f = 4000 px on 640x480 (half-diagonal 5.7 deg), true k3 = 0. A free k3 is
    # ill-conditioned there (its sigma is in the hundreds), and the BIC must drop it.
    long_k = np.array([[4000.0, 0.0, 320.0], [0.0, 4000.0, 240.0], [0.0, 0.0, 1.0]])
    long_d = np.array([-0.3, 0.0, 0.0, 0.0, 0.0])
    obj, img = make_points(long_k, long_d, 12, rng, 0.1)
    cal = calibrate_points(obj, img, SIZE)
    assert "k3" in cal.fixed and cal.distortion[4] == 0.0 and cal.k3_delta_bic > 0
    free = calibrate_points(obj, img, SIZE, k3="free")
    assert free.std_distortion[4] > 1000  # vs |k3| < 1 for real lenses
    # Wide lens with a real k3: the BIC must keep it and recover it.
    wide_k = np.array([[300.0, 0.0, 320.0], [0.0, 300.0, 240.0], [0.0, 0.0, 1.0]])
    wide_d = np.array([-0.25, 0.06, 0.0, 0.0, -0.006])
    obj, img = make_points(wide_k, wide_d, 12, rng, 0.1, max_tilt=0.5)
    cal = calibrate_points(obj, img, SIZE)
    assert "k3" not in cal.fixed and cal.k3_delta_bic < 0
    assert abs(cal.distortion[4] - wide_d[4]) <= 4 * cal.std_distortion[4]


def test_outlier_view_is_dropped_and_reported():
    rng = np.random.default_rng(3)
    obj, img = make_points(TRUE_K, TRUE_D, 10, rng, 0.15)
    img[4] = img[4] + rng.normal(0.0, 3.0, img[4].shape)  # a botched detection
    names = [f"v{i}.png" for i in range(10)]
    cal = calibrate_points(obj, img, SIZE, names=names)
    assert [r.name for r in cal.rejected] == ["v4.png"]
    assert cal.rejected[0].reason.startswith("outlier: reprojection rms")
    assert [v.name for v in cal.views] == [n for n in names if n != "v4.png"]
    assert cal.rms_px < 0.25  # sqrt(2) x 0.15 px noise once the bad view is out
    # Nine views at 0.15 px leave f and c uncertain by 1-2 px: truth within 4 sigma.
    assert np.all(np.abs(cal.matrix - TRUE_K) <= 4 * cal.std_matrix + 1e-9)
    # Too few views to drop it: a clear error, not a bad calibration.
    with pytest.raises(InputError, match=r"v4\.png: reprojection rms .* is an outlier .*need 10"):
        calibrate_points(obj, img, SIZE, names=names, min_images=10)
    # Rejection off keeps it.
    kept = calibrate_points(obj, img, SIZE, names=names, outlier_factor=np.inf)
    assert kept.rejected == () and kept.rms_px > 0.5


def test_fronto_parallel_views_do_not_fix_the_focal_length():
    rng = np.random.default_rng(9)
    obj, img = make_points(TRUE_K, np.zeros(5), 6, rng, 0.3, max_tilt=0.005)
    with pytest.raises(InputError, match="focal length is not determined"):
        calibrate_points(obj, img, SIZE, zero_tangent=True, k3="fixed")


def test_toml_is_the_rig_camera_table(synthetic_views):
    _, images = synthetic_views
    cal = calibrate_camera(images[:6], CHESS_BOARD, names=[f"c{i}.png" for i in range(6)])
    doc = tomllib.loads(cal.to_toml())
    cam = doc["camera"]
    assert set(cam) == {"width", "height", "matrix", "distortion", "calibration"}
    assert (cam["width"], cam["height"]) == SIZE
    np.testing.assert_array_equal(cam["matrix"], cal.matrix)  # repr floats round-trip exactly
    np.testing.assert_array_equal(cam["distortion"], cal.distortion)
    c = cam["calibration"]
    assert c["board"] == "chessboard" and c["board_size"] == [9, 6] and c["square"] == 0.025
    assert c["images_used"] == 6 and c["images_rejected"] == 0
    assert c["rms_px"] == cal.rms_px
    np.testing.assert_array_equal(c["std_matrix"], cal.std_matrix)
    np.testing.assert_array_equal(c["std_distortion"], cal.std_distortion)
    assert [i["file"] for i in c["images"]] == [f"c{i}.png" for i in range(6)]
    assert [i["rms_px"] for i in c["images"]] == [v.rms_px for v in cal.views]
    # TOML holds no inf: a sigma the views cannot pin is left out and said so, never "inf"
    unknown = dataclasses.replace(cal, std_distortion=np.full(5, np.inf))
    text = unknown.to_toml()
    assert "std_distortion left out" in text and "inf" not in text
    c = tomllib.loads(text)["camera"]["calibration"]
    assert "std_distortion" not in c
    np.testing.assert_array_equal(c["std_matrix"], cal.std_matrix)


# ------------------------------------------------------------------------------------------
# board specs and library errors


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("chessboard", (9,), 0.025), r"board size: expected two counts of inner corners >= 3"),
        (("chessboard", (9, 1), 0.025), r"board size: expected two counts"),
        # OpenCV's findChessboardCorners refuses a count of 2 (a cv2.error traceback before)
        (("chessboard", (9, 2), 0.025), r"board size: expected two counts of inner corners >= 3"),
        # a chessboard takes no ChArUco option, the legacy layout included
        (("chessboard", (9, 6), 0.025, None, None, True), r"no marker size, dictionary or legacy"),
        # outside any real board in any unit: 1e300 overflowed calibrateCamera's float32 points
        (("chessboard", (9, 6), 1e300), r"board square: 1e\+300 is outside 1e-06 to 1e\+06"),
        (("chessboard", (9, 6), 1e-9), r"board square: 1e-09 is outside"),
        (("charuco", (5, 7), 0.04, 1e-7, "DICT_6X6_250"), r"board marker: 1e-07 is outside"),
        (("chessboard", (9, 6), 0.0), r"board square: expected a positive length, got 0.0"),
        (("chessboard", (9, 6), "abc"), r"board square: expected a positive length"),
        (("charuco", (5, 7), 0.04), r"board marker: a ChArUco board needs the marker side"),
        (("charuco", (5, 7), 0.04, 0.04, "DICT_6X6_250"), r"must be smaller than the square"),
        (("charuco", (5, 7), 0.04, 0.02, "DICT_6X6"), r"unknown name 'DICT_6X6'"),
        (("charuco", (20, 20), 0.04, 0.02, "DICT_4X4_50"), r"holds 50 markers, a 20x20 board"),
        (("circles", (5, 7), 0.04), r"board kind: expected 'chessboard' or 'charuco'"),
    ],
)
def test_bad_board_specs(args, message):
    with pytest.raises(InputError, match=message):
        BoardSpec(*args)


def test_image_size_mismatch(tmp_path):
    rng = np.random.default_rng(1)
    a = tmp_path / "a.png"
    b = tmp_path / "b.png"
    cv2.imwrite(str(a), rng.integers(0, 255, (480, 640), dtype=np.uint8))
    cv2.imwrite(str(b), rng.integers(0, 255, (240, 320), dtype=np.uint8))
    with pytest.raises(InputError, match=r"b\.png: image size 320x240 differs from .*a\.png"):
        calibrate_camera([a, b], CHESS_BOARD)


# ------------------------------------------------------------------------------------------
# command line


@needs_chess
def test_cli_writes_camera_toml_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "camera.toml"
    argv = ["calibrate", "camera", str(CHESS), "--chessboard", "9x6", "--square", "0.025"]
    argv += ["--fix-aspect-ratio", "--out", str(out)]
    assert main(argv) == 0
    doc = tomllib.loads(out.read_text())
    assert doc["camera"]["calibration"]["images_used"] == 13
    assert doc["camera"]["calibration"]["fixed"][0] == "aspect_ratio"
    assert doc["camera"]["matrix"][0][0] == doc["camera"]["matrix"][1][1]
    capsys.readouterr()
    before = out.read_text()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists; pass --force" in err[0]
    assert out.read_text() == before
    assert main([*argv, "--force", "--k3", "free"]) == 0
    assert "k3" not in tomllib.loads(out.read_text())["camera"]["calibration"]["fixed"]


def _bad_inputs(tmp):
    """(name, argv without --out, expected message) for each bad input."""
    blank = tmp / "blank"
    blank.mkdir()
    for i in range(3):  # not identical: a file given twice is refused before the search
        cv2.imwrite(str(blank / f"b{i}.png"), np.full((120, 160), 128 + i, np.uint8))
    junk = tmp / "junk.png"
    junk.write_text("not an image")
    small = tmp / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 100), np.uint8))
    chess = [str(p) for p in chess_files()]
    charuco = str(CHARUCO / "choriginal.jpg")
    chess_args = ["--chessboard", "9x6", "--square", "0.025"]
    charuco_args = ["--square", "0.04", "--marker", "0.02"]
    cases = [
        ("no board", [str(blank), *chess_args], "no board found in any of the 3 images"),
        ("too few", [*chess[:2], *chess_args], "too few usable images: 2 of 2 (need 4)"),
        (
            "board too big",
            [*chess[:3], "--chessboard", "10x6", "--square", "0.025"],
            "no board found in any of the 3 images (chessboard 10x6",
        ),
        (
            "wrong charuco size",
            [charuco, "--charuco", "7x5", *charuco_args],
            "17 markers but no ChArUco corners",
        ),
        (
            "wrong dictionary",
            [charuco, "--charuco", "5x7", *charuco_args, "--dictionary", "DICT_4X4_50"],
            "no DICT_4X4_50 markers found",
        ),
        (
            "bad size text",
            [*chess[:4], "--chessboard", "9by6", "--square", "0.025"],
            "--chessboard 9by6: expected two counts like 9x6",
        ),
        ("no square", [*chess[:4], "--chessboard", "9x6"], "--square: the square side is required"),
        (
            "bad square",
            [*chess[:4], "--chessboard", "9x6", "--square", "1cm"],
            "--square 1cm: expected a number",
        ),
        ("no board option", [*chess[:4], "--square", "0.025"], "no board: give --chessboard"),
        (
            "both boards",
            [*chess[:4], *chess_args, "--charuco", "5x7"],
            "give either --chessboard or --charuco, not both",
        ),
        (
            "no marker",
            [charuco, "--charuco", "5x7", "--square", "0.04"],
            "--marker: a ChArUco board needs the marker side",
        ),
        (
            "marker too big",
            [charuco, "--charuco", "5x7", "--square", "0.04", "--marker", "0.05"],
            "marker side 0.05 must be smaller than the square side 0.04",
        ),
        (
            "unknown dictionary",
            [charuco, "--charuco", "5x7", *charuco_args, "--dictionary", "DICT_9X9"],
            "unknown name 'DICT_9X9'",
        ),
        (
            "unreadable",
            [str(junk), *chess[:4], *chess_args],
            "junk.png: cannot be read as an image",
        ),
        ("missing", [str(tmp / "nope.png"), *chess_args], "nope.png: no such image file or folder"),
        (
            "size mismatch",
            [*chess[:4], str(small), *chess_args],
            "small.png: image size 100x100 differs from",
        ),
    ]
    return cases


@pytest.mark.skipif(not (CHESS.is_dir() and CHARUCO.is_dir()), reason=ABSENT)
def test_cli_bad_input_catalogue(tmp_path, capfd):
    # capfd, not capsys: a native library writing on file descriptor 2 breaks the one line too
    work = tmp_path / "in"
    work.mkdir()
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = _bad_inputs(work)
    cases.append(
        (
            "empty folder",
            [str(empty), "--chessboard", "9x6", "--square", "0.025"],
            "empty: folder holds no images",
        )
    )
    for name, argv, message in cases:
        out = tmp_path / f"{name.replace(' ', '_')}.toml"
        rc = main(["calibrate", "camera", *argv, "--out", str(out)])
        captured = capfd.readouterr()
        lines = captured.err.strip().splitlines()
        assert rc == 2, name
        assert len(lines) == 1, (name, lines)
        assert lines[0].startswith("stabfit calibrate: error: "), (name, lines)
        assert message in lines[0], (name, lines[0])
        assert not out.exists(), name
        assert list(tmp_path.glob(f".{out.name}*")) == [], name  # no temporary left behind
    # --out itself missing
    rc = main(["calibrate", "camera", str(CHESS), "--chessboard", "9x6", "--square", "0.025"])
    lines = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "--out: give the output file" in lines[0]


# ------------------------------------------------------------------------------------------
# faults of `stabfit calibrate camera` (review): each refusal is one line on the terminal


def exif_rotated_jpeg(path, image, orientation=6):
    """Write ``image`` as a JPEG whose EXIF Orientation tag is ``orientation``.

    6 says "turn 90 degrees clockwise to view", what a camera held upright writes. The APP1
    segment is built by hand (a little-endian TIFF header and one IFD entry: tag 0x0112,
    type SHORT, one value), so the test needs no EXIF library; the pixels stay as encoded.
    """
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    tiff = b"II*\x00" + struct.pack("<IH", 8, 1)
    tiff += struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack("<I", 0)
    payload = b"Exif\x00\x00" + tiff
    app1 = b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload
    data = data.tobytes()
    path.write_bytes(data[:2] + app1 + data[2:])  # right after the SOI marker


def test_load_image_ignores_exif_orientation_like_the_frame_reader(tmp_path):
    # The tracker reads films with IMREAD_UNCHANGED, which ignores EXIF orientation; the
    # calibration read with IMREAD_GRAYSCALE, which applies it, and so calibrated a 480x640
    # camera (cx, cy swapped) for 640x480 films. Both must see the same pixels.
    rng = np.random.default_rng(4)
    image = rng.integers(0, 256, (60, 80), dtype=np.uint8)
    frames = tmp_path / "frames"
    frames.mkdir()
    exif_rotated_jpeg(frames / "frame_000001.jpg", image)
    assert cv2.imread(str(frames / "frame_000001.jpg"), cv2.IMREAD_GRAYSCALE).shape == (80, 60)
    grey = load_image(frames / "frame_000001.jpg")
    assert grey.shape == (60, 80)
    with open_source(frames, frame_rate=100.0) as source:
        np.testing.assert_array_equal(grey, source.read(0).image)  # the same decoder: exact


def test_exif_rotated_photos_calibrate_in_sensor_order(tmp_path, synthetic_views):
    # End to end: six synthetic 640x480 views saved as EXIF-rotated JPEGs must give a 640x480
    # camera with the true centre. JPEG (quality 95) moves corners by a few hundredths of a
    # pixel, so cx, cy within 3 px of the truth (reported std ~1 px for 6 views), against the
    # 106 px the swap (cx = 235.6 for 342) put there.
    _, images = synthetic_views
    files = []
    for i, image in enumerate(images[:6]):
        exif_rotated_jpeg(tmp_path / f"v{i}.jpg", image)
        files.append(tmp_path / f"v{i}.jpg")
    cal = calibrate_camera(files, CHESS_BOARD)
    assert cal.image_size == SIZE and cal.rejected == ()
    assert abs(cal.matrix[0, 2] - TRUE_K[0, 2]) < 3 and abs(cal.matrix[1, 2] - TRUE_K[1, 2]) < 3


def test_a_repeated_view_is_refused(synthetic_views):
    # Counted twice, a view's corners pass for independent measurements and every sigma comes
    # out sqrt 2 too small; arrays with the same pixels as a used view are refused too.
    _, images = synthetic_views
    views = [*images[:5], images[2].copy()]
    with pytest.raises(InputError, match=r"^image\[5\]: the same pixels as image\[2\]; .*sqrt 2"):
        calibrate_camera(views, CHESS_BOARD)
    # a repeated image without the board does not enter the fit, and is no error
    blank = np.full(images[0].shape, 128, np.uint8)
    assert calibrate_camera([blank, *images[:5], blank], CHESS_BOARD).n_images == 5


@needs_chess
def test_subpix_window_bound_is_half_the_corner_spacing():
    # left02.jpg's smallest corner spacing is 21.8 px: OpenCV's sample window of 11 px (half
    # the spacing, to the nearest pixel) is allowed, 12 px is not; a 30 px window on these
    # photos gave fx = 423 +- 17 px for ~533 at 9.6 px rms.
    image = load_image(CHESS / "left02.jpg")
    assert detect_board(image, CHESS_BOARD, subpix_half_window=11).n_corners == 54
    with pytest.raises(InputError, match=r"corner spacing \(21\.8 px\).*at most 11 px") as info:
        detect_board(image, CHESS_BOARD, subpix_half_window=12)
    assert info.value.largest == 11


def test_image_too_small_for_the_board_is_named(tmp_path):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((5, 5), np.uint8))
    # a 10x7-square board at 4 px a square (the detector needs about 6) needs 40x28 px
    with pytest.raises(InputError, match=r"tiny\.png: 5x5 px is too small for a chessboard 9x6"):
        calibrate_camera([tiny], CHESS_BOARD)
    with pytest.raises(InputError, match=r"tiny\.png: 39x39 px is too small .* at least 40x28"):
        cv2.imwrite(str(tiny), np.zeros((39, 39), np.uint8))
        calibrate_camera([tiny], CHESS_BOARD)
    # a bare array: the message says it is small, not that it is not 2-D
    with pytest.raises(InputError, match=r"image: 5x5 px is too small to find a board in"):
        detect_board(np.zeros((5, 5), np.uint8), CHESS_BOARD)


@needs_chess
def test_corrupt_jpeg_is_listed_as_damaged_and_the_terminal_stays_quiet(tmp_path, capfd):
    # libjpeg decodes a JPEG with corrupt data, filling what it lost with grey, and prints
    # "Corrupt JPEG data: ..." on the process's stderr: the image must be listed as damaged
    # (in the decoder's words), not used or listed as "no board found", and nothing but the
    # report may reach the terminal.
    data = bytearray((CHESS / "left01.jpg").read_bytes())
    data[len(data) // 2 : len(data) // 2 + 40] = b"\xff" * 40
    bad = tmp_path / "corrupt.jpg"
    bad.write_bytes(bytes(data))
    out = tmp_path / "camera.toml"
    argv = ["calibrate", "camera", str(bad), *map(str, chess_files()[1:])]
    argv += ["--chessboard", "9x6", "--square", "0.025", "--out", str(out)]
    assert main(argv) == 0
    captured = capfd.readouterr()
    assert captured.err == ""
    assert "corrupt.jpg: rejected, damaged file (Corrupt JPEG data" in captured.out
    cal = tomllib.loads(out.read_text())["camera"]["calibration"]
    assert cal["images_used"] == 12
    assert cal["rejected"][0]["reason"].startswith("damaged file (Corrupt JPEG data")
    with pytest.raises(InputError, match=r"corrupt\.jpg: damaged image file \(Corrupt JPEG"):
        load_image(bad)


def _fault(tmp, case):
    """(argv without --out, expected message) of one fault's input, built in ``tmp``."""
    chess = [str(p) for p in chess_files()]
    board = ["--chessboard", "9x6", "--square", "0.025"]
    left01 = CHESS / "left01.jpg"
    if case.startswith("duplicate"):
        same = tmp / "same.jpg"
        if case == "duplicate-symlink":
            same.symlink_to(CHESS / "left05.jpg")
        elif case == "duplicate-contents":
            shutil.copyfile(CHESS / "left05.jpg", same)
        elif case == "duplicate-spelling":
            same = CHESS / ".." / CHESS.name / "left05.jpg"
        else:
            return [str(CHESS), str(CHESS), *board], "left01.jpg: given twice; a view counted twice"
        how = "the same contents as" if case == "duplicate-contents" else "the same file as"
        return [*chess, str(same), *board], f"{same}: {how} {CHESS / 'left05.jpg'}"
    if case.startswith("chessboard-"):
        size = case.split("-")[1]
        message = f"--chessboard {size}: each inner-corner count must be at least 3"
        return [*chess, "--chessboard", size, "--square", "0.025"], message
    if case.startswith("subpix-"):
        window = case.split("-")[1]
        if window == "charuco":
            argv = [chess[0], "--charuco", "5x7", "--square", "0.04", "--marker", "0.02"]
            return [*argv, "--subpix-window", "5"], "--subpix-window: only a chessboard's"
        # left02.jpg's spacing is the smallest, 21.8 px: the largest window all allow is 11;
        # 12 is too large for it alone (the next smallest spacing is 25.3 px)
        message = (
            f"--subpix-window {window}: more than half the corner spacing in "
            f"{1 if window == '12' else 13} of the 13 images with the board (smallest 21.8 px, "
            f"in {CHESS / 'left02.jpg'}), so the corner search can slide onto the neighbouring "
            "corner; give at most 11"
        )
        return [*chess, *board, "--subpix-window", window], message
    if case.startswith("truncated-"):
        suffix = case.split("-")[1]
        if suffix == "png":
            data = cv2.imencode(".png", load_image(left01))[1].tobytes()
        else:
            data = left01.read_bytes()
        path = tmp / f"trunc.{suffix}"
        path.write_bytes(data[: len(data) // 2])
        # a truncated PNG made libpng print "libpng error: Read Error" first; a truncated
        # JPEG was listed as "no board found"
        return [str(path), *chess[1:], *board], f"trunc.{suffix}: cannot be read as an image, "
    if case.startswith("square-"):
        square = case.split("-", 1)[1]
        return [*chess, "--chessboard", "9x6", "--square", square], "board square: "
    if case == "tiny-image":
        cv2.imwrite(str(tmp / "tiny.png"), np.zeros((5, 5), np.uint8))
        return [str(tmp / "tiny.png"), *chess, *board], "tiny.png: 5x5 px is too small for a"
    if case == "dictionary-with-chessboard":
        argv = [*chess, *board, "--dictionary", "DICT_4X4_50"]
        return argv, "--dictionary: a chessboard has no markers; did you mean --charuco?"
    assert case == "legacy-with-chessboard"
    argv = [*chess, *board, "--legacy-pattern"]
    return argv, "--legacy-pattern: a chessboard has no markers; did you mean --charuco?"


@needs_chess
@pytest.mark.parametrize(
    "case",
    [
        # 1: a view counted twice (every sigma too small by sqrt 2)
        "duplicate-folder",
        "duplicate-spelling",
        "duplicate-symlink",
        "duplicate-contents",
        # 3: OpenCV's detector needs 3 inner corners each way (a cv2.error traceback before)
        "chessboard-2x2",
        "chessboard-3x2",
        "chessboard-9x2",
        # 4: cornerSubPix's window (1000: a cv2.error traceback; 30: fx 20 % off, silently)
        "subpix-1000",
        "subpix-30",
        "subpix-12",
        "subpix-charuco",
        # 5: damaged files and a square outside any real board (a numpy warning before)
        "truncated-png",
        "truncated-jpg",
        "square-1e300",
        "square-1e-300",
        # 6: an image too small for the board, named
        "tiny-image",
        # 7: ChArUco options with a chessboard, refused like --marker
        "dictionary-with-chessboard",
        "legacy-with-chessboard",
    ],
)
def test_cli_fault_is_refused_in_one_line_on_the_terminal(tmp_path, capfd, case):
    # capfd, not capsys: libpng and libjpeg write to file descriptor 2 directly
    argv, message = _fault(tmp_path, case)
    out = tmp_path / "camera.toml"
    rc = main(["calibrate", "camera", *argv, "--out", str(out)])
    lines = capfd.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(lines) == 1, lines
    assert lines[0].startswith("stabfit calibrate: error: "), lines
    assert message in lines[0], lines[0]
    assert not out.exists()
