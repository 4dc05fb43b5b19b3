"""A second, independent raw renderer: thin-lens micro-lenses, one ray per sub-sample (SPEC §3-§4).

:mod:`holo2d.synth.render` evaluates SPEC §3's mapping ``X = c_k +/- (s -
c_k) mu / M`` per sub-sample and models defocus as a Gaussian blur of each
layer's texture.  This module traces rays instead, so that the quality tests
of the extraction methods do not rest on the model the methods were designed
with alone:

* every sensor pixel is integrated by ``rays`` rays (stratified, jittered
  positions in the pixel), each through a random point ``u`` of its
  micro-lens's disc (radius ``lens_radius * pitch_x / 2``);
* the micro-lens is a thin lens focused at the patch size ``focus``: the
  sensor point ``s`` has its conjugate ``P = c_k + q (s - c_k) mu / M_f``
  (``q = +1`` upright, ``-1`` inverted, ``c_k`` the lens centre), and the ray
  ``u -> P`` meets the plane of patch size ``M`` at ``u + (P - u) M_f / M``
  (the depth of that plane is proportional to ``1 / M``).  Through the lens
  centre this is SPEC §3's mapping; off it, a layer away from the focus is
  blurred by the lens's own disc, and a layer is partly seen past an
  occluding edge (per-ray occlusion), which a texture blur cannot give;
* each ray takes the colour of the first layer (front first) whose
  coverage holds its point; continuous-depth layers are met by fixed-point
  iteration on ``M = M(p(M))``;
* the pixel's micro-image is the nearest lens centre (the Voronoi cell of
  the lattice: squares or hexagons), found by inverting the lattice of
  :meth:`holo2d.camera.Camera.centre` and testing the 3 x 3 candidates;
* natural vignetting ``cos^4`` of the ray's angle (the sensor
  ``lens_distance * pitch_x`` behind the lens), optional extra radial
  fall-off, and a circular or square field stop per micro-image.

The image is the *pre-processed* raw (SPEC §2: no crop, no 180° turn), so
``holo2d.api.prepare(raw, camera)`` gives its 4D view.  Texture lookups are
bilinear with texel centres at ``+0.5`` and clamped at the border (the
convention of :class:`holo2d.synth.layers.Layer`), after a Gaussian
anti-alias filter sized to the spacing of the rays in the X plane.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.synth.layers import Scene

__all__ = ["trace_raw", "trace_ground_truth", "complete_extent"]

APERTURES = ("none", "circle", "square")
#: rays per chunk (bounds the memory: about 60 bytes a ray per channel)
_CHUNK = 1 << 19


def _check_camera(camera: Camera) -> None:
    if any(camera.crop) or camera.rotate180:
        raise InputError("trace_raw renders the pre-processed raw: give a camera without crop "
                         "and rotate180 (apply them to the output if needed)")


def _lattice(camera: Camera):
    """The lattice of lens centres: ``centre(k, l) = o + A (k, l) (+ hex shift)``."""
    t = math.radians(camera.rotation)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return rot, np.array([camera.offset_x, camera.offset_y])


def _nearest_centre(camera: Camera, sx: np.ndarray, sy: np.ndarray):
    """Centre of the nearest micro-lens (Voronoi cell) of sensor points ``(sx, sy)``."""
    rot, off = _lattice(camera)
    # grid coordinates: rotate back, divide by the pitches
    dx, dy = sx - off[0], sy - off[1]
    gx = rot[0, 0] * dx + rot[1, 0] * dy
    gy = rot[0, 1] * dx + rot[1, 1] * dy
    l0 = np.round(gy / camera.pitch_y)
    best_d = np.full(sx.shape, np.inf)
    cx = np.zeros_like(sx)
    cy = np.zeros_like(sy)
    for dl in (-1.0, 0.0, 1.0):
        l_ = l0 + dl
        shift = np.where(np.mod(l_, 2) == 1, 0.5, 0.0) if camera.grid == "hex" else 0.0
        k0 = np.round(gx / camera.pitch_x - shift)
        for dk in (-1.0, 0.0, 1.0):
            ux = (k0 + dk + shift) * camera.pitch_x
            uy = l_ * camera.pitch_y
            d = (gx - ux) ** 2 + (gy - uy) ** 2
            sel = d < best_d
            best_d = np.where(sel, d, best_d)
            px = off[0] + rot[0, 0] * ux + rot[0, 1] * uy
            py = off[1] + rot[1, 0] * ux + rot[1, 1] * uy
            cx = np.where(sel, px, cx)
            cy = np.where(sel, py, cy)
    return cx, cy


def _texel(layer, px, py):
    """Texel coordinates (row, column) of X points, texel centres at ``+0.5``."""
    ox, oy = layer.origin
    return (py - oy) / layer.scale - 0.5, (px - ox) / layer.scale - 0.5


def _lookup(a: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a 2D array at (row, column), clamped at the border."""
    return ndimage.map_coordinates(a, [r, c], order=1, mode="nearest", prefilter=False)


