"""The synthetic focused-plenoptic camera: raw rendering and ground truth (SPEC §3-§4).

Mapping (SPEC §3, thesis §4.2.2.3 and Eq. 20).  A sensor sample at continuous
position ``s`` (pre-processed image coordinates) belongs to the micro-image
``k`` whose cell holds it (nearest centre ``c_k`` of :meth:`Camera.centre`:
rounding in grid coordinates for square cells, the nearer of the two adjacent
rows for hexagonal cells).  It sees, for a layer of patch size ``M``, the
virtual-image point::

    X = c_k + (s - c_k) * mu / M      (upright)
    X = c_k - (s - c_k) * mu / M      (inverted)

per image axis with ``(mu_x, mu_y) = camera.mu``.  The front-most layer that
covers its ``X`` wins.  For a layer whose ``M`` varies over X the equation is
solved per sample by fixed-point iteration on ``M = M(X(M))`` (a contraction
for the slopes of physical surfaces).  So a scene point at ``X`` appears in
micro-image ``k`` at ``s = c_k + M (X - c_k) / mu`` (mirrored about ``c_k``
when inverted), and moves by exactly ``M`` samples between neighbours.

Ground truth (SPEC §4): ``GT(X) = T_i(X + pov * mu / M_i)`` of the first layer
``i`` covering ``X + pov * mu / M_i``, at the pixel centres of the
pre-processed image, restricted to the X-plane extent of the complete
micro-images (:attr:`holo2d.camera.LightField.extent`), and area-averaged
(exact box integration) to an output size.

PoV convention: ``pov`` is in samples of the *upright* micro-image.  For an
inverted camera the micro-images are first turned upright (rotated 180°
about ``c_k``), so the patch of PoV ``pov`` lies at the raw sensor position
``c_k - pov``; it sees ``X = c_k + pov * mu / M`` in both cases, which is what
the ground truth above shows.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage, signal, sparse

from holo2d.camera import Camera, lens_colour
from holo2d.errors import InputError
from holo2d.synth import _kernels
from holo2d.synth.layers import Layer, Scene, pack

__all__ = ["render_raw", "disc_kernel", "ground_truth", "patch_size_map", "depth_edge_mask",
           "preprocessed_shape", "extent", "area_average", "area_matrix",
           "BAYER_PATTERN"]

#: the colour filter array of :func:`render_raw` (``bayer=True``), from pixel (0, 0)
BAYER_PATTERN = "RGGB"


# --------------------------------------------------------------- geometry
def _shape2(shape) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in tuple(shape)[:2])
    except (TypeError, ValueError):
        raise InputError(f"shape must be (height, width), got {shape!r}") from None
    if h < 1 or w < 1:
        raise InputError(f"shape must be positive, got {h}x{w}")
    return h, w


def preprocessed_shape(camera: Camera, shape) -> tuple[int, int]:
    """``(H, W)`` of the raw image of ``shape`` after the camera's crop window."""
    h, w = _shape2(shape)
    up, down, left, right = camera.crop
    if up + down >= h or left + right >= w:
        raise InputError(f"crop window {camera.crop} is larger than the {w}x{h} raw image")
    return h - up - down, w - left - right


def extent(camera: Camera, shape) -> tuple[float, float, float, float]:
    """X-plane extent ``(x0, y0, x1, y1)`` of the complete micro-images.

    The same as ``light_field(preprocess(raw, camera), camera).extent``
    for a raw image of ``shape``: the union of the pitch cells of the complete
    micro-images.
    """
    c = camera.centres(preprocessed_shape(camera, shape))
    return (float(c[..., 0].min() - camera.pitch_x / 2), float(c[..., 1].min() - camera.pitch_y / 2),
            float(c[..., 0].max() + camera.pitch_x / 2), float(c[..., 1].max() + camera.pitch_y / 2))


