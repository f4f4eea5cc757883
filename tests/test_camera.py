import numpy as np
import pytest

from tracking._camera import Camera
from tracking._errors import InputError


def make_camera(**changes):
    fields = dict(
        width=640,
        height=480,
        matrix=[[810.0, 0.0, 318.3], [0.0, 790.0, 244.1], [0.0, 0.0, 1.0]],
        distortion=[-0.12, 0.06, 0.001, -0.0007, 0.01],
        mirrored=False,
        rvec=[0.02, -0.03, 0.01],
        tvec=[0.01, -0.02, 1.5],
        frame_rate=250.0,
    )
    fields.update(changes)
    return Camera(**fields)


def reference_projection(camera, points):
    """OpenCV's pinhole + k1 k2 p1 p2 k3 model written out independently of cv2."""
    theta = np.linalg.norm(camera.rvec)
    k = camera.rvec / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rotation = np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx
    xc = points @ rotation.T + camera.tvec
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    k1, k2, p1, p2, k3 = camera.distortion
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    fx, s, cx = camera.matrix[0]
    fy, cy = camera.matrix[1, 1], camera.matrix[1, 2]
    u = fx * xd + s * yd + cx
    v = fy * yd + cy
    if camera.mirrored:
        u = camera.width - 1 - u
    return np.column_stack([u, v])


@pytest.mark.parametrize("mirrored", [False, True])
def test_project_matches_written_out_model(mirrored):
    rng = np.random.default_rng(1)
    camera = make_camera(mirrored=mirrored)
    points = rng.uniform([-0.4, -0.3, -0.2], [0.4, 0.3, 0.4], size=(50, 3))
    # Both are double-precision evaluations of the same formula: 1e-9 px is rounding only.
    np.testing.assert_allclose(
        camera.project(points), reference_projection(camera, points), atol=1e-9
    )


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"mirrored": True},
        {"distortion": [-0.1, 0.05, 0.001, -0.0007]},
        {"distortion": [-0.08, 0.05, 4e-4, -3e-4, 0.01, 0.02, -0.01, 0.005], "mirrored": True},
        {"distortion": [-0.08, 0.05, 4e-4, -3e-4, 0.01, 0.02, -0.01, 0.005, 1e-3, 0, 0, 0]},
    ],
)
def test_project_many_is_project(changes):
    rng = np.random.default_rng(2)
    camera = make_camera(**changes)
    points = rng.uniform([-0.4, -0.3, -0.2], [0.4, 0.3, 0.4], size=(200, 3))
    np.testing.assert_allclose(camera.project_many(points), camera.project(points), atol=1e-9)


def test_pixel_centre_and_mirror_convention():
    # With no distortion and an identity pose, a point on the optical axis lands on the
    # principal point, in pixel coordinates whose origin is the centre of the top-left pixel;
    # the mirror sends column x to width - 1 - x (so the centre column stays put).
    camera = make_camera(distortion=[0, 0, 0, 0, 0], rvec=[0, 0, 0], tvec=[0, 0, 0])
    np.testing.assert_allclose(camera.project([0.0, 0.0, 2.0]), [318.3, 244.1], atol=1e-12)
    flipped = camera.replace(mirrored=True)
    np.testing.assert_allclose(flipped.project([0.0, 0.0, 2.0]), [639 - 318.3, 244.1], atol=1e-12)
    centred = flipped.replace(matrix=[[800, 0, 319.5], [0, 800, 239.5], [0, 0, 1]])
    np.testing.assert_allclose(centred.project([0.0, 0.0, 1.0]), [319.5, 239.5], atol=1e-12)


