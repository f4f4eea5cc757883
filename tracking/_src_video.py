"""Video files (AVI, MP4, MOV, MKV, ...) decoded by OpenCV, one frame at a time.

Frames are numbered 0, 1, ... in stream order and converted to 8-bit grey. A video container's
frame rate is a *playback* rate (high-speed footage is usually exported at 25 or 30 frames/s),
so the camera rate given as ``frame_rate`` wins; the container's rate is used only when none is
given, and the log says so. Iteration decodes sequentially; :meth:`VideoSource.read` of an
arbitrary index seeks first. If the stream ends before the container's frame count, the
missing frames are flagged.

FFmpeg's own complaints about a damaged stream (a line on stderr per bad frame, such as
``[mjpeg @ 0x...] overread 8``) are silenced: those frames are flagged frames already. The
reader sets ``OPENCV_FFMPEG_LOGLEVEL=-8`` (FFmpeg's quiet level) unless it is set; OpenCV
reads the variable when the process opens its first FFmpeg capture, so a script that opened
one before should set it itself.
"""

import math
import os
from pathlib import Path

import numpy as np

from tracking._errors import InputError
from tracking._src_base import FrameError, FrameSource, logger, to_grey

#: FourCC codes (lower case) of codecs that predict frames from their neighbours (MPEG-4
#: Part 2, H.264, H.265, VP8/VP9, AV1, MPEG-1/2, WMV). On one seed film re-encoded as
#: mp4v the tracker's RMS error was 3.2x its median sigma (key frames 0.8x, predicted
#: frames 3.2x); the intra-frame MJPG stayed at or below 1x.
INTER_FRAME_CODECS = frozenset(
    {"mp4v", "xvid", "divx", "dx50", "fmp4", "3iv2", "h264", "avc1", "x264", "h265", "hevc",
     "hev1", "hvc1", "vp80", "vp90", "vp09", "av01", "mpg1", "mpg2", "wmv1", "wmv2", "wmv3"}
)  # fmt: skip


class VideoSource(FrameSource):
    """Frames of a video file through ``cv2.VideoCapture``.

    Parameters
    ----------
    path : path-like
        The video file.
    frame_rate : float or None
        Camera frame rate [1/s]; ``None`` falls back to the container's playback rate.
    time_source : str
        Where ``frame_rate`` came from, for provenance (unused without ``frame_rate``).
    """

    kind = "video"

    def __init__(self, path, frame_rate=None, time_source="frame_rate argument"):
        # before the capture opens: OpenCV takes FFmpeg's log level from the environment then
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        import cv2

        path = Path(path)
        self._cap = cv2.VideoCapture(str(path))
        if not self._cap.isOpened():
            raise InputError(
                f"{path}: OpenCV cannot open this video (unknown codec or not a video); convert"
                " it to MJPG .avi or export its frames to a folder"
            )
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        container_fps = float(self._cap.get(cv2.CAP_PROP_FPS))
        if count <= 0:
            count = self._count_by_grabbing()
        if count <= 0 or width <= 0 or height <= 0:
            self._cap.release()
            raise InputError(f"{path}: video holds no decodable frames; check the file")
        if frame_rate is not None:
            rate = frame_rate
        elif math.isfinite(container_fps) and container_fps > 0:
            rate, time_source = container_fps, "video container (playback rate)"
            logger.warning(
                "%s: no camera frame rate given; using the container's playback rate %g"
                " frames/s, which is often not the camera's",
                path,
                container_fps,
            )
        else:
            self._cap.release()
            raise InputError(
                f"{path}: video carries no frame rate; pass frame_rate (the rig's [camera]"
                " frame_rate)"
            )
        numbers = np.arange(count)
        self._setup(
            path,
            width=width,
            height=height,
            bit_depth=8,
            frame_numbers=numbers,
            frame_rate=rate,
            time_source=time_source,
            header={"frame_count": count, "container_fps": container_fps, "fourcc": self._fourcc()},
        )
        self._position = 0

    @property
    def inter_frame(self):
        """Whether the codec predicts frames from their neighbours (:data:`INTER_FRAME_CODECS`)."""
        return self.header["fourcc"].lower() in INTER_FRAME_CODECS

    def _fourcc(self):
        import cv2

        code = int(self._cap.get(cv2.CAP_PROP_FOURCC))
        return "".join(chr((code >> (8 * k)) & 0xFF) for k in range(4)).strip("\0")

    def _count_by_grabbing(self):
        import cv2

        count = 0
        while self._cap.grab():
            count += 1
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        return count

    def __iter__(self):
        # Sequential decoding from the start: no seeking, which is slow and inexact for
        # inter-frame codecs.
        if self._position != 0:
            self._seek(0)
        for index in range(self.n_frames):
            yield self.read(index)

    def _seek(self, index):
        import cv2

        self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        self._position = index

    def _decode(self, index):
        if index != self._position:
            self._seek(index)
        ok, image = self._cap.read()
        if not ok or image is None:
            self._position = -1  # unknown: seek before the next read
            raise FrameError(
                f"{self._where(index)}: the stream ends or fails here although the container"
                f" states {self.n_frames} frames"
            )
        self._position = index + 1
        return to_grey(image)

    def _release(self):
        if self._cap is not None:
            self._cap.release()
            self._cap = None
