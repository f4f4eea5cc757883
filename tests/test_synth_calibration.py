"""Calibration footage: boards seen through the rig's mirrored camera, wind-off frames."""

import cv2
import numpy as np
import pytest

from synth._calibration_footage import CHARUCO, board_views, write_calibration_footage
from synth._errors import InputError
from synth._rigfile import seed_rig
from tracking._calibrate import BoardSpec, detect_board
from tracking._geometry import load_geometry


def test_chessboard_views_put_corners_where_the_camera_projects_them():
    camera = seed_rig().geometry.camera
    board = BoardSpec.chessboard(9, 6, 0.05)
    views = board_views(camera, {"kind": "chessboard", "size": (9, 6), "square": 0.05}, 3, seed=1)
    assert len(views) == 3
    for view in views:
        # The recording is mirrored: flipped back, it is the virtual camera's image.
        detection = detect_board(view.image[:, ::-1].copy(), board)
        truth, _ = cv2.projectPoints(
            board.object_points, view.rvec, view.tvec, camera.matrix, camera.distortion
        )
        err = np.linalg.norm(detection.corners - truth.reshape(-1, 2), axis=1)
        # Anti-aliased renders with 1.5 grey levels of noise: sub-pixel corners within 0.2 px.
        assert err.max() < 0.2
        # Detected unflipped, the corners are the mirror images x -> width - 1 - x.
        flipped = truth.reshape(-1, 2).copy()
        flipped[:, 0] = camera.width - 1 - flipped[:, 0]
        raw = detect_board(view.image, board)
        if raw.n_corners == board.n_corners:
            d = np.linalg.norm(flipped[:, None] - raw.corners[None], axis=2).min(axis=1)
            assert d.max() < 0.2


def test_charuco_views_are_detected():
    camera = seed_rig().geometry.camera
    spec = BoardSpec.charuco(5, 7, 0.08, 0.04, "DICT_6X6_250")
    views = board_views(camera, CHARUCO, 2, seed=2)
    for view in views:
        detection = detect_board(view.image[:, ::-1].copy(), spec)
        assert detection.n_corners >= 20  # of 24 inner corners


def test_calibration_footage_folder(tmp_path):
    out = write_calibration_footage(
        tmp_path / "cal", n_views=2, wind_off_deg=[(0, 0), (10, -5), (-20, 15)], seed=3
    )
    assert sorted(p.name for p in out.iterdir()) == [
        "board_poses.csv", "charuco", "chessboard", "meta.json", "rig.toml", "wind_off",
    ]  # fmt: skip
    poses = (out / "board_poses.csv").read_text().splitlines()
    assert poses[0] == "board,file,rx,ry,rz,tx,ty,tz" and len(poses) == 5
    truth = (out / "wind_off" / "truth.csv").read_text().splitlines()
    rows = [line.split(",") for line in truth if not line.startswith("#")]
    header, rows = rows[0], rows[1:]
    alpha = [float(r[header.index("alpha_rad")]) for r in rows]
    beta = [float(r[header.index("beta_rad")]) for r in rows]
    np.testing.assert_allclose(np.degrees(alpha), [0, 10, -20], atol=1e-12)
    np.testing.assert_allclose(np.degrees(beta), [0, -5, 15], atol=1e-12)
    assert len(list((out / "wind_off" / "frames").iterdir())) == 3
    assert load_geometry(out / "rig.toml") == seed_rig().geometry


def test_bad_calibration_settings(tmp_path):
    with pytest.raises(InputError, match="n_views: expected a positive integer"):
        board_views(seed_rig().geometry.camera, n_views=0)
    with pytest.raises(InputError, match="wind_off_deg: give at least two"):
        write_calibration_footage(tmp_path / "x", wind_off_deg=[(0, 0)])
    assert not (tmp_path / "x").exists()


def test_cli_calibration_footage(tmp_path, capsys):
    from stabfit.cli import main

    out = tmp_path / "cal"
    assert main(["synth", "--calibration", "--views", "1", "--out", str(out), "--quiet"]) == 0
    assert "calibration footage" in capsys.readouterr().out
    assert len(list((out / "chessboard").iterdir())) == 1
    assert len(list((out / "wind_off" / "frames").iterdir())) == 17