def _antialias(scene: Scene, camera: Camera, rays_per_axis: float):
    """Layer textures low-passed to the spacing of the rays in the X plane.

    Rays ``1 / rays_per_axis`` sensor px apart land ``mu / (M rays_per_axis)``
    X px apart; where that exceeds a texel, a Gaussian of ``0.45 sqrt(step^2
    - 1)`` texels keeps the finer content from aliasing (the smallest ``M`` of
    a continuous-depth layer, so its near end is a little softer).
    """
    mu = max(camera.mu)
    out = []
    for layer in scene.layers:
        step = mu / (layer.m_range[0] * rays_per_axis) / layer.scale
        sigma = 0.45 * math.sqrt(max(step * step - 1.0, 0.0))
        tex = layer.texture
        if sigma > 0.05:
            s = (sigma, sigma) + (0,) * (tex.ndim - 2)
            tex = ndimage.gaussian_filter(tex, s, mode="nearest")
        out.append(tex)
    return out


def _hit(scene, textures, ray_point, n, channels):
    """Colour of the first layer each ray meets; ``ray_point(M) -> (px, py)``."""
    col = np.zeros((n, channels), np.float64)
    todo = np.arange(n)
    for layer, tex in zip(scene.layers, textures):
        if todo.size == 0:
            break
        if layer.varying:
            m = np.full(todo.size, float(np.mean(layer.patch_size)))
            for _ in range(8):
                px, py = ray_point(m, todo)
                r, c = _texel(layer, px, py)
                m = _lookup(layer.patch_size, r, c)
            px, py = ray_point(m, todo)
        else:
            px, py = ray_point(np.full(todo.size, layer.patch_size), todo)
        r, c = _texel(layer, px, py)
        if layer.alpha is None:
            cover = np.ones(todo.size, bool)
        else:
            cover = _lookup(layer.alpha, r, c) >= 0.5
        idx, r, c = todo[cover], r[cover], c[cover]
        if tex.ndim == 2:
            col[idx, 0] = _lookup(tex, r, c)
        else:
            for ch in range(channels):
                col[idx, ch] = _lookup(tex[..., ch], r, c)
        todo = todo[~cover]
    return col


