"""Pixels packed without gaps, big-endian bit order: the raw layouts of camera files.

A group of ``lcm(8, bits) / 8`` bytes holds ``lcm(8, bits) / bits`` pixels, the first
pixel in the group's most significant bits: Phantom's P10 (5 bytes, 4 pixels) and the
12-bit packing of Photron ``.mraw`` and Phantom ``.cine`` files (3 bytes, 2 pixels).
"""

import math

import numpy as np


def _spans(bits):
    """The bit pieces of a group, and its pixels and bytes.

    One piece per pixel and byte it touches: (pixel, byte, bits, shift in the pixel, shift
    in the byte).
    """
    group = math.lcm(8, bits)
    spans = []
    for k in range(group // bits):
        first, last = k * bits, (k + 1) * bits
        for byte in range(first // 8, (last - 1) // 8 + 1):
            a, z = max(first, 8 * byte), min(last, 8 * byte + 8)
            spans.append((k, byte, z - a, last - z, 8 * byte + 8 - z))
    return spans, group // bits, group // 8


def unpack_bits(data, height, width, bits):
    """Unpack ``height * width`` pixels of ``bits`` bits each.

    Parameters
    ----------
    data : bytes
        ``height * width * bits // 8`` bytes.
    height, width : int
        Frame size [px].
    bits : int
        Bits per pixel (10, 12).

    Returns
    -------
    ndarray of shape (height, width), uint16, values 0 .. 2**bits - 1
    """
    spans, pixels, size = _spans(bits)
    b = np.frombuffer(data, np.uint8).reshape(-1, size).astype(np.uint16)
    out = np.zeros((b.shape[0], pixels), np.uint16)
    for k, byte, n, in_pixel, in_byte in spans:
        out[:, k] |= ((b[:, byte] >> in_byte) & ((1 << n) - 1)) << in_pixel
    return out.reshape(height, width)


def pack_bits(image, bits):
    """Pack pixels (0 .. 2**bits - 1) of ``bits`` bits each; inverse of :func:`unpack_bits`.

    Parameters
    ----------
    image : ndarray of shape (H, W), H * W a whole number of groups
    bits : int

    Returns
    -------
    bytes
    """
    spans, pixels, size = _spans(bits)
    p = np.asarray(image, np.uint16).reshape(-1, pixels)
    out = np.zeros((p.shape[0], size), np.uint8)
    for k, byte, n, in_pixel, in_byte in spans:
        out[:, byte] |= (((p[:, k] >> in_pixel) & ((1 << n) - 1)) << in_byte).astype(np.uint8)
    return out.tobytes()
