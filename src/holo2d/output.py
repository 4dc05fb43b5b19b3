"""Output conditioning: the common test conditions of thesis §5.1.2 / SPEC §6.

An extraction is scaled to a given height keeping its aspect (bilinear, as in
the thesis), then cut equally left and right (when wider) or padded with equal
black bars (when narrower) to the aspect of the holoscopic image.
"""
from __future__ import annotations

import numpy as np

from holo2d.errors import InputError

__all__ = ["scale_to_height", "fit_width", "condition", "mirror", "patch_map_image",
           "write_patch_map", "patch_map_paths"]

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


def mirror(image: np.ndarray, flip: str) -> np.ndarray:
    """Mirror ``image`` left-right (``flip='h'``) or top-bottom (``'v'``)."""
    if flip == "h":
        return image[:, ::-1]
    if flip == "v":
        return image[::-1]
    raise InputError(f"--flip must be h or v, got {flip!r}")


def patch_map_image(pmap: np.ndarray, shape, bar: int | None = None) -> np.ndarray:
    """A colour picture of a patch-size map at an output's size, with a scale bar.

    The map (one value per micro-image or per pixel) is scaled to ``shape``
    (nearest neighbour: each micro-image keeps one flat colour), coloured
    with viridis from its minimum to its maximum, and its bottom ``bar``
    rows (default 6 % of the height, at least 12, at most half) become a
    scale bar: the colour ramp with the minimum written at its left end and
    the maximum at its right end.

    Parameters
    ----------
    pmap : (l, k) array
        Patch sizes; NaN (no estimate) is drawn black.
    shape : (h, w)
        Size of the map part (the extraction's size).

    Returns
    -------
    (h, w, 3) float32 array
    """
    from matplotlib import colormaps

    h, w = int(shape[0]), int(shape[1])
    p = np.asarray(pmap, np.float64)
    rows = np.minimum((np.arange(h) * p.shape[0]) // h, p.shape[0] - 1)
    cols = np.minimum((np.arange(w) * p.shape[1]) // w, p.shape[1] - 1)
    big = p[rows][:, cols]
    finite = np.isfinite(big)
    lo, hi = (float(np.nanmin(p)), float(np.nanmax(p))) if finite.any() else (0.0, 1.0)
    t = (big - lo) / (hi - lo) if hi > lo else np.zeros_like(big)
    cmap = colormaps["viridis"]
    rgb = cmap(np.nan_to_num(t))[..., :3]
    rgb[~finite] = 0.0
    bar = min(h // 2, max(12, int(round(0.06 * h))) if bar is None else int(bar))
    ramp = cmap(np.linspace(0.0, 1.0, w))[..., :3]
    scale = np.repeat(ramp[None], bar, axis=0)
    if bar >= 8:
        scale = _label(scale, f"{lo:.3g}", left=True)
        scale = _label(scale, f"{hi:.3g}", left=False)
    if bar:
        rgb[h - bar:] = scale
    return rgb.astype(np.float32)


def _label(img: np.ndarray, text: str, left: bool) -> np.ndarray:
    """Write ``text`` into ``img`` (white on a black box) at its left or right end."""
    from PIL import Image, ImageDraw, ImageFont

    pil = Image.fromarray((np.clip(img, 0, 1) * 255).astype(np.uint8))
    draw = ImageDraw.Draw(pil)
    size = max(8, int(img.shape[0] * 0.75))
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:          # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
    x0, y0, x1, y1 = draw.textbbox((0, 0), text, font=font)
    tw, th = x1 - x0, y1 - y0
    x = 2 if left else img.shape[1] - tw - 4
    y = max(0, (img.shape[0] - th) // 2 - y0)
    draw.rectangle((x - 1, 0, x + tw + 1, img.shape[0]), fill=(0, 0, 0))
    draw.text((x - x0, y), text, fill=(255, 255, 255), font=font)
    return np.asarray(pil, np.float32) / 255.0


def patch_map_paths(path) -> tuple:
    """``(numbers .npy, picture .png)`` of a patch-map output given as ``X.npy`` or ``X.png``."""
    from pathlib import Path

    path = Path(path)
    if path.suffix.lower() not in (".npy", ".png"):
        raise InputError(f"--patch-map must end in .npy or .png, got '{path}'")
    return path.with_suffix(".npy"), path.with_suffix(".png")


def write_patch_map(path, pmap: np.ndarray, shape, *, picture: np.ndarray | None = None,
                    inputs=()) -> tuple:
    """Write a patch-size map as numbers (``.npy``) and as a picture (``.png``).

    ``path`` may end in either; both files are written beside each other:
    the ``.npy`` holds ``pmap`` (float32 or wider), the ``.png`` is
    :func:`patch_map_image` of ``picture`` (default ``pmap``) at ``shape``.
    Returns the two paths.
    """
    import io as _io

    from holo2d.io import atomic_write, check_output_path, write_image

    npy, png = patch_map_paths(path)
    check_output_path(npy, inputs, suffixes=None)
    buf = _io.BytesIO()
    pmap = np.asarray(pmap)
    np.save(buf, pmap.astype(np.result_type(pmap.dtype, np.float32), copy=False))
    img = patch_map_image(pmap if picture is None else picture, shape)
    atomic_write(npy, buf.getvalue())
    write_image(png, img, bits=8, inputs=inputs)
    return npy, png
