"""NIQE, the Natural Image Quality Evaluator (Mittal, Soundararajan & Bovik 2013)."""
from __future__ import annotations

import numpy as np
from scipy.special import gamma

from holo2d.errors import InputError
from holo2d.metrics._input import check_image, check_not_constant, check_size, matlab_gray_uint8
from holo2d.metrics._matlab import imresize
from holo2d.metrics._model import niqe_pristine
from holo2d.metrics._nss import aggd_fit, block_moments, mscn

__all__ = ["niqe", "niqe_features", "niqe_features_sharpness", "train_niqe", "SHARPNESS"]

BLOCK = 96
#: ``sh_th`` of ``estimatemodelparam.m``: training keeps the blocks sharper than this x the sharpest
SHARPNESS = 0.75
#: neighbour shifts of ``computefeature.m`` (circular, within a block)
_SHIFTS = ((0, 1), (1, 0), (1, 1), (1, -1))


def _block_features(structdis: np.ndarray, size: int) -> np.ndarray:
    """The 18 features of ``computefeature.m`` for every block: ``(n_blocks, 18)``.

    Blocks are ``size`` x ``size``, in MATLAB ``blkproc`` (column-major) order.
    """
    moments = block_moments(structdis, (size, size), _SHIFTS)
    alpha, lstd, rstd = aggd_fit(moments[0])
    feats = np.empty((alpha.shape[0], 18))
    with np.errstate(invalid="ignore"):
        k = np.sqrt(gamma(1.0 / alpha) / gamma(3.0 / alpha))
        feats[:, 0] = alpha
        feats[:, 1] = (lstd * k + rstd * k) / 2.0
        for i in range(len(_SHIFTS)):
            alpha, lstd, rstd = aggd_fit(moments[i + 1])
            k = np.sqrt(gamma(1.0 / alpha) / gamma(3.0 / alpha))
            betal, betar = lstd * k, rstd * k
            feats[:, 2 + 4 * i] = alpha
            feats[:, 3 + 4 * i] = (betar - betal) * (gamma(2.0 / alpha) / gamma(1.0 / alpha))
            feats[:, 4 + 4 * i] = betal
            feats[:, 5 + 4 * i] = betar
    return feats


