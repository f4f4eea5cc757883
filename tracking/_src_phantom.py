"""Vision Research Phantom ``.cine`` files, read a frame at a time with numpy.

A small reader rather than pycine: pycine reads frames in sequence only, rescales the data
(a fixed 10-bit -> 12-bit linearisation table, black/white-level stretching) and logs every frame;
we need random access and the camera's own pixel values. Layout (little-endian):

- ``CINEFILEHEADER`` (44 bytes at 0): ``"CI"``, header size, compression (0 = grey or
  interpolated colour), version, first movie image, total image count, ``FirstImageNo``,
  ``ImageCount``, offsets of the bitmap header, the ``SETUP`` block and the image-offset table.
- ``BITMAPINFOHEADER`` (40 bytes): width, height, bit count, ``biCompression`` (0 = unpacked,
  256 = P10 packed 10-bit, 1024 = P12L packed 12-bit), image size.
- ``SETUP``: ``FrameRate`` (uint32 at byte 768; the old 16-bit field at byte 0 as fallback),
  ``CFA`` (808; 0 = grey sensor) and ``RealBPP`` (896; significant bits).
- Image-offset table: ``ImageCount`` int64 file offsets. At each: ``AnnotationSize`` (uint32),
  annotation, then the pixels start at ``offset + AnnotationSize`` (their byte count is the
  uint32 just before).

Pixels: unpacked data are stored bottom row first (a DIB with positive height) and are flipped;
P10 / P12L packed data are stored top row first (as pycine and PIMS read them). P10 packs 4
pixels in 5 bytes, P12L 2 pixels in 3 bytes, both big-endian bit order. Values are returned as
stored: for P10 that is the camera's 10-bit code 0..1023 (Phantom's P10 is a companded code
of 12-bit sensor data, monotonic in light but not linear; no linearisation is applied).

Timing: frame ``i`` is camera image number ``FirstImageNo + i`` (0 = trigger) at time
``number / FrameRate``. The per-frame time stamps of the tagged blocks are not used: in the
real sample file the last stamp is garbage (and that frame is empty).
"""

import math
import struct
from pathlib import Path

import numpy as np

from tracking._errors import InputError
from tracking._src_base import FrameError, FrameSource, to_grey
from tracking._src_packed import pack_bits, unpack_bits
from tracking._src_photron import unpack_12bit

_FILE_HEADER = struct.Struct("<2sHHHiIiIIII")
_BITMAP_HEADER = struct.Struct("<IiiHHIIiiII")
_SETUP_FRAMERATE16, _SETUP_LENGTH = 0, 142
_SETUP_FRAMERATE, _SETUP_CFA, _SETUP_REALBPP = 768, 808, 896


def _u32(block, offset):
    return struct.unpack_from("<I", block, offset)[0] if offset + 4 <= len(block) else None


