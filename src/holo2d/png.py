"""PNG reading and writing for gray and RGB 8/16-bit images, on both cores.

A big raw's whole command spent 1.75 s in libpng's decoding and 1.5 s in its
encoding (6000 x 3996 RGB, 16 bits), all on one core.  Here the DEFLATE
stream goes through ISA-L (``isal.isal_zlib``, Intel's Intelligent Storage
Acceleration Library; the standard library's :mod:`zlib` where it is not
installed) and the row filters of ISO/IEC 15948 §9 through the compiled core
(:mod:`holo2d._png`):

* :func:`read_float` inflates the IDAT data into the tail of the float32
  image and undoes each row's filter (any of the five), converting the
  samples to ``v / 255`` or ``v / 65535``: the values of
  ``holo2d.io.to_float(imagecodecs.png_decode(data))``, with no integer
  image beside the float one.  A big image is inflated in a thread (ISA-L)
  while the calling thread faults in the pages the inflater will write
  (Linux) and undoes each band of rows as soon as it has arrived, in the
  time of the slower of the two; one of up to
  :data:`ONE_SHOT` bytes (a video frame) is inflated in one call by
  libdeflate (``imagecodecs.deflate_decode``), which takes half ISA-L's
  time;
* :func:`encode` cuts the image into strips of :data:`STRIP` bytes; in a
  pool of threads each strip's rows become levels (from a float32 image),
  get the Up filter and are deflated (ISA-L level :data:`LEVEL`), ending on
  a byte boundary (a sync flush), so that the strips, one IDAT chunk each,
  join into one zlib stream, as pigz does.  The strips depend on the image
  alone, so the bytes do not depend on the number of threads.

Only the common layout is handled: colour type 0 or 2, 8 or 16 bits, not
interlaced, no transparency chunk; for anything else (or a stream that does
not inflate: corrupt, truncated) :func:`read_float` returns None and the
caller decodes with imagecodecs, whose errors name the problem.
"""
from __future__ import annotations

import struct
import threading
import zlib

import numpy as np

try:
    from isal import isal_zlib as codec
except ImportError:  # pragma: no cover - isal is a dependency; the stdlib is the fallback
    codec = zlib

__all__ = ["read_float", "encode", "SIGNATURE", "LEVEL", "STRIP", "ONE_SHOT"]

SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: compression level of :func:`encode` (ISA-L's levels are 0-3: level 1 is 2.8x faster than
#: zlib-ng's level 2 and as small on the scenes of docs/benchmarks.md)
LEVEL = 1
#: filtered bytes per strip deflated on its own by :func:`encode`
STRIP = 1 << 20
#: inflated bytes per band of rows undone by :func:`read_float`
_BAND = 1 << 20
#: up to this many inflated bytes :func:`read_float` inflates in one call (libdeflate)
ONE_SHOT = 1 << 25
#: compressed bytes handed to the inflater at a time
_PIECE = 1 << 20
#: bytes of the output buffer faulted in ahead of the inflater at a time
_POPULATE = 1 << 24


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


def _inflate_into(pieces, buf, start, end, progress):
    """Inflate the zlib stream ``pieces`` into ``buf[start:end]``, reporting as it goes.

    ``progress`` is ``[bytes written, done, ok]`` under its condition
    ``progress[3]``; a stream longer or shorter than ``end - start`` or
    corrupt ends with ``ok`` False.
    """
    cond = progress[3]
    pos, ok = start, False
    try:
        d = codec.decompressobj()
        for piece in pieces:
            for i in range(0, len(piece), _PIECE):
                tail = piece[i:i + _PIECE]
                while tail:
                    chunk = d.decompress(tail, end - pos + 1)
                    tail = d.unconsumed_tail
                    if pos + len(chunk) > end:
                        raise ValueError("more data than the image holds")
                    buf[pos:pos + len(chunk)] = np.frombuffer(chunk, np.uint8)
                    pos += len(chunk)
                    with cond:
                        progress[0] = pos
                        cond.notify()
        ok = pos == end and d.eof
    except Exception:   # corrupt or truncated: libpng will say what is wrong
        ok = False
    finally:
        with cond:
            progress[1], progress[2] = True, ok
            cond.notify()


def read_float(data: bytes) -> np.ndarray | None:
    """The float32 image of a gray or RGB 8/16-bit PNG, or None for any other PNG.

    The same values as ``to_float(imagecodecs.png_decode(data))``: ``(H, W)``
    or ``(H, W, 3)``, in [0, 1].  An image of up to :data:`ONE_SHOT` inflated
    bytes is inflated in one call (libdeflate), a bigger one in a thread while
    this one undoes the row filters band by band (ISA-L).
    """
    import imagecodecs

    from holo2d import _png

    if data[:8] != SIGNATURE or data[12:16] != b"IHDR" or len(data) < 33:
        return None
    w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", data[16:29])
    if depth not in (8, 16) or colour not in (0, 2) or interlace or w == 0 or h == 0:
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
    state = np.zeros(2 * row_bytes + 2, np.uint8)

    def undo(y0, y1):                   # False: an unknown filter type, for libpng to report
        return _png.unfilter_to_float(buf, offset, out.reshape(-1), y0, y1, row_bytes, bpp,
                                      depth, state) < 0

    if size <= ONE_SHOT and imagecodecs.DEFLATE.available:
        # a frame-sized image: libdeflate inflates it whole in half ISA-L's time, and a
        # pipeline would save less than that
        try:
            whole = len(imagecodecs.deflate_decode(b"".join(idat), out=buf[offset:])) == size
        except Exception:  # corrupt or truncated: libpng will say what is wrong
            return None
        return out if whole and undo(0, h) else None
    return out if _inflate_beside(idat, buf, offset, h, row_bytes + 1, undo) else None


_MADV_POPULATE_WRITE = 23     # Linux 5.14+: fault pages in for writing, leaving their data
_madvise = []


def _populate(buf, start, end) -> bool:
    """Fault in ``buf[start:end]``'s pages for writing, their contents unchanged; False
    where the system cannot (then the first write to each page faults it in, as usual).

    Safe while another thread writes there: no byte is written.
    """
    if not _madvise:
        import sys
        fn = None
        if sys.platform.startswith("linux"):   # the advice's number means other things elsewhere
            try:
                import ctypes
                fn = ctypes.CDLL(None, use_errno=True).madvise
                fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
            except (OSError, AttributeError):   # no libc symbol
                fn = None
        _madvise.append(fn)
    if _madvise[0] is None:
        return False
    import mmap
    page = mmap.PAGESIZE
    addr = buf.ctypes.data + start
    lo = addr - addr % page
    return _madvise[0](lo, addr + (end - start) - lo, _MADV_POPULATE_WRITE) == 0


def _inflate_beside(idat, buf, offset, h, row_len, undo) -> bool:
    """Inflate ``idat`` into ``buf[offset:]`` in a thread while ``undo(y0, y1)`` runs on
    each band of rows as soon as it has arrived; whether the stream and its rows were whole."""
    progress = [offset, False, False, threading.Condition()]
    inflater = threading.Thread(target=_inflate_into, args=(idat, buf, offset, buf.size, progress),
                                name="holo2d-inflate", daemon=True)
    inflater.start()
    band = max(1, _BAND // row_len)
    cond = progress[3]
    try:
        # the inflater is the slower of the two: this thread takes over its first touch of
        # the pages it will write (and then of the float rows' own), ahead of it
        for start in range(offset, buf.size, _POPULATE):
            if progress[0] < start and not _populate(buf, start, min(buf.size, start + _POPULATE)):
                break
        _populate(buf, 0, offset)
        for y0 in range(0, h, band):
            y1 = min(h, y0 + band)
            with cond:
                while progress[0] < offset + y1 * row_len and not progress[1]:
                    cond.wait()
                if progress[0] < offset + y1 * row_len:
                    return False        # short or corrupt stream
            if not undo(y0, y1):
                return False
    finally:
        inflater.join()
    return progress[2]


def _adler32_combine(a1: int, a2: int, len2: int) -> int:
    """The Adler-32 of ``A + B`` from that of ``A``, that of ``B`` and ``len(B)`` (RFC 1950 §8.2).

    Adler-32 is ``s1 = 1 + sum(bytes)``, ``s2 = sum of the running s1``, both
    mod 65521: appending ``B`` adds its byte sum to ``s1``, and to ``s2`` its
    own ``s2`` plus ``len(B)`` times ``A``'s ``s1`` (less the 1 ``B``'s sums
    started from).

    Examples
    --------
    >>> a, b = b"holo", b"scopic"
    >>> _adler32_combine(zlib.adler32(a), zlib.adler32(b), len(b)) == zlib.adler32(a + b)
    True
    """
    base = 65521
    s1a, s2a = a1 & 0xFFFF, a1 >> 16
    s1b, s2b = a2 & 0xFFFF, a2 >> 16
    s1 = (s1a + s1b - 1) % base
    s2 = (s2a + s2b + len2 * s1a - len2) % base
    return (s2 << 16) | s1


def _deflate_strip(flat, y0, y1, depth, last):
    """Rows ``y0 .. y1 - 1`` as one IDAT chunk's worth of deflate data: ``(data, adler, n)``.

    The rows (and the one above, for the Up filter) are made ``depth``-bit
    levels first when ``flat`` is float32 (:func:`holo2d.levels.quantise`),
    Up-filtered into this strip's own buffer and deflated (raw, no header);
    every strip but the last ends with a sync flush (an empty stored block),
    which leaves the stream on a byte boundary with the strip complete.
    ``adler`` is the Adler-32 of the ``n`` filtered bytes.
    """
    from holo2d import _png

    src = flat[max(0, y0 - 1):y1]
    if flat.dtype == np.float32:
        from holo2d.levels import quantise   # its one compiled pass, on these rows alone
        src = quantise(src, depth)
    above = src[0] if y0 > 0 else np.zeros(src.shape[1], src.dtype)
    rows = np.empty((y1 - y0, src.shape[1] * depth // 8 + 1), np.uint8)
    (_png.up_filter_16 if depth == 16 else _png.up_filter_8)(src[1:] if y0 > 0 else src, above, rows)
    c = codec.compressobj(LEVEL, zlib.DEFLATED, -15)
    data = c.compress(rows) + c.flush(zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH)
    return data, codec.adler32(rows), rows.size


def _in_threads(func, jobs, n: int) -> list:
    """``[func(*job) for job in jobs]``, on this thread and ``n - 1`` more taking the next job.

    Plain threads, not a :mod:`concurrent.futures` pool: a small image's strips
    are done before a pool's imports would be (2 ms).  The first error is raised.
    """
    out = [None] * len(jobs)
    if n <= 1:
        return [func(*job) for job in jobs]
    todo = iter(range(len(jobs)))
    lock = threading.Lock()
    errors = []

    def work():
        while not errors:
            with lock:
                i = next(todo, None)
            if i is None:
                return
            try:
                out[i] = func(*jobs[i])
            except BaseException as exc:   # handed to the caller
                errors.append(exc)

    helpers = [threading.Thread(target=work, name="holo2d-deflate", daemon=True)
               for _ in range(n - 1)]
    for t in helpers:
        t.start()
    work()
    for t in helpers:
        t.join()
    if errors:
        raise errors[0]
    return out


def encode(image: np.ndarray, bits: int | None = None) -> bytes:
    """PNG bytes of a gray or RGB image ``(H, W[, 3])``.

    ``image`` holds ``uint8`` or ``uint16`` levels, or is ``float32`` in [0, 1]
    with ``bits`` (8 or 16): then every strip makes its own rows levels
    (:func:`holo2d.levels.quantise`'s numbers), so that no whole-image integer copy
    is made and the conversion runs on all threads.  Rows with the Up filter,
    deflated in strips of :data:`STRIP` bytes by up to
    :func:`holo2d.threads.num_threads` threads, one IDAT chunk per strip,
    which join into one zlib stream (RFC 1950: a header, the strips, the
    Adler-32 of all filtered bytes, combined from the strips').  The same
    bytes for any number of threads.
    """
    from holo2d import threads

    image = np.ascontiguousarray(image)
    h, w = image.shape[:2]
    if h == 0 or w == 0:
        raise ValueError(f"a PNG holds at least one pixel, got a {w}x{h} image")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype == np.float32:
        if bits not in (8, 16):
            raise ValueError("a float32 image needs bits=8 or bits=16")
        depth = bits
    else:
        depth = 16 if image.dtype == np.uint16 else 8
    flat = image.reshape(h, w * channels)
    step = max(1, STRIP // (w * channels * depth // 8 + 1))
    jobs = [(flat, y0, min(h, y0 + step), depth, y0 + step >= h) for y0 in range(0, h, step)]
    strips = _in_threads(_deflate_strip, jobs, min(threads.num_threads(), len(jobs)))
    adler = 1
    for _, a, size in strips:
        adler = _adler32_combine(adler, a, size)
    colour = 2 if channels == 3 else 0
    bodies = [data for data, _, _ in strips]
    bodies[0] = b"\x78\x01" + bodies[0]
    bodies[-1] = bodies[-1] + struct.pack(">I", adler & 0xFFFFFFFF)
    parts = [SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))]
    parts += [_chunk(b"IDAT", body) for body in bodies]
    parts.append(_chunk(b"IEND", b""))
    return b"".join(parts)


def _chunk(kind: bytes, body) -> bytes:
    """One PNG chunk: length, type, data, CRC-32 of type and data."""
    crc = zlib.crc32(body, zlib.crc32(kind)) & 0xFFFFFFFF
    return b"".join((struct.pack(">I", len(body)), kind, bytes(body), struct.pack(">I", crc)))
