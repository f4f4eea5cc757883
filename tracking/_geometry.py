"""Rig geometry: the camera, the gimbal, the marks on the model and the tunnel fiducials.

This is the geometry part of rig.toml (docs/rig.md): the ``[camera]``, ``[gimbal]``,
``[[marks.model]]`` and ``[[marks.fiducial]]`` tables. Frames and signs follow docs/contracts.md:
tunnel frame T (x upstream, y starboard, z down, origin at the pivot), body frame B (x nose,
y right wing, z down), gimbal order "yaw-pitch" with ``R_TB = Rz(psi) Ry(theta)``,
``alpha = theta`` and ``beta = -psi``.

The gimbal readings that the rig's zero angles refer to are ``theta = alpha + zero_alpha``
and ``-psi = beta + zero_beta``: the marks are fixed in the frame the gimbal carries, and
``zero_alpha`` / ``zero_beta`` are the readings at which the model is at zero incidence.
"""

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stabfit_common import check_table_keys, toml_document, toml_table
from tracking._camera import Camera, fields_equal
from tracking._disc_images import disc_images, rim_offsets
from tracking._errors import InputError
from tracking._rig_view import check_view

GIMBAL_ORDERS = ("yaw-pitch",)
POLARITIES = ("light", "dark")
#: How a mark is imaged: "disc", a flat painted disc of the mark's radius and normal (a
#: foreshortened ellipse whose centre is not the projection of the disc's centre), or
#: "bead", a mark imaged as a circle centred on the projection of its centre.
MARK_SHAPES = ("disc", "bead")
#: Default unit normal of a mark: -x, facing downstream, towards the camera that views the
#: model from behind (the normal of the model's flat base; in T for a fiducial on the
#: test-section frame).
DEFAULT_NORMAL = (-1.0, 0.0, 0.0)

_CAMERA_KEYS = ("width", "height", "matrix", "distortion", "frame_rate", "mirrored", "rvec", "tvec")
_GIMBAL_KEYS = ("order", "pivot", "zero_alpha", "zero_beta")
_MARK_KEYS = ("name", "position", "radius", "polarity", "shape", "normal")


@dataclass(frozen=True, eq=False)
class Mark:
    """A circular reference mark.

    Parameters
    ----------
    name : str
        Unique name of the mark.
    position : array_like of shape (3,)
        Centre, in the body frame B relative to the pivot for a model mark, in the tunnel
        frame T for a fiducial [length].
    radius : float
        Radius of the mark [length].
    polarity : {"light", "dark"}
        "light" on a darker surround or "dark" on a lighter one.
    shape : {"disc", "bead"}
        "disc": a flat disc of ``radius`` with unit ``normal``, imaged as a foreshortened
        ellipse; "bead": imaged as a circle centred on the projection of ``position``.
    normal : array_like of shape (3,)
        Outward unit normal of a disc (in B for a model mark, in T for a fiducial); it is
        normalised here. Default ``(-1, 0, 0)``: facing downstream, towards the camera.
    """

    name: str
    position: np.ndarray
    radius: float
    polarity: str = "light"
    shape: str = "disc"
    normal: np.ndarray = DEFAULT_NORMAL

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"mark name: expected a non-empty string, got {self.name!r}")
        pos = _vector(self.position, f"mark {self.name!r} position")
        object.__setattr__(self, "position", pos)
        radius = _number(self.radius, f"mark {self.name!r} radius")
        if radius <= 0:
            raise InputError(f"mark {self.name!r} radius: must be positive, got {radius!r}")
        object.__setattr__(self, "radius", radius)
        if self.polarity not in POLARITIES:
            raise InputError(
                f"mark {self.name!r} polarity: expected 'light' or 'dark', got {self.polarity!r}"
            )
        if self.shape not in MARK_SHAPES:
            raise InputError(
                f"mark {self.name!r} shape: expected 'disc' or 'bead', got {self.shape!r}"
            )
        normal = _vector(self.normal, f"mark {self.name!r} normal")
        length = float(np.linalg.norm(normal))
        if length < 1e-6:
            raise InputError(f"mark {self.name!r} normal: must be a non-zero vector, got {normal}")
        normal = normal / length
        normal.flags.writeable = False
        object.__setattr__(self, "normal", normal)

    def __eq__(self, other):
        return fields_equal(self, other, Mark)

    __hash__ = None

    def to_dict(self):
        """The mark as a rig.toml table."""
        return {
            "name": self.name,
            "position": self.position.tolist(),
            "radius": self.radius,
            "polarity": self.polarity,
            "shape": self.shape,
            "normal": self.normal.tolist(),
        }


