import tomllib

import numpy as np
import pytest

from tracking._errors import InputError
from tracking._geometry import RigGeometry, body_to_tunnel, geometry_to_toml, load_geometry
from tracking._seed_rig import default_geometry


def test_body_to_tunnel_is_a_rotation_with_the_design_signs():
    rng = np.random.default_rng(10)
    alpha = rng.uniform(-0.8, 0.8, 20)
    beta = rng.uniform(-0.8, 0.8, 20)
    r = body_to_tunnel(alpha, beta)
    assert r.shape == (20, 3, 3)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)
    # DESIGN.md: the model moves along +x_T relative to the air; in B that velocity is
    # (u, v, w) = R_TB^T x_T, and alpha = atan(w / u), beta = asin(v / V) exactly.
    v_b = np.einsum("nji,j->ni", r, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.arctan2(v_b[:, 2], v_b[:, 0]), alpha, atol=1e-14)
    np.testing.assert_allclose(np.arcsin(v_b[:, 1]), beta, atol=1e-14)


def test_signs_nose_up_and_nose_right():
    nose = np.array([1.0, 0.0, 0.0])
    # Positive alpha puts the nose up (-z_T, since z is down).
    assert (body_to_tunnel(0.3, 0.0) @ nose)[2] < 0
    # Nose right (+y_T, starboard) is negative beta.
    assert (body_to_tunnel(0.0, -0.3) @ nose)[1] > 0


def test_unsupported_order():
    with pytest.raises(InputError, match="gimbal order: 'pitch-yaw' is not supported"):
        body_to_tunnel(0.1, 0.2, order="pitch-yaw")


def test_zero_readings_and_pivot():
    g = default_geometry()
    shifted = g.replace(zero_alpha=0.05, zero_beta=-0.02, pivot=[0.01, 0.0, -0.02])
    expected = np.einsum("ij,nj->ni", body_to_tunnel(0.15, -0.02 + 0.1), g.marks_B) + [
        0.01,
        0.0,
        -0.02,
    ]
    np.testing.assert_allclose(shifted.mark_positions_T(0.1, 0.1), expected, atol=1e-15)


def test_mark_jacobian_matches_finite_differences():
    g = default_geometry().replace(zero_alpha=0.01, zero_beta=-0.02)
    for alpha, beta in [(0.0, 0.0), (0.5, -0.3), (-0.6, 0.6)]:
        pixels, jac = g.project_marks(alpha, beta, jacobian=True)
        np.testing.assert_allclose(pixels, g.project_marks(alpha, beta), atol=1e-12)
        h = 1e-6
        fd_a = (g.project_marks(alpha + h, beta) - g.project_marks(alpha - h, beta)) / (2 * h)
        fd_b = (g.project_marks(alpha, beta + h) - g.project_marks(alpha, beta - h)) / (2 * h)
        # ~100-300 px/rad derivatives; central-difference error ~1e-9, rounding ~1e-7.
        np.testing.assert_allclose(jac[:, :, 0], fd_a, atol=1e-5)
        np.testing.assert_allclose(jac[:, :, 1], fd_b, atol=1e-5)


def test_toml_round_trip_is_exact(tmp_path):
    g = default_geometry().replace(zero_alpha=0.0123456789012345, pivot=[1e-3, -2e-4, 1 / 3])
    text = geometry_to_toml(g)
    path = tmp_path / "rig.toml"
    path.write_text(text)
    assert load_geometry(path) == g
    assert load_geometry(tomllib.loads(text)) == g


