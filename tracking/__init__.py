"""Frames in, reference marks found, alpha and beta out (knows nothing of aerodynamics)."""

from tracking._camera import Camera
from tracking._errors import InputError
from tracking._geometry import RigGeometry, default_geometry, load_geometry
from tracking._sources import Frame, FrameSource, open_source

__all__ = [
    "Camera",
    "Frame",
    "FrameSource",
    "InputError",
    "RigGeometry",
    "default_geometry",
    "load_geometry",
    "open_source",
]
