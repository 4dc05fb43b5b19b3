"""Texture-based extraction methods of thesis §3.2: AVe, VSBe, SSPe and SSPBe.

Each method is a short composition of the shared parts: the 4D view
(:mod:`holo2d.camera`), patch sampling inside micro-images
(:func:`patch_samples`) and the projection/blending kernel
(:func:`holo2d.render.projection.project_blend`).

PoV convention: ``pov = (x, y)`` in micro-image samples, upright frame (for
inverted micro-images the sensor position is ``c_k - pov``), see
:mod:`holo2d.render.projection`.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.render.projection import check_pov, patch_centre_offset, project_blend

__all__ = ["ave", "vsbe", "sspe", "sspbe", "focal_stack", "patch_samples"]


def _channels_last(lf: LightField) -> np.ndarray:
    return lf.data if lf.data.ndim == 5 else lf.data[..., None]


def _squeeze(lf: LightField, image: np.ndarray) -> np.ndarray:
    return image[..., 0] if lf.data.ndim == 4 else image


def patch_samples(lf: LightField, size: int, pov=(0.0, 0.0)) -> np.ndarray:
    """The ``size x size`` patch at each micro-image's centre + PoV.

    Sample ``j`` of the patch sits at ``c_k + o + (j - (size - 1) / 2)``
    along each axis, with ``o`` the sensor offset of the PoV; where that is
    not on the sample grid (parity of ``size`` and of the micro-image differ,
    or a fractional PoV) it is interpolated bilinearly inside the micro-image.
    Inverted micro-images are read rotated by 180° (thesis §3.2.3: patches
    are flipped), so the patch is always upright.

    Returns
    -------
    (L, K, size, size[, C]) float32 array
    """
    size = int(size)
    ny, nx = lf.samples
    if size < 1 or size > min(nx, ny):
        raise InputError(f"patch size {size} must be between 1 and the micro-image size {min(nx, ny)}")
    ox, oy = patch_centre_offset(lf, pov)
    u = (nx - 1) / 2 + ox + np.arange(size) - (size - 1) / 2
    v = (ny - 1) / 2 + oy + np.arange(size) - (size - 1) / 2
    if u.min() < -1e-9 or v.min() < -1e-9 or u.max() > nx - 1 + 1e-9 or v.max() > ny - 1 + 1e-9:
        raise InputError(f"a {size}x{size} patch at PoV {tuple(pov)} leaves the micro-image; "
                         "use a smaller --patch or --pov")
    data = _channels_last(lf)
    ui = np.round(u)
    vi = np.round(v)
    if np.allclose(u, ui) and np.allclose(v, vi):
        patch = data[:, :, vi.astype(int)][:, :, :, ui.astype(int)]  # exact indexing
    else:
        # one bilinear interpolation (Eq. 23-25) from the sensor, inside each cell
        patch = lf.sample(u - (nx - 1) / 2, v - (ny - 1) / 2)
        patch = patch if patch.ndim == 5 else patch[..., None]
    if lf.camera.inverted:
        patch = patch[:, :, ::-1, ::-1]
    return _squeeze(lf, np.ascontiguousarray(patch, dtype=np.float32))


def ave(lf: LightField, *, pov=(0.0, 0.0)) -> np.ndarray:
    """Basic view extraction, AVe (thesis §3.2.1).

    One sample per micro-image, all at the same position: the sample nearest
    to the centre + PoV, by exact indexing (no interpolation).

    Returns
    -------
    (L, K[, C]) float32 array: one pixel per micro-image.
    """
    check_pov(lf, pov)
    ny, nx = lf.samples
    ox, oy = patch_centre_offset(lf, pov)
    u = int(math.floor((nx - 1) / 2 + ox + 0.5))
    v = int(math.floor((ny - 1) / 2 + oy + 0.5))
    u = min(max(u, 0), nx - 1)
    v = min(max(v, 0), ny - 1)
    return np.ascontiguousarray(lf.data[:, :, v, u], dtype=np.float32)


def vsbe(lf: LightField, *, pov=(0.0, 0.0), views: int = 3, drift: int = 0) -> np.ndarray:
    """View selective blending, VSBe (thesis §3.2.2, Eq. 5).

    ``views x views`` adjacent AVe views around the PoV are upsampled by
    ``views`` with bicubic interpolation, overlaid with a drift of
    ``position = drift * viewNumber`` (Eq. 5, integer pixels of the
    upsampled views, view numbers counted from the central view) and averaged
    where they overlap.

    Returns
    -------
    (views * L, views * K[, C]) float32 array
    """
    views = int(views)
    drift = int(drift)
    if views < 1:
        raise InputError(f"--views must be >= 1 for vsbe, got {views}")
    offsets = np.arange(views) - (views - 1) / 2
    L, K = lf.grid_shape
    H, W = views * L, views * K
    C = lf.channels
    acc = np.zeros((H, W, C), np.float64)
    cnt = np.zeros((H, W), np.float64)
    for iy, dy in enumerate(offsets):
        for ix, dx in enumerate(offsets):
            view = ave(lf, pov=(pov[0] + dx, pov[1] + dy)).astype(np.float64)
            up = _upsample_bicubic(view.reshape(L, K, C), views)
            sy = int(round(drift * dy))
            sx = int(round(drift * dx))
            ys = slice(max(0, sy), min(H, H + sy))
            xs = slice(max(0, sx), min(W, W + sx))
            ys_src = slice(max(0, -sy), min(H, H - sy))
            xs_src = slice(max(0, -sx), min(W, W - sx))
            acc[ys, xs] += up[ys_src, xs_src]
            cnt[ys, xs] += 1
    out = acc / np.maximum(cnt, 1)[..., None]
    return _squeeze(lf, np.clip(out, 0, 1).astype(np.float32))


def _upsample_bicubic(view: np.ndarray, factor: int) -> np.ndarray:
    """Bicubic upsampling by an integer factor, pixel centres aligned."""
    L, K, C = view.shape
    if factor == 1:
        return view
    yy = (np.arange(L * factor) + 0.5) / factor - 0.5
    xx = (np.arange(K * factor) + 0.5) / factor - 0.5
    Y, X = np.meshgrid(yy, xx, indexing="ij")
    from scipy.ndimage import map_coordinates  # lazy: heavy import, VSBe only

    return np.stack([map_coordinates(view[..., c], [Y, X], order=3, mode="nearest")
                     for c in range(C)], axis=-1)


def sspe(lf: LightField, *, patch: float, pov=(0.0, 0.0)) -> np.ndarray:
    """Single-sized patch extraction, SSPe (thesis §3.2.3).

    The ``M x M`` patch at each micro-image's centre + PoV (flipped when
    inverted), tiled side by side.  ``M`` is rounded to an integer.

    Returns
    -------
    (L * M, K * M[, C]) float32 array
    """
    m = int(round(float(patch)))
    p = patch_samples(lf, m, pov)
    L, K = lf.grid_shape
    tiles = p if p.ndim == 5 else p[..., None]
    out = tiles.transpose(0, 2, 1, 3, 4).reshape(L * m, K * m, tiles.shape[-1])
    return _squeeze(lf, out)


def _type_weights(lf, m, lens_types):
    """Lens-type weights at patch size ``m`` when asked for (SPEC §2), else ``None``."""
    from holo2d.render.lens_types import resolve, type_weights
    return type_weights(lf, float(m)) if resolve(lf, bool(lens_types)) else None


def sspbe(lf: LightField, *, patch: float, pov=(0.0, 0.0), out_height=None,
          aperture: float = 1.0, lens_types: bool = False) -> np.ndarray:
    """Single-sized patch blending, SSPBe (thesis §3.2.4, Georgiev & Lumsdaine).

    Integral projection with one (possibly fractional) patch size for all
    micro-images and Gaussian blending (Eq. 23-28), through the shared kernel.
    ``lens_types``: on a multi-focus camera, weight every micro-image by how
    sharp its lens type is at ``patch``
    (:func:`holo2d.render.lens_types.type_weights`).
    """
    return project_blend(lf, float(patch), pov=pov, out_height=out_height, aperture=aperture,
                         micro_weights=_type_weights(lf, patch, lens_types))


def focal_stack(lf: LightField, patches, *, pov=(0.0, 0.0), out_height=None,
                aperture: float = 1.0, lens_types: bool = False):
    """Refocusing: SSPBe at every patch size of ``patches`` (an iterable of M).

    The grid model, output grid and compiled kernel are shared between the
    planes; only the per-M projection is redone.  ``lens_types``: as
    :func:`sspbe`, per plane.

    Yields
    ------
    (M, image) pairs.
    """
    for m in patches:
        yield float(m), project_blend(lf, float(m), pov=pov, out_height=out_height,
                                      aperture=aperture,
                                      micro_weights=_type_weights(lf, m, lens_types))


# ----------------------------------------------------------------- registry
from holo2d.methods import register  # noqa: E402

register("ave", description="AVe (§3.2.1): one sample per micro-image at the PoV")(
    lambda lf, *, pov=(0.0, 0.0), out_height=None: ave(lf, pov=pov))
register("vsbe", description="VSBe (§3.2.2): n x n views upsampled, drifted, averaged")(
    lambda lf, *, pov=(0.0, 0.0), out_height=None, views=3, drift=0:
    vsbe(lf, pov=pov, views=views, drift=drift))
register("sspe", takes_patch=True, description="SSPe (§3.2.3): tiled M x M patches")(
    lambda lf, *, patch, pov=(0.0, 0.0), out_height=None: sspe(lf, patch=patch, pov=pov))
register("sspbe", takes_patch=True,
         description="SSPBe (§3.2.4): integral projection with Gaussian blending at one M")(
    lambda lf, *, patch, pov=(0.0, 0.0), out_height=None, aperture=1.0, lens_types=False:
    sspbe(lf, patch=patch, pov=pov, out_height=out_height, aperture=aperture,
          lens_types=lens_types))
