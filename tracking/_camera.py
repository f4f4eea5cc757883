"""The camera model shared by the tracker and the renderer.

A plane-mirror view is described as a *virtual* camera behind the model looking upstream
whose recorded image is flipped left-right (``mirrored = true``). The projection is OpenCV's
pinhole model with ``k1 k2 p1 p2 k3`` distortion; a point ``X_T`` of the tunnel frame goes to
the virtual camera frame as ``x_cam = R(rvec) X_T + tvec`` and, when the camera is mirrored,
the virtual camera's pixel ``(x, y)`` is recorded at ``(width - 1 - x, y)``.

Pixel coordinates are ``(x, y) = (column, row)`` with the origin at the centre of the top-left
pixel, as everywhere in stabfit (see docs/rig.md).
"""

from dataclasses import dataclass, fields

import cv2
import numpy as np

from tracking._errors import InputError

_DISTORTION_LENGTHS = (4, 5, 8, 12, 14)
#: The largest width or height [px] a camera may have: 16 times the 4096 px side of
#: today's largest high-speed sensors, and a 65536 x 65536 grey frame is already 4 GiB.
MAX_SIDE = 65536


def _frozen_array(value, shape, name):
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"camera {name}: expected numbers of shape {shape}, got {value!r}"
        ) from None
    if array.shape != shape:
        raise InputError(f"camera {name}: expected shape {shape}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"camera {name}: every entry must be finite, got {array.tolist()}")
    array.flags.writeable = False
    return array


def fields_equal(a, b, cls):
    """``a == b`` for frozen dataclasses holding arrays: every field, arrays element-wise.

    NotImplemented when ``b`` is not a ``cls`` (Python then tries ``b == a``).
    """
    if not isinstance(b, cls):
        return NotImplemented
    return all(
        np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
        for x, y in ((getattr(a, f.name), getattr(b, f.name)) for f in fields(cls))
    )


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated (virtual) camera.

    Parameters
    ----------
    width, height : int
        Image size [px].
    matrix : array_like of shape (3, 3)
        OpenCV camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    distortion : array_like of shape (5,)
        OpenCV distortion coefficients ``k1 k2 p1 p2 k3`` (4, 8, 12 or 14 entries are also
        accepted, in OpenCV's order).
    mirrored : bool
        Whether the recorded image is the virtual camera's image flipped left-right.
    rvec : array_like of shape (3,)
        Rodrigues rotation vector of the pose: ``x_cam = R(rvec) X_T + tvec`` [rad].
    tvec : array_like of shape (3,)
        Translation of the pose [length unit of the rig].
    frame_rate : float
        Frame rate used when a frame source carries no timing [frames/s].
    """

    width: int
    height: int
    matrix: np.ndarray
    distortion: np.ndarray
    mirrored: bool
    rvec: np.ndarray
    tvec: np.ndarray
    frame_rate: float

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise InputError(f"camera {name}: expected a positive integer, got {value!r}")
            if value > MAX_SIDE:
                # a typing error: one frame of it would not fit in memory (synth rendering
                # it failed allocating terabytes)
                raise InputError(
                    f"camera {name}: {value} px is more than any camera's {MAX_SIDE} px; "
                    "give the sensor's size in pixels"
                )
            object.__setattr__(self, name, int(value))
        matrix = _frozen_array(self.matrix, (3, 3), "matrix")
        if matrix[0, 0] <= 0 or matrix[1, 1] <= 0:
            raise InputError(f"camera matrix: fx and fy must be positive, got {matrix.tolist()}")
        if matrix[1, 0] != 0 or matrix[2, 0] != 0 or matrix[2, 1] != 0 or matrix[2, 2] != 1:
            raise InputError(
                "camera matrix: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "
                f"got {matrix.tolist()}"
            )
        object.__setattr__(self, "matrix", matrix)
        n_dist = np.size(self.distortion) if np.ndim(self.distortion) == 1 else -1
        if n_dist not in _DISTORTION_LENGTHS:
            raise InputError(
                f"camera distortion: expected a list of 5 numbers [k1, k2, p1, p2, k3] "
                f"(or 4, 8, 12, 14 in OpenCV's order), got {self.distortion!r}"
            )
        object.__setattr__(
            self, "distortion", _frozen_array(self.distortion, (n_dist,), "distortion")
        )
        object.__setattr__(self, "rvec", _frozen_array(self.rvec, (3,), "rvec"))
        object.__setattr__(self, "tvec", _frozen_array(self.tvec, (3,), "tvec"))
        if not isinstance(self.mirrored, bool | np.bool_):
            raise InputError(f"camera mirrored: expected true or false, got {self.mirrored!r}")
        object.__setattr__(self, "mirrored", bool(self.mirrored))
        rate = self.frame_rate
        if isinstance(rate, bool) or not isinstance(rate, int | float | np.number):
            raise InputError(f"camera frame_rate: expected a positive number, got {rate!r}")
        if not np.isfinite(rate) or rate <= 0:
            raise InputError(f"camera frame_rate: expected a positive number, got {rate!r}")
        object.__setattr__(self, "frame_rate", float(rate))
        rotation, _ = cv2.Rodrigues(self.rvec.reshape(3, 1))
        rotation.flags.writeable = False
        object.__setattr__(self, "_rotation", rotation)

    def __eq__(self, other):
        return fields_equal(self, other, Camera)

    __hash__ = None

    @property
    def rotation(self):
        """The rotation ``R`` of ``x_cam = R X_T + tvec``, shape (3, 3)."""
        return self._rotation

    @property
    def focal_length(self):
        """float: geometric-mean focal length ``sqrt(fx fy)`` [px]."""
        return float(np.sqrt(self.matrix[0, 0] * self.matrix[1, 1]))

    @property
    def position_T(self):
        """The (virtual) camera centre in the tunnel frame, shape (3,) [length]."""
        return -self._rotation.T @ self.tvec

    def replace(self, **changes):
        """Return a copy with the given fields replaced."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        fields.update(changes)
        return Camera(**fields)

    def to_camera(self, points_T):
        """Tunnel-frame points in the virtual camera frame.

        Parameters
        ----------
        points_T : array_like of shape (..., 3)
            Points in the tunnel frame T [length].

        Returns
        -------
        ndarray of shape (..., 3)
            The same points in the camera frame (z is the depth along the optical axis).
        """
        points = np.asarray(points_T, dtype=float)
        return points @ self._rotation.T + self.tvec

    def project(self, points_T):
        """Project tunnel-frame points to recorded pixel coordinates.

        Parameters
        ----------
        points_T : array_like of shape (N, 3) or (3,)
            Points in the tunnel frame T [length]; they must lie in front of the camera.

        Returns
        -------
        ndarray of shape (N, 2) or (2,)
            Recorded pixel coordinates (x = column, y = row) [px], origin at the centre of the
            top-left pixel, after the mirror flip when ``mirrored``.
        """
        points = np.asarray(points_T, dtype=float)
        single = points.ndim == 1
        pts = points.reshape(-1, 3)
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        image, _ = cv2.projectPoints(pts, self.rvec, self.tvec, self.matrix, self.distortion)
        image = image.reshape(-1, 2)
        if self.mirrored:
            image[:, 0] = (self.width - 1) - image[:, 0]
        return image[0] if single else image

    def project_many(self, points_T):
        """:meth:`project` of many points at once, in numpy: the same pixels to rounding.

        ``cv2.projectPoints`` also computes every point's derivatives by the pose and the
        intrinsics (called from Python it always does), 15x the projection's cost for the
        acquisition's pattern grid of ~30000 points. Distortion up to OpenCV's rational
        ``k4 k5 k6`` (8 coefficients; the skew ``matrix[0, 1]`` ignored, as OpenCV does);
        thin-prism and tilt terms go through :meth:`project`.

        Parameters
        ----------
        points_T : array_like of shape (N, 3)
            Points in the tunnel frame T [length], in front of the camera.

        Returns
        -------
        ndarray of shape (N, 2)
            Recorded pixel coordinates [px].
        """
        if len(self.distortion) > 8:
            return self.project(np.asarray(points_T, dtype=float).reshape(-1, 3))
        xc = self.to_camera(np.asarray(points_T, dtype=float).reshape(-1, 3))
        x = xc[:, 0] / xc[:, 2]
        y = xc[:, 1] / xc[:, 2]
        coefficients = np.zeros(8)
        coefficients[: len(self.distortion)] = self.distortion
        k1, k2, p1, p2, k3, k4, k5, k6 = coefficients
        r2 = x * x + y * y
        radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        u = self.matrix[0, 0] * xd + self.matrix[0, 2]
        v = self.matrix[1, 1] * yd + self.matrix[1, 2]
        if self.mirrored:
            u = (self.width - 1) - u
        return np.column_stack([u, v])

    def project_with_jacobian(self, points_T):
        """Project points and return the derivatives of the pixels.

        Parameters
        ----------
        points_T : array_like of shape (N, 3)
            Points in the tunnel frame T [length].

        Returns
        -------
        pixels : ndarray of shape (N, 2)
            Recorded pixel coordinates [px] (as :meth:`project`).
        d_points : ndarray of shape (N, 2, 3)
            Derivative of each pixel with respect to its point ``X_T`` [px / length].
        d_pose : ndarray of shape (N, 2, 6)
            Derivative with respect to ``(rvec, tvec)`` [px / rad, px / length].
        """
        pts = np.asarray(points_T, dtype=float).reshape(-1, 3)
        image, jac = cv2.projectPoints(pts, self.rvec, self.tvec, self.matrix, self.distortion)
        image = image.reshape(-1, 2)
        jac = jac.reshape(-1, 2, jac.shape[1])
        d_pose = jac[:, :, :6].copy()
        # x_cam = R X + t, so d px / d X = (d px / d t) R.
        d_points = jac[:, :, 3:6] @ self._rotation
        if self.mirrored:
            image[:, 0] = (self.width - 1) - image[:, 0]
            d_points[:, 0, :] *= -1
            d_pose[:, 0, :] *= -1
        return image, d_points, d_pose

    def pixel_radius(self, points_T, radius):
        """Image radius of a spherical or facing mark: ``sqrt(fx fy) * radius / depth`` [px].

        Parameters
        ----------
        points_T : array_like of shape (..., 3)
            Mark centres in the tunnel frame [length].
        radius : float or array_like of shape (...)
            Mark radii [length].

        Returns
        -------
        ndarray of shape (...)
            Radii in the image [px].
        """
        depth = self.to_camera(points_T)[..., 2]
        return self.focal_length * np.asarray(radius, dtype=float) / depth

    def normalized(self, pixels):
        """Undistorted normalized image coordinates of recorded pixels.

        Parameters
        ----------
        pixels : array_like of shape (N, 2)
            Recorded pixel coordinates [px] (mirror flip included when ``mirrored``).

        Returns
        -------
        ndarray of shape (N, 2)
            ``(x_cam / z_cam, y_cam / z_cam)`` of the rays through the pixels.
        """
        px = np.array(pixels, dtype=float).reshape(-1, 2)
        if self.mirrored:
            px[:, 0] = (self.width - 1) - px[:, 0]
        if px.shape[0] == 0:
            return np.zeros((0, 2))
        # OpenCV's default stops after 5 iterations; iterate to convergence instead.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        out = cv2.undistortPoints(
            px.reshape(-1, 1, 2), self.matrix, self.distortion, None, None, criteria=criteria
        )
        return out.reshape(-1, 2)

    def to_dict(self):
        """The ``[camera]`` table of rig.toml as plain Python values."""
        return {
            "width": self.width,
            "height": self.height,
            "matrix": self.matrix.tolist(),
            "distortion": self.distortion.tolist(),
            "frame_rate": self.frame_rate,
            "mirrored": self.mirrored,
            "rvec": self.rvec.tolist(),
            "tvec": self.tvec.tolist(),
        }
