"""Frames in, reference marks found, alpha and beta out (knows nothing of aerodynamics)."""

from tracking._errors import InputError

__all__ = ["InputError"]
