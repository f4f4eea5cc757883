"""Frames held in memory as a frame source."""

import numpy as np

from tracking._errors import InputError
from tracking._src_base import FrameSource


class ArraySource(FrameSource):
    """Frames held in memory, shape (N, H, W), as a frame source.

    Parameters
    ----------
    frames : ndarray of shape (N, H, W), uint8 or uint16
    frame_rate : float
        [frames/s]; frame i is at time i / frame_rate.
    bit_depth : int, optional
        Significant bits (8 for uint8, 16 for uint16 unless given).
    time_source : str
        Where ``frame_rate`` came from, for the summary (e.g. the rig's camera).
    """

    kind = "memory"
    #: nothing to decode: a thread reading ahead would cost more than it overlaps
    reads_ahead = False

    def __init__(self, frames, frame_rate, bit_depth=None, time_source="frame_rate argument"):
        frames = np.asarray(frames)
        if frames.ndim != 3 or frames.dtype not in (np.uint8, np.uint16) or len(frames) == 0:
            raise InputError(
                "frames: expected a non-empty uint8 or uint16 array of shape (N, H, W), got "
                f"{frames.dtype} of shape {frames.shape}"
            )
        n = len(frames)
        self._frames = frames
        self._setup(
            "<memory>",
            width=frames.shape[2],
            height=frames.shape[1],
            bit_depth=bit_depth or (8 if frames.dtype == np.uint8 else 16),
            frame_numbers=np.arange(n),
            frame_rate=frame_rate,
            time_source=time_source,
            header={},
        )

    def _decode(self, index):
        return self._frames[index]
