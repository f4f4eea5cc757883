"""Pose, registration, identification and the Cramer-Rao bound, on exact projections."""

import numpy as np
import pytest

from tracking._identify import PatternGrid, identify_fiducials, identify_marks
from tracking._pose import MarkProjector, angle_crb, solve_pose, spot_information
from tracking._register import fit_registration, identity
from tracking._seed_rig import default_geometry


@pytest.fixture(scope="module")
def geometry():
    return default_geometry()


def block_cov(sd, m):
    return np.eye(2 * m) * sd**2


@pytest.mark.parametrize("zeros", [(0.0, 0.0), (0.012, -0.03)])
def test_fast_projector_equals_the_geometry(geometry, zeros):
    g = geometry.replace(zero_alpha=zeros[0], zero_beta=zeros[1], pivot=[0.002, -0.001, 0.003])
    project = MarkProjector(g)
    for alpha, beta in [(0.0, 0.0), (0.5, -0.4), (-0.7, 0.69)]:
        pix, jac = project(alpha, beta)
        ref_pix, ref_jac = g.project_marks(alpha, beta, jacobian=True)
        np.testing.assert_allclose(pix, ref_pix, rtol=0, atol=1e-9)
        np.testing.assert_allclose(jac, ref_jac, rtol=1e-12, atol=1e-9)


def test_pose_round_trip_from_exact_marks(geometry):
    rng = np.random.default_rng(0)
    for _ in range(20):
        alpha, beta = rng.uniform(-0.7, 0.7, 2)
        marks = geometry.project_marks(alpha, beta)
        start = np.array([alpha, beta]) + rng.normal(0, 0.03, 2)
        pose = solve_pose(geometry, marks, block_cov(0.01, len(marks)), *start)
        assert pose.success
        # exact input: the solution is the truth to rounding (1e-12 rad tolerance on a
        # Gauss-Newton that stops at 1e-12 rad steps)
        assert abs(pose.alpha - alpha) < 1e-10 and abs(pose.beta - beta) < 1e-10
        assert pose.used.all()


def test_pose_sigma_matches_monte_carlo_scatter(geometry):
    rng = np.random.default_rng(1)
    alpha, beta = 0.3, -0.2
    exact = geometry.project_marks(alpha, beta)
    sd = 0.05
    est, sig = [], []
    for _ in range(400):
        marks = exact + rng.normal(0, sd, exact.shape)
        pose = solve_pose(geometry, marks, block_cov(sd, len(marks)), alpha, beta)
        est.append([pose.alpha - alpha, pose.beta - beta])
        sig.append(pose.sigma)
    est, sig = np.array(est), np.array(sig)
    ratio = np.sqrt(np.mean(est**2, axis=0)) / sig.mean(axis=0)
    # 400 draws: the RMS is known to ~3.5 %; allow 12 %
    assert np.all(np.abs(ratio - 1) < 0.12), ratio


def test_pose_drops_a_wrong_mark_and_tolerates_missing_ones(geometry):
    alpha, beta = -0.25, 0.4
    marks = geometry.project_marks(alpha, beta)
    marks[2] += (3.0, -2.0)  # a detection on the wrong spot
    marks[5] = np.nan  # a lost mark
    pose = solve_pose(geometry, marks, block_cov(0.02, len(marks)), 0.0, 0.0)
    assert pose.success
    assert not pose.used[2] and not pose.used[5] and pose.used.sum() == 5
    assert abs(pose.alpha - alpha) < 1e-9 and abs(pose.beta - beta) < 1e-9


def test_pose_needs_enough_marks(geometry):
    marks = geometry.project_marks(0.1, 0.1)
    marks[:5] = np.nan
    pose = solve_pose(geometry, marks, block_cov(0.02, len(marks)), 0.1, 0.1, min_marks=3)
    assert not pose.success
    assert pose.message == "2 usable marks; a pose needs 3"
    assert np.isnan(pose.alpha)


