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

Signed numbers: a Phantom export numbers its images from the trigger, ``run_-249.png`` ..
``run_0.png`` (or ``run_-0100`` .. ``run_00000`` .. ``run_+0148``), so a ``-`` or ``+`` right
before the numbering digits is the number's sign, and the frames run from -249 up, when

- the names differ by it (some carry a sign and some none, or both signs occur: a
  separator is the same in every name), or
- it follows another separator or starts the name (``run_-0012``: nobody doubles a
  separator).

Otherwise it is a separator and the number is positive: ``frame-0012`` in every name is
frame 12, as is ``take-3_0012`` (the ``-`` there is before another digit run). A signed
number is a frame number like any other: its time is ``number / frame rate``, negative
before the trigger, as a ``.cine``'s are. What the rule cannot tell is a range wholly
before the trigger written without the doubled separator (``run-0012`` in every name):
that is read as positive, and time runs backwards; rename such files ``run_-0012``.

Checks at opening: each file's header (a few bytes: PNG IHDR, BMP info header, JPEG SOF,
TIFF first page through tifffile) gives its size and bit depth; all readable frames must
agree (else :class:`tracking.InputError`). A TIFF of more than one page is a stack (ImageJ
saves a whole film as one), not a frame: an InputError asks for one file per frame, since
OpenCV would read its first page only and the film would be one frame long. A file whose
header cannot be read, or whose pixels then fail to decode (truncated, not an image),
becomes a flagged frame naming the file, as does an entry that is no file at all.

