"""The 4D light-field view ``lf[l, k, v, u]`` of a pre-processed holoscopic image (SPEC §2).

The view holds the ``n_y x n_x`` samples of every *complete* micro-image of
a :class:`holo2d.camera.Camera`'s grid (``n = floor(pitch)`` per axis), at
unit spacing on the sensor and centred on ``c_kl``: sample ``(u, v)`` sits at
``c_kl + (u - (n_x - 1) / 2, v - (n_y - 1) / 2)``.  Where the grid is aligned
with the pixels this is a zero-copy reshape of the image; otherwise the
samples are resampled bilinearly, band by band where a method asks
(:meth:`LightField.data_bands`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

__all__ = ["LightField", "light_field", "cell_bounds", "bilinear_gather"]


class _Samples:
    """:attr:`LightField.data`: the 4D samples, resampled from the image on first use.

    A light field made with ``data=None`` resamples its micro-images only when
    something reads :attr:`LightField.data` (then keeps them); the default
    method reads them band by band instead (:meth:`LightField.data_bands`), so
    that a 6000 x 3996 raw never holds its 0.27 GiB of 4D samples beside the
    image and the output.  Read by the dataclass as a field without a default.
    """

    def __get__(self, lf, owner=None):
        if lf is None:
            raise AttributeError("data")   # for dataclasses: the field has no default
        data = lf.__dict__["_data"]
        if data is None:
            du, dv = lf.sample_offsets()
            data = lf.sample(du, dv)
            lf.__dict__["_data"] = data
        return data

    def __set__(self, lf, value):
        lf.__dict__["_data"] = value


@dataclass(frozen=True)
class LightField:
    """The 4D view of a pre-processed holoscopic image.

    Attributes
    ----------
    data : (L, K, n_y, n_x[, C]) float32 array
        ``data[l, k, v, u]``: sample (u, v) of micro-image (k, l).  On a grid
        not aligned with the pixels it is resampled from ``image`` when first
        read (:class:`_Samples`); :meth:`data_bands` gives it a band of
        micro-image rows at a time without keeping it.
    centres : (L, K, 2) float64 array
        Continuous (x, y) centre of each micro-image in the pre-processed image.
    camera : Camera
    shape : tuple
        ``(H, W)`` of the pre-processed image: the X plane's resolution.
    image : (H, W[, C]) float32 array
        The pre-processed image itself (``data`` is a view of it when the
        grid is aligned).  Kernels that sample at arbitrary positions read it
        directly, so a fractional grid is interpolated once, not twice.
    bounds : (4, L, K) intp array
        ``x_lo, x_hi, y_lo, y_hi``: the pixel indices whose centres lie inside
        each micro-image's pitch cell; sampling never reads outside them.
    """

    data: np.ndarray = _Samples()
    centres: np.ndarray
    camera: Camera
    shape: tuple
    image: np.ndarray = None
    bounds: np.ndarray = None

    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(L, K)``: rows and columns of complete micro-images."""
        return self.centres.shape[0], self.centres.shape[1]

    @property
    def samples(self) -> tuple[int, int]:
        """``(n_y, n_x)``: samples per micro-image."""
        data = self.__dict__["_data"]
        return self.camera.samples if data is None else (data.shape[2], data.shape[3])

    @property
    def channels(self) -> int:
        data = self.__dict__["_data"]
        if data is None:
            return 1 if self.image.ndim == 2 else self.image.shape[2]
        return 1 if data.ndim == 4 else data.shape[4]

    def data_bands(self, max_bytes: int = 32 << 20, halo: int = 0):
        """The 4D samples a band of micro-image rows at a time, none of them kept.

        Yields ``(l0, l1, h0, data)``: ``data`` holds rows ``h0 <= l < h0 +
        len(data)`` of :attr:`data` (the same numbers), which take in rows ``l0 <=
        l < l1`` and ``halo`` rows on either side (within the grid); the ``l0 ..
        l1`` cover the grid once, in order.  Samples already made (an aligned
        grid's view of the image, or a :attr:`data` that was read) come whole, as
        one band; else each band is resampled (about ``max_bytes`` of samples).
        """
        L, K = self.grid_shape
        data = self.__dict__["_data"]
        if data is not None:
            yield 0, L, 0, data
            return
        from holo2d import _resample, threads
        from holo2d.resample import micro_image_samples

        ny, nx = self.samples
        C = self.channels
        row = K * ny * nx * C * 4
        step = max(1, max_bytes // max(1, row) - 2 * halo)
        du, dv = self.sample_offsets()
        # what the mean micro-image needs of every pass, kept (a few MiB): the next reader of
        # the samples for it (:meth:`row_sums`) need not resample them again
        sums = np.empty((L, ny, nx, C))
        for l0 in range(0, L, step):
            l1 = min(L, l0 + step)
            h0, h1 = max(0, l0 - halo), min(L, l1 + halo)
            band = micro_image_samples(self.image, self.centres[h0:h1], self.bounds[:, h0:h1],
                                       du, dv)
            yield l0, l1, h0, band
            core = band[l0 - h0:l1 - h0]
            _resample.row_sums(core if core.ndim == 5 else core[..., None], sums[l0:l1],
                               threads.num_threads())
        self.__dict__["_row_sums"] = sums

    def row_sums(self) -> np.ndarray:
        """``(L, n_y, n_x, C)`` float64: ``sum_k data[l, k]`` of every row of micro-images.

        The sums of the compiled core (``holo2d._resample.row_sums``, ``k`` in
        order), from the samples of the last pass of :meth:`data_bands` over
        the grid when there was one (a resampled grid is not resampled again).
        """
        sums = self.__dict__.get("_row_sums")
        if sums is not None:
            return sums
        data = self.__dict__["_data"]
        if data is None:
            for _ in self.data_bands():       # the pass keeps them
                pass
            return self.__dict__["_row_sums"]
        from holo2d import _resample, threads

        L, K = self.grid_shape
        V, U = self.samples
        sums = np.empty((L, V, U, self.channels))
        _resample.row_sums(data if data.ndim == 5 else data[..., None], sums,
                           threads.num_threads())
        self.__dict__["_row_sums"] = sums
        return sums

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)``: the X-plane region covered by the complete micro-images.

        Each micro-image covers one pitch cell around its centre in the X
        plane, whatever the patch size (SPEC §3), so the extraction's field of
        view is the union of those cells.
        """
        cam = self.camera
        c = self.centres
        return (float(c[..., 0].min() - cam.pitch_x / 2), float(c[..., 1].min() - cam.pitch_y / 2),
                float(c[..., 0].max() + cam.pitch_x / 2), float(c[..., 1].max() + cam.pitch_y / 2))

    @property
    def lens_types(self) -> np.ndarray:
        """``(L, K)`` int array: the index into ``camera.lens_types`` of each micro-image.

        All zeros for a one-type camera.
        """
        k0, l0, K, L = self.camera.complete_range(self.shape)
        return self.camera.lens_type(np.arange(k0, k0 + K)[None, :], np.arange(l0, l0 + L)[:, None])

    def sample_offsets(self) -> tuple[np.ndarray, np.ndarray]:
        """Offsets ``(du, dv)`` of the samples from the micro-image centre."""
        ny, nx = self.samples
        return np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2

    def sample(self, du, dv) -> np.ndarray:
        """Bilinear samples at ``c_kl + (du, dv)`` in every micro-image.

        ``du`` (length U) and ``dv`` (length V) are sensor offsets from the
        centre; the result is ``(L, K, V, U[, C])``.  One interpolation from
        the pre-processed image, inside each micro-image's cell only.
        """
        from holo2d.resample import micro_image_samples  # compiled; the same numbers as

        # bilinear_gather on the broadcast positions, without their float64 copies
        return micro_image_samples(self.image, self.centres, self.bounds,
                                   np.asarray(du, np.float64), np.asarray(dv, np.float64))

    def micro_images(self):
        """Iterate over ``(k, l, centre, micro_image)`` of the complete micro-images."""
        L, K = self.grid_shape
        for l in range(L):
            for k in range(K):
                yield k, l, self.centres[l, k], self.data[l, k]


def cell_bounds(centres: np.ndarray, camera: Camera, shape) -> np.ndarray:
    """Pixel-index bounds ``(x_lo, x_hi, y_lo, y_hi)`` of each micro-image's pitch cell.

    A pixel belongs to micro-image k when its centre lies in
    ``[c_k - pitch/2, c_k + pitch/2)`` along each axis.
    """
    h, w = int(shape[0]), int(shape[1])
    cx, cy = centres[..., 0], centres[..., 1]
    hx, hy = camera.pitch_x / 2, camera.pitch_y / 2
    return np.stack([np.clip(np.ceil(cx - hx - 0.5), 0, w - 1),
                     np.clip(np.ceil(cx + hx - 0.5) - 1, 0, w - 1),
                     np.clip(np.ceil(cy - hy - 0.5), 0, h - 1),
                     np.clip(np.ceil(cy + hy - 0.5) - 1, 0, h - 1)]).astype(np.intp)


def bilinear_gather(image: np.ndarray, xs: np.ndarray, ys: np.ndarray,
                     lo: tuple, hi: tuple) -> np.ndarray:
    """Bilinear samples of ``image`` at continuous positions (pixel centres at +0.5).

    ``lo``/``hi`` are per-sample bounds (broadcast with ``xs``/``ys``) on the
    pixel indices that may be used: the pixels whose centres lie in the
    micro-image's own cell, so that a sample near a cell border never mixes
    in the neighbouring micro-image (it is extrapolated as a constant there).
    """
    h, w = image.shape[:2]
    fx = xs - 0.5
    fy = ys - 0.5
    x0 = np.floor(fx).astype(np.intp)
    y0 = np.floor(fy).astype(np.intp)
    ax = (fx - x0).astype(np.float32)
    ay = (fy - y0).astype(np.float32)
    xlo, ylo = lo
    xhi, yhi = hi
    x0c = np.clip(x0, xlo, xhi)
    x1c = np.clip(x0 + 1, xlo, xhi)
    y0c = np.clip(y0, ylo, yhi)
    y1c = np.clip(y0 + 1, ylo, yhi)
    if image.ndim == 3:
        ax = ax[..., None]
        ay = ay[..., None]
    top = image[y0c, x0c] * (1 - ax) + image[y0c, x1c] * ax
    bottom = image[y1c, x0c] * (1 - ax) + image[y1c, x1c] * ax
    return (top * (1 - ay) + bottom * ay).astype(np.float32)


def light_field(image: np.ndarray, camera: Camera) -> LightField:
    """The 4D view ``lf[l, k, v, u]`` of a pre-processed holoscopic image.

    Parameters
    ----------
    image : (H, W[, C]) float32 array
        The pre-processed image (crop and rotation already applied, see
        :func:`holo2d.preprocess.preprocess`).
    camera : Camera

    Returns
    -------
    LightField
        A zero-copy view where :meth:`Camera.is_aligned`, else a bilinear
        resampling of each micro-image at unit spacing around its centre,
        made when ``data`` is first read (or a band at a time,
        :meth:`LightField.data_bands`).

    Examples
    --------
    >>> from holo2d.camera import Camera
    >>> img = np.arange(36, dtype=np.float32).reshape(6, 6)
    >>> lf = light_field(img, Camera(pitch_x=3))
    >>> lf.data.shape, float(lf.data[1, 0, 0, 0])
    ((2, 2, 3, 3), 18.0)
    """
    image = np.asarray(image)
    if image.dtype != np.float32:
        image = image.astype(np.float32)
    h, w = image.shape[:2]
    k0, l0, K, L = camera.complete_range((h, w))
    centres = camera.centres((h, w))
    bounds = cell_bounds(centres, camera, (h, w))
    ny, nx = camera.samples
    lf = LightField(data=None, centres=centres, camera=camera, shape=(h, w), image=image,
                    bounds=bounds)
    if camera.is_aligned():
        x0 = int(round(centres[0, 0, 0] - nx / 2))
        y0 = int(round(centres[0, 0, 1] - ny / 2))
        block = image[y0:y0 + L * ny, x0:x0 + K * nx]
        data = block.reshape((L, ny, K, nx) + image.shape[2:]).swapaxes(1, 2)
        return dataclasses.replace(lf, data=data)
    return lf   # resampled when first read (:attr:`LightField.data`, :meth:`LightField.data_bands`)
