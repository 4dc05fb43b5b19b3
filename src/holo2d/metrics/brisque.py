"""BRISQUE, the Blind/Referenceless Image Spatial Quality Evaluator (Mittal et al. 2012)."""
from __future__ import annotations

import numpy as np
from scipy.special import gamma

from holo2d.errors import InputError
from holo2d.metrics._input import check_image, check_not_constant, check_size, matlab_gray_uint8
from holo2d.metrics._matlab import imresize
from holo2d.metrics._model import brisque_range, brisque_svr
from holo2d.metrics._nss import aggd_fit, block_moments, ggd_fit, mscn

__all__ = ["brisque", "brisque_features"]

#: neighbour shifts of ``brisque_feature.m`` (MATLAB ``circshift``)
_SHIFTS = ((0, 1), (1, 0), (1, 1), (-1, 1))
MIN_SIZE = 16


def brisque_features(gray: np.ndarray) -> np.ndarray:
    """The 36 BRISQUE features of a gray image (``brisque_feature.m``).

    Per scale (full, then MATLAB ``imresize`` by 0.5): the GGD shape and
    variance of the MSCN coefficients (7x7 Gaussian window, sigma 7/6, zero
    padding as ``filter2``), then for the products with the four circularly
    shifted neighbours (horizontal, vertical, two diagonals) the AGGD shape,
    mean, left and right variance (Mittal et al. 2012, Eq. 3-10).

    Parameters
    ----------
    gray : (M, N) float64 array
        Gray levels on the 0-255 scale.

    Returns
    -------
    features : (36,) float64 array
    """
    feats = []
    im = gray
    for scale in (1, 2):
        structdis, _ = mscn(im, mode="constant")
        moments = block_moments(structdis, structdis.shape, _SHIFTS)  # one block: the image
        alpha, std = (float(x[0]) for x in ggd_fit(moments[0]))
        feats += [alpha, std ** 2]
        for i in range(len(_SHIFTS)):
            a, lstd, rstd = (float(x[0]) for x in aggd_fit(moments[i + 1]))
            const = np.sqrt(gamma(1.0 / a)) / np.sqrt(gamma(3.0 / a))
            mean = (rstd - lstd) * (gamma(2.0 / a) / gamma(1.0 / a)) * const
            feats += [a, mean, lstd ** 2, rstd ** 2]
        if scale == 1:
            im = imresize(im, 0.5)
    return np.array(feats, dtype=np.float64)


def _svm_scale(features: np.ndarray, model=None) -> np.ndarray:
    """libsvm ``svm-scale -r allrange`` on features written with ``%f``, read back with ``%g``.

    ``brisquescore.m`` prints the features with ``fprintf('%f')`` (6 decimals)
    and ``svm-scale`` prints the scaled values with ``%g`` (6 significant
    digits); both roundings are reproduced, because the SVR sees those numbers.
    """
    lower, upper, fmin, fmax = brisque_range(model)
    out = np.empty_like(features)
    for i, v in enumerate(features):
        v = float(f"{v:f}")
        if v == fmin[i]:
            s = lower
        elif v == fmax[i]:
            s = upper
        else:
            s = lower + (upper - lower) * (v - fmin[i]) / (fmax[i] - fmin[i])
        out[i] = float(f"{s:g}")
    return out


def _svr_predict(x: np.ndarray, model=None) -> float:
    """epsilon-SVR with RBF kernel: ``sum_i coef_i exp(-gamma |sv_i - x|^2) - rho`` (libsvm)."""
    model = brisque_svr(model)
    d2 = np.sum((model["sv"] - x[None, :]) ** 2, axis=1)
    return float(model["coef"] @ np.exp(-model["gamma"] * d2) - model["rho"])


def brisque(image, model=None) -> float:
    """BRISQUE score of an image, with the original LIVE model.

    Lower is better: about 0-20 for pristine photographs, up to about 100 for
    strongly distorted ones (the DMOS scale of the LIVE database; values a
    little below 0 occur).  The model is the LIVE release's epsilon-SVR
    (``allmodel``: RBF, gamma 0.05, 774 support vectors, rho -153.591) with
    its feature scaling (``allrange``), evaluated in NumPy.

    Parameters
    ----------
    image : (M, N) or (M, N, 3) array
        uint8, uint16, or float in [0, 1]; at least 16 x 16 pixels.  RGB is
        converted as ``brisquescore.m`` does (``rgb2gray`` of the 8-bit
        image); any input is brought to 8-bit levels first (``im2uint8``).
    model : str or path, optional
        Another SVR: ``"synthetic"`` (the one shipped, fitted on holo2d's
        synthetic extractions against ``100 (1 - SSIM)``,
        ``data/brisque_synthetic.model``), or a libsvm epsilon-SVR model file
        with an RBF kernel whose feature scaling is the ``svm-scale`` range
        file ``<model>.range`` beside it.  Default: the published LIVE model.

    Returns
    -------
    score : float

    Raises
    ------
    InputError
        For an image smaller than 16 x 16, a constant image, NaN values, or
        a model file that cannot be read.

    Notes
    -----
    Mittal, Moorthy & Bovik (2012), "No-reference image quality assessment in
    the spatial domain", IEEE Trans. Image Processing 21(12): the 36 features
    of Table I (Eq. 1-10), then the support-vector regression of Sec. IV,
    as ``brisquescore.m`` computes it (features printed with ``%f``,
    ``svm-scale``, ``svm-predict``).  The minimum size keeps at least one 7 x 7
    window at the half scale.

    Examples
    --------
    >>> from skimage import data
    >>> round(brisque(data.camera()), 1)
    -7.3
    """
    a = check_image(image)
    check_size(a, MIN_SIZE, MIN_SIZE, "BRISQUE", "a 7x7 window at half scale")
    if model is not None:                      # a bad model file: refused before any work
        brisque_svr(model), brisque_range(model)
    gray = matlab_gray_uint8(a).astype(np.float64)
    check_not_constant(gray, "BRISQUE")
    feats = brisque_features(gray)
    if not np.isfinite(feats).all():
        raise InputError("BRISQUE features are undefined for this image (almost no structure); "
                         "rate a larger or less uniform image")
    return _svr_predict(_svm_scale(feats, model), model)
