"""The size of an OpenEXR image from its header, in plain Python.

``envydepth info`` prints each texture's resolution; reading it here rather
than through OpenImageIO (:func:`envydepth_usd.imagefile.image_size`) spares
the command importing OpenImageIO and numpy (about a fifth of its start-up).
Anything this reader does not recognise is left to OpenImageIO: it returns
None, never guesses.

An OpenEXR file starts with the magic number ``76 2f 31 01``, a 4-byte
version field and the first part's header: attributes ``name\\0 type\\0
size value`` (size a little-endian int32) up to an empty name. The image's
pixels are its ``dataWindow`` (``box2i``: xMin, yMin, xMax, yMax), which is
what OpenImageIO reports as the width and height of subimage 0.
"""

from __future__ import annotations

import struct
from pathlib import Path

__all__ = ["exr_size"]

_MAGIC = b"\x76\x2f\x31\x01"
#: Headers longer than this are left to OpenImageIO.
_MAX_HEADER = 1 << 20


def exr_size(path) -> tuple[int, int] | None:
    """``(height, width)`` of an OpenEXR file's first part, or None when the
    file cannot be read or is not an OpenEXR file with a well-formed header."""
    try:
        with open(Path(path), "rb") as f:
            head = f.read(8)
            if len(head) < 8 or head[:4] != _MAGIC:
                return None
            data = f.read(_MAX_HEADER)
    except OSError:
        return None
    pos = 0
    while True:
        name, pos = _cstring(data, pos)
        if not name:                        # the header's end: no dataWindow
            return None
        kind, pos = _cstring(data, pos)
        if kind is None or pos + 4 > len(data):
            return None
        (size,) = struct.unpack_from("<i", data, pos)
        pos += 4
        if size < 0 or pos + size > len(data):
            return None
        if name == b"dataWindow":
            if kind != b"box2i" or size != 16:
                return None
            x0, y0, x1, y1 = struct.unpack_from("<4i", data, pos)
            if x1 < x0 or y1 < y0:
                return None
            return y1 - y0 + 1, x1 - x0 + 1
        pos += size


def _cstring(data: bytes, pos: int):
    """The NUL-terminated bytes at ``pos`` and the position after the NUL;
    ``(None, pos)`` without a NUL."""
    end = data.find(b"\0", pos, pos + 256)
    if end < 0:
        return None, pos
    return data[pos:end], end + 1
