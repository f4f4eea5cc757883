"""Whether the rig's camera can see its marks: checked once, before a frame is read.

The tracker sizes every search window and the acquisition's band-pass from each mark's
image radius at zero incidence (``sqrt(fx fy) * radius / depth``, docs/rig.md). A camera
pose that puts a mark at or behind the camera makes that radius negative (OpenCV then fails
deep inside a blur), and a radius in the wrong length unit makes a window larger than the
frame, which no frame can fill: every search fails, slowly. Both are mistakes in the rig
file, so they are refused naming its keys rather than found out frame by frame.
"""

import numpy as np

from tracking._detect import mask_radius
from tracking._errors import InputError

#: The smallest image radius [px] of a mark the tracker can find: a quarter pixel, a spot
#: of 0.2 px^2, is lost in one pixel's noise (the seed rig's marks image 3.5-4 px; a tvec in
#: mm in a ft rig, or a focal length in mm, makes them image 0.007-0.04 px)
MIN_IMAGE_RADIUS = 0.25


def _entries(geometry):
    """(key, mark, centre in T at zero incidence) of every model mark, then every fiducial."""
    marks_T = geometry.mark_positions_T(0.0, 0.0)
    out = [
        (f"marks.model entry {i + 1}", mk, marks_T[i]) for i, mk in enumerate(geometry.model_marks)
    ]
    out += [
        (f"marks.fiducial entry {i + 1}", mk, mk.position)
        for i, mk in enumerate(geometry.fiducials)
    ]
    return out


def check_view(geometry):
    """Raise InputError unless every mark is in front of the camera and measurable in its frame.

    Checked at zero incidence, the pose the tracker sizes its windows at: each model mark
    (at the pivot plus its position) and each fiducial must have a positive depth in the
    camera frame, and an image small enough for its spot-fit window to fit in the frame.

    Parameters
    ----------
    geometry : RigGeometry

    Raises
    ------
    InputError
        One line naming the rig keys (``[camera] rvec, tvec`` or the mark's ``radius``) and
        what would fix them; the caller prefixes the rig file.
    """
    cam = geometry.camera
    entries = _entries(geometry)
    centres = np.array([centre for _, _, centre in entries])
    depth = cam.to_camera(centres)[:, 2]
    for (key, mark, _), z in zip(entries, depth, strict=True):
        if not z > 0:
            where = ", ".join(f"{v:.6g}" for v in cam.position_T)
            raise InputError(
                f"[camera] rvec, tvec: {key} (mark {mark.name!r}) is not in front of the "
                f"camera at zero incidence (depth {z:.6g} [length]; the camera centre is at "
                f"({where}) in T); give the camera's pose, "
                "x_cam = R(rvec) X_T + tvec in the rig's length unit, so that every mark has "
                "a positive depth (and check [gimbal] pivot)"
            )
    # The spot fit reads the pixels within mask_radius(R0) of a mark's centre and refuses a
    # window that crosses the frame's edge ("too close to the frame edge"), so a mark whose
    # window is wider than the frame's smaller side cannot be measured anywhere in the frame,
    # whatever the pose: a hard limit of the detector, not a tuned margin. With the window
    # 1.6 R0 + 0.2 px that is an image radius R0 above about 0.31 of the smaller side (150 px
    # in a 640x480 frame, 40 times the seed rig's 3.5-4 px marks).
    side = min(cam.width, cam.height)
    radii = cam.focal_length * np.array([mark.radius for _, mark, _ in entries]) / depth
    window = 2 * np.ceil(mask_radius(radii)) + 1
    for (key, mark, _), r, z, w in zip(entries, radii, depth, window, strict=True):
        if r < MIN_IMAGE_RADIUS:
            raise InputError(
                f"{key}: mark {mark.name!r} radius: {mark.radius:.6g} [length] images "
                f"{r:.3g} px in radius at zero incidence (depth {z:.6g}), below the "
                f"{MIN_IMAGE_RADIUS} px a mark must span to be found; check the rig's length "
                "unit (radius, position and [camera] tvec alike) and the focal length"
            )
        if w > side:
            raise InputError(
                f"{key}: mark {mark.name!r} radius: {mark.radius:.6g} [length] images "
                f"{r:.4g} px in radius at zero incidence (depth {z:.6g}), and its spot-fit "
                f"window ({w:.0f} px across) cannot fit in the {cam.width}x{cam.height} frame; "
                "give radius in the rig's length unit (that of position and [camera] tvec)"
            )
