"""Photron FASTCAM raw recordings: ``.mraw`` frames with a ``.cih`` or ``.cihx`` header.

A small numpy reader rather than pyMRAW: pyMRAW unpacks a whole 12-bit recording into memory
and needs numba-compiled helpers and xmltodict; the format is simple enough to read a frame at a
time. Layout: frames stored one after another, rows top to bottom, no per-frame header.

- 8-bit: one byte per pixel.
- 16-bit: little-endian ``uint16``. If the header's effective bit depth is smaller and its
  effective side is ``Higher``, the data are shifted down to ``0 .. 2**depth - 1``.
- 12-bit packed: 3 bytes hold 2 pixels, big-endian bit order:
  ``p0 = b0 << 4 | b1 >> 4``, ``p1 = (b1 & 0x0F) << 8 | b2``.
- 24-bit: colour BGR, converted to grey.

Timing: frame ``i`` has camera number ``start + i * step`` (``Start Frame`` / ``Save Step`` of a
``.cih``, ``startFrame`` / ``skipFrame`` of a ``.cihx``) and time ``number / record rate``; the
stored frame rate is ``record rate / step``.
"""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from tracking._errors import InputError
from tracking._src_base import FrameSource, logger, to_grey
from tracking._src_packed import pack_bits, unpack_bits


def find_photron_pair(path):
    """Return ``(mraw, header)`` paths for a ``.mraw``, ``.cih`` or ``.cihx`` path."""
    path = Path(path)
    mraw = path.with_suffix(".mraw")
    if path.suffix.lower() == ".mraw":
        for suffix in (".cihx", ".cih"):
            candidate = path.with_suffix(suffix)
            if candidate.is_file():
                return path, candidate
        raise InputError(
            f"{path}: no {path.stem}.cih or {path.stem}.cihx header beside it; Photron raw frames"
            " cannot be decoded without their header (copy it from the camera export)"
        )
    if not mraw.is_file():
        raise InputError(
            f"{path}: no {mraw.name} beside this header; only MRAW recordings are read (save the"
            " recording as MRAW in PFV, or export its frames as TIFF and pass the folder)"
        )
    return mraw, path


def _read_cih(path):
    """Parse a text ``.cih`` header into ``{key: str}`` (first occurrence of each key)."""
    fields = {}
    text = path.read_bytes().decode("latin-1")
    for line in text.splitlines():
        key, sep, value = line.partition(" : ")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


def _read_cihx(path):
    """Parse the XML ``<cih>`` block of a ``.cihx`` header into ``{dotted.path: str}``."""
    raw = path.read_bytes()
    start, end = raw.find(b"<cih>"), raw.rfind(b"</cih>")
    if start < 0 or end < 0:
        raise InputError(f"{path}: no <cih> ... </cih> block; this is not a Photron .cihx header")
    try:
        root = ET.fromstring(raw[start : end + len(b"</cih>")].decode("utf-8", errors="replace"))
    except ET.ParseError as exc:
        raise InputError(f"{path}: the <cih> XML block is malformed ({exc})") from None
    fields = {}

    def walk(node, prefix):
        for child in node:
            key = f"{prefix}{child.tag}"
            if len(child):
                walk(child, key + ".")
            else:
                fields.setdefault(key, (child.text or "").strip())

    walk(root, "")
    return fields


# The fields the reader needs, as (.cih key, .cihx path).
_FIELDS = {
    "frames": ("Total Frame", "frameInfo.totalFrame"),
    "width": ("Image Width", "imageDataInfo.resolution.width"),
    "height": ("Image Height", "imageDataInfo.resolution.height"),
    "color_bit": ("Color Bit", "imageDataInfo.colorInfo.bit"),
    "record_rate": ("Record Rate(fps)", "recordInfo.recordRate"),
    "file_format": ("File Format", "imageFileInfo.fileFormat"),
}
_OPTIONAL = {
    "start": ("Start Frame", "frameInfo.startFrame", "0"),
    "step": ("Save Step", "frameInfo.skipFrame", "1"),
    "effective_depth": ("EffectiveBit Depth", "imageDataInfo.effectiveBit.depth", ""),
    "effective_side": ("EffectiveBit Side", "imageDataInfo.effectiveBit.side", "Lower"),
    "color_type": ("Color Type", "imageDataInfo.colorInfo.type", "Mono"),
}


def _number(header_path, key, text, kind=int):
    try:
        value = kind(float(text)) if kind is int else kind(text)
    except ValueError:
        raise InputError(
            f"{header_path}: field '{key}' is {text!r}, not a number; re-save the recording's"
            " header from PFV"
        ) from None
    return value


