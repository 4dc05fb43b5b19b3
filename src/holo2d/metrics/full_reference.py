"""Full-reference metrics: PSNR and SSIM against a ground truth (scikit-image)."""
from __future__ import annotations

import numpy as np

from holo2d.errors import InputError
from holo2d.metrics._input import check_image

__all__ = ["psnr", "ssim"]

#: Wang et al. (2004): Gaussian window, sigma 1.5 (11 x 11), population covariance
_SSIM_WINDOW = 11


def _to_unit_float(a: np.ndarray) -> np.ndarray:
    if a.dtype == bool:
        return a.astype(np.float64)
    if np.issubdtype(a.dtype, np.integer):
        return a.astype(np.float64) / float(np.iinfo(a.dtype).max)
    return a.astype(np.float64)


def _pair(image, reference, border: int, min_side: int, metric: str):
    """Validate, convert to float64 [0, 1] and crop ``border`` pixels from each edge."""
    a = check_image(image, "image")
    b = check_image(reference, "reference")
    if a.shape != b.shape:
        def size(x):
            return f"{x.shape[1]}x{x.shape[0]}" + (" RGB" if x.ndim == 3 else " gray")
        raise InputError(f"image is {size(a)} but the reference is {size(b)}; {metric} needs "
                         "the same size and channels (extract at the reference's size)")
    if isinstance(border, bool) or not isinstance(border, (int, np.integer)) or border < 0:
        raise InputError(f"border must be a whole number of pixels >= 0, not {border!r}")
    h, w = a.shape[:2]
    if h - 2 * border < min_side or w - 2 * border < min_side:
        raise InputError(f"image is {w}x{h} px; after removing a border of {border} px "
                         f"{metric} needs at least {min_side}x{min_side} px; use a smaller border")
    crop = (slice(border, h - border), slice(border, w - border))
    return _to_unit_float(a)[crop], _to_unit_float(b)[crop]


def psnr(image, reference, *, border: int = 0) -> float:
    """Peak signal-to-noise ratio of ``image`` against ``reference``, in dB.

    Higher is better; ``inf`` for identical images.

    Parameters
    ----------
    image, reference : (M, N[, 3]) arrays
        Same shape; uint8/uint16 (scaled by their maximum) or float in [0, 1].
    border : int
        Pixels removed from each edge before comparing (e.g. the incomplete
        micro-images at the border of an extraction).

    Returns
    -------
    psnr : float
        ``10 log10(1 / MSE)`` with the data range 1.

    Notes
    -----
    :func:`skimage.metrics.peak_signal_noise_ratio` with ``data_range=1``.
    """
    from skimage.metrics import peak_signal_noise_ratio

    a, b = _pair(image, reference, border, 1, "PSNR")
    if np.array_equal(a, b):
        return float("inf")
    return float(peak_signal_noise_ratio(b, a, data_range=1.0))


def ssim(image, reference, *, border: int = 0) -> float:
    """Structural similarity of ``image`` and ``reference`` (Wang et al. 2004).

    Between -1 and 1, 1 for identical images; higher is better.  RGB images
    give the mean of the per-channel SSIM.

    Parameters
    ----------
    image, reference : (M, N[, 3]) arrays
        Same shape, at least 11 x 11 after ``border``; uint8/uint16 or float
        in [0, 1].
    border : int
        Pixels removed from each edge before comparing.

    Returns
    -------
    ssim : float

    Notes
    -----
    Wang, Bovik, Sheikh & Simoncelli (2004), "Image quality assessment: from
    error visibility to structural similarity", IEEE Trans. Image Processing
    13(4), Eq. (13), with the paper's settings as scikit-image documents them:
    :func:`skimage.metrics.structural_similarity` with ``gaussian_weights=True``,
    ``sigma=1.5``, ``use_sample_covariance=False``, ``data_range=1``.
    """
    from skimage.metrics import structural_similarity

    a, b = _pair(image, reference, border, _SSIM_WINDOW, "SSIM")
    return float(structural_similarity(
        b, a, data_range=1.0, gaussian_weights=True, sigma=1.5,
        use_sample_covariance=False, channel_axis=-1 if a.ndim == 3 else None))
