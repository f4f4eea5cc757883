"""Frame sources behind one interface: ``open_source(path, frame_rate) -> FrameSource``.

What can be opened
------------------
- a folder of PNG / TIFF / JPEG / BMP frames (:mod:`tracking._src_folder`);
- a ``synth`` output folder (a ``frames/`` subfolder beside ``truth.csv`` and ``rig.toml``):
  its ``frames/`` are read, timed by its ``rig.toml`` ``[camera] frame_rate`` unless
  ``frame_rate`` is given;
- a video file OpenCV decodes (:mod:`tracking._src_video`);
- a Phantom ``.cine`` (:mod:`tracking._src_phantom`);
- a Photron ``.mraw`` with its ``.cih`` / ``.cihx`` header, given as any of the three
  (:mod:`tracking._src_photron`).

Timing: a camera file's header wins (``.cine`` frame rate, Photron record rate and save step);
a ``frame_rate`` passed for one is ignored with a log message when it disagrees. Folders and
videos carry no camera timing and use ``frame_rate``; without one, a folder is an error and a
video falls back to its container's playback rate.

Every source streams: a frame is read from disk when asked for, so memory holds one frame
whatever the length of the film. Conventions for images, numbers, times and flagged frames
are those of :mod:`tracking._src_base`.

Examples
--------
>>> with open_source("run7.cine") as source:                       # doctest: +SKIP
...     for frame in source:
...         if frame.ok:
...             marks = find_marks(frame.image)
"""

import math
import tomllib
from pathlib import Path

from stabfit_common import IMAGE_FORMATS, PHANTOM_SUFFIXES, PHOTRON_SUFFIXES, VIDEO_SUFFIXES
from tracking._errors import InputError
from tracking._src_base import Frame, FrameSource, check_frame_rate, logger
from tracking._src_folder import FolderSource
from tracking._src_phantom import CineSource
from tracking._src_photron import PhotronSource
from tracking._src_video import VideoSource

__all__ = ["Frame", "FrameSource", "open_source"]


def _synth_frame_rate(folder):
    """The ``[camera] frame_rate`` of a synth output folder's ``rig.toml``, or None."""
    rig = folder / "rig.toml"
    if not rig.is_file():
        return None
    try:
        with rig.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(
            f"{rig}: not valid TOML ({exc}); fix the file or pass frame_rate"
        ) from None
    camera = data.get("camera", {})
    if "frame_rate" not in camera:
        return None
    return check_frame_rate(camera["frame_rate"], what=f"{rig}: [camera] frame_rate")


def open_source(path, frame_rate=None, *, rate_source="frame_rate argument"):
    """Open a film as a stream of grey frames.

    Parameters
    ----------
    path : path-like
        Folder of frames, synth output folder, video file, ``.cine``, or ``.mraw`` /
        ``.cih`` / ``.cihx``.
    frame_rate : float, optional
        Camera frame rate [frames/s] (the rig's ``[camera] frame_rate``), for sources whose
        files carry no camera timing. Ignored for ``.cine`` and Photron files.
    rate_source : str
        Where ``frame_rate`` came from (``"rig's [camera] frame_rate"``, ...): the source's
        ``time_source`` when its frames are timed by ``frame_rate``, so that its
        :meth:`~FrameSource.summary` names it.

    Returns
    -------
    FrameSource
        Iterate it for :class:`Frame` objects, or ``read(i)``; close it (or use ``with``).

    Raises
    ------
    tracking.InputError
        Missing path, empty folder, mixed frame sizes or bit depths, unknown file type, no
        timing, or a damaged header; one line naming the file and the fix.
    """
    path = Path(path)
    if frame_rate is not None:
        frame_rate = check_frame_rate(frame_rate)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder; check the path")
    if path.is_dir():
        frames = path / "frames"
        if frames.is_dir():
            if frame_rate is None:
                frame_rate = _synth_frame_rate(path)
                if frame_rate is not None:
                    return FolderSource(frames, frame_rate, f"{path / 'rig.toml'} frame_rate")
            folder = frames
        else:
            folder = path
        if frame_rate is None:
            raise InputError(
                f"{folder}: a folder of frames carries no timing; pass frame_rate (the rig's"
                " [camera] frame_rate)"
            )
        return FolderSource(folder, frame_rate, rate_source)
    suffix = path.suffix.lower()
    if suffix in PHANTOM_SUFFIXES:
        source = CineSource(path)
    elif suffix in PHOTRON_SUFFIXES:
        source = PhotronSource(path)
    elif suffix in VIDEO_SUFFIXES:
        return VideoSource(path, frame_rate, rate_source)
    elif suffix in IMAGE_FORMATS:
        raise InputError(
            f"{path}: a single image is not a film; pass the folder that holds the frames"
        )
    else:
        raise InputError(
            f"{path}: unknown film type '{path.suffix}'; give a folder of PNG/TIFF/JPEG/BMP"
            f" frames, a video ({', '.join(VIDEO_SUFFIXES)}), a .cine or a .mraw/.cih/.cihx"
        )
    if frame_rate is not None and not math.isclose(frame_rate, source.frame_rate, rel_tol=1e-6):
        logger.info(
            "%s: using the header's %g frames/s, not the %s %g",
            path,
            source.frame_rate,
            rate_source,
            frame_rate,
        )
    return source
