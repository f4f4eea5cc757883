"""Folders of still frames: PNG, TIFF, JPEG or BMP, 8- or 16-bit, grey or colour.

Which files are frames: every file with an image suffix (``.png``, ``.tif``/``.tiff``,
``.jpg``/``.jpeg``, ``.bmp``, any case) whose name does not start with a dot; other files are
ignored. One image format per folder. An entry named like a frame that is no regular file (a
folder, a symbolic link to nothing) is a frame too, and a flagged one: its name says a frame
was there.

Order and numbers: the frame number is the last run of digits in the file name that varies
from file to file (``run3_frame0012.png`` -> 12, ``img_0012_8bit.png`` -> 12) and frames are
ordered by it, so ``frame2`` comes before
``frame10``; gaps in the numbering are kept (they are gaps in time). If no name has digits the
frames are numbered 0, 1, ... in natural-sort order. Two files with one number, or a mix of
numbered and unnumbered names, is an error (two recordings in one folder).

Checks at opening: each file's header (a few bytes: PNG IHDR, BMP info header, JPEG SOF,
TIFF first page through tifffile) gives its size and bit depth; all readable frames must
agree (else :class:`tracking.InputError`). A file whose header cannot be read, or whose
pixels then fail to decode (truncated, not an image), becomes a flagged frame naming the file,
as does an entry that is no file at all.

Pixels are decoded by OpenCV (``imdecode`` of the file's bytes, so any path works); colour is
converted to grey. ``bit_depth`` is the container depth (8 or 16): a 16-bit TIFF holding 12-bit
camera data reports 16 and keeps its values 0..4095.
"""

import os
import re
from collections import Counter
from pathlib import Path

import numpy as np

from stabfit_common import FILM_SUFFIXES, IMAGE_FORMATS, VIDEO_SUFFIXES
from tracking._errors import InputError
from tracking._src_base import FrameError, FrameSource, to_grey

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def natural_key(name):
    """Sort key that orders digit runs by value: ``frame2`` < ``frame10``."""
    return [
        (0, int(tok), "") if tok.isdigit() else (1, 0, tok.lower())
        for tok in re.split(r"(\d+)", name)
        if tok
    ]


def _png_header(path):
    with path.open("rb") as f:
        head = f.read(33)
    if head[:8] != _PNG_SIGNATURE:
        raise FrameError("not a PNG image (no PNG signature)")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise FrameError("PNG header incomplete (truncated file)")
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return width, height, 16 if head[24] == 16 else 8


def _bmp_header(path):
    with path.open("rb") as f:
        head = f.read(30)
    if head[:2] != b"BM":
        raise FrameError("not a BMP image (does not start with 'BM')")
    if len(head) < 30:
        raise FrameError("BMP header incomplete (truncated file)")
    width = int.from_bytes(head[18:22], "little", signed=True)
    height = int.from_bytes(head[22:26], "little", signed=True)
    return width, abs(height), 8