def _cam_array(camera: Camera) -> np.ndarray:
    t = math.radians(camera.rotation)
    hexa = camera.grid == "hex"
    mux, muy = camera.mu
    return np.array([camera.offset_x, camera.offset_y, camera.pitch_x, camera.pitch_y,
                     math.cos(t), math.sin(t), 1.0 if hexa else 0.0,
                     (camera.pitch_x * math.sqrt(3) / 2) / camera.pitch_y if hexa else 1.0,
                     mux, muy, -1.0 if camera.inverted else 1.0], np.float64)


def _half_axes(camera: Camera) -> tuple[float, float]:
    """Semi-axes of the micro-image's inscribed ellipse (radius 1 of ``aperture``)."""
    if camera.grid == "hex":
        return camera.pitch_x / 2, camera.pitch_y / math.sqrt(3)
    return camera.pitch_x / 2, camera.pitch_y / 2


def _pov(pov) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in pov)
    except (TypeError, ValueError):
        raise InputError(f"pov must be (x, y) in micro-image samples, got {pov!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"pov must be finite, got {pov!r}")
    return x, y


# --------------------------------------------------------------- texture filtering
def _gauss(img: np.ndarray, sx: float, sy: float) -> np.ndarray:
    if sx < 0.05 and sy < 0.05:
        return img
    sigma = (sy, sx) + (0,) * (img.ndim - 2)
    return ndimage.gaussian_filter(img, sigma, mode="nearest").astype(np.float32)


def disc_kernel(dx: float, dy: float | None = None, oversample: int = 8) -> np.ndarray:
    """A normalised pillbox (uniform disc) of diameters ``(dx, dy)`` pixels.

    The thin-lens defocus of a micro-lens (SPEC §2 ``lens_types``): every
    pixel weighs the area of the disc it covers (``oversample`` sub-samples
    per axis), so a disc narrower than a pixel is (nearly) the identity.

    Examples
    --------
    >>> k = disc_kernel(3.0)
    >>> k.shape, round(float(k.sum()), 6), bool(k[2, 2] > k[0, 0])
    ((5, 5), 1.0, True)
    """
    dy = dx if dy is None else dy
    rx, ry = max(float(dx), 0.0) / 2, max(float(dy), 0.0) / 2
    if rx < 1e-3 or ry < 1e-3:
        return np.ones((1, 1), np.float64)
    nx, ny = int(math.ceil(rx - 0.5)), int(math.ceil(ry - 0.5))
    o = int(oversample)
    sub = (np.arange(o) + 0.5) / o - 0.5
    xs = (np.arange(-nx, nx + 1)[:, None] + sub[None, :]).ravel()
    ys = (np.arange(-ny, ny + 1)[:, None] + sub[None, :]).ravel()
    inside = ((xs[None, :] / rx) ** 2 + (ys[:, None] / ry) ** 2) <= 1.0
    k = inside.reshape(2 * ny + 1, o, 2 * nx + 1, o).sum(axis=(1, 3)).astype(np.float64)
    if k.sum() == 0:  # pragma: no cover - a disc always covers its own centre
        return np.ones((1, 1), np.float64)
    return k / k.sum()


def _disc(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """``img`` convolved with :func:`disc_kernel` (border samples repeated)."""
    k = disc_kernel(dx, dy)
    if k.size == 1:
        return img
    py, px = k.shape[0] // 2, k.shape[1] // 2
    pad = ((py, py), (px, px)) + ((0, 0),) * (img.ndim - 2)
    big = np.pad(img, pad, mode="edge").astype(np.float64)
    kk = k if img.ndim == 2 else k[..., None]
    out = signal.fftconvolve(big, kk, mode="valid", axes=(0, 1))
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def _blur_layer(layer: Layer, sigma_of_m, disc_of_m=None, step: float | None = None) -> Layer:
    """The layer with its texture blurred by ``sigma_of_m(M) -> (sx, sy)`` X pixels
    (Gaussian) and then by a disc of diameters ``disc_of_m(M) -> (dx, dy)`` X pixels.

    A layer of varying ``M`` gets a spatially varying blur: the texture is
    blurred at a few levels of ``M`` (6, or one per ``step`` of M) and blended
    per texel by its own ``M``.
    """
    sc = layer.scale

    def blurred(m):
        tex = _gauss(layer.texture, *(v / sc for v in sigma_of_m(m)))
        if disc_of_m is not None:
            tex = _disc(tex, *(v / sc for v in disc_of_m(m)))
        return tex

    if not layer.varying:
        tex = blurred(layer.patch_size)
    else:
        lo, hi = layer.m_range
        n = 6 if step is None else max(6, int(math.ceil((hi - lo) / step)) + 1)
        n = 1 if hi - lo < 1e-3 else n
        levels = np.linspace(lo, hi, n)
        stack = [blurred(m) for m in levels]
        if n == 1:
            tex = stack[0]
        else:
            pos = (layer.patch_size - lo) / (hi - lo) * (n - 1)
            i0 = np.clip(np.floor(pos).astype(int), 0, n - 2)
            f = (pos - i0).astype(np.float32)
            if layer.texture.ndim == 3:
                f = f[..., None]
            tex = np.zeros_like(layer.texture)
            for j in range(n - 1):
                sel = i0 == j
                if not sel.any():
                    continue
                tex[sel] = (stack[j][sel] * (1 - f[sel]) + stack[j + 1][sel] * f[sel])
    if tex is layer.texture:
        return layer
    return Layer(tex, layer.patch_size, layer.alpha, layer.origin, layer.scale, layer.name)


def _prepare(scene: Scene, camera: Camera, supersample: int, defocus: float, focus, prefilter: bool,
             lens_focus: float | None = None):
    """The scene's layers blurred for one render: anti-aliasing, the Gaussian
    ``defocus`` about ``focus``, and, for a lens type focused at ``lens_focus``,
    the thin-lens disc of ``|M - lens_focus|`` sensor samples (SPEC §2)."""
    mux, muy = camera.mu
    if focus is None:
        lo, hi = scene.m_range
        focus = 0.5 * (lo + hi)

    def sigma_of_m(m):
        out = []
        for mu in (mux, muy):
            step = mu / (m * supersample)  # X pixels between sub-samples
            aa = 0.4 * math.sqrt(max(step * step - 1.0, 0.0)) if prefilter else 0.0
            df = defocus * abs(m - focus) * mu / m  # sensor sigma -> X pixels
            out.append(math.hypot(aa, df))
        return tuple(out)

    disc_of_m = None
    if lens_focus is not None:
        def disc_of_m(m):  # sensor diameter |M - M_t| -> X pixels
            return tuple(abs(m - lens_focus) * mu / m for mu in (mux, muy))

    layers = [_blur_layer(l, sigma_of_m, disc_of_m, step=None if lens_focus is None else 0.5)
              for l in scene.layers]
    return layers, float(focus)


# --------------------------------------------------------------- raw rendering
def render_raw(scene: Scene, camera: Camera, shape, supersample: int = 4, *,
               vignetting: float = 0.0, aperture: float = 0.0, defocus: float = 0.0,
               focus: float | None = None, noise: float = 0.0, poisson: float | None = None,
               bayer: bool = False, rng=None, prefilter: bool = True) -> np.ndarray:
    """Render the raw holoscopic image of a layered scene (SPEC §3-§4).

    Every sensor pixel is the mean of ``supersample x supersample`` samples
    on a regular sub-grid of its area; each sample takes the colour of the
    front-most layer covering the X point it sees (module docstring, SPEC §3:
    ``X = c_k +/- (s - c_k) mu / M``).  The camera's crop window and 180°
    rotation are honoured: the returned image is the *raw* sensor image, and
    ``preprocess(raw, camera)`` gives the image whose pixel coordinates are
    the X plane.

    Parameters
    ----------
    scene : Scene
    camera : Camera
        Square or hex grid, any pitch (fractional, ``pitch_x != pitch_y`` for
        elliptical micro-images), rotation, offset, inverted, crop,
        rotate180.  Cells that are cut by the image border are rendered as
        they are (incomplete border micro-images).
    shape : (H, W)
        Size of the raw image.
    supersample : int
        Sub-samples per pixel and axis (box filter, no aliasing).
    vignetting : float
        Micro-lens vignetting: a sample is weighted ``max(0, 1 - v rho^2)``
        with ``rho`` its radius normalised to the cell's inscribed ellipse
        (semi-axes ``pitch_x/2, pitch_y/2``; ``pitch_x/2, pitch_y/sqrt(3)`` on
        hex grids).
    aperture : float
        Circular (elliptical) micro-images: samples at ``rho > aperture`` are
        black; 0 = the whole cell is lit.
    defocus : float
        Micro-lens defocus: a layer of patch size ``M`` is blurred by a
        Gaussian of ``defocus * |M - focus|`` sensor samples (sigma).
    focus : float, optional
        The in-focus patch size of ``defocus``; default the middle of the
        scene's M range.
    noise : float
        Standard deviation of additive Gaussian sensor noise (read noise).
    poisson : float, optional
        Photon count at value 1.0: shot noise ``Poisson(v * poisson) / poisson``
        (applied before the Gaussian noise).
    bayer : bool
        Return an RGGB mosaic (``BAYER_PATTERN``, from pixel (0, 0)) of an RGB
        scene as a 2D image; noise is added to the mosaic.
    rng : numpy.random.Generator or int, optional
        Source of the noise (a seed or a Generator); same seed, same image.
    prefilter : bool
        Low-pass the textures just enough that ``supersample`` samples per
        pixel do not alias (where a sub-sample step exceeds one X pixel).

    Returns
    -------
    raw : (H, W[, 3]) float32 array
        Values in [0, 1]; 2D for gray scenes and Bayer mosaics.

    Notes
    -----
    Super-sampling integrates the pixel's area; the texture blur for
    ``defocus`` and ``prefilter`` is applied in the X plane (sensor sigma times
    ``mu / M``), per level of ``M`` for continuous-depth layers.

    A camera with ``lens_types`` (SPEC §2, multi-focus) renders every
    micro-image through its type's thin lens: a layer of patch size ``M`` seen
    through a type focused at ``M_t`` is blurred by a disc (pillbox) of
    diameter ``|M - M_t|`` sensor samples, i.e. ``|M - M_t| mu / M`` X
    pixels, applied to the texture in X coordinates (per level of ``M``, in
    steps of half a sample, for continuous-depth layers).  One render per type
    shades only the sub-samples of that type's cells; the renders add.  The
    ground truth stays all in focus.

    Examples
    --------
    >>> from holo2d.synth import SCENES
    >>> cam = Camera(pitch_x=36)
    >>> scene = SCENES["plane"]((144, 144), 36.0)
    >>> render_raw(scene, cam, (144, 144), supersample=2).shape
    (144, 144, 3)
    """
    h, w = _shape2(shape)
    preprocessed_shape(camera, (h, w))
    ss = int(supersample)
    if ss != supersample or ss < 1 or ss > 16:
        raise InputError(f"supersample must be an integer in 1..16, got {supersample!r}")
    for name, v in (("vignetting", vignetting), ("aperture", aperture), ("defocus", defocus), ("noise", noise)):
        if not math.isfinite(float(v)) or float(v) < 0:
            raise InputError(f"{name} must be >= 0, got {v!r}")
    if poisson is not None and not (math.isfinite(float(poisson)) and float(poisson) > 0):
        raise InputError(f"poisson must be a positive photon count, got {poisson!r}")
    if bayer and scene.channels != 3:
        raise InputError("a Bayer mosaic needs an RGB scene (drop --gray)")
    up, down, left, right = camera.crop
    x0, y0 = (-right, -down) if camera.rotate180 else (-left, -up)
    ax, ay = _half_axes(camera)
    cam = _cam_array(camera)
    types = camera.lens_types
    # one render per lens type, each shading only its own sub-lattice's cells
    passes = [(None, -1)] if not types else [
        (t.focus_patch, int(lens_colour(*t.offset, camera.grid, len(types))) if len(types) > 1 else -1)
        for t in types]
    out = None
    for lens_focus, colour in passes:
        layers, _ = _prepare(scene, camera, ss, float(defocus), focus, prefilter, lens_focus)
        lf, li, tex, abuf, cbuf, mbuf, nc = pack(layers)
        part = np.empty((h, w, nc), np.float32)
        _kernels.render_kernel(part, float(x0), float(y0), ss, cam, lf, li, tex, abuf, cbuf, mbuf,
                               float(vignetting), float(aperture), ax, ay, colour, max(len(types), 1))
        out = part if out is None else out + part
    if camera.rotate180:
        out = np.ascontiguousarray(out[::-1, ::-1])
    if bayer:
        mosaic = np.empty((h, w), np.float32)
        mosaic[0::2, 0::2] = out[0::2, 0::2, 0]
        mosaic[0::2, 1::2] = out[0::2, 1::2, 1]
        mosaic[1::2, 0::2] = out[1::2, 0::2, 1]
        mosaic[1::2, 1::2] = out[1::2, 1::2, 2]
        out = mosaic
    elif nc == 1:
        out = out[..., 0]
    if noise > 0 or poisson is not None:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        step = max(1, (1 << 22) // max(1, out[0].size))
        for r0 in range(0, h, step):
            chunk = out[r0:r0 + step]
            if poisson is not None:
                chunk[...] = gen.poisson(np.clip(chunk, 0, None).astype(np.float64) * poisson) / poisson
            if noise > 0:
                chunk += gen.standard_normal(chunk.shape, dtype=np.float32) * np.float32(noise)
    np.clip(out, 0.0, 1.0, out=out)
    return out


# --------------------------------------------------------------- ground truth
def _composite_box(scene: Scene, camera: Camera, box, pov, maps=True):
    """GT values, M and layer index at the pixel centres of ``box = (ix0, iy0, w, h)``
    (M and layer are ``None`` unless ``maps``)."""
    ix0, iy0, bw, bh = box
    lf, li, tex, abuf, cbuf, mbuf, nc = pack(scene.layers)
    vals = np.empty((bh, bw, nc), np.float32)
    n = (bh, bw) if maps else (1, 1)
    mvals = np.empty(n, np.float64)
    layer = np.empty(n, np.int64)
    mux, muy = camera.mu
    _kernels.composite_grid(vals, mvals, layer, float(ix0), float(iy0), pov[0], pov[1], mux, muy,
                            lf, li, tex, abuf, cbuf, mbuf)
    return (vals, mvals, layer) if maps else (vals, None, None)


def _points(scene: Scene, camera: Camera, xs, ys, pov):
    lf, li, tex, abuf, cbuf, mbuf, nc = pack(scene.layers)
    mux, muy = camera.mu
    xs = np.ascontiguousarray(xs, np.float64).ravel()
    ys = np.ascontiguousarray(ys, np.float64).ravel()
    return _kernels.composite_points(xs, ys, pov[0], pov[1], mux, muy, lf, li, tex, abuf, cbuf, mbuf, nc)


def _boxes(ext):
    """Covering pixel box of the extent, and the slice of pixels centred inside it."""
    x0, y0, x1, y1 = ext
    ix0, iy0 = math.floor(x0 + 1e-9), math.floor(y0 + 1e-9)
    ix1, iy1 = math.ceil(x1 - 1e-9), math.ceil(y1 - 1e-9)
    cx0, cy0 = math.ceil(x0 - 0.5 - 1e-9), math.ceil(y0 - 0.5 - 1e-9)
    cx1, cy1 = math.ceil(x1 - 0.5 - 1e-9), math.ceil(y1 - 0.5 - 1e-9)
    inner = (slice(cy0 - iy0, cy1 - iy0), slice(cx0 - ix0, cx1 - ix0))
    return (ix0, iy0, ix1 - ix0, iy1 - iy0), inner


def _out_size(ext, out_height) -> tuple[int, int]:
    x0, y0, x1, y1 = ext
    oh = int(out_height)
    if oh != out_height or oh < 1:
        raise InputError(f"output height must be a positive integer, got {out_height!r}")
    return oh, max(1, int(round(oh * (x1 - x0) / (y1 - y0))))


def area_matrix(n_out: int, lo: float, hi: float, p0: int, n_in: int):
    """Sparse ``(n_out, n_in)`` box-integration weights: output j covers
    ``[lo + j s, lo + (j + 1) s)``, input pixel i covers ``[p0 + i, p0 + i + 1)``."""
    step = (hi - lo) / n_out
    e = lo - p0 + np.arange(n_out + 1) * step
    i_lo = np.floor(e[:-1]).astype(np.int64)
    span = int(np.ceil(step)) + 2
    cols = i_lo[:, None] + np.arange(span)[None, :]
    wts = np.minimum(e[1:, None], cols + 1) - np.maximum(e[:-1, None], cols)
    wts = np.clip(wts, 0, None) / step
    rows = np.broadcast_to(np.arange(n_out)[:, None], cols.shape)
    keep = (wts > 1e-12) & (cols >= 0) & (cols < n_in)
    return sparse.csr_matrix((wts[keep].astype(np.float32), (rows[keep], cols[keep])), shape=(n_out, n_in))


def area_average(image: np.ndarray, origin, ext, out_shape) -> np.ndarray:
    """Exact area average of a pixel image over the rectangle ``ext``.

    Parameters
    ----------
    image : (h, w[, C]) array
        Pixel ``(i, j)`` covers ``[ox + j, ox + j + 1) x [oy + i, oy + i + 1)``.
    origin : (ox, oy) ints
    ext : (x0, y0, x1, y1)
        The rectangle to integrate; it must lie inside the image.
    out_shape : (h', w')
        Output pixel ``(i, j)`` is the mean of the image over its cell of the
        rectangle divided into ``h' x w'`` cells.
    """
    img = np.asarray(image, np.float32)
    h, w = img.shape[:2]
    oh, ow = out_shape
    ay = area_matrix(oh, ext[1], ext[3], origin[1], h)
    ax = area_matrix(ow, ext[0], ext[2], origin[0], w)
    rest = img.shape[2:]
    t = ay @ img.reshape(h, -1)                             # (oh, w * C)
    t = t.reshape((oh, w) + rest).swapaxes(0, 1).reshape(w, -1)
    t = (ax @ t).reshape((ow, oh) + rest).swapaxes(0, 1)
    return np.ascontiguousarray(t, dtype=np.float32)


def ground_truth(scene: Scene, camera: Camera, shape, pov=(0, 0), out_height: int | None = None) -> np.ndarray:
    """The all-in-focus ground-truth 2D image of a synthetic scene (SPEC §4).

    ``GT(X) = T_i(X + pov * mu / M_i)`` of the first layer ``i`` that covers
    ``X + pov * mu / M_i`` (``M_i`` solved at that point for a
    continuous-depth layer), sampled at the pixel centres of the
    pre-processed image inside the extent of the complete micro-images.

    Parameters
    ----------
    scene : Scene
    camera : Camera
    shape : (H, W)
        Size of the *raw* image (the camera's crop is subtracted).
    pov : (x, y)
        Point of view in (upright) micro-image samples (SPEC §3).
    out_height : int, optional
        Area-average (exact box integration over the extent) to
        ``h' x w'`` with ``w' = round(h' * extent_w / extent_h)`` (thesis
        §4.2.4, Eq. 22).  ``None``: the X-resolution image, i.e. the pixels
        whose centres lie inside the extent.

    Returns
    -------
    gt : (h, w[, 3]) float32 array

    Examples
    --------
    >>> from holo2d.synth import SCENES
    >>> scene = SCENES["plane"]((144, 144), 36.0)
    >>> ground_truth(scene, Camera(pitch_x=36), (144, 144)).shape
    (144, 144, 3)
    >>> ground_truth(scene, Camera(pitch_x=36), (144, 144), out_height=40).shape
    (40, 40, 3)
    """
    pov = _pov(pov)
    ext = extent(camera, shape)
    box, inner = _boxes(ext)
    vals, _, _ = _composite_box(scene, camera, box, pov, maps=False)
    if out_height is None:
        out = vals[inner]
    else:
        out = area_average(vals, box[:2], ext, _out_size(ext, out_height))
    out = np.clip(out, 0.0, 1.0)
    return out[..., 0] if scene.channels == 1 else out


def patch_size_map(scene: Scene, camera: Camera, shape, pov=(0, 0), per: str = "pixel",
                   out_height: int | None = None) -> np.ndarray:
    """The ground-truth patch-size map (SPEC §4): ``M`` of the layer the GT shows.

    Parameters
    ----------
    scene, camera, shape, pov
        As for :func:`ground_truth`.
    per : {'pixel', 'micro_image'}
        ``'pixel'``: per X-plane pixel, on the grid of :func:`ground_truth`
        (``out_height`` given: the value at each output pixel's centre).
        ``'micro_image'``: an ``(L, K)`` array matching
        ``light_field(...).centres``: the ``M`` seen at each complete
        micro-image's centre ``+ pov``, i.e. the GT patch size at
        ``X = c_k`` (the point an extraction at that PoV puts at ``c_k``).

    Returns
    -------
    (h, w) or (L, K) float64 array
        NaN where no layer covers X.
    """
    pov = _pov(pov)
    if per == "micro_image":
        c = camera.centres(preprocessed_shape(camera, shape))
        m, _ = _points(scene, camera, c[..., 0], c[..., 1], pov)
        return m.reshape(c.shape[:2])
    if per != "pixel":
        raise InputError(f"per must be 'pixel' or 'micro_image', got {per!r}")
    ext = extent(camera, shape)
    if out_height is None:
        box, inner = _boxes(ext)
        ys = box[1] + np.arange(box[3]) + 0.5
        xs = box[0] + np.arange(box[2]) + 0.5
        ys, xs = ys[inner[0]], xs[inner[1]]
    else:
        oh, ow = _out_size(ext, out_height)
        xs = ext[0] + (np.arange(ow) + 0.5) * (ext[2] - ext[0]) / ow
        ys = ext[1] + (np.arange(oh) + 0.5) * (ext[3] - ext[1]) / oh
    gx, gy = np.meshgrid(xs, ys)
    m, _ = _points(scene, camera, gx, gy, pov)
    return m.reshape(gx.shape)


def depth_edge_mask(scene: Scene, camera: Camera, shape, pov=(0, 0), width: float = 2.0,
                    out_height: int | None = None, tol: float = 0.5) -> np.ndarray:
    """Pixels within ``width`` X pixels of a depth edge, for masked evaluation.

    A depth edge lies between 4-neighbouring pixels of the ground truth that
    show different layers or patch sizes differing by more than ``tol``
    samples (a continuous-depth layer has no edge inside it).

    Parameters
    ----------
    scene, camera, shape, pov
        As for :func:`ground_truth`.
    width : float
        Radius (X pixels) of the disc the edges are dilated with.
    out_height : int, optional
        On the output grid of :func:`ground_truth`: an output pixel is marked
        when its area touches a marked X pixel.
    tol : float

    Returns
    -------
    mask : (h, w) bool array
    """
    pov = _pov(pov)
    ext = extent(camera, shape)
    box, inner = _boxes(ext)
    pad = int(math.ceil(width)) + 1
    big = (box[0] - pad, box[1] - pad, box[2] + 2 * pad, box[3] + 2 * pad)
    _, m, layer = _composite_box(scene, camera, big, pov)
    m = np.nan_to_num(m, nan=-1.0)
    edge = np.zeros(m.shape, bool)
    for axis in (0, 1):
        diff = (np.diff(layer, axis=axis) != 0) | (np.abs(np.diff(m, axis=axis)) > tol)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        edge[tuple(lo)] |= diff
        edge[tuple(hi)] |= diff
    r = max(float(width), 0.0)
    if r > 0:
        n = int(math.floor(r))
        yy, xx = np.mgrid[-n:n + 1, -n:n + 1]
        edge = ndimage.binary_dilation(edge, structure=(xx * xx + yy * yy) <= r * r + 1e-9)
    edge = edge[pad:-pad, pad:-pad]
    if out_height is None:
        return edge[inner]
    return area_average(edge.astype(np.float32), box[:2], ext, _out_size(ext, out_height)) > 1e-6
