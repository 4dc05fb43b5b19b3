"""Output conditioning: the common test conditions of thesis §5.1.2 / SPEC §6.

An extraction is scaled to a given height keeping its aspect (bilinear, as in
the thesis), then cut equally left and right (when wider) or padded with equal
black bars (when narrower) to the aspect of the holoscopic image.
"""
from __future__ import annotations

import numpy as np

from holo2d.errors import InputError

__all__ = ["scale_to_height", "fit_width", "condition"]

FITS = ("crop", "pad", "none")


def scale_to_height(image: np.ndarray, height: int) -> np.ndarray:
    """Scale ``image`` to ``height`` rows keeping its aspect (bilinear, antialiased)."""
    height = int(height)
    if height < 1:
        raise InputError(f"output height must be >= 1, got {height}")
    h, w = image.shape[:2]
    width = max(1, int(round(w * height / h)))
    if (h, w) == (height, width):
        return image.astype(np.float32, copy=False)
    from skimage.transform import resize  # lazy: heavy import, rarely needed

    out = resize(image, (height, width) + image.shape[2:], order=1, mode="edge",
                 anti_aliasing=height < h, preserve_range=True)
    return out.astype(np.float32)


def fit_width(image: np.ndarray, width: int, fit: str = "crop") -> np.ndarray:
    """Cut equally left/right (wider) or pad equal black bars (narrower) to ``width``.

    ``fit='crop'`` cuts a wider image and pads a narrower one (the thesis's
    rule); ``fit='pad'`` does the same but never cuts (a wider image is
    letter-boxed top and bottom instead); ``fit='none'`` returns the image.
    """
    if fit not in FITS:
        raise InputError(f"--fit must be one of {', '.join(FITS)}, got {fit!r}")
    if fit == "none":
        return image
    h, w = image.shape[:2]
    width = int(width)
    if w > width:
        if fit == "crop":
            cut = w - width
            return image[:, cut // 2: cut // 2 + width]
        # letter-box: pad rows so that the aspect matches
        extra = int(round(w * h / width)) - h
        pad = [(extra // 2, extra - extra // 2), (0, 0)] + [(0, 0)] * (image.ndim - 2)
        return np.pad(image, pad)
    if w < width:
        extra = width - w
        pad = [(0, 0), (extra // 2, extra - extra // 2)] + [(0, 0)] * (image.ndim - 2)
        return np.pad(image, pad)
    return image


def condition(image: np.ndarray, height: int | None, aspect: float | None,
              fit: str = "crop") -> np.ndarray:
    """The test conditions of thesis §5.1.2 (SPEC §6).

    Parameters
    ----------
    image : (h, w[, C]) array
        An extraction.
    height : int or None
        Output height; None keeps the extraction's height.
    aspect : float or None
        Width / height of the holoscopic image (the pre-processed raw); None
        keeps the extraction's own aspect.
    fit : {'crop', 'pad', 'none'}

    Returns
    -------
    (height, round(aspect * height)[, C]) float32 array

    Examples
    --------
    >>> img = np.ones((10, 30), np.float32)
    >>> condition(img, 10, 2.0).shape     # wider: cut equally left and right
    (10, 20)
    >>> float(condition(img, 10, 4.0)[:, :5].max())   # narrower: black bars
    0.0
    """
    out = image if height is None else scale_to_height(image, height)
    if aspect is None or fit == "none":
        return out
    h = out.shape[0]
    return fit_width(out, int(round(aspect * h)), fit)