class CineSource(FrameSource):
    """Frames of a Phantom ``.cine`` file (see the module docstring for the format).

    Parameters
    ----------
    path : path-like
        The ``.cine`` file.
    """

    kind = "cine"

    def __init__(self, path):
        self._file = None
        path = Path(path)
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(_FILE_HEADER.size + _BITMAP_HEADER.size)
            if len(head) < _FILE_HEADER.size or head[:2] != b"CI":
                raise InputError(
                    f"{path}: not a Phantom cine file (it does not start with 'CI'); check the"
                    " file or re-save it from PCC as a .cine"
                )
            (
                _,
                _,
                compression,
                version,
                _,
                _,
                first_no,
                count,
                off_bitmap,
                off_setup,
                off_offsets,
            ) = _FILE_HEADER.unpack_from(head)
            f.seek(off_bitmap)
            bitmap = f.read(_BITMAP_HEADER.size)
            if len(bitmap) < _BITMAP_HEADER.size:
                raise InputError(f"{path}: file ends inside its bitmap header (truncated cine)")
            (_, width, height, _, bit_count, bi_compression, bi_size, *_) = _BITMAP_HEADER.unpack(
                bitmap
            )
            f.seek(off_setup)
            setup = f.read(1024)
            f.seek(off_offsets)
            table = f.read(8 * count)
        if len(table) < 8 * count:
            raise InputError(
                f"{path}: file ends inside its image-offset table (truncated cine; {count} images"
                " stated)"
            )
        if count == 0:
            raise InputError(f"{path}: cine header states 0 images; nothing to read")
        if compression != 0:
            raise InputError(
                f"{path}: cine compression {compression} (JPEG or raw colour) is not supported;"
                " re-save it from PCC as an uncompressed or packed grey cine"
            )
        # Fields beyond the SETUP's stated length belong to a newer version than the file's.
        setup_length = struct.unpack_from("<H", setup, _SETUP_LENGTH)[0] if len(setup) >= 144 else 0
        usable = setup[:setup_length]
        frame_rate = _u32(usable, _SETUP_FRAMERATE) or 0
        if not frame_rate and len(setup) >= 2:
            frame_rate = struct.unpack_from("<H", setup, _SETUP_FRAMERATE16)[0]
        if not frame_rate:
            raise InputError(
                f"{path}: cine SETUP block states no frame rate; the header is damaged"
            )
        cfa = _u32(usable, _SETUP_CFA) or 0
        real_bpp = _u32(usable, _SETUP_REALBPP) or 0
        packed_bits = {256: 10, 1024: 12}.get(bi_compression)
        if bi_compression not in (0, 256, 1024):
            raise InputError(
                f"{path}: bitmap compression {bi_compression} is not 0, 256 (P10) or 1024 (P12L);"
                " cannot decode"
            )
        if packed_bits is None and bit_count not in (8, 16, 24, 48):
            raise InputError(f"{path}: {bit_count} bits per pixel is not 8, 16, 24 or 48")
        if cfa & 0xFF and bit_count not in (24, 48):
            raise InputError(
                f"{path}: raw colour-sensor data (CFA code {cfa}) is not supported; re-save it"
                " from PCC as a grey cine"
            )
        if packed_bits and (width * abs(height)) % (8 // math.gcd(8, packed_bits)):
            raise InputError(
                f"{path}: a {packed_bits}-bit packed image of {width}x{abs(height)} px is not a"
                " whole number of bytes; the header is damaged"
            )
        self._rows_flipped = height > 0 and packed_bits is None
        height = abs(height)
        if packed_bits:
            bit_depth = packed_bits
            self._frame_bytes = width * height * packed_bits // 8
        else:
            channel_bits = 16 if bit_count in (16, 48) else 8
            bit_depth = real_bpp if 0 < real_bpp <= channel_bits else channel_bits
            self._frame_bytes = width * height * bit_count // 8
        self._bit_count, self._packed_bits = bit_count, packed_bits
        self._offsets = np.frombuffer(table, "<i8").copy()
        self._file_size = size
        numbers = first_no + np.arange(count)
        self._setup(
            path,
            width=width,
            height=height,
            bit_depth=bit_depth,
            frame_numbers=numbers,
            frame_rate=frame_rate,
            time_source="cine header",
            header={
                "version": version,
                "FirstImageNo": first_no,
                "ImageCount": count,
                "biWidth": width,
                "biHeight": height,
                "biBitCount": bit_count,
                "biCompression": bi_compression,
                "biSizeImage": bi_size,
                "FrameRate": frame_rate,
                "RealBPP": real_bpp,
                "CFA": cfa,
            },
        )
        self._file = open(path, "rb")  # noqa: SIM115 - held open for streaming; closed in close()

    def _decode(self, index):
        offset = int(self._offsets[index])
        if not 0 < offset < self._file_size:
            raise FrameError(
                f"{self._where(index)}: image offset {offset} lies outside the {self._file_size}"
                "-byte file (truncated or damaged cine)"
            )
        self._file.seek(offset)
        annotation = self._file.read(4)
        if len(annotation) < 4:
            raise FrameError(f"{self._where(index)}: file ends at the image (truncated cine)")
        annotation_size = struct.unpack("<I", annotation)[0]
        data = self._read_frame(offset + annotation_size, index, "image", "truncated cine")
        h, w = self.height, self.width
        if self._packed_bits == 10:
            return unpack_p10(data, h, w)
        if self._packed_bits == 12:
            # P12L is the 3-bytes-for-2-pixels, most-significant-first layout of Photron's
            return unpack_12bit(data, h, w)
        if self._bit_count in (8, 24):
            image = np.frombuffer(data, np.uint8)
        else:
            image = np.frombuffer(data, "<u2").astype(np.uint16)
        image = image.reshape(h, w, -1)
        if self._rows_flipped:
            image = image[::-1]
        return to_grey(np.ascontiguousarray(image if image.shape[2] > 1 else image[:, :, 0]))


def unpack_p10(data, height, width):
    """Unpack Phantom P10 pixels (5 bytes -> 4 pixels, big-endian bit order)."""
    return unpack_bits(data, height, width, 10)


def pack_p10(image):
    """Pack ``uint16`` pixels (0..1023) into the layout of :func:`unpack_p10`."""
    return pack_bits(image, 10)