def _stratified(n_axis: int, n_pix: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Jittered stratified positions in the unit pixel, ``(n_pix, n_axis**2)`` each."""
    j = (np.arange(n_axis)[None, :] + rng.random((n_pix, n_axis))) / n_axis
    i = (np.arange(n_axis)[None, :] + rng.random((n_pix, n_axis))) / n_axis
    return (np.repeat(j, n_axis, axis=1), np.tile(i, (1, n_axis)))


def trace_raw(scene: Scene, camera: Camera, shape, *, rays: int = 9, lens_radius: float = 0.0,
              focus: float | None = None, aperture: str = "none", aperture_size: float = 0.95,
              lens_distance: float = 3.0, vignetting: float = 0.0, rng=0) -> np.ndarray:
    """Render the pre-processed raw of a layered scene by tracing rays (module docstring).

    Parameters
    ----------
    scene : Scene
    camera : Camera
        Square or hex grid, any pitch, rotation, offset, inverted; no crop or
        rotate180 (the output is the pre-processed image).
    shape : (H, W)
    rays : int
        Rays per pixel, rounded to a square number (stratified and jittered).
    lens_radius : float
        Radius of the micro-lens disc the rays pass through, in half pitches
        (0: a pinhole, every layer sharp).
    focus : float, optional
        The patch size the micro-lenses are focused at (default: the middle
        of the scene's M range).
    aperture : {'none', 'circle', 'square'}
        Field stop of each micro-image: none (the whole Voronoi cell), a disc
        of ``aperture_size`` times the cell's inscribed radius, or a square of
        ``aperture_size`` times the pitch.
    lens_distance : float
        Sensor-to-lens distance in pitches (natural vignetting ``cos^4``).
    vignetting : float
        Extra radial fall-off ``max(0, 1 - v rho^2)``, ``rho`` the radius over
        the cell's inscribed radius.
    rng : int or numpy.random.Generator
        Source of the jitter and the lens points (same seed, same image).

    Returns
    -------
    (H, W[, 3]) float32 array in [0, 1]
    """
    _check_camera(camera)
    h, w = (int(v) for v in tuple(shape)[:2])
    if h < 1 or w < 1:
        raise InputError(f"shape must be positive, got {shape!r}")
    if aperture not in APERTURES:
        raise InputError(f"aperture must be one of {', '.join(APERTURES)}, got {aperture!r}")
    for name, v in (("lens_radius", lens_radius), ("vignetting", vignetting)):
        if not (math.isfinite(float(v)) and float(v) >= 0):
            raise InputError(f"{name} must be >= 0, got {v!r}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    n_axis = max(1, int(round(math.sqrt(rays))))
    lo, hi = scene.m_range
    m_f = 0.5 * (lo + hi) if focus is None else float(focus)
    q = -1.0 if camera.inverted else 1.0
    mux, muy = camera.mu
    b = float(lens_distance) * camera.pitch_x
    r_lens = float(lens_radius) * camera.pitch_x / 2
    inscribed = (camera.pitch_x / 2, camera.pitch_y / math.sqrt(3)) if camera.grid == "hex" \
        else (camera.pitch_x / 2, camera.pitch_y / 2)
    textures = _antialias(scene, camera, n_axis)
    nc = scene.channels
    out = np.zeros((h * w, nc), np.float64)
    per = n_axis * n_axis
    rows_per_chunk = max(1, _CHUNK // (w * per))
    for r0 in range(0, h, rows_per_chunk):
        r1 = min(h, r0 + rows_per_chunk)
        n_pix = (r1 - r0) * w
        jx, jy = _stratified(n_axis, n_pix, gen)
        pix = np.arange(r0 * w, r1 * w)
        sx = (pix % w)[:, None] + jx
        sy = (pix // w)[:, None] + jy
        sx, sy = sx.ravel(), sy.ravel()
        cx, cy = _nearest_centre(camera, sx, sy)
        if r_lens > 0:
            rad = r_lens * np.sqrt(gen.random(sx.size))
            ang = 2 * np.pi * gen.random(sx.size)
            ux, uy = cx + rad * np.cos(ang), cy + rad * np.sin(ang)
        else:
            ux, uy = cx, cy
        # conjugate of s at the focus plane, then the ray u -> P
        pxf = cx + q * (sx - cx) * mux / m_f
        pyf = cy + q * (sy - cy) * muy / m_f

        def ray_point(m, idx):
            f = m_f / m
            return ux[idx] + (pxf[idx] - ux[idx]) * f, uy[idx] + (pyf[idx] - uy[idx]) * f

        col = _hit(scene, textures, ray_point, sx.size, nc)
        # weights: field stop, natural vignetting, extra fall-off
        ex, ey = sx - cx, sy - cy
        rho = np.hypot(ex / inscribed[0], ey / inscribed[1])
        wgt = (1.0 + ((sx - ux) ** 2 + (sy - uy) ** 2) / (b * b)) ** -2.0
        if vignetting > 0:
            wgt *= np.clip(1.0 - vignetting * rho ** 2, 0.0, None)
        if aperture == "circle":
            wgt *= rho <= aperture_size
        elif aperture == "square":
            wgt *= (np.abs(ex) <= aperture_size * camera.pitch_x / 2) & \
                   (np.abs(ey) <= aperture_size * camera.pitch_y / 2)
        val = (col * wgt[:, None]).reshape(n_pix, per, nc).mean(axis=1)
        out[r0 * w:r1 * w] = val
    img = np.clip(out.reshape(h, w, nc), 0.0, 1.0).astype(np.float32)
    return img[..., 0] if nc == 1 else img


def complete_extent(camera: Camera, shape) -> tuple[float, float, float, float]:
    """X extent ``(x0, y0, x1, y1)`` of the complete micro-images' pitch cells (SPEC §4)."""
    c = camera.centres(tuple(shape)[:2])
    return (float(c[..., 0].min() - camera.pitch_x / 2), float(c[..., 1].min() - camera.pitch_y / 2),
            float(c[..., 0].max() + camera.pitch_x / 2), float(c[..., 1].max() + camera.pitch_y / 2))


def trace_ground_truth(scene: Scene, camera: Camera, shape, out_height: int, samples: int = 4,
                       rng=0) -> np.ndarray:
    """The all-in-focus ground truth (SPEC §4, PoV 0): ``GT(X) = T_i(X)`` of the first layer covering X.

    Each output pixel of the extent of the complete micro-images
    (:func:`complete_extent`, divided into ``out_height x round(out_height
    w / h)`` cells) is the mean of ``samples^2`` jittered stratified points
    of its cell (box filter).
    """
    _check_camera(camera)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    x0, y0, x1, y1 = complete_extent(camera, shape)
    oh = int(out_height)
    ow = max(1, int(round(oh * (x1 - x0) / (y1 - y0))))
    sx_, sy_ = (x1 - x0) / ow, (y1 - y0) / oh
    nc = scene.channels
    out = np.zeros((oh * ow, nc))
    per = samples * samples
    rows = max(1, _CHUNK // (ow * per))
    for r0 in range(0, oh, rows):
        r1 = min(oh, r0 + rows)
        n_pix = (r1 - r0) * ow
        jx, jy = _stratified(samples, n_pix, gen)
        pix = np.arange(r0 * ow, r1 * ow)
        px = (x0 + ((pix % ow)[:, None] + jx) * sx_).ravel()
        py = (y0 + ((pix // ow)[:, None] + jy) * sy_).ravel()
        col = _hit(scene, [l.texture for l in scene.layers], lambda m, idx: (px[idx], py[idx]),
                   px.size, nc)
        out[r0 * ow:r1 * ow] = col.reshape(n_pix, per, nc).mean(axis=1)
    img = np.clip(out.reshape(oh, ow, nc), 0, 1).astype(np.float32)
    return img[..., 0] if nc == 1 else img
