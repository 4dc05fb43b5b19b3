"""PNG reading and writing for gray and RGB 8/16-bit images, fast (issue 17).

A big raw's whole command spent 1.75 s in libpng's decoding and 1.5 s in its
encoding (6000 x 3996 RGB, 16 bits), all on one core.  Here the DEFLATE
stream goes through zlib-ng (``imagecodecs.zlibng_*``, 2-3x faster than
zlib) and the row filters of ISO/IEC 15948 §9 through the compiled core
(:mod:`holo2d._png`):

* :func:`read_float` inflates the IDAT data into the tail of the float32
  image and undoes each row's filter (any of the five) while converting it
  to ``v / 255`` or ``v / 65535``: the values of
  ``holo2d.io.to_float(imagecodecs.png_decode(data))``, with no integer
  image beside the float one;
* :func:`encode` writes every row with the Up filter, deflated at zlib-ng
  level 2 (smaller and faster than libpng's level 4 with the Paeth filter on
  the scenes of docs/benchmarks.md).

Only the common layout is handled: colour type 0 or 2, 8 or 16 bits, not
interlaced, no transparency chunk; for anything else (or a stream zlib-ng
cannot inflate: corrupt, truncated) :func:`read_float` returns None and the
caller decodes with imagecodecs, whose errors name the problem.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

__all__ = ["read_float", "encode", "SIGNATURE", "LEVEL"]

SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: zlib-ng compression level of :func:`encode`
LEVEL = 2
#: bytes per IDAT chunk written
IDAT_SIZE = 1 << 22
#: rows filtered per block in :func:`encode`
_ROWS = 256


def _chunks(data: bytes):
    """``(type, start, end)`` of every chunk after the signature; stops at IEND or a cut."""
    pos = len(SIGNATURE)
    while pos + 8 <= len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 8 + n
        if end + 4 > len(data):
            return
        yield kind, pos + 8, end
        if kind == b"IEND":
            return
        pos = end + 4


def read_float(data: bytes) -> np.ndarray | None:
    """The float32 image of a gray or RGB 8/16-bit PNG, or None for any other PNG.

    The same values as ``to_float(imagecodecs.png_decode(data))``: ``(H, W)``
    or ``(H, W, 3)``, in [0, 1].
    """
    import imagecodecs

    from holo2d import _png

    if data[:8] != SIGNATURE or data[12:16] != b"IHDR" or len(data) < 33:
        return None
    w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", data[16:29])
    if depth not in (8, 16) or colour not in (0, 2) or interlace or w == 0 or h == 0:
        return None
    if not imagecodecs.ZLIBNG.available:
        return None
    idat = []
    for kind, start, end in _chunks(data):
        if kind == b"tRNS":
            return None
        if kind == b"IDAT":
            idat.append(memoryview(data)[start:end])
    channels = 3 if colour == 2 else 1
    bpp = channels * depth // 8
    row_bytes = w * bpp
    size = h * (row_bytes + 1)
    out = np.empty((h, w, 3) if channels == 3 else (h, w), np.float32)
    buf = out.reshape(-1).view(np.uint8)
    offset = buf.size - size            # the filtered rows in the float buffer's tail
    stream = b"".join(idat)
    del idat
    try:
        inflated = imagecodecs.zlibng_decode(stream, out=buf[offset:])
    except Exception:  # corrupt or truncated: imagecodecs' own decoder says what is wrong
        return None
    if len(inflated) != size:
        return None
    del stream
    if _png.unfilter_to_float(buf, offset, out.reshape(-1), h, row_bytes, bpp, depth) >= 0:
        return None                     # an unknown filter type: let libpng report it
    return out


def encode(q: np.ndarray) -> bytes:
    """PNG bytes of a gray or RGB ``uint8``/``uint16`` image ``(H, W[, 3])``."""
    import imagecodecs

    from holo2d import _png

    q = np.ascontiguousarray(q)
    h, w = q.shape[:2]
    channels = 1 if q.ndim == 2 else q.shape[2]
    depth = 16 if q.dtype == np.uint16 else 8
    m = w * channels
    flat = q.reshape(h, m)
    rows = np.empty((h, m * depth // 8 + 1), np.uint8)
    filt = _png.up_filter_16 if depth == 16 else _png.up_filter_8
    above = np.zeros(m, q.dtype)
    for y in range(0, h, _ROWS):
        filt(flat[y:y + _ROWS], above, rows[y:y + _ROWS])
        above = flat[min(h, y + _ROWS) - 1]
    stream = imagecodecs.zlibng_encode(rows, level=LEVEL)
    del rows
    colour = 2 if channels == 3 else 0
    parts = [SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))]
    view = memoryview(stream)
    for i in range(0, max(len(stream), 1), IDAT_SIZE):
        parts.append(_chunk(b"IDAT", view[i:i + IDAT_SIZE]))
    parts.append(_chunk(b"IEND", b""))
    return b"".join(parts)


def _chunk(kind: bytes, body) -> bytes:
    """One PNG chunk: length, type, data, CRC-32 of type and data."""
    crc = zlib.crc32(body, zlib.crc32(kind)) & 0xFFFFFFFF
    return b"".join((struct.pack(">I", len(body)), kind, bytes(body), struct.pack(">I", crc)))
