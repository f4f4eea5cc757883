"""The frame-source interface every reader implements: frames one at a time, never the film.

Conventions shared by all sources
---------------------------------
- An image is a 2-D ``numpy.ndarray`` of shape ``(height, width)``, grey, row 0 at the top.
  Colour inputs are converted to grey (OpenCV's BT.601 luma weights).
- ``dtype`` is ``uint8`` when ``bit_depth <= 8`` and ``uint16`` otherwise. Values keep the
  native depth, never rescaled: 12-bit data are ``uint16`` with values 0..4095, 10-bit data
  0..1023, 16-bit PNG/TIFF 0..65535.
- ``frame_numbers`` are the camera's (or the file names') frame numbers, ``times`` [s] the
  frame times: ``time = frame_number / camera frame rate``, so for raw camera files time 0 is
  the trigger and a gap in the numbering is a gap in time.
- A frame that cannot be read (truncated file, not an image, an empty camera frame) is
  *flagged*, not fatal: its :class:`Frame` has ``image=None`` and ``error`` names the file
  and the problem. Bad input as a whole (missing path, empty folder, mixed sizes, no timing)
  raises :class:`tracking.InputError` when the source is opened.
"""

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

logger = logging.getLogger("tracking.sources")


class FrameError(Exception):
    """One frame cannot be decoded; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of a source.

    Attributes
    ----------
    index : int
        Position in the source, 0 .. n_frames - 1.
    number : int
        The frame number the camera (or the file name) gives it.
    time_s : float
        Frame time [s] (see the module conventions).
    image : ndarray of shape (height, width) or None
        Grey image, ``uint8`` or ``uint16`` at native bit depth; ``None`` when flagged.
    error : str or None
        Why the frame is flagged (names the file), or ``None`` for a good frame.
    """

    index: int
    number: int
    time_s: float
    image: np.ndarray | None
    error: str | None = None

    @property
    def ok(self):
        """Whether the frame holds an image."""
        return self.image is not None


def log_flagged(frame):
    """Log the warning :meth:`FrameSource.read` gives a flagged frame."""
    logger.warning("flagged frame %d: %s", frame.index, frame.error)


def check_frame_rate(frame_rate, what="frame_rate"):
    """Return ``frame_rate`` as a float, or raise if it is not a positive finite number.

    Parameters
    ----------
    frame_rate : float
        Frames per second [1/s].
    what : str
        Name used in the error message.
    """
    from tracking._errors import InputError

    try:
        value = float(frame_rate)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(
            f"{what} must be a positive number of frames per second, got {frame_rate!r}"
        )
    return value


def to_grey(image):
    """Convert a decoded image to 2-D grey, keeping its dtype.

    Parameters
    ----------
    image : ndarray of shape (H, W), (H, W, 1), (H, W, 2), (H, W, 3) or (H, W, 4)
        Grey, grey+alpha, BGR or BGRA (OpenCV channel order).

    Returns
    -------
    ndarray of shape (H, W)
    """
    import cv2

    if image.ndim == 2:
        return image
    channels = image.shape[2]
    if channels in (1, 2):
        return np.ascontiguousarray(image[:, :, 0])
    if channels == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if channels == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise FrameError(f"image has {channels} channels; expected grey, BGR or BGRA")


def _constant(image):
    """Whether every pixel of ``image`` has one value.

    A sparse sample first (a grid of a few hundred pixels): a picture with any noise at all
    differs within it, and only a frame whose sample is constant is read through (a whole
    frame's minimum and maximum cost about as much as the rest of its reading).
    """
    sample = image[::29, ::31]
    if sample.min() != sample.max():
        return False
    return bool(image.min() == image.max())