class PhotronSource(FrameSource):
    """Frames of a Photron ``.mraw`` recording (see the module docstring for the format).

    Parameters
    ----------
    path : path-like
        The ``.mraw``, ``.cih`` or ``.cihx`` file.
    """

    kind = "mraw"

    def __init__(self, path):
        self._file = None
        mraw, header_path = find_photron_pair(path)
        is_xml = header_path.suffix.lower() == ".cihx"
        raw = _read_cihx(header_path) if is_xml else _read_cih(header_path)
        values = {}
        for name, keys in _FIELDS.items():
            key = keys[is_xml]
            if key not in raw:
                raise InputError(
                    f"{header_path}: header has no '{key}' field; re-save the recording's header"
                    " from PFV"
                )
            values[name] = (key, raw[key])
        for name, (cih_key, cihx_key, default) in _OPTIONAL.items():
            key = cihx_key if is_xml else cih_key
            values[name] = (key, raw.get(key, default))

        n = _number(header_path, *values["frames"])
        width = _number(header_path, *values["width"])
        height = _number(header_path, *values["height"])
        color_bit = _number(header_path, *values["color_bit"])
        record_rate = _number(header_path, *values["record_rate"], kind=float)
        start = _number(header_path, *values["start"])
        step = max(1, _number(header_path, *values["step"]))
        fmt = values["file_format"][1]
        if fmt.lower() != "mraw":
            raise InputError(
                f"{header_path}: file format is {fmt!r}; only MRAW recordings are read (export"
                " TIFF frames to a folder and pass the folder instead)"
            )
        if color_bit not in (8, 12, 16, 24):
            raise InputError(
                f"{header_path}: colour bit {color_bit} is not 8, 12, 16 or 24; cannot decode"
                f" {mraw.name}"
            )
        if n <= 0 or width <= 0 or height <= 0:
            raise InputError(
                f"{header_path}: header states {n} frames of {width}x{height} px; nothing to read"
            )
        if not record_rate > 0:
            raise InputError(
                f"{header_path}: record rate {record_rate} is not positive; the header is damaged"
            )
        if color_bit == 12 and (width * height) % 2:
            raise InputError(
                f"{header_path}: a 12-bit frame of {width}x{height} px is not a whole number of"
                " bytes; the header is damaged"
            )
        depth_text = values["effective_depth"][1]
        effective = int(float(depth_text)) if re.fullmatch(r"\d+(\.0*)?", depth_text) else None
        self._shift = 0
        bit_depth = {24: 8}.get(color_bit, color_bit)
        if color_bit == 16 and effective and effective < 16:
            bit_depth = effective
            if values["effective_side"][1].lower() == "higher":
                self._shift = 16 - effective
        self._color_bit = color_bit
        self._frame_bytes = width * height * color_bit // 8
        size = mraw.stat().st_size
        complete = size // self._frame_bytes
        if complete == 0:
            raise InputError(
                f"{mraw}: holds {size} bytes, less than one {width}x{height} {color_bit}-bit frame"
                f" ({self._frame_bytes} bytes); the recording was not copied completely"
            )
        if complete < n:
            logger.warning(
                "%s: %d bytes hold %d of the %d frames its header states; the rest are flagged",
                mraw,
                size,
                complete,
                n,
            )
        elif size > n * self._frame_bytes:
            logger.warning(
                "%s: %d bytes beyond the %d frames its header states are ignored",
                mraw,
                size - n * self._frame_bytes,
                n,
            )
        numbers = start + step * np.arange(n)
        self._setup(
            mraw,
            width=width,
            height=height,
            bit_depth=bit_depth,
            frame_numbers=numbers,
            frame_rate=record_rate / step,
            numbering_rate=record_rate,
            time_source=f"{header_path.suffix.lstrip('.')} header",
            header={"header_file": str(header_path), **{k: v for k, (_, v) in values.items()}},
        )
        self.record_rate = record_rate
        self._file = open(mraw, "rb")  # noqa: SIM115 - held open for streaming; closed in close()

    @property
    def reads_ahead(self):
        """Whether a thread reads ahead: not for 8-bit frames, which are the file's bytes.

        Their decoding is the file read alone (~40 us a frame), all a thread could overlap;
        when another process keeps one of two cores busy, the reading and the tracking
        thread share the other and a thread reading ahead cost 5-20 % (docs/benchmarks.md,
        2026-12-18, session 8). The 12-, 16- and 24-bit frames' unpacking is worth it.
        """
        return self._color_bit != 8

    def _decode(self, index):
        data = self._read_frame(index * self._frame_bytes, index, "frame", "truncated recording")
        h, w = self.height, self.width
        if self._color_bit == 8:
            return data.reshape(h, w)
        if self._color_bit == 16:
            image = np.frombuffer(data, "<u2").reshape(h, w).astype(np.uint16)
            return image >> self._shift if self._shift else image
        if self._color_bit == 24:
            return to_grey(np.frombuffer(data, np.uint8).reshape(h, w, 3))
        return unpack_12bit(data, h, w)


def unpack_12bit(data, height, width):
    """Unpack Photron 12-bit packed pixels (3 bytes -> 2 pixels, big-endian bit order)."""
    return unpack_bits(data, height, width, 12)


def pack_12bit(image):
    """Pack ``uint16`` pixels (0..4095) into the layout of :func:`unpack_12bit`."""
    return pack_bits(image, 12)