def niqe_features(gray: np.ndarray) -> np.ndarray:
    """The 36 NIQE features of every 96 x 96 block of a gray image.

    Follows ``computequality.m`` of the LIVE release: the image is cropped to
    whole blocks, MSCN coefficients use a 7x7 Gaussian window (sigma 7/6) with
    replicate padding; 18 AGGD features per block (Mittal et al. 2013,
    Sec. III) at full and at half resolution (MATLAB bicubic ``imresize`` by
    0.5, with antialiasing), blocks of 48 x 48 there.

    Parameters
    ----------
    gray : (M, N) float64 array
        Gray levels on the 0-255 scale, M, N >= 96.

    Returns
    -------
    features : (n_blocks, 36) float64 array
        NaN where a block is flat (no positive or negative coefficients).
    """
    h, w = gray.shape
    im = gray[: (h // BLOCK) * BLOCK, : (w // BLOCK) * BLOCK]
    out = []
    for scale in (1, 2):
        structdis, _ = mscn(im, mode="nearest")
        out.append(_block_features(structdis, BLOCK // scale))
        if scale == 1:
            im = imresize(im, 0.5)
    return np.hstack(out)


def niqe_features_sharpness(gray: np.ndarray):
    """NIQE block features and each block's sharpness (``estimatemodelparam.m``).

    The features are those of :func:`niqe_features`; the sharpness of a block
    is the mean of the local deviation ``sigma`` of the MSCN normalisation
    over it, at full resolution (``computemean`` of the release).

    Returns
    -------
    features : (n_blocks, 36) float64 array
    sharpness : (n_blocks,) float64 array
    """
    h, w = gray.shape
    bh, bw = h // BLOCK, w // BLOCK
    im = np.ascontiguousarray(gray[: bh * BLOCK, : bw * BLOCK], dtype=np.float64)
    _, sigma = mscn(im, mode="nearest")
    # blkproc order: column-major over the blocks, as _block_features
    sharp = sigma.reshape(bh, BLOCK, bw, BLOCK).mean(axis=(1, 3)).T.ravel()
    return niqe_features(gray), sharp


def train_niqe(images, sharpness: float = SHARPNESS):
    """Fit NIQE's pristine multivariate Gaussian on images the user calls pristine.

    The published training procedure (``estimatemodelparam.m`` of the LIVE
    release, Mittal, Soundararajan & Bovik 2013, Sec. III-IV): every image is
    brought to 8-bit gray as :func:`niqe` does, cut into 96 x 96 blocks, and
    the blocks whose sharpness (:func:`niqe_features_sharpness`) exceeds
    ``sharpness`` times the image's sharpest block are kept; the model is the
    ``nanmean`` and ``nancov`` of their 36 features.

    Parameters
    ----------
    images : iterable of arrays
        Gray or RGB, uint8/uint16 or float [0, 1], each at least 96 x 96 px.
    sharpness : float
        ``sh_th`` of the release (0.75).

    Returns
    -------
    mu : (36,) float64 array
    cov : (36, 36) float64 array

    Raises
    ------
    InputError
        No image, an image smaller than one block, or fewer than two usable
        blocks in all.
    """
    feats = []
    count = 0
    for image in images:
        count += 1
        a = check_image(image, f"training image {count}")
        check_size(a, BLOCK, BLOCK, "NIQE training", "one 96x96 block")
        gray = matlab_gray_uint8(a).astype(np.float64)
        f, sh = niqe_features_sharpness(gray)
        if sh.max() <= 0:
            continue
        feats.append(f[sh > sharpness * sh.max()])
    if count == 0:
        raise InputError("no training image given; NIQE needs pristine images to fit")
    x = np.vstack(feats) if feats else np.empty((0, 36))
    x = x[~np.isnan(x).any(axis=1)]
    if x.shape[0] < 2:
        raise InputError(f"only {x.shape[0]} usable 96x96 block(s) in the training images; "
                         "NIQE training needs at least 2 (give more or larger textured images)")
    return x.mean(axis=0), _nancov(x)


def _nancov(x: np.ndarray) -> np.ndarray:
    """MATLAB ``nancov``: rows with any NaN dropped, N - 1 normalisation (N for one row)."""
    x = x[~np.isnan(x).any(axis=1)]
    n = x.shape[0]
    d = x - x.mean(axis=0)
    return d.T @ d / (n - 1 if n > 1 else 1)


def niqe(image, model=None) -> float:
    """NIQE score of an image: its distance from the pristine natural-image model.

    Lower is better; pristine natural photographs score about 2-5, strong
    blur or noise 8-15.  This is the published metric with its published
    model: the LIVE release (``computequality.m`` with 96 x 96 blocks, no
    overlap) and its pristine multivariate Gaussian (``mu_prisparam``,
    ``cov_prisparam``).

    Parameters
    ----------
    image : (M, N) or (M, N, 3) array
        uint8, uint16, or float in [0, 1]; at least 96 x 96 pixels.  RGB is
        converted with MATLAB's ``rgb2gray`` on the 8-bit image; any input is
        brought to 8-bit levels first (``im2uint8``), as the reference reads
        8-bit files.

    model : str or path, optional
        Another pristine model: ``"synthetic"`` (the one shipped, fitted on
        ground-truth all-in-focus images of holo2d's synthetic scenes,
        ``data/niqe_synthetic.npz``), or an ``.npz`` written by
        ``holo2d metrics --train-niqe`` (keys ``mu_pris_param``,
        ``cov_pris_param``).  Default: the published LIVE model.

    Returns
    -------
    score : float

    Raises
    ------
    InputError
        For an image smaller than one 96 x 96 block, a constant image, NaN
        values, an image with no textured block, or a model file that cannot
        be read.

    Notes
    -----
    Mittal, Soundararajan & Bovik (2013), "Making a 'completely blind' image
    quality analyzer", IEEE Signal Processing Letters 20(3), Eq. (10):

    ``D = sqrt((nu1 - nu2)^T ((Sigma1 + Sigma2) / 2)^+ (nu1 - nu2))``

    with ``nu1, Sigma1`` the pristine model and ``nu2, Sigma2`` the mean
    (``nanmean``) and covariance (``nancov``) of the image's block features;
    ``^+`` is the pseudo-inverse.  As in the release, every block is used
    (the sharpness selection, threshold 0.75 x max, applies only when the
    pristine model is trained).  The thesis (§5.2.2, Eq. 29) prints the same
    distance.

    Examples
    --------
    >>> from skimage import data
    >>> round(niqe(data.camera()), 2)
    3.1
    """
    a = check_image(image)
    check_size(a, BLOCK, BLOCK, "NIQE", "one 96x96 block")
    gray = matlab_gray_uint8(a).astype(np.float64)
    check_not_constant(gray, "NIQE")
    feats = niqe_features(gray)
    valid = ~np.isnan(feats).any(axis=1)
    if not valid.any():
        raise InputError("no 96x96 block of the image has texture (all are flat); "
                         "NIQE cannot rate it, check the image")
    mu_pris, cov_pris = niqe_pristine(model)
    mu_dist = np.nanmean(feats, axis=0)
    cov_dist = _nancov(feats)
    m = (cov_pris + cov_dist) / 2.0
    inv = np.linalg.pinv(m, rcond=max(m.shape) * np.finfo(np.float64).eps)
    d = mu_pris - mu_dist
    return float(np.sqrt(abs(d @ inv @ d)))
