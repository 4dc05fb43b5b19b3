"""Input checking and conversion shared by the metrics (done once, at the boundary)."""
from __future__ import annotations

import numpy as np

from holo2d.errors import InputError
from holo2d.metrics._matlab import im2uint8, rgb2gray


def check_image(image, what: str = "image") -> np.ndarray:
    """Validate an image array; return it as an array of shape (H, W) or (H, W, 3).

    Accepts uint8, uint16, bool and float (in [0, 1]) images, gray or RGB
    (a trailing alpha channel, or a single channel axis, is dropped).

    Raises
    ------
    InputError
        For a wrong shape, an empty image, NaN or infinite values, or float
        values outside [0, 1].
    """
    a = np.asarray(image)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise InputError(f"{what} is not a numeric array (dtype {a.dtype}); "
                         "pass a uint8 or float [0, 1] image")
    if np.iscomplexobj(a):
        raise InputError(f"{what} is complex; pass a real uint8 or float [0, 1] image")
    if a.ndim == 3 and a.shape[2] in (2, 4):
        a = a[..., :-1]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise InputError(f"{what} of shape {a.shape} is neither gray (H, W) nor RGB (H, W, 3)")
    if a.size == 0:
        raise InputError(f"{what} is empty (shape {a.shape})")
    if np.issubdtype(a.dtype, np.floating):
        if not np.isfinite(a).all():
            raise InputError(f"{what} contains NaN or infinite values; "
                             "replace them (e.g. with 0) before rating it")
        lo, hi = float(a.min()), float(a.max())
        if lo < -1e-6 or hi > 1 + 1e-6:
            raise InputError(f"float {what} has values in [{lo:g}, {hi:g}], outside [0, 1]; "
                             "divide 8-bit data by 255 or pass it as uint8")
    elif np.issubdtype(a.dtype, np.signedinteger) and a.min() < 0:
        raise InputError(f"{what} has negative integer values; pass uint8/uint16 or float [0, 1]")
    return a


def check_size(a: np.ndarray, min_h: int, min_w: int, metric: str, why: str) -> None:
    """Refuse an image smaller than ``min_h`` x ``min_w`` pixels."""
    h, w = a.shape[:2]
    if h < min_h or w < min_w:
        raise InputError(f"image is {w}x{h} px, too small for {metric}: it needs at least "
                         f"{min_w}x{min_h} px ({why}); rate a larger image")


def check_not_constant(gray: np.ndarray, metric: str) -> None:
    """Refuse an image whose pixels are all equal (the metric is undefined)."""
    if gray.min() == gray.max():
        raise InputError(f"image is constant (every pixel is {gray.flat[0]:g}); {metric} needs "
                         "image structure to rate, check that the right file was given")


def matlab_gray_uint8(image) -> np.ndarray:
    """Gray ``uint8`` image as the LIVE MATLAB code sees it.

    RGB: ``rgb2gray(im2uint8(image))`` (rounded to ``uint8``, as MATLAB does
    for an 8-bit image read with ``imread``); gray: ``im2uint8(image)``.
    """
    u8 = im2uint8(image)
    return rgb2gray(u8) if u8.ndim == 3 else u8


def channel_mean_gray(image) -> np.ndarray:
    """Gray ``float64`` image on the 0-255 scale as the mean of the channels.

    Each channel is first brought to ``uint8`` levels (``im2uint8``), so an
    8-bit file read as float gives exactly the numbers of the 8-bit data.
    """
    u8 = im2uint8(image).astype(np.float64)
    # blindimagequality.m: Y = (1/la) * sum(X, 3)
    return (1.0 / 3.0) * u8.sum(axis=2) if u8.ndim == 3 else u8