def _number(value, label):
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise InputError(f"{label}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{label}: expected a finite number, got {value!r}")
    return value


def _vector(value, label):
    if not isinstance(value, list | tuple | np.ndarray) or len(value) != 3:
        raise InputError(f"{label}: expected a list of 3 numbers [x, y, z], got {value!r}")
    array = np.array([_number(v, label) for v in value])
    array.flags.writeable = False
    return array


def body_to_tunnel(alpha, beta, order="yaw-pitch"):
    """Rotation from the body frame to the tunnel frame.

    Parameters
    ----------
    alpha, beta : float or array_like of shape (...)
        Gimbal angles [rad]; for order "yaw-pitch" ``theta = alpha`` and ``psi = -beta``.
    order : {"yaw-pitch"}
        Gimbal order: outer yaw about z_T, inner pitch about the yawed y axis.

    Returns
    -------
    ndarray of shape (..., 3, 3)
        ``R_TB = Rz(psi) Ry(theta)``, so that ``X_T = R_TB X_B``.
    """
    if order not in GIMBAL_ORDERS:
        raise InputError(f"gimbal order: {order!r} is not supported; use one of {GIMBAL_ORDERS}")
    if np.ndim(alpha) == 0 and np.ndim(beta) == 0:
        # Scalar fast path (the renderer calls this for every sub-exposure).
        ct, st = math.cos(alpha), math.sin(alpha)
        cp, sp = math.cos(-beta), math.sin(-beta)
        return np.array([[cp * ct, -sp, cp * st], [sp * ct, cp, sp * st], [-st, 0.0, ct]])
    ct, st, cp, sp, zero = _gimbal_trig(alpha, beta)
    # Rz(psi) @ Ry(theta) written out.
    rows = [
        [cp * ct, -sp, cp * st],
        [sp * ct, cp, sp * st],
        [-st, zero, ct],
    ]
    return _matrices(rows)


