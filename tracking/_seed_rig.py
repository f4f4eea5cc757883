"""The seed rig: the camera, marks and fiducials of the project's reference model.

:func:`default_geometry` is the geometry synth draws and the tests track by default (bead
marks); :func:`with_disc_marks` turns any rig's marks into flat painted discs.
"""

import numpy as np

from tracking._camera import Camera
from tracking._geometry import (
    DEFAULT_NORMAL,
    Mark,
    RigGeometry,
    _rotation_from_rvec,
    _rvec_from_rotation,
)

#: Body diameter of the seed-rig model, d = 1 in [ft].
SEED_DIAMETER = 1.0 / 12.0


def _seed_camera():
    # A virtual camera on the tunnel axis, 1.4 ft behind the pivot, looking upstream: camera x
    # is starboard (y_T), camera y is down (z_T), the optical axis is upstream (x_T). A small
    # misalignment makes the default realistic rather than ideal.
    look_upstream = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    tilt = _rotation_from_rvec([0.006, -0.004, 0.003])
    rotation = tilt @ look_upstream
    centre_T = np.array([-1.4, 0.004, -0.003])
    rvec = _rvec_from_rotation(rotation)
    tvec = -rotation @ centre_T
    return Camera(
        width=640,
        height=480,
        matrix=[[800.0, 0.0, 322.4], [0.0, 800.0, 236.8], [0.0, 0.0, 1.0]],
        distortion=[-0.08, 0.05, 0.0004, -0.0003, 0.0],
        mirrored=True,
        rvec=np.round(rvec, 12),
        tvec=np.round(tvec, 12),
        frame_rate=250.0,
    )


# Model marks of the seed rig in units of d (B frame, relative to the pivot): beads on the
# base (a triangle of side 0.57 d, so that marks stay apart when the base is foreshortened
# at 55 deg total incidence) and on the fin tips of the default model of synth (base at
# x = -3 d, fins of chord 2.5 d with the trailing edge on the base, horizontal pair 2.5 d
# tip to tip, vertical pair 3.75 d): three at trailing-edge tips and the top one 0.75 d
# ahead of the trailing edge, a second x station that no other mark crosses within
# +-40 deg (the marks stay >= 15 px apart).
# Off-axis positions make the pattern sensitive to both angles and unambiguous under the
# mirror flip.
_SEED_MARKS_D = (
    ("base_starboard", (-3.0, 0.31, 0.11)),
    ("base_top", (-3.0, -0.06, -0.33)),
    ("base_port", (-3.0, -0.25, 0.21)),
    ("fin_top_tip", (-2.25, 0.0, -1.875)),
    ("fin_bottom_tip", (-3.0, 0.0, 1.875)),
    ("fin_starboard_tip", (-3.0, 1.25, 0.0)),
    ("fin_port_tip", (-3.0, -1.25, 0.0)),
)
_SEED_MARK_RADIUS_D = 0.06

# Tunnel fiducials of the seed rig [ft, T frame]: marks on the test-section window frame,
# 0.9 ft upstream of the pivot, one near each corner of the image.
_SEED_FIDUCIALS = (
    ("fid_port_upper", (0.9, -0.78, -0.56)),
    ("fid_starboard_upper", (0.9, 0.78, -0.56)),
    ("fid_starboard_lower", (0.9, 0.78, 0.56)),
    ("fid_port_lower", (0.9, -0.78, 0.56)),
    ("fid_upper_centre", (0.9, 0.0, -0.6)),
)
_SEED_FIDUCIAL_RADIUS = 0.012


def default_geometry():
    """Geometry of the default ("seed") rig, an assumption documented in docs/rig.md.

    A virtual camera (640 x 480, f = 800 px, small barrel distortion, mirrored) 1.4 ft behind
    the pivot looking upstream at the 1-inch model, seven marks on the model's base and fin
    tips, five fiducials on the tunnel window frame, all beads (imaged as circles);
    :func:`with_disc_marks` makes them flat discs facing downstream.

    Returns
    -------
    RigGeometry
    """
    d = SEED_DIAMETER
    # beads: synth draws them as circles on their projections (its default footage)
    marks = tuple(
        Mark(name, np.array(pos) * d, _SEED_MARK_RADIUS_D * d, "light", "bead")
        for name, pos in _SEED_MARKS_D
    )
    fiducials = tuple(
        Mark(name, pos, _SEED_FIDUCIAL_RADIUS, "light", "bead") for name, pos in _SEED_FIDUCIALS
    )
    return RigGeometry(camera=_seed_camera(), model_marks=marks, fiducials=fiducials)


def with_disc_marks(geometry, normal=DEFAULT_NORMAL):
    """The same rig with every mark and fiducial a flat disc of the given normal.

    Parameters
    ----------
    geometry : RigGeometry
    normal : array_like of shape (3,)
        Unit normal of every disc (B for model marks, T for fiducials); default facing
        downstream, towards the camera.

    Returns
    -------
    RigGeometry
    """
    from dataclasses import replace

    return geometry.replace(
        model_marks=tuple(replace(m, shape="disc", normal=normal) for m in geometry.model_marks),
        fiducials=tuple(replace(m, shape="disc", normal=normal) for m in geometry.fiducials),
    )