@pytest.mark.parametrize("mirrored", [False, True])
def test_jacobians_match_finite_differences(mirrored):
    rng = np.random.default_rng(2)
    camera = make_camera(mirrored=mirrored)
    points = rng.uniform([-0.3, -0.3, -0.1], [0.3, 0.3, 0.3], size=(6, 3))
    pixels, d_points, d_pose = camera.project_with_jacobian(points)
    np.testing.assert_allclose(pixels, camera.project(points), atol=1e-12)
    h = 1e-6
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        fd = (camera.project(points + step) - camera.project(points - step)) / (2 * h)
        # Central differences: truncation ~h^2 * f''' and rounding ~1e-13/h; 1e-5 px/length
        # relative to derivatives of ~500 px/length is far above both.
        np.testing.assert_allclose(d_points[:, :, j], fd, rtol=1e-6, atol=1e-5)
    pose = np.concatenate([camera.rvec, camera.tvec])
    for j in range(6):
        plus, minus = pose.copy(), pose.copy()
        plus[j] += h
        minus[j] -= h
        cp = camera.replace(rvec=plus[:3], tvec=plus[3:])
        cm = camera.replace(rvec=minus[:3], tvec=minus[3:])
        fd = (cp.project(points) - cm.project(points)) / (2 * h)
        np.testing.assert_allclose(d_pose[:, :, j], fd, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("mirrored", [False, True])
def test_normalized_inverts_project(mirrored):
    rng = np.random.default_rng(3)
    camera = make_camera(mirrored=mirrored)
    points = rng.uniform([-0.3, -0.25, -0.1], [0.3, 0.25, 0.3], size=(40, 3))
    rays = camera.normalized(camera.project(points))
    xc = camera.to_camera(points)
    # The iterative undistortion converges to 1e-12 in pixels; 1e-9 in normalized units
    # (~1e-6 px) leaves room for the conditioning of the distortion model.
    np.testing.assert_allclose(rays, xc[:, :2] / xc[:, 2:], atol=1e-9)


def test_pixel_radius_and_position():
    camera = make_camera(rvec=[0, 0, 0], tvec=[0, 0, 2.0], distortion=[0, 0, 0, 0, 0])
    np.testing.assert_allclose(camera.position_T, [0, 0, -2.0])
    # f = sqrt(810 * 790); a mark of radius 0.01 at depth 2 subtends f * 0.01 / 2.
    expected = np.sqrt(810 * 790) * 0.01 / 2.0
    assert camera.pixel_radius([0, 0, 0], 0.01) == pytest.approx(expected, rel=1e-12)


def test_equality_and_frozen():
    a, b = make_camera(), make_camera()
    assert a == b
    assert a != a.replace(mirrored=True)
    with pytest.raises(AttributeError):
        a.width = 10
    with pytest.raises(ValueError):
        a.matrix[0, 0] = 1.0


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"width": 0}, "camera width: expected a positive integer"),
        ({"height": 480.5}, "camera height: expected a positive integer"),
        ({"matrix": [[800, 0, 320], [0, 800, 240]]}, "camera matrix: expected shape (3, 3)"),
        ({"matrix": [[-800, 0, 320], [0, 800, 240], [0, 0, 1]]}, "fx and fy must be positive"),
        ({"matrix": [[800, 0, 320], [0, 800, 240], [0, 0, 2]]}, "expected [[fx, s, cx]"),
        ({"distortion": [0.1, 0.0, 0.0]}, "camera distortion: expected a list of 5 numbers"),
        ({"distortion": [0.1, "x", 0, 0, 0]}, "camera distortion: expected numbers"),
        ({"rvec": [0, 0]}, "camera rvec: expected shape (3,)"),
        ({"tvec": [0, float("nan"), 1]}, "camera tvec: every entry must be finite"),
        ({"mirrored": "yes"}, "camera mirrored: expected true or false"),
        ({"frame_rate": -1.0}, "camera frame_rate: expected a positive number"),
    ],
)
def test_bad_camera(changes, message):
    with pytest.raises(InputError) as info:
        make_camera(**changes)
    assert message in str(info.value)
    assert "\n" not in str(info.value)