def test_registration_recovers_a_similarity_and_its_inverse():
    rng = np.random.default_rng(2)
    reg0 = identity(640, 480)
    nominal = rng.uniform([20, 20], [620, 460], (5, 2))
    phi, k, shift = 2e-3, 1.001, np.array([0.4, -0.3])
    c = reg0.centre
    rot = k * np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    # the film moved: recorded = S^-1(nominal), i.e. nominal = rot (recorded - c) + c + shift
    recorded = (nominal - c - shift) @ np.linalg.inv(rot).T + c
    cov = np.tile(np.eye(2) * 1e-4, (5, 1, 1))
    reg = fit_registration(recorded, nominal, cov, 640, 480)
    assert reg.n_used == 5
    np.testing.assert_allclose(reg.apply(recorded), nominal, atol=1e-9)
    np.testing.assert_allclose(reg.inverse_apply(nominal), recorded, atol=1e-9)
    assert reg.rotation == pytest.approx(phi, abs=1e-12)
    assert reg.scale == pytest.approx(k, abs=1e-12)
    # one fiducial: a shift only; none: the identity
    one = fit_registration(
        np.where(np.arange(5)[:, None] == 0, recorded, np.nan), nominal, cov, 640, 480
    )
    assert one.n_used == 1 and one.params[0] == 1.0 and one.params[1] == 0.0
    none = fit_registration(np.full((5, 2), np.nan), nominal, cov, 640, 480)
    assert none.n_used == 0 and np.array_equal(none.params, [1.0, 0.0, 0.0, 0.0])


def test_registration_covariance_matches_scatter():
    rng = np.random.default_rng(3)
    nominal = np.array([[40.0, 40.0], [600.0, 40.0], [600.0, 440.0], [40.0, 440.0], [320, 25]])
    sd = 0.05
    cov = np.tile(np.eye(2) * sd**2, (5, 1, 1))
    probe = np.array([[320.0, 240.0], [500.0, 100.0]])
    mapped, covs = [], None
    for _ in range(500):
        reg = fit_registration(nominal + rng.normal(0, sd, (5, 2)), nominal, cov, 640, 480)
        m, full = reg.apply(probe, np.zeros((2, 2, 2)))
        mapped.append(m.reshape(-1))
        covs = full
    scatter = np.std(mapped, axis=0)
    ratio = scatter / np.sqrt(np.diag(covs))
    # 500 draws: sd known to ~3 %; allow 12 %
    assert np.all(np.abs(ratio - 1) < 0.12), ratio


def test_identification_from_the_pattern(geometry):
    rng = np.random.default_rng(4)
    grid = PatternGrid(geometry)
    for _ in range(10):
        alpha, beta = rng.uniform(-0.7, 0.7, 2)
        marks = geometry.project_marks(alpha, beta)
        keep = rng.permutation(len(marks))[:5]  # two marks missing
        stray = rng.uniform([50, 50], [590, 430], (3, 2))  # three spots that are no mark
        cand = np.vstack([marks[keep], stray])
        a, b, assigned, _ = identify_marks(grid, cand, gate=9.0)
        # the grid is 1.5 deg: the best node is within a grid step of the truth
        assert abs(a - alpha) < np.radians(1.6) and abs(b - beta) < np.radians(1.6)
        for k in range(len(marks)):
            if k in keep:
                np.testing.assert_array_equal(assigned[k], marks[k])
            else:
                stray_hit = np.any(np.all(np.isclose(assigned[k], stray), axis=1))
                assert np.all(np.isnan(assigned[k])) or stray_hit


def test_identify_fiducials_by_proximity(geometry):
    nominal = geometry.project_fiducials()
    cand = np.vstack([nominal[[0, 2, 3]] + 1.5, [[320.0, 240.0]]])
    fids, taken = identify_fiducials(cand, nominal, gate=10.0)
    np.testing.assert_array_equal(fids[[0, 2, 3]], cand[:3])
    assert np.all(np.isnan(fids[[1, 4]]))
    assert taken.tolist() == [True, True, True, False]


def test_crb_is_reached_by_the_pose_from_spot_limited_marks(geometry):
    # With marks whose centres scatter exactly at their information limit, the pose's
    # scatter equals the bound (the estimator is efficient for a linearised model).
    rng = np.random.default_rng(5)
    info = spot_information(3.5, 0.7, 220.0, 15.0, 1.3, 255.0, 0.05)
    sd = 1 / np.sqrt(info)
    assert 0.003 < sd < 0.01  # px: the localisation limit of DESIGN.md's formula, order-wise
    alpha, beta = 0.2, 0.1
    crb = angle_crb(geometry, alpha, beta, np.full(7, info))
    exact = geometry.project_marks(alpha, beta)
    errs = []
    for _ in range(300):
        pose = solve_pose(
            geometry, exact + rng.normal(0, sd, exact.shape), block_cov(sd, 7), alpha, beta
        )
        errs.append([pose.alpha - alpha, pose.beta - beta])
    ratio = np.sqrt(np.mean(np.square(errs), axis=0) / np.diag(crb))
    assert np.all(np.abs(ratio - 1) < 0.13), ratio  # 300 draws: ~4 % standard error
    # nuisance jitter parameters can only loosen the bound
    with_jitter = angle_crb(geometry, alpha, beta, np.full(7, info), np.full(5, info))
    assert np.all(np.diag(with_jitter) >= np.diag(crb) * (1 - 1e-12))


