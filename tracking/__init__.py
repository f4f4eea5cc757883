"""Frames in, reference marks found, alpha and beta out (knows nothing of aerodynamics)."""

from stabfit_common import IMAGE_FORMATS, IMAGE_SUFFIXES, VIDEO_SUFFIXES, toml_value
from tracking._board_detect import board_pose, detect_board, detect_markers
from tracking._calibrate import CameraCalibration, calibrate_camera, calibrate_points
from tracking._calibrate_rig import calibrate_rig
from tracking._calibration_board import BoardSpec, parse_board_size
from tracking._camera import Camera
from tracking._detect import DetectOptions
from tracking._errors import InputError
from tracking._geometry import RigGeometry, geometry_to_toml, load_geometry
from tracking._known_angles import KnownAngles, load_known_angles
from tracking._overlay import draw_overlay, write_overlays
from tracking._read_ahead import share_cores
from tracking._rig_result import RigCalibration, report_json, rig_toml_with_geometry
from tracking._seed_rig import SEED_DIAMETER, default_geometry, with_disc_marks
from tracking._sources import Frame, FrameSource, open_source
from tracking._src_array import ArraySource
from tracking._src_folder import list_frames, natural_key
from tracking._track import (
    QUALITY_FLAGS,
    TrackOptions,
    TrackResult,
    default_overlay_rows,
    track,
)

__all__ = [
    "IMAGE_FORMATS",
    "IMAGE_SUFFIXES",
    "QUALITY_FLAGS",
    "SEED_DIAMETER",
    "VIDEO_SUFFIXES",
    "ArraySource",
    "BoardSpec",
    "Camera",
    "DetectOptions",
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
    "default_overlay_rows",
    "detect_board",
    "detect_markers",
    "draw_overlay",
    "geometry_to_toml",
    "list_frames",
    "load_geometry",
    "load_known_angles",
    "natural_key",
    "open_source",
    "parse_board_size",
    "report_json",
    "rig_toml_with_geometry",
    "share_cores",
    "toml_value",
    "track",
    "with_disc_marks",
    "write_overlays",
]
