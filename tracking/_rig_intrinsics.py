"""Camera intrinsics in the rig calibration: read from a camera file, with their covariance.

The adjustment moves the intrinsics along the principal axes of their prior covariance
(:func:`_intrinsics_basis`), so that a camera file's uncertainty is the prior they keep.
"""

import tomllib
from pathlib import Path

import numpy as np

from tracking._camera import Camera
from tracking._errors import InputError


def _intrinsics_vector(camera):
    """``fx fy cx cy k1 k2 p1 p2 k3`` of a camera (the order of ``calibrate camera``).

    A 4-coefficient distortion has k3 = 0; coefficients past k3 are not among them.
    """
    k = camera.matrix
    dist = np.zeros(5)
    given = np.ravel(camera.distortion)[:5]
    dist[: len(given)] = given
    return np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2], *dist])


def _matrix_and_distortion(camera, v):
    """Camera matrix and distortion with ``fx fy cx cy k1 k2 p1 p2 k3`` from ``v``.

    Any further distortion coefficients of ``camera`` (k4 ...) are kept as they are.
    """
    matrix = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
    given = np.ravel(camera.distortion)
    dist = np.concatenate([np.asarray(v[4:9], dtype=float), given[5:]])
    return matrix, dist


def _with_intrinsics(camera, v):
    matrix, dist = _matrix_and_distortion(camera, v)
    return camera.replace(matrix=matrix, distortion=dist)


def _intrinsics_basis(covariance):
    """``B`` (9, R) with ``B @ B.T`` the intrinsics' covariance, or None when it is zero.

    From the eigenvectors of the correlation matrix, scaled back by the standard
    deviations: a fixed intrinsic (sd 0) and a direction the covariance does not have
    (``fx`` moving with ``fy`` at a fixed aspect ratio) add no parameter; every other one is
    re-estimated with its camera-file prior. (Eigenvectors of the covariance itself mix
    px^2 with the distortion's unitless squares: a cut relative to its largest eigenvalue,
    some 1e4 px^2, dropped the tangential coefficients' 1e-9 and held them fixed.)
    """
    if covariance is None:
        return None
    cov = 0.5 * (np.asarray(covariance, float) + np.asarray(covariance, float).T)
    sd, free, corr = _correlation(cov)
    if not free.any():
        return None
    values, vectors = np.linalg.eigh(corr)
    keep = values > 1e-12 * float(values.max())
    basis = np.zeros((len(sd), int(keep.sum())))
    basis[free] = sd[free, None] * vectors[:, keep] * np.sqrt(values[keep])
    return basis


def _correlation(cov):
    """Standard deviations, which of them are non-zero, and the correlation matrix of those.

    The scale-free form of a covariance whose entries mix px^2 with unitless squares.
    """
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    free = sd > 0
    return sd, free, cov[np.ix_(free, free)] / np.outer(sd[free], sd[free])


def _intrinsics_covariance(source):
    """Covariance (9, 9) of a camera file's intrinsics, or None when it gives none.

    ``[camera.calibration] covariance`` (written by ``stabfit calibrate camera``), else the
    squares of its ``std_matrix`` / ``std_distortion`` on the diagonal.
    """
    from tracking._calibrate import INTRINSICS

    try:
        table = tomllib.loads(Path(source).read_text(encoding="utf-8"))["camera"]["calibration"]
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    if not isinstance(table, dict):
        return None
    if not {"covariance", "std_matrix", "std_distortion"} & table.keys():
        return None  # a calibration table without uncertainties: the intrinsics held exact
    try:
        if table.get("covariance_order") == list(INTRINSICS):
            cov = np.array(table["covariance"], dtype=float)
        else:
            s, sd = np.array(table["std_matrix"], float), np.array(table["std_distortion"], float)
            cov = np.diag(np.concatenate([[s[0, 0], s[1, 1], s[0, 2], s[1, 2]], sd[:5]]) ** 2)
    except (KeyError, TypeError, ValueError, IndexError):
        raise InputError(
            f"{source}: [camera.calibration] covariance or std_matrix/std_distortion are "
            "malformed; give a `stabfit calibrate camera` output"
        ) from None
    if cov.shape != (9, 9) or not np.all(np.isfinite(cov)):
        raise InputError(
            f"{source}: [camera.calibration] covariance must be a finite 9x9 matrix "
            f"({', '.join(INTRINSICS)})"
        )
    if not _positive_semidefinite(cov):
        raise InputError(
            f"{source}: [camera.calibration] covariance is not a covariance (a negative "
            "variance, or correlations beyond +-1); give a `stabfit calibrate camera` output"
        )
    return cov


def _positive_semidefinite(cov):
    """Whether ``cov`` is symmetric with no negative variance along any direction.

    Tested on its correlation matrix (unitless), to the rounding of the nine digits or so
    a camera file keeps.
    """
    if not np.allclose(cov, cov.T, rtol=1e-6, atol=0.0):
        return False
    if np.any(np.diag(cov) < 0):
        return False
    _, free, corr = _correlation(cov)
    if np.any(cov[~free] != 0.0):  # a fixed intrinsic correlated with another
        return False
    return not free.any() or float(np.linalg.eigvalsh(corr).min()) > -1e-6


def _intrinsics(camera, source):
    """``camera`` with the intrinsics (size, matrix, distortion) of a camera file or Camera."""
    if isinstance(source, Camera):
        keys = {k: getattr(source, k) for k in ("width", "height", "matrix", "distortion")}
        return camera.replace(**keys)
    path = Path(source)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(
            f"{path}: camera file not found; give a `calibrate camera` output"
        ) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: cannot read the camera file ({exc})") from None
    table = data.get("camera")
    if not isinstance(table, dict):
        raise InputError(f"{path}: no [camera] table; give a `stabfit calibrate camera` output")
    for key in ("width", "height", "matrix", "distortion"):
        if key not in table:
            raise InputError(f"{path}: [camera] has no {key!r}; give a `calibrate camera` output")
    try:
        return camera.replace(**{k: table[k] for k in ("width", "height", "matrix", "distortion")})
    except InputError as exc:
        raise InputError(f"{path}: [{exc}".replace("[camera ", "[camera] ", 1)) from None