def test_spot_information_matches_the_localisation_formula():
    # DESIGN.md: sigma_x >= (sigma_n / C) sqrt(2 sigma_e / (sqrt(pi) R)) for uniform noise;
    # with a level-independent noise (floor huge) the numeric information agrees within a
    # few per cent for R >> sigma_e.
    radius, blur, contrast, noise = 6.0, 0.7, 200.0, 2.0
    info = spot_information(radius, blur, contrast, 20.0, noise, 255.0, 1e9)
    formula = (noise / contrast) * np.sqrt(2 * blur / (np.sqrt(np.pi) * radius))
    # quantisation (1/12 grey^2) adds to the 4 grey^2 noise: 2 % in variance
    assert 1 / np.sqrt(info) == pytest.approx(formula * np.sqrt(1 + 1 / 48), rel=0.03)


@pytest.mark.parametrize(
    "change",
    [
        {},
        {"matrix": [[800.0, 3.0, 322.0], [0.0, 790.0, 236.0], [0.0, 0.0, 1.0]]},
        {"distortion": [-0.08, 0.05, 4e-4, -3e-4, 0.01, 0.02, -0.01, 0.005]},
        {"mirrored": False},
    ],
)
def test_compiled_gauss_newton_equals_the_camera_model(geometry, change):
    # The compiled pose kernel re-implements OpenCV's projection for speed; it must give the
    # solution and covariance the general path (cv2.projectPoints) gives, to rounding.
    g = geometry.replace(camera=geometry.camera.replace(**change), zero_alpha=0.01)
    rng = np.random.default_rng(6)
    marks = g.project_marks(0.3, -0.4) + rng.normal(0, 0.05, (7, 2))
    fast, general = MarkProjector(g), MarkProjector(g)
    general.compiled = False
    assert fast.compiled
    a = solve_pose(fast, marks, block_cov(0.05, 7), 0.25, -0.35)
    b = solve_pose(general, marks, block_cov(0.05, 7), 0.25, -0.35)
    assert abs(a.alpha - b.alpha) < 1e-14 and abs(a.beta - b.beta) < 1e-14
    np.testing.assert_allclose(a.cov, b.cov, rtol=1e-9)
    np.testing.assert_allclose(a.residuals, b.residuals, atol=1e-9)
    assert a.chi2 == pytest.approx(b.chi2, rel=1e-9)
    # the compiled projection the tracker centres its windows on
    np.testing.assert_allclose(fast.pixels(0.3, -0.4), g.project_marks(0.3, -0.4), atol=1e-9)
    assert np.array_equal(general.pixels(0.3, -0.4), g.project_marks(0.3, -0.4))


def test_compiled_pose_fails_and_rejects_as_the_general_path(geometry):
    fast, general = MarkProjector(geometry), MarkProjector(geometry)
    general.compiled = False
    marks = geometry.project_marks(0.2, 0.1)
    bad = block_cov(0.05, len(marks))
    bad[2, 2] = -1.0
    for project in (fast, general):
        pose = solve_pose(project, marks, bad, 0.2, 0.1)
        assert not pose.success and pose.message == "mark covariance not positive definite"
    # a mark 3 px off (60 sigma) is dropped, the same one on both paths
    off = marks.copy()
    off[2] += 3.0
    a = solve_pose(fast, off, block_cov(0.05, len(marks)), 0.2, 0.1)
    b = solve_pose(general, off, block_cov(0.05, len(marks)), 0.2, 0.1)
    assert a.success and not a.used[2] and a.used.sum() == len(marks) - 1
    assert np.array_equal(a.used, b.used)
    assert abs(a.alpha - b.alpha) < 1e-14 and abs(a.beta - b.beta) < 1e-14
    np.testing.assert_allclose(a.residuals, b.residuals, atol=1e-9)