def _jpeg_header(path):
    with path.open("rb") as f:
        data = f.read(1 << 18)  # the frame header follows EXIF etc., within 256 KiB
    if data[:2] != b"\xff\xd8":
        raise FrameError("not a JPEG image (no FF D8 start marker)")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise FrameError(f"JPEG marker structure broken at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:
            i += 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 10 > len(data):
                break
            precision = data[i + 4]
            height = int.from_bytes(data[i + 5 : i + 7], "big")
            width = int.from_bytes(data[i + 7 : i + 9], "big")
            return width, height, 16 if precision > 8 else 8
        i += 2 + int.from_bytes(data[i + 2 : i + 4], "big")
    raise FrameError("JPEG ends before its frame header (truncated file)")


def _tiff_header(path):
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            shape, dtype = page.shape, np.dtype(page.dtype)
            samples = page.samplesperpixel
    except (tifffile.TiffFileError, OSError, ValueError, IndexError, KeyError) as exc:
        raise FrameError(f"not a readable TIFF image ({exc})") from None
    if dtype not in (np.uint8, np.uint16):
        raise FrameError(f"TIFF pixels are {dtype}; frames must be 8- or 16-bit integers")
    if samples > 1 and len(shape) == 3 and shape[0] == samples:
        shape = shape[1:]
    return shape[1], shape[0], 8 * dtype.itemsize


_HEADER_READERS = {
    "PNG": _png_header,
    "BMP": _bmp_header,
    "JPEG": _jpeg_header,
    "TIFF": _tiff_header,
}


def _numbering_run(digits):
    """Which digit run (counted from the end) numbers the frames.

    The last run that varies between files, so ``img_0001_8bit.png`` is numbered by 0001;
    the last run if none varies or the names have different run counts.
    """
    counts = {len(d) for d in digits}
    if len(counts) == 1:
        for k in range(-1, -counts.pop() - 1, -1):
            if len({int(d[k]) for d in digits}) > 1:
                return k
    return -1


def _not_a_file(path):
    """Why a frame entry holds no image because it is no regular file, or None for a file."""
    if path.is_file():
        return None
    if path.is_symlink() and not path.exists():
        return f"a symbolic link to {os.readlink(path)}, which leads to no file"
    if path.is_dir():
        return "a folder, not an image file"
    return "not a regular file (a pipe, socket or device)"


def list_frames(folder, *, every_entry=False):
    """The frame files of a folder, in frame order, with their frame numbers.

    Parameters
    ----------
    folder : pathlib.Path
    every_entry : bool
        Also list the entries named like frames that are no regular file (a folder, a
        symbolic link to nothing): frames without an image, which :class:`FolderSource`
        flags. Without it the list holds the files whose bytes make up the film. The
        numbers, and the checks on them, are the same either way.

    Returns
    -------
    files : list of pathlib.Path
    numbers : ndarray of shape (n,), int64
    """
    files, numbers = _frame_entries(folder)
    if every_entry:
        return files, numbers
    regular = np.array([p.is_file() for p in files], dtype=bool)
    return [p for p, keep in zip(files, regular, strict=True) if keep], numbers[regular]


def _frame_entries(folder):
    # Hidden files are skipped: copies from macOS carry "._frame_0001.png" resource forks.
    listing = list(folder.iterdir())
    files = [p for p in listing if p.suffix.lower() in IMAGE_FORMATS and not p.name.startswith(".")]
    if not files:
        films = sorted(
            p.name for p in listing if p.suffix.lower() in FILM_SUFFIXES + VIDEO_SUFFIXES
        )
        hint = (
            f"; it holds {films[0]}: pass that file" if films else "; point at the folder of frames"
        )
        raise InputError(
            f"{folder}: folder holds no frames (no .png, .tif, .tiff, .jpg, .jpeg or .bmp"
            f" files){hint}"
        )
    formats = sorted({IMAGE_FORMATS[p.suffix.lower()] for p in files})
    if len(formats) > 1:
        raise InputError(
            f"{folder}: holds {' and '.join(formats)} frames; keep one image format per folder"
        )
    files.sort(key=lambda p: natural_key(p.name))
    digits = [re.findall(r"\d+", p.stem) for p in files]
    numbered = [bool(d) for d in digits]
    if not any(numbered):
        return files, np.arange(len(files), dtype=np.int64)
    if not all(numbered):
        lone = files[numbered.index(False)].name
        raise InputError(
            f"{folder}: {lone} has no frame number in its name but {sum(numbered)} other frames"
            " do; move it out of the folder"
        )
    run = _numbering_run(digits)  # once: it looks at every name
    numbers = [int(d[run]) for d in digits]
    seen = {}
    for p, number in zip(files, numbers, strict=True):
        if number in seen:
            raise InputError(
                f"{folder}: {seen[number].name} and {p.name} both carry frame number {number};"
                " keep one recording per folder"
            )
        seen[number] = p
    order = np.argsort(numbers, kind="stable")
    return [files[i] for i in order], np.asarray(numbers, dtype=np.int64)[order]


class FolderSource(FrameSource):
    """Frames from a folder of still images (see the module docstring).

    Parameters
    ----------
    folder : path-like
        The folder of frames.
    frame_rate : float
        Camera frame rate [1/s]; ``time = frame number / frame_rate``.
    time_source : str
        Where ``frame_rate`` came from, for provenance.
    """

    kind = "folder"

    def __init__(self, folder, frame_rate, time_source="frame_rate argument"):
        folder = Path(folder)
        self._files, numbers = list_frames(folder, every_entry=True)
        self._format = IMAGE_FORMATS[self._files[0].suffix.lower()]
        reader = _HEADER_READERS[self._format]
        self._header_errors = {}
        geometry = {}
        for i, p in enumerate(self._files):
            # never opened when no file: a pipe named like a frame would block the reading
            problem = _not_a_file(p)
            if problem is not None:
                self._header_errors[i] = problem
                continue
            try:
                geometry[i] = reader(p)
            except (FrameError, OSError) as exc:
                self._header_errors[i] = str(exc)
        if not geometry:
            raise InputError(
                f"{folder}: none of its {len(self._files)} {self._format} files is a readable"
                f" image ({self._files[0].name}: {self._header_errors[0]}); check the export"
            )
        sizes = Counter((w, h) for w, h, _ in geometry.values())
        (width, height), common = sizes.most_common(1)[0]
        for i, (w, h, _) in geometry.items():
            if (w, h) != (width, height):
                raise InputError(
                    f"{folder}: {self._files[i].name} is {w}x{h} px but {common} other frames are"
                    f" {width}x{height} px; every frame must have one size (re-export the"
                    " sequence at one size)"
                )
        depths = Counter(d for _, _, d in geometry.values())
        bit_depth, common = depths.most_common(1)[0]
        for i, (_, _, d) in geometry.items():
            if d != bit_depth:
                raise InputError(
                    f"{folder}: {self._files[i].name} is {d}-bit but {common} other frames are"
                    f" {bit_depth}-bit; every frame must have one bit depth"
                )
        self._setup(
            folder,
            width=width,
            height=height,
            bit_depth=bit_depth,
            frame_numbers=numbers,
            frame_rate=frame_rate,
            time_source=time_source,
            header={
                "format": self._format,
                "files": len(self._files),
                "first_file": self._files[0].name,
                "last_file": self._files[-1].name,
            },
        )

    @property
    def files(self):
        """The frame files, in frame order (list of pathlib.Path)."""
        return list(self._files)

    def _where(self, index):
        return f"{self._files[index]} (frame {int(self.frame_numbers[index])})"

    def _decode(self, index):
        import cv2

        if index in self._header_errors:
            raise FrameError(f"{self._where(index)}: {self._header_errors[index]}")
        path = self._files[index]
        data = np.fromfile(path, dtype=np.uint8)
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if image is None:
            raise FrameError(
                f"{self._where(index)}: {self._format} data do not decode ({data.size} bytes;"
                " truncated or corrupt file)"
            )
        return to_grey(image)
