"""Frames in, reference marks found, alpha and beta out (knows nothing of aerodynamics)."""

from tracking._calibrate import (
    BoardSpec,
    CameraCalibration,
    board_pose,
    calibrate_camera,
    calibrate_points,
    detect_board,
    detect_markers,
)
from tracking._calibrate_rig import KnownAngles, RigCalibration, calibrate_rig, load_known_angles
from tracking._camera import Camera
from tracking._errors import InputError
from tracking._geometry import RigGeometry, default_geometry, load_geometry
from tracking._overlay import draw_overlay, write_overlays
from tracking._sources import Frame, FrameSource, open_source
from tracking._track import QUALITY_FLAGS, ArraySource, TrackOptions, TrackResult, track

__all__ = [
    "QUALITY_FLAGS",
    "ArraySource",
    "BoardSpec",
    "Camera",
    "CameraCalibration",
    "Frame",
    "FrameSource",
    "InputError",
    "KnownAngles",
    "RigCalibration",
    "RigGeometry",
    "TrackOptions",
    "TrackResult",
    "board_pose",
    "calibrate_camera",
    "calibrate_points",
    "calibrate_rig",
    "default_geometry",
    "detect_board",
    "detect_markers",
    "draw_overlay",
    "load_geometry",
    "load_known_angles",
    "open_source",
    "track",
    "write_overlays",
]