class FrameSource:
    """A film as a sequence of grey frames, read one at a time.

    Subclasses set the geometry in ``__init__`` (through :meth:`_setup`) and implement
    ``_decode(index) -> ndarray`` (raising :class:`FrameError` or ``OSError`` /
    ``ValueError`` for an unreadable frame). Use :func:`tracking._sources.open_source`
    rather than the subclasses.

    Attributes
    ----------
    path : pathlib.Path
        What was opened.
    kind : str
        ``"folder"``, ``"video"``, ``"cine"`` or ``"mraw"``.
    n_frames, width, height : int
        Frame count and frame size [px].
    bit_depth : int
        Significant bits per pixel (8, 10, 12, 16, ...).
    dtype : numpy.dtype
        ``uint8`` for ``bit_depth <= 8``, else ``uint16``.
    full_scale : float
        The largest grey level of that bit depth (255, 1023, 4095, 65535).
    frame_rate : float
        Stored frames per second [1/s] (a Photron save step of 100 at 15 000 fps gives 150).
    frame_numbers : ndarray of shape (n_frames,), int64
        Camera or file-name frame numbers.
    times : ndarray of shape (n_frames,) [s]
        Frame times.
    time_source : str
        Where the timing came from (e.g. ``"cine header"``, ``"frame_rate argument"``).
    header : mapping
        The raw header fields the reader used (read-only), for provenance.
    """

    kind = "source"
    #: Whether :func:`tracking._read_ahead.read_ahead` reads the frames in a background
    #: thread: decoding them takes long enough to overlap with the tracking
    reads_ahead = True

    def _setup(
        self,
        path,
        *,
        width,
        height,
        bit_depth,
        frame_numbers,
        frame_rate,
        time_source,
        header,
        numbering_rate=None,
    ):
        """Set the source's geometry and timing (every subclass's ``__init__`` calls it).

        The frame times follow the module's convention, ``frame_numbers / numbering_rate``:
        ``numbering_rate`` is the rate [frames/s] the camera numbers its frames at, which is
        ``frame_rate`` unless the camera stored only every n-th frame (a Photron save step).
        """
        self.path = Path(path)
        self.width = int(width)
        self.height = int(height)
        self.bit_depth = int(bit_depth)
        self.dtype = np.dtype(np.uint8 if self.bit_depth <= 8 else np.uint16)
        self.full_scale = float(2 ** min(self.bit_depth, 16) - 1)
        self.frame_numbers = np.asarray(frame_numbers, dtype=np.int64)
        self.frame_numbers.setflags(write=False)
        self.times = self.frame_numbers / float(numbering_rate or frame_rate)
        self.times.setflags(write=False)
        self.frame_rate = float(frame_rate)
        self.time_source = str(time_source)
        self.header = MappingProxyType(dict(header))
        self.n_frames = len(self.frame_numbers)
        self._closed = False

    # -- the interface --------------------------------------------------------------------

    def __len__(self):
        return self.n_frames

    def __iter__(self):
        for index in range(self.n_frames):
            yield self.read(index)

    def read(self, index):
        """Read one frame.

        Parameters
        ----------
        index : int
            Position in the source, ``-n_frames <= index < n_frames``.

        Returns
        -------
        Frame
            With ``image=None`` and ``error`` set when the frame cannot be read.
        """
        frame = self._read_unlogged(index)
        if frame.error is not None:
            log_flagged(frame)
        return frame

    def _read_unlogged(self, index):
        """:meth:`read` without its warning for a flagged frame (:func:`log_flagged`)."""
        if self._closed:
            raise ValueError(f"{self.path}: frame source is closed")
        index = int(index)
        if not -self.n_frames <= index < self.n_frames:
            raise IndexError(f"{self.path}: frame index {index} outside 0..{self.n_frames - 1}")
        index %= self.n_frames
        image, error = None, None
        try:
            image = self._checked(self._decode(index), index)
        except (FrameError, OSError, ValueError) as exc:
            error = str(exc)
        if error is None and _constant(image):
            # No sensor delivers a picture without noise: a constant frame is a frame the
            # camera never filled (seen in the real Phantom sample's last image).
            lo = int(image.flat[0])
            error = f"{self._where(index)}: every pixel is {lo}; the camera recorded no picture"
            image = None
        return Frame(
            index=index,
            number=int(self.frame_numbers[index]),
            time_s=float(self.times[index]),
            image=image,
            error=error,
        )

    def close(self):
        """Release the file handles; further reads raise ``ValueError``."""
        self._closed = True
        self._release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        return (
            f"<{type(self).__name__} {self.path}: {self.n_frames} frames {self.width}x"
            f"{self.height} px, {self.bit_depth}-bit, {self.frame_rate:g} frames/s "
            f"({self.time_source})>"
        )

    def summary(self):
        """One line describing the source, for logs and reports."""
        return (
            f"{self.path} ({self.kind}): {self.n_frames} frames of {self.width}x{self.height} px,"
            f" {self._depth_text()}, {self.frame_rate:g} frames/s from the {self.time_source}"
        )

    def _depth_text(self):
        """The bit depth as :meth:`summary` gives it (a source that inferred it says how)."""
        return f"{self.bit_depth}-bit"

    # -- for subclasses -------------------------------------------------------------------

    def _decode(self, index):
        raise NotImplementedError

    #: The open file a raw camera reader streams its frames from, closed by :meth:`close`.
    _file = None

    def _release(self):
        if self._file is not None:
            self._file.close()
            self._file = None

    def _read_frame(self, offset, index, unit, damage):
        """The ``_frame_bytes`` bytes of frame ``index`` at ``offset`` of the open file.

        A ``uint8`` array the file is read into: a frame of plain pixels is a view of it, no
        copy (nor the zero fill of a ``bytearray``). FrameError when the file ends first:
        "the file ends N bytes into this <unit> of M bytes (<damage>)".
        """
        self._file.seek(offset)
        data = np.empty(self._frame_bytes, np.uint8)
        got = self._file.readinto(data)
        if got < self._frame_bytes:
            raise FrameError(
                f"{self._where(index)}: the file ends {got} bytes into this {unit} of"
                f" {self._frame_bytes} bytes ({damage})"
            )
        return data

    def _where(self, index):
        """Name the frame for messages: the file and the frame."""
        return f"{self.path.name} frame {index} (number {int(self.frame_numbers[index])})"

    def _checked(self, image, index):
        """Check a decoded image against the source geometry and dtype."""
        if image.shape != (self.height, self.width):
            raise FrameError(
                f"{self._where(index)}: decoded to {image.shape[1]}x{image.shape[0]} px but the"
                f" source is {self.width}x{self.height} px"
            )
        if image.dtype != self.dtype:
            raise FrameError(
                f"{self._where(index)}: decoded as {image.dtype} but the source is {self.dtype}"
            )
        return image
