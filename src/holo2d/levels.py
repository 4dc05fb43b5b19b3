"""Sample levels: images of integer levels to ``float32`` in [0, 1], and back (SPEC §1).

The one home of the conversion both ways, for :mod:`holo2d.io` (read and
write), :mod:`holo2d.png` (its strips, quantised as they are encoded) and
:mod:`holo2d.video` (its frames).
"""
from __future__ import annotations

import numpy as np

from holo2d.errors import InputError

#: elements converted per step by :func:`quantise` (its float temporaries stay this small)
CHUNK = 1 << 20

__all__ = ["CHUNK", "quantise", "to_float"]


def to_float(array) -> np.ndarray:
    """Convert an integer or float image to ``float32`` in [0, 1], alpha dropped.

    Integers are divided by their type's maximum (255 for 8-bit, 65535 for
    16-bit), in one pass with no float temporary.  Floats are kept as they are
    (clipped to [0, 1], in a new array); NaN or infinite values are refused.
    """
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[2] in (2, 4):  # gray+alpha, RGBA
        a = a[..., :-1]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise InputError(f"image of shape {a.shape} is neither gray (H, W) nor RGB (H, W, 3)")
    if a.size == 0 or min(a.shape[:2]) == 0:
        raise InputError(f"image is empty ({a.shape[1] if a.ndim > 1 else 0}x{a.shape[0]} px)")
    if a.dtype == bool:
        return a.astype(np.float32)
    if np.issubdtype(a.dtype, np.integer):
        return np.divide(a, np.float32(np.iinfo(a.dtype).max), dtype=np.float32)
    lo, hi = a.min(), a.max()      # NaN propagates to both, an infinity to one
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise InputError("image contains NaN or infinite values; replace them before extraction")
    if a.dtype != np.float32:
        out = a.astype(np.float32)   # a new array: clipped in place
        return np.clip(out, 0.0, 1.0, out=out) if lo < 0 or hi > 1 else out
    return np.clip(a, 0.0, 1.0)


def quantise(image: np.ndarray, bits: int) -> np.ndarray:
    """Round a [0, 1] image to 8- or 16-bit levels (values outside are clipped).

    ``q = rint(clip(top * v, 0, top))`` in ``float32``, ``top`` = 255 or
    65535: exact for every level of either depth (a level ``q`` read back as
    ``q / top`` returns to ``q``).  A contiguous float32 image is converted
    in one compiled pass (``holo2d._png.quantise_float``, the same numbers);
    anything else runs on :data:`CHUNK` elements at a time, so no full-size
    float temporary is made.
    """
    a = np.asarray(image)
    if np.issubdtype(a.dtype, np.integer):
        if bits == 8 and a.dtype == np.uint8 or bits == 16 and a.dtype == np.uint16:
            return a
        a = to_float(a)
    top = np.float32(255 if bits == 8 else 65535)
    out = np.empty(a.shape, np.uint8 if bits == 8 else np.uint16)
    if a.dtype == np.float32 and a.flags.c_contiguous and a.size:
        from holo2d import _png           # the same steps in one compiled pass
        if _png.quantise_float(a.reshape(-1), out.reshape(-1), top):
            raise InputError("cannot write an image with NaN or infinite values")
        return out
    blocks = [Ellipsis]
    if a.ndim >= 2 and a.size:           # blocks of whole rows, about CHUNK elements each
        rows = max(1, CHUNK // (a.size // a.shape[0]))
        blocks = [(slice(r, r + rows),) for r in range(0, a.shape[0], rows)]
    for block in blocks:
        scaled = np.multiply(a[block], top, dtype=np.float32)
        if not np.isfinite(scaled).all():
            raise InputError("cannot write an image with NaN or infinite values")
        np.clip(scaled, 0.0, top, out=scaled)
        np.rint(scaled, out=scaled)
        out[block] = scaled
    return out