def _gimbal_trig(alpha, beta):
    """Cosines and sines of theta = alpha and psi = -beta (broadcast arrays), and zeros."""
    theta = np.asarray(alpha, dtype=float)
    psi = -np.asarray(beta, dtype=float)
    theta, psi = np.broadcast_arrays(theta, psi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return ct, st, cp, sp, np.zeros_like(ct)


def _matrices(rows):
    """(..., 3, 3) matrices from 3 x 3 nested lists of (...) arrays."""
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _body_to_tunnel_derivatives(alpha, beta):
    """Derivatives of ``R_TB`` with respect to alpha and beta, each (..., 3, 3)."""
    ct, st, cp, sp, zero = _gimbal_trig(alpha, beta)
    d_theta = [[-cp * st, zero, cp * ct], [-sp * st, zero, sp * ct], [-ct, zero, -st]]
    d_psi = [[-sp * ct, -cp, -sp * st], [cp * ct, -sp, cp * st], [zero, zero, zero]]
    return _matrices(d_theta), -_matrices(d_psi)


@dataclass(frozen=True, eq=False)
class RigGeometry:
    """Everything the tracker and the renderer need to know about where things are.

    Parameters
    ----------
    camera : Camera
        The (virtual) camera.
    model_marks : tuple of Mark
        Marks on the model, positions in B relative to the pivot [length].
    fiducials : tuple of Mark
        Fixed marks on the tunnel, positions in T [length].
    gimbal_order : str
        "yaw-pitch" (the only order supported).
    pivot : ndarray of shape (3,)
        Gimbal pivot in T [length].
    zero_alpha, zero_beta : float
        Gimbal readings at zero incidence [rad].
    """

    camera: Camera
    model_marks: tuple
    fiducials: tuple = ()
    gimbal_order: str = "yaw-pitch"
    pivot: np.ndarray = (0.0, 0.0, 0.0)
    zero_alpha: float = 0.0
    zero_beta: float = 0.0

    def __post_init__(self):
        if not isinstance(self.camera, Camera):
            raise InputError(
                f"geometry camera: expected a Camera, got {type(self.camera).__name__}"
            )
        marks = tuple(self.model_marks)
        fiducials = tuple(self.fiducials)
        if not marks:
            raise InputError("geometry: no [[marks.model]] entries; add at least one model mark")
        for m in marks + fiducials:
            if not isinstance(m, Mark):
                raise InputError(f"geometry marks: expected Mark objects, got {type(m).__name__}")
        names = [m.name for m in marks + fiducials]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise InputError(
                f"geometry marks: duplicate mark names {duplicates}; names must be unique"
            )
        object.__setattr__(self, "model_marks", marks)
        object.__setattr__(self, "fiducials", fiducials)
        if self.gimbal_order not in GIMBAL_ORDERS:
            raise InputError(
                f"[gimbal] order: {self.gimbal_order!r} is not supported; "
                f"use one of {GIMBAL_ORDERS}"
            )
        object.__setattr__(self, "pivot", _vector(self.pivot, "[gimbal] pivot"))
        object.__setattr__(self, "zero_alpha", _number(self.zero_alpha, "[gimbal] zero_alpha"))
        object.__setattr__(self, "zero_beta", _number(self.zero_beta, "[gimbal] zero_beta"))
        body = np.array([m.position for m in marks])
        body.flags.writeable = False
        object.__setattr__(self, "_marks_B", body)
        object.__setattr__(self, "_normals_B", np.array([m.normal for m in marks]))
        radii = np.array([m.radius for m in marks])
        object.__setattr__(self, "_radii", radii)
        object.__setattr__(self, "_is_disc", np.array([m.shape == "disc" for m in marks]))
        object.__setattr__(self, "_rims_B", rim_offsets(self._normals_B, radii))

    def __eq__(self, other):
        return fields_equal(self, other, RigGeometry)

    __hash__ = None

    @property
    def mark_names(self):
        """Names of the model marks, in order."""
        return tuple(m.name for m in self.model_marks)

    @property
    def marks_B(self):
        """Model-mark centres in B relative to the pivot, shape (M, 3) [length]."""
        return self._marks_B

    @property
    def fiducials_T(self):
        """Fiducial centres in T, shape (F, 3) [length]."""
        return np.array([m.position for m in self.fiducials]).reshape(-1, 3)

    def body_to_tunnel(self, alpha, beta):
        """``R_TB`` at incidence ``(alpha, beta)`` [rad], zero readings included; (..., 3, 3)."""
        return body_to_tunnel(alpha + self.zero_alpha, beta + self.zero_beta, self.gimbal_order)

    def to_tunnel(self, points_B, alpha, beta):
        """Body-frame points (relative to the pivot) in the tunnel frame.

        Parameters
        ----------
        points_B : array_like of shape (N, 3)
            Points in B relative to the pivot [length].
        alpha, beta : float or array_like of shape (...)
            Incidence [rad].

        Returns
        -------
        ndarray of shape (..., N, 3)
            Points in T [length].
        """
        rotation = self.body_to_tunnel(alpha, beta)
        points = np.asarray(points_B, dtype=float)
        return np.einsum("...ij,nj->...ni", rotation, points) + self.pivot

    def mark_positions_T(self, alpha, beta):
        """Model-mark centres in the tunnel frame, shape (..., M, 3) [length]."""
        return self.to_tunnel(self._marks_B, alpha, beta)

    def project_marks(self, alpha, beta, jacobian=False):
        """Recorded pixel positions of the model marks.

        Parameters
        ----------
        alpha, beta : float
            Incidence [rad].
        jacobian : bool
            Also return the derivatives with respect to ``(alpha, beta)``.

        Returns
        -------
        pixels : ndarray of shape (M, 2)
            Mark centres in the recorded image [px].
        d_angles : ndarray of shape (M, 2, 2), only if ``jacobian``
            ``d_angles[m, i, j] = d pixels[m, i] / d (alpha, beta)[j]`` [px / rad].
        """
        points = self.mark_positions_T(alpha, beta)
        if not jacobian:
            return self.camera.project(points)
        pixels, d_points, _ = self.camera.project_with_jacobian(points)
        d_alpha, d_beta = _body_to_tunnel_derivatives(
            alpha + self.zero_alpha, beta + self.zero_beta
        )
        d_x = np.stack([self._marks_B @ d_alpha.T, self._marks_B @ d_beta.T], axis=-1)  # (M, 3, 2)
        return pixels, d_points @ d_x

    def project_fiducials(self):
        """Recorded pixel positions of the fiducials, shape (F, 2) [px]."""
        return self.camera.project(self.fiducials_T)

    def mark_images(self, alpha, beta):
        """The image ellipses of the model marks at incidence ``(alpha, beta)``.

        See :func:`disc_images`; the offsets are what a spot fit's centre differs by from
        :meth:`project_marks`.

        Returns
        -------
        centres : ndarray of shape (M, 2) [px]
            Centres of the marks' image ellipses in the recorded frame.
        shapes : ndarray of shape (M, 2, 2) [px^2]
            Ellipse matrices ``S``: the image outline is ``{c + v : v^T S^-1 v = 1}``.
        projected : ndarray of shape (M, 2) [px]
            Projections of the mark centres (:meth:`project_marks`).
        """
        rotation = self.body_to_tunnel(alpha, beta)
        centres_T = self._marks_B @ rotation.T + self.pivot
        rims_T = self._rims_B @ rotation.T + centres_T[:, None, :]
        return disc_images(self.camera, centres_T, None, self._radii, self._is_disc, rims_T=rims_T)

    def fiducial_images(self):
        """The image ellipses of the fiducials: centres (F, 2), shapes (F, 2, 2), projected."""
        fids = self.fiducials
        return disc_images(
            self.camera,
            self.fiducials_T,
            np.array([m.normal for m in fids]).reshape(-1, 3),
            [m.radius for m in fids],
            [m.shape == "disc" for m in fids],
        )

    def replace(self, **changes):
        """Return a copy with the given fields replaced."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        fields.update(changes)
        return RigGeometry(**fields)

    def to_dict(self):
        """The geometry tables of rig.toml as plain Python values."""
        return {
            "camera": self.camera.to_dict(),
            "gimbal": {
                "order": self.gimbal_order,
                "pivot": self.pivot.tolist(),
                "zero_alpha": self.zero_alpha,
                "zero_beta": self.zero_beta,
            },
            "marks": {
                "model": [m.to_dict() for m in self.model_marks],
                "fiducial": [m.to_dict() for m in self.fiducials],
            },
        }


def _read_toml(source):
    if isinstance(source, dict):
        return source, "rig"
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(
            f"{path}: rig file not found; give the path of an existing rig.toml"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the rig file ({exc})") from None
    try:
        return tomllib.loads(text), str(path)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


def _table(data, key, label):
    if key not in data:
        raise InputError(f"{label}: missing table [{key}]; see docs/rig.md for its keys")
    table = data[key]
    if not isinstance(table, dict):
        raise InputError(f"{label}: [{key}] must be a table; see docs/rig.md")
    return table


def _check_keys(table, allowed, required, where):
    check_table_keys(table, allowed, required, where, InputError)


def _parse_marks(entries, where):
    if not isinstance(entries, list):
        raise InputError(f"{where}: expected an array of tables [[{where.split(': ')[-1]}]]")
    marks = []
    for i, entry in enumerate(entries):
        at = f"{where} entry {i + 1}"
        if not isinstance(entry, dict):
            raise InputError(f"{at}: expected a table with keys {list(_MARK_KEYS)}")
        _check_keys(entry, _MARK_KEYS, ("name", "position", "radius"), at)
        try:
            marks.append(
                Mark(
                    entry["name"],
                    entry["position"],
                    entry["radius"],
                    entry.get("polarity", "light"),
                    entry.get("shape", "disc"),
                    entry.get("normal", DEFAULT_NORMAL),
                )
            )
        except InputError as exc:
            raise InputError(f"{at}: {exc}") from None
    return tuple(marks)


def load_geometry(source):
    """Read the geometry tables of a rig.toml.

    Parameters
    ----------
    source : path-like or dict
        A rig.toml file, or its already-parsed contents.

    Returns
    -------
    RigGeometry

    Raises
    ------
    InputError
        One line naming the file, the table or key, and what would fix it; also when a mark
        is not in front of the camera at zero incidence, or images too large for its
        spot-fit window to fit in the frame (:func:`tracking._rig_view.check_view`).
    """
    data, label = _read_toml(source)
    cam = _table(data, "camera", label)
    if "calibration" in cam:
        # [camera.calibration] records how the intrinsics were obtained (docs/rig.md):
        # informational, accepted and ignored here.
        if not isinstance(cam["calibration"], dict):
            raise InputError(f"{label}: [camera] calibration must be a table [camera.calibration]")
        cam = {k: v for k, v in cam.items() if k != "calibration"}
    _check_keys(cam, _CAMERA_KEYS, _CAMERA_KEYS, f"{label}: [camera]")
    try:
        camera = Camera(**{k: cam[k] for k in _CAMERA_KEYS})
    except InputError as exc:
        raise InputError(f"{label}: [{exc}".replace("[camera ", "[camera] ", 1)) from None
    gimbal = data.get("gimbal", {})
    if not isinstance(gimbal, dict):
        raise InputError(f"{label}: [gimbal] must be a table; see docs/rig.md")
    _check_keys(gimbal, _GIMBAL_KEYS, ("order",), f"{label}: [gimbal]")
    marks = _table(data, "marks", label)
    _check_keys(marks, ("model", "fiducial"), ("model",), f"{label}: [marks]")
    model_marks = _parse_marks(marks["model"], f"{label}: marks.model")
    fiducials = _parse_marks(marks.get("fiducial", []), f"{label}: marks.fiducial")
    try:
        geometry = RigGeometry(
            camera=camera,
            model_marks=model_marks,
            fiducials=fiducials,
            gimbal_order=gimbal["order"],
            pivot=gimbal.get("pivot", (0.0, 0.0, 0.0)),
            zero_alpha=gimbal.get("zero_alpha", 0.0),
            zero_beta=gimbal.get("zero_beta", 0.0),
        )
        # a camera that cannot see the marks is a mistake of this file: named here, where
        # the file is known, before any tool reads a frame through it
        check_view(geometry)
    except InputError as exc:
        raise InputError(f"{label}: {exc}") from None
    return geometry


_CAMERA_COMMENTS = {
    "width": "[px]",
    "height": "[px]",
    "matrix": "OpenCV K [px]: [[fx, s, cx], [0, fy, cy], [0, 0, 1]]",
    "distortion": "OpenCV k1 k2 p1 p2 k3",
    "frame_rate": "[frames/s], used when the source carries no timing",
    "mirrored": "recorded image = the virtual camera's image flipped left-right",
    "rvec": "x_cam = R(rvec) x_T + tvec (Rodrigues) [rad]",
    "tvec": "[length]",
}


_GIMBAL_COMMENTS = {
    "order": "R_TB = Rz(psi) Ry(theta)",
    "pivot": "pivot in T [length]",
    "zero_alpha": "reading at alpha = 0",
    "zero_beta": "reading at beta = 0",
}

_CAMERA_NOTE = "the virtual camera seen through the mirror"

#: The comment line that opens the geometry tables of a rig.toml.
GEOMETRY_HEADER = "---- geometry (tracking, synth): see docs/rig.md ----"

_MARK_COMMENTS = {
    "radius": "[length]",
    "polarity": '"light" on a darker surround or "dark" on a lighter one',
    "shape": '"disc" (flat, painted) or "bead" (imaged as a circle)',
    "normal": "unit normal of the disc (same frame as position)",
}


def geometry_to_toml(geometry, header=True):
    """The geometry tables of rig.toml, with comments, as text.

    Parameters
    ----------
    geometry : RigGeometry
    header : bool
        Start with a comment line naming the section.

    Returns
    -------
    str
        TOML text that :func:`load_geometry` reads back to an equal ``RigGeometry``.
    """
    d = geometry.to_dict()
    gimbal = toml_table(d["gimbal"], _GIMBAL_COMMENTS)
    tables = [
        ("camera", toml_table(d["camera"], _CAMERA_COMMENTS, _CAMERA_NOTE)),
        ("gimbal", gimbal),
    ]
    for kind, comment in (("model", "in B, relative to the pivot"), ("fiducial", "in T")):
        note = f"position {comment} [length]"
        rows = [toml_table(mark, _MARK_COMMENTS, note) for mark in d["marks"][kind]]
        if rows:
            tables.append((f"marks.{kind}", rows))
    return toml_document(tables, header=[GEOMETRY_HEADER] if header else ())


# ---------------------------------------------------------------- the seed rig


def _rotation_from_rvec(rvec):
    import cv2

    rotation, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    return rotation


def _rvec_from_rotation(rotation):
    import cv2

    rvec, _ = cv2.Rodrigues(np.asarray(rotation, dtype=float))
    return rvec.ravel()