Pixels are decoded by OpenCV (``imdecode`` of the file's bytes, so any path works); colour is
converted to grey. Values are never rescaled: a 16-bit file holding 12-bit camera data keeps
its values 0..4095. ``bit_depth`` is the significant depth: 8 for 8-bit files; for 16-bit
files the smallest of 10, 12 and 14 bits whose range holds every level of up to
:data:`DEPTH_SAMPLES` frames spread over the film (decoded at opening), else 16. Cameras of
10 to 14 bits store their values unshifted, and the tracker's thresholds are fractions of
``full_scale``: at 65535, 12-bit data would sit at 6 % of it and no mark would be acquired.
The summary says when the depth was found so (``12-bit (levels up to 4095 in 16-bit PNG
files)``); a later frame with levels above that range is tracked as it is, with one warning.
"""

import os
import re
from collections import Counter
from pathlib import Path

import numpy as np

from stabfit_common import FILM_SUFFIXES, IMAGE_FORMATS, VIDEO_SUFFIXES
from tracking._errors import InputError
from tracking._src_base import FrameError, FrameSource, logger, to_grey

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: At most this many frames, spread over the film, are decoded at opening to find the
#: significant bit depth of 16-bit files (about 3 ms each for 640 x 480 PNG)
DEPTH_SAMPLES = 16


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
            pages = len(tif.pages)
            if tif.is_imagej:  # a large ImageJ stack has one page directory for all images
                pages = max(pages, int((tif.imagej_metadata or {}).get("images", 1)))
    except (tifffile.TiffFileError, OSError, ValueError, IndexError, KeyError) as exc:
        raise FrameError(f"not a readable TIFF image ({exc})") from None
    if pages > 1:
        # not a flagged frame: OpenCV decodes the first page only, and a folder holding
        # the film as one stack would be tracked as a film of one frame
        raise InputError(
            f"{path}: holds {pages} pages: a stack, not a frame; export one file per frame"
            " (ImageJ: File > Save As > Image Sequence)"
        )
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


def _signs(stems, starts):
    """The sign (+1 or -1) each name gives its frame number (the module's rule).

    Parameters
    ----------
    stems : list of str
        The file names without suffix.
    starts : list of int
        Where the numbering digit run starts in each.
    """
    marks = [
        stem[i - 1] if i > 0 and stem[i - 1] in "+-" else ""
        for stem, i in zip(stems, starts, strict=True)
    ]
    if not any(marks):
        return [1] * len(stems)
    differ = len(set(marks)) > 1
    doubled = all(
        i == 1 or not stem[i - 2].isalnum()
        for stem, i, mark in zip(stems, starts, marks, strict=True)
        if mark
    )
    if not (differ or doubled):
        return [1] * len(stems)  # "frame-0012" in every name: a separator
    return [-1 if mark == "-" else 1 for mark in marks]


def _refuse_negative(folder, files, runs, run, numbers):
    """Raise the InputError for names numbered below 0, with the renaming that fixes it.

    angles.csv's ``frame`` column holds no negative number (a negative frame is written as
    an empty cell, which reads back as "no frame"), and renumbering silently would make the
    file names and the rows disagree: the user renames, and the times stay in order.
    """
    low = int(np.argmin(numbers))
    shift = -numbers[low]
    stem, match = files[low].stem, runs[low][run]
    width = max(len(match.group()), len(str(max(numbers) + shift)))  # keep the padding
    start = match.start() - (match.start() > 0 and stem[match.start() - 1] in "+-")
    renamed = f"{stem[:start]}{0:0{width}d}{stem[match.end() :]}{files[low].suffix}"
    raise InputError(
        f"{folder}: the names carry signed frame numbers ({min(numbers)} .. {max(numbers)},"
        " numbered from the trigger) and angles.csv holds none below 0; rename the files to"
        f" count from 0 (add {shift} to each: {files[low].name} -> {renamed})"
    )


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


def _decode_file(path, fmt):
    """The grey image of one frame file (FrameError naming the format when it does not decode)."""
    import cv2

    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise FrameError(f"{fmt} data do not decode ({data.size} bytes; truncated or corrupt file)")
    return to_grey(image)


def _significant_bits(files, readable, fmt):
    """The significant depth of a 16-bit film (the module's rule) and the highest level seen.

    Parameters
    ----------
    files : list of pathlib.Path
    readable : list of int
        The indices of the files whose header was read.
    fmt : str

    Returns
    -------
    bits : int
        10, 12, 14 or 16.
    peak : int or None
        The highest level of the sampled frames (None when none decoded).
    sampled : int
        How many frames were decoded.
    """
    picks = np.unique(np.linspace(0, len(readable) - 1, DEPTH_SAMPLES).round().astype(int))
    peak, sampled = None, 0
    for k in picks:
        try:
            level = int(_decode_file(files[readable[k]], fmt).max())
        except (FrameError, OSError, ValueError):
            continue  # flagged when it is read
        peak, sampled = level if peak is None else max(peak, level), sampled + 1
    if peak is None:
        return 16, None, 0
    return next(bits for bits in (10, 12, 14, 16) if peak < 2**bits), peak, sampled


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
    runs = [list(re.finditer(r"\d+", p.stem)) for p in files]
    digits = [[m.group() for m in r] for r in runs]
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
    signs = _signs([p.stem for p in files], [r[run].start() for r in runs])
    numbers = [sign * int(d[run]) for sign, d in zip(signs, digits, strict=True)]
    seen = {}
    for p, number in zip(files, numbers, strict=True):
        if number in seen:
            raise InputError(
                f"{folder}: {seen[number].name} and {p.name} both carry frame number {number};"
                " keep one recording per folder"
            )
        seen[number] = p
    if min(numbers) < 0:
        _refuse_negative(folder, files, runs, run, numbers)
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
        self._container_bits = bit_depth
        peak, self._sampled = None, 0
        if bit_depth == 16:
            bit_depth, peak, self._sampled = _significant_bits(
                self._files, sorted(geometry), self._format
            )
        self._above_range_warned = False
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
                "file_bit_depth": self._container_bits,
                "sampled_peak_level": peak,
            },
        )

    @property
    def files(self):
        """The frame files, in frame order (list of pathlib.Path)."""
        return list(self._files)

    def _where(self, index):
        return f"{self._files[index]} (frame {int(self.frame_numbers[index])})"

    def _depth_text(self):
        if self.bit_depth == self._container_bits:
            return super()._depth_text()
        return (
            f"{self.bit_depth}-bit (levels up to {int(self.header['sampled_peak_level'])} in"
            f" {self._container_bits}-bit {self._format} files)"
        )

    def _decode(self, index):
        if index in self._header_errors:
            raise FrameError(f"{self._where(index)}: {self._header_errors[index]}")
        try:
            image = _decode_file(self._files[index], self._format)
        except FrameError as exc:
            raise FrameError(f"{self._where(index)}: {exc}") from None
        if self.bit_depth < self._container_bits and not self._above_range_warned:
            top = int(image.max())
            if top > self.full_scale:
                # the thresholds stay those of the sampled frames' range: a film that
                # really uses more of the 16 bits is tracked with them, said once
                self._above_range_warned = True
                logger.warning(
                    "%s: levels up to %d, above the %d-bit range (0..%d) of the %d frames"
                    " sampled at opening; the tracking thresholds are set for that range",
                    self._where(index),
                    top,
                    self.bit_depth,
                    int(self.full_scale),
                    self._sampled,
                )
        return image