def test_default_geometry_keeps_marks_in_frame_and_sensitive():
    g = default_geometry()
    cam = g.camera
    assert cam.mirrored and (cam.width, cam.height) == (640, 480)
    assert len(g.model_marks) >= 6 and len(g.fiducials) >= 4
    grid = np.radians(np.linspace(-40, 40, 9))
    worst_condition = 0.0
    for alpha in grid:
        for beta in grid:
            pixels, jac = g.project_marks(alpha, beta, jacobian=True)
            radii = cam.pixel_radius(
                g.mark_positions_T(alpha, beta), [m.radius for m in g.model_marks]
            )
            # Each mark and a surround of 2.5 radii stays inside the image.
            margin = 2.5 * radii
            assert np.all(pixels[:, 0] - margin > 0) and np.all(
                pixels[:, 0] + margin < cam.width - 1
            )
            assert np.all(pixels[:, 1] - margin > 0) and np.all(
                pixels[:, 1] + margin < cam.height - 1
            )
            # Stacked (2M x 2) sensitivity: both angles are seen, at >= 100 px/rad each.
            s = np.linalg.svd(jac.reshape(-1, 2), compute_uv=False)
            assert s[-1] > 100.0
            worst_condition = max(worst_condition, s[0] / s[-1])
    assert worst_condition < 5.0
    # Marks never merge: the closest pair stays > 4 mark radii (~14 px) apart.
    for alpha in grid:
        for beta in grid:
            p = g.project_marks(alpha, beta)
            gaps = np.linalg.norm(p[:, None] - p[None], axis=-1) + 1e9 * np.eye(len(p))
            assert gaps.min() > 14.0
    fid = g.project_fiducials()
    assert np.all((fid > 20) & (fid < [cam.width - 21, cam.height - 21]))
    # The model fills a good part of the frame: base-to-fin-tip spans > 100 px at zero.
    zero = g.project_marks(0.0, 0.0)
    assert np.ptp(zero[:, 1]) > 150 and np.ptp(zero[:, 0]) > 100


def _rig_dict():
    return tomllib.loads(geometry_to_toml(default_geometry()))


def _drop(path):
    def edit(d):
        table = d
        for key in path[:-1]:
            table = table[key]
        del table[path[-1]]

    return edit


def _set(path, value):
    def edit(d):
        table = d
        for key in path[:-1]:
            table = table[key]
        table[path[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_drop(["camera"]), "rig: missing table [camera]"),
        (_drop(["camera", "matrix"]), "rig: [camera]: missing key 'matrix'"),
        (_set(["camera", "widht"], 640), "rig: [camera]: unknown key 'widht'"),
        (_set(["camera", "width"], -5), "rig: [camera] width: expected a positive integer"),
        (_set(["camera", "distortion"], [0.1]), "rig: [camera] distortion: expected a list of 5"),
        (_set(["gimbal", "order"], "roll-pitch"), "[gimbal] order: 'roll-pitch' is not supported"),
        (_drop(["gimbal", "order"]), "rig: [gimbal]: missing key 'order'"),
        (_set(["gimbal", "pivot"], [0, 0]), "[gimbal] pivot: expected a list of 3 numbers"),
        (_set(["gimbal", "zero_alpha"], "0"), "[gimbal] zero_alpha: expected a number"),
        (_drop(["marks"]), "rig: missing table [marks]"),
        (_set(["marks", "model"], []), "no [[marks.model]] entries"),
        (_set(["marks", "extra"], []), "rig: [marks]: unknown key 'extra'"),
        (
            lambda d: d["marks"]["model"][1].pop("radius"),
            "marks.model entry 2: missing key 'radius'",
        ),
        (
            lambda d: d["marks"]["model"][0].update(radius=-1.0),
            "marks.model entry 1: mark 'base_starboard' radius: must be positive",
        ),
        (
            lambda d: d["marks"]["model"][0].update(position=[1, 2]),
            "mark 'base_starboard' position: expected a list of 3 numbers",
        ),
        (
            lambda d: d["marks"]["fiducial"][0].update(polarity="bright"),
            "polarity: expected 'light' or 'dark'",
        ),
        (
            lambda d: d["marks"]["model"][1].update(name="base_starboard"),
            "duplicate mark names ['base_starboard']",
        ),
    ],
)
def test_bad_rig_geometry(edit, message):
    data = _rig_dict()
    edit(data)
    with pytest.raises(InputError) as info:
        load_geometry(data)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_camera_calibration_subtable_is_ignored():
    data = _rig_dict()
    data["camera"]["calibration"] = {
        "board": "chessboard",
        "rms_px": 0.2,
        "images": [{"file": "a"}],
    }
    assert load_geometry(data) == default_geometry()
    data["camera"]["calibration"] = 3
    with pytest.raises(InputError, match=r"calibration must be a table \[camera.calibration\]"):
        load_geometry(data)


def test_bad_rig_files(tmp_path):
    with pytest.raises(InputError, match="rig file not found"):
        load_geometry(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera\nwidth = 3\n")
    with pytest.raises(InputError, match=r"bad.toml: not valid TOML"):
        load_geometry(bad)


def test_geometry_needs_marks():
    g = default_geometry()
    with pytest.raises(InputError, match="no \\[\\[marks.model\\]\\] entries"):
        RigGeometry(camera=g.camera, model_marks=())
