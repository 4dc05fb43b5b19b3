"""The micro-lens aperture: which samples of a micro-image carry light, and how much.

Unprocessed Raytrix- and Lytro-type raws have circular micro-images with dark
gaps between them, and every micro-lens darkens towards its rim
(vignetting).  A blend that treats every sample of the pitch cell alike
mixes the dark gaps into the image: a honeycomb at the micro-image pitch.
The lens-aperture model is a radial gain profile ``g(r)``, the relative
response of a sample ``r`` sensor samples from its micro-image centre
(docs/rpbe.md, Eq. R4):

* from the :class:`~holo2d.camera.Camera` when it has an aperture model
  (``aperture_radius`` and ``vignetting``, from calibration or a white
  image);
* otherwise from the raw itself: averaged over all micro-images, the scene
  content at any one offset from the centre is a mean over a thousand
  different scene points, so what remains of the mean micro-image is the
  lens's response times the mean brightness (:func:`mean_micro_image`).

Functions here take a :class:`~holo2d.camera.LightField` and return arrays.
"""
from __future__ import annotations

import numpy as np

from holo2d.camera import LightField

__all__ = ["mean_micro_image", "radial_profile", "radial_gain", "GAIN_STEP", "GAIN_MIN"]

#: radial resolution of the gain table, in sensor samples
GAIN_STEP = 0.25
#: samples whose relative gain is below this are outside the lens aperture
GAIN_MIN = 0.3


def mean_micro_image(lf: LightField) -> np.ndarray:
    """The mean luminance micro-image ``(n_y, n_x)`` over all complete micro-images.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> lf = light_field(np.full((40, 40), 0.5, np.float32), Camera(pitch_x=10))
    >>> mean_micro_image(lf).shape, float(mean_micro_image(lf)[5, 5])
    ((10, 10), 0.5)
    """
    # over the micro-images first (float64 sums, a row of micro-images per thread in the
    # compiled core), then the channels: no full-size luminance copy of the 4D view (a
    # resampled grid's samples come a band at a time, or from the similarity map's pass)
    L, K = lf.grid_shape
    rows = lf.row_sums()
    mean = rows.sum(axis=0) / (L * K)
    return mean.mean(axis=-1) if lf.image.ndim == 3 else mean[..., 0]


def radial_profile(image: np.ndarray, step: float = GAIN_STEP) -> np.ndarray:
    """Mean of a micro-image-sized array in rings of width ``step`` around its centre.

    Ring ``i`` holds the samples with ``i * step <= r < (i + 1) * step``;
    rings with no sample are NaN.  The array is centred at
    ``((n_x - 1) / 2, (n_y - 1) / 2)``, the micro-image centre in the 4D
    view's sample grid (:mod:`holo2d.camera`).
    """
    ny, nx = image.shape
    v, u = np.mgrid[0:ny, 0:nx]
    r = np.hypot(u - (nx - 1) / 2, v - (ny - 1) / 2)
    ring = (r / step).astype(np.intp).ravel()
    n = int(ring.max()) + 1
    total = np.bincount(ring, weights=image.ravel(), minlength=n)
    count = np.bincount(ring, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def radial_gain(lf: LightField, step: float = GAIN_STEP, gain_min: float = GAIN_MIN):
    """The lens gain table ``(g, step, gain_min)`` that the blending kernel takes.

    ``g[i]`` is the relative gain at ``r = i * step`` sensor samples from the
    micro-image centre (docs/rpbe.md Eq. R4): from the camera's aperture
    model when it has one, else from the raw's :func:`mean_micro_image`
    (its ring means smoothed over one sample, scaled so that the centre is
    1, each ring at most its inner neighbour: a lens only darkens outwards).
    The table ends where the sample box ends; beyond it the kernel takes no
    sample.

    Parameters
    ----------
    lf : LightField
    step : float
        Ring width in sensor samples.
    gain_min : float
        Relative gain below which a sample is outside the aperture.

    Returns
    -------
    (table, step, gain_min) : ((n,) float64 array, float, float)
        What :func:`holo2d.render.projection.project_blend` takes as
        ``lens_gain``.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> cam = Camera(pitch_x=20, aperture_radius=8.0, vignetting=(1.0, 0.6))
    >>> g, step, gmin = radial_gain(light_field(np.ones((60, 60), np.float32), cam))
    >>> float(g[0]), round(float(g[int(4 / step)]), 2), float(g[int(9 / step)])
    (1.0, 0.8, 0.0)
    """
    ny, nx = lf.samples
    rmax = float(np.hypot(nx / 2, ny / 2)) + 2 * step
    r = np.arange(int(np.ceil(rmax / step)) + 2) * step
    cam = lf.camera
    if cam.aperture_radius is not None:
        return cam.aperture_gain(r, 0.0), float(step), float(gain_min)
    prof = radial_profile(mean_micro_image(lf), step)
    table = np.zeros(r.size)
    ok = np.isfinite(prof)
    if not ok.any():
        return np.ones(r.size), float(step), float(gain_min)
    # rings that hold no sample (the radii of a sample grid leave gaps) take
    # the value of their neighbours; the table ends with the last ring
    rings = np.arange(prof.size)
    prof = np.interp(rings, rings[ok], prof[ok])
    # smoothed over one sample of radius; the centre (the brightest of the
    # rings within 2 samples) is the reference, 1; outwards a lens only
    # darkens: the running minimum, which also keeps a bright ring of the
    # scene from lifting the rim
    width = max(1, int(round(1.0 / step)))
    prof = np.convolve(np.pad(prof, width, mode="edge"), np.ones(2 * width + 1) / (2 * width + 1),
                       mode="valid")
    ref = float(np.max(prof[:max(1, int(2.0 / step)) + 1]))
    if not ref > 0:
        return np.ones(r.size), float(step), float(gain_min)
    rel = np.clip(prof / ref, 0.0, 1.0)
    table[:rel.size] = np.minimum.accumulate(rel)
    return table, float(step), float(gain_min)
