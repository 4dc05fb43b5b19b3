"""Pre-processing of thesis §4.2.1: crop window (Eq. 7) and 180° rotation (Eq. 8)."""
from __future__ import annotations

import math

import numpy as np

from holo2d.camera import Camera
from holo2d.errors import InputError

__all__ = ["crop", "rotate180", "preprocess", "complete_window", "white_point", "exposure_gain",
           "linear_percentile", "WHITE_PERCENTILE", "WHITE_SAMPLES", "DIM"]


def crop(image: np.ndarray, window) -> np.ndarray:
    """Keep the samples inside the crop window (thesis Eq. 7).

    ``I_crop(x, y) = {I(x, y) : d_x^L <= x <= M' - 1 - d_x^R, d_y^U <= y <= N' - 1 - d_y^D}``

    Parameters
    ----------
    image : (N', M'[, C]) array
    window : (up, down, left, right) ints
        Samples removed from each side.

    Returns
    -------
    (N' - up - down, M' - left - right[, C]) array (a view).
    """
    up, down, left, right = (int(v) for v in window)
    h, w = image.shape[:2]
    if min(up, down, left, right) < 0:
        raise InputError(f"crop values must be >= 0, got {tuple(window)}")
    if up + down >= h or left + right >= w:
        raise InputError(f"crop window (up {up}, down {down}, left {left}, right {right}) "
                         f"is larger than the {w}x{h} image; reduce --crop")
    return image[up:h - down, left:w - right]


def rotate180(image: np.ndarray) -> np.ndarray:
    """Rotate the image by 180° (thesis Eq. 8): ``I_rot(x, y) = I_crop(M-1-x, N-1-y)``."""
    return image[::-1, ::-1]


def preprocess(image: np.ndarray, camera: Camera) -> np.ndarray:
    """Apply the camera's crop window (Eq. 7) and then its 180° rotation (Eq. 8)."""
    out = crop(image, camera.crop)
    if camera.rotate180:
        out = rotate180(out)
    return out


def complete_window(camera: Camera, shape) -> Camera:
    """The camera cropped to its complete micro-images (the automatic window).

    When the user gives no crop window, the thesis's pre-processing still
    wants "only complete micro-images" (§4.2.1.1).  This returns a camera
    whose ``crop`` cuts the raw image of ``shape`` to the cells of the
    complete micro-images (rounded outward to whole pixels, clipped to the
    image) and whose offset is moved accordingly.  Only defined for cameras
    without ``rotate180`` or with a zero crop.
    """
    h, w = int(shape[0]), int(shape[1])
    up, down, left, right = camera.crop
    inner = (h - up - down, w - left - right)
    c = camera.centres(inner)
    if c.size == 0:
        raise InputError(f"no complete micro-image of {camera.pitch_x:.1f} x {camera.pitch_y:.1f} px "
                         f"fits the {inner[1]}x{inner[0]} image; check the pitch and offset")
    x0 = max(0, math.floor(c[..., 0].min() - camera.pitch_x / 2 + 1e-6))
    y0 = max(0, math.floor(c[..., 1].min() - camera.pitch_y / 2 + 1e-6))
    x1 = min(inner[1], math.ceil(c[..., 0].max() + camera.pitch_x / 2 - 1e-6))
    y1 = min(inner[0], math.ceil(c[..., 1].max() + camera.pitch_y / 2 - 1e-6))
    if camera.rotate180:
        # the offset refers to the rotated image: window sides swap
        new_crop = (up + inner[0] - y1, down + y0, left + inner[1] - x1, right + x0)
    else:
        new_crop = (up + y0, down + inner[0] - y1, left + x0, right + inner[1] - x1)
    return camera.replace(crop=new_crop, offset_x=camera.offset_x - x0,
                          offset_y=camera.offset_y - y0)


#: the robust white point of a raw: this percentile of its values
WHITE_PERCENTILE = 99.9
#: a raw whose white point is below this fraction of full scale is "dim" and scaled up
DIM = 0.5


#: :func:`white_point` reads every ``size // WHITE_SAMPLES``-th value (at least this many:
#: a thousand above the 99.9th percentile); 15 ms on any raw
WHITE_SAMPLES = 1_000_000


def linear_percentile(values: np.ndarray, percentile: float) -> float:
    """``np.percentile(values, percentile)`` (its default, linear method), exactly.

    The two order statistics around the virtual index ``(n - 1) q / 100``
    come from one :func:`numpy.partition` and are interpolated as NumPy's
    ``_lerp`` does (in the values' type), without the work ``np.percentile``
    adds for the general case (a partition at four ranks, NaN checks).

    Parameters
    ----------
    values : 1-D float array without NaN (it is not modified)
    percentile : float in [0, 100]
    """
    v = np.asarray(values).reshape(-1)
    n = v.size
    index = (n - 1) * (percentile / 100)
    lo = int(np.floor(index))
    if index >= n - 1:
        return float(v.max())
    part = np.partition(v, [lo, lo + 1])
    a, b = part[lo], part[lo + 1]
    t = index - lo
    diff = b - a
    return float(a + diff * t if t < 0.5 else b - diff * (1 - t))


def white_point(image: np.ndarray, percentile: float = WHITE_PERCENTILE) -> float:
    """The robust white point of a raw: a high percentile of its values (all channels).

    The brightest 0.1 % (hot pixels, specular highlights) do not set it.  It
    is the percentile of an evenly strided subsample (every ``size //
    WHITE_SAMPLES``-th value in memory order, the step raised to the next
    number prime to 6 so that all three channels are read; 0.7 to 2 million
    values; all of a smaller raw): deterministic, and as good as all the
    values for a percentile.
    """
    a = np.asarray(image)
    step = max(1, a.size // WHITE_SAMPLES)
    while math.gcd(step, 6) != 1:
        step += 1
    flat = a.reshape(-1)               # a view of a contiguous raw
    return linear_percentile(flat[::step] if step > 1 else flat, percentile)


def exposure_gain(image: np.ndarray, dim: float = DIM, white: float | None = None) -> float:
    """The gain that scales a dim raw to its white point; 1 for a raw that uses its range.

    ``g = 1 / white_point(image)`` when the white point is below ``dim`` of
    full scale (a 12-bit sensor in a 16-bit file, an under-exposed capture),
    else 1.  One gain serves every view and frame of a shot: compute it once
    (on the raw, or the first frame) and pass it to every extraction.
    ``white``: the raw's :func:`white_point`, when the caller has it already.
    """
    wp = white_point(image) if white is None else float(white)
    if wp <= 0.0 or wp >= dim:
        return 1.0
    return 1.0 / wp
