"""Deterministic 8-bit grayscale PNG encoding (the Oxford raw Velodyne images).

A minimal encoder (IHDR, one IDAT, IEND; filter type 0 on every row; zlib at a fixed level; no
timestamps or text chunks), so that the same image always gives the same bytes whatever the
Pillow version. Decoding goes through Pillow, which reads any valid PNG.
"""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
from numpy.typing import NDArray

from leader.data.formats.base import PathLike, format_error

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ZLIB_LEVEL = 6


def _chunk(kind: bytes, payload: bytes) -> bytes:
    crc = zlib.crc32(kind + payload) & 0xFFFFFFFF
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", crc)


def encode_gray8(image_hw: NDArray[np.uint8]) -> bytes:
    """PNG bytes of a (H, W) uint8 image, byte-identical for identical input."""
    img = np.asarray(image_hw)
    if img.ndim != 2 or img.dtype != np.uint8 or 0 in img.shape:
        raise format_error(None, "image", "a non-empty (H, W) uint8 array",
                           f"shape {img.shape} dtype {img.dtype}")
    height, width = img.shape
    rows = np.zeros((height, width + 1), dtype=np.uint8)  # leading 0 = filter type "None"
    rows[:, 1:] = img
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)  # 8-bit grayscale
    return (PNG_SIGNATURE + _chunk(b"IHDR", header)
            + _chunk(b"IDAT", zlib.compress(rows.tobytes(), ZLIB_LEVEL)) + _chunk(b"IEND", b""))


def decode_gray8(data: bytes, path: PathLike | None = None) -> NDArray[np.uint8]:
    """(H, W) uint8 array of an 8-bit grayscale PNG; FormatError for anything else."""
    from PIL import Image, UnidentifiedImageError

    if not data.startswith(PNG_SIGNATURE):
        raise format_error(path, "signature", "a PNG file", repr(data[:8]))
    try:
        with Image.open(io.BytesIO(data)) as image:
            if image.mode != "L":
                raise format_error(path, "image mode", "8-bit grayscale ('L')", image.mode)
            return np.array(image, dtype=np.uint8)
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise format_error(path, "image data", "a decodable PNG", str(exc)) from exc
