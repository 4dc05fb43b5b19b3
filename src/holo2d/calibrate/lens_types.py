"""Lens types from the raw alone: is a hexagonal raw multi-focus, and which sub-lattice is which type.

A multi-focus camera (SPEC §2 ``lens_types``; Raytrix) interleaves three
types of micro-lens on the three sub-lattices of the hexagonal grid
(:func:`holo2d.camera.lens_colour`): no two neighbours alike.  A type focused
at patch size ``M_t`` blurs a point at ``M`` by a disc of about ``|M - M_t|``
px, so at any depth the three sub-lattices differ in sharpness, in an order
that changes with the depth.  A one-type raw shows no such difference: its
neighbours see nearly the same content, equally sharp.

Method (:func:`detect_lens_types`):

1. **Sharpness.**  Per complete micro-image, the log of the mean energy of
   the band between Gaussian scales 1 and 2 px (a difference of Gaussians)
   inside the central disc of radius 0.3 pitch (away from the lens
   boundaries and the dark gaps).  Against the mean of its six neighbours
   (which belong to the two other sub-lattices, three each) this residual
   cancels the content and the vignetting; what is left is the type's
   defocus, and noise.
2. **Multi-focus or not.**  The residuals, in tiles of 6 x 6 micro-images
   (a region of about one depth), are split by sub-lattice: the variance
   between the three sub-lattice means against the variance within them is
   an F ratio, pooled over the tiles.  A one-type raw gives about 1 (its
   residuals do not depend on the sub-lattice); a multi-focus raw gives
   several times more.  ``confidence = 1 - 1 / F``; the raw is multi-focus
   where ``F >= F_MIN`` and the sub-lattice explains at least ``ETA_MIN`` of
   the residuals' variance.
3. **Focus per type.**  Only then the patch size ``M`` of every micro-image
   is estimated (:func:`holo2d.patches.patch_sizes`, the thesis's chain) and
   the three focus patches ``M_t`` are fitted to the residuals by the model
   ``r_i = 1.5 a (h_c(i) - mean_t h_t)`` with ``h_t = band_loss(|M_i - M_t|)``
   (:func:`band_loss`: the band's loss under the thin-lens disc of SPEC §2)
   and a free scale ``a`` (noise and texture compress the residuals), by
   exhaustive search on a 0.25 px grid over 0.1-0.5 pitch (:func:`_fit_focus`).
   The order of the focus patches needs depth variation in the scene: at a
   single depth only the sharpest sub-lattice is known (the two blurred types
   could lie on either side), and a focus outside the depths the scene shows
   is an extrapolation (the diagnostics' ``depths`` give that range).

Cost: one difference of Gaussians on the micro-images' central discs and
a few array operations; the patch sizes only on multi-focus raws, on at most
64 x 64 micro-images (the central ones).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from holo2d.camera import Camera, LensType, lens_colour, light_field

__all__ = ["LensTypeDetection", "detect_lens_types", "F_MIN", "ETA_MIN"]

#: pooled F ratio (between / within sub-lattices) from which a raw is multi-focus
F_MIN = 2.5
#: fraction of the sharpness residuals' variance the sub-lattice must explain
ETA_MIN = 0.1
#: tiles of TILE x TILE micro-images: regions of about one depth
TILE = 6
#: at most this many micro-images per side are used (the central ones)
MAX_SIDE = 64
#: the blur (px) at which the sharpness band is half gone (model of step 3)
B0 = 2.0


@dataclass(frozen=True)
class LensTypeDetection:
    """The result of :func:`detect_lens_types`.

    Attributes
    ----------
    lens_types : tuple of LensType
        One per sub-lattice, in order of focus (nearest depth, largest
        ``focus_patch``, first); ``()`` for a one-type raw.
    confidence : float
        ``1 - 1 / F`` in [0, 1]: how clearly the sub-lattices differ in
        sharpness (about 0 for a one-type raw).
    info : dict
        JSON-able diagnostics: ``F``, ``eta2``, ``tiles``, ``depths`` (the
        range of tile patch sizes the focus fit saw), ``reason``.
    """

    lens_types: tuple = ()
    confidence: float = 0.0
    info: dict = field(default_factory=dict)


def _window(camera: Camera, shape):
    """``(k0, l0, K, L)`` of the complete micro-images, cut to the central MAX_SIDE per side
    (``l0`` kept even: the hexagonal rows keep their parity)."""
    k0, l0, K, L = camera.complete_range(shape)
    if K > MAX_SIDE:
        k0, K = k0 + (K - MAX_SIDE) // 2, MAX_SIDE
    if L > MAX_SIDE:
        d = (L - MAX_SIDE) // 2
        d -= d % 2
        l0, L = l0 + d, MAX_SIDE
    return k0, l0, K, L


def sharpness(image: np.ndarray, camera: Camera, ks: np.ndarray, ls: np.ndarray) -> np.ndarray:
    """Log band energy (Gaussian scales 1-2 px) in the central disc (radius 0.3 pitch) of
    micro-images ``(ks, ls)`` (broadcast (L, K) index arrays) of the pre-processed image
    (gray, or the mean of its first three channels; any scale)."""
    cx, cy = camera.centre(ks, ls)
    r = 0.3 * min(camera.pitch_x, camera.pitch_y / (math.sqrt(3) / 2) if camera.grid == "hex"
                  else camera.pitch_y)
    m = int(math.ceil(r)) + 6                        # margin for the Gaussians (3 sigma of 2 px)
    h, w = image.shape[:2]
    x0 = np.clip(np.floor(cx).astype(int) - m, 0, w - 2 * m - 1)
    y0 = np.clip(np.floor(cy).astype(int) - m, 0, h - 2 * m - 1)
    n = 2 * m + 1
    ii = np.arange(n)
    # only the boxes are read (and made gray): cheaper than the whole raw
    stack = image[(y0[..., None] + ii)[..., :, None], (x0[..., None] + ii)[..., None, :]]
    if stack.ndim == ks.ndim + 3:
        stack = stack[..., :3].mean(axis=-1, dtype=np.float32)
    stack = stack.astype(np.float32, copy=False)
    shp = stack.shape
    stack = stack.reshape((-1, n, n))
    g1 = ndimage.gaussian_filter(stack, (0, 1.0, 1.0), mode="nearest", truncate=3.0)
    g2 = ndimage.gaussian_filter(stack, (0, 2.0, 2.0), mode="nearest", truncate=3.0)
    band = ((g1 - g2) ** 2).reshape(shp)
    # the disc about each exact centre, in the box's pixel-centre coordinates
    px = (x0[..., None] + ii + 0.5) - cx[..., None]
    py = (y0[..., None] + ii + 0.5) - cy[..., None]
    disc = (px[..., None, :] ** 2 + py[..., :, None] ** 2) <= r * r
    e = (band * disc).sum(axis=(-2, -1)) / np.maximum(disc.sum(axis=(-2, -1)), 1)
    return np.log(e + 1e-12)


def _neighbour_residual(S: np.ndarray, ls: np.ndarray) -> np.ndarray:
    """``S`` minus the mean of its six hexagonal neighbours (odd rows shifted +pitch/2);
    NaN on the border micro-images."""
    R = np.full(S.shape, np.nan)
    c = S[1:-1, 1:-1]
    side = S[1:-1, :-2] + S[1:-1, 2:]
    odd = (ls[1:-1] % 2 == 1)[:, None]
    up = np.where(odd, S[:-2, 1:-1] + S[:-2, 2:], S[:-2, :-2] + S[:-2, 1:-1])
    down = np.where(odd, S[2:, 1:-1] + S[2:, 2:], S[2:, :-2] + S[2:, 1:-1])
    R[1:-1, 1:-1] = c - (side + up + down) / 6.0
    return R


def _tiles(R: np.ndarray, colour: np.ndarray):
    """Per tile of TILE x TILE: sub-lattice means (3,), counts (3,), within SS, n."""
    L, K = R.shape
    out = []
    for l in range(1, L - 1, TILE):
        for k in range(1, K - 1, TILE):
            r = R[l:l + TILE, k:k + TILE]
            c = colour[l:l + TILE, k:k + TILE]
            ok = np.isfinite(r)
            counts = np.array([(ok & (c == t)).sum() for t in range(3)])
            if counts.min() < 3:
                continue
            means = np.array([r[ok & (c == t)].mean() for t in range(3)])
            within = sum(((r[ok & (c == t)] - means[t]) ** 2).sum() for t in range(3))
            out.append((means, counts, within, int(ok.sum())))
    return out


def _f_ratio(tiles):
    """Pooled F ratio and eta^2 of the sub-lattice over the tiles (means centred per tile)."""
    between = within = 0.0
    n = 0
    for means, counts, w, nt in tiles:
        grand = (means * counts).sum() / counts.sum()
        between += float((counts * (means - grand) ** 2).sum())
        within += w
        n += nt
    d1, d2 = 2 * len(tiles), n - 3 * len(tiles)
    if d2 <= 0 or within <= 0:
        return 0.0, 0.0
    return (between / d1) / (within / d2), between / (between + within)


def band_loss(b) -> np.ndarray:
    """``log(E(b) / E(0))``: the loss of the sharpness band's energy under a disc blur of diameter ``b`` px.

    ``E(b) = integral |DoG(nu)|^2 |D_b(nu)|^2 P(nu) d^2 nu`` with the difference of
    Gaussians of :func:`sharpness` (sigma 1 and 2 px), the disc's transfer
    function ``D_b = 2 J1(pi b nu) / (pi b nu)`` (the thin-lens defocus of
    SPEC §2) and a natural-image spectrum ``P ~ 1 / nu^2``.

    Examples
    --------
    >>> [round(float(v), 2) for v in band_loss([0.0, 4.0, 12.0])]
    [0.0, -0.85, -3.43]
    """
    from scipy.special import j1
    nu = np.linspace(1e-4, 0.5, 2000)
    dog2 = (np.exp(-2 * np.pi ** 2 * nu ** 2) - np.exp(-8 * np.pi ** 2 * nu ** 2)) ** 2
    b = np.atleast_1d(np.asarray(b, np.float64))
    x = np.pi * b[:, None] * nu[None, :]
    d = np.where(x > 1e-9, 2 * j1(x) / np.maximum(x, 1e-12), 1.0)
    e = np.trapezoid(dog2 * d * d * 2 * np.pi / nu, nu, axis=1)
    e0 = np.trapezoid(dog2 * 2 * np.pi / nu, nu)
    return np.log(e / e0)


_BS = np.linspace(0.0, 64.0, 513)
_LOSS = band_loss(_BS)

#: the scale of the observed residuals against :func:`band_loss` (noise and texture
#: compress them): fitted within these bounds
ALPHA = (0.25, 2.0)


def _fit_focus(R: np.ndarray, colour: np.ndarray, M: np.ndarray, pitch: float):
    """The focus patch per sub-lattice (3,) fitted to the micro-images (module docstring, step 3).

    Every micro-image ``i`` with a residual ``R_i`` and a patch size ``M_i``
    is one observation of ``R_i = alpha x_i``, ``x_i = sum_t a_it h(|M_i - f_t|)``,
    ``a_it = 1.5 (delta(t, c_i) - 1/3)`` (its own type against the mean of the
    three: its six neighbours hold the two others, three each) and ``h`` the
    band's loss (:func:`band_loss`).  The least squares separate into sums over
    the micro-images per pair of candidate focuses, so every triple of a 0.25 px
    grid over 0.1-0.5 pitch is tried at once.
    """
    ok = np.isfinite(R) & np.isfinite(M)
    y, c, m = R[ok], colour[ok], M[ok]
    if y.size < 9:
        return np.full(3, math.nan), (math.nan, math.nan)
    grid = np.arange(0.1 * pitch, 0.5 * pitch + 1e-9, 0.25)
    h = np.interp(np.abs(m[None, :] - grid[:, None]), _BS, _LOSS)     # (F, N), b in px
    a = 1.5 * ((c[None, :] == np.arange(3)[:, None]) - 1.0 / 3.0)    # (3, N)
    A = np.einsum("tN,N,fN->tf", a, y, h)                             # (3, F)
    C = np.einsum("tN,uN,fN,gN->tufg", a, a, h, h, optimize=True)    # (3, 3, F, F)
    n = grid.size
    i, j, k = np.ix_(np.arange(n), np.arange(n), np.arange(n))
    idx = (i, j, k)
    sxy = A[0][i] + A[1][j] + A[2][k]
    sxx = sum(C[t, u][idx[t], idx[u]] for t in range(3) for u in range(3))
    alpha = np.clip(sxy / np.maximum(sxx, 1e-12), *ALPHA)
    err = alpha * alpha * sxx - 2 * alpha * sxy                     # + sum y^2 (a constant)
    best = np.unravel_index(int(np.argmin(err)), err.shape)
    return np.array([grid[best[0]], grid[best[1]], grid[best[2]]]), (float(m.min()), float(m.max()))


def detect_lens_types(image, camera: Camera) -> LensTypeDetection:
    """Detect a multi-focus raw and its lens types from per-micro-image sharpness.

    Parameters
    ----------
    image : (H, W[, C]) array
        The raw (as the camera's ``crop`` / ``rotate180`` expect).
    camera : Camera
        Its detected (one-type) geometry; only hexagonal grids carry three
        interleaved types (SPEC §2).

    Returns
    -------
    LensTypeDetection
        ``lens_types`` with ``offset`` = one member (k, l) of each
        sub-lattice in the camera's numbering, and ``focus_patch``;
        ``()`` where the raw shows one type.

    Examples
    --------
    >>> from holo2d.synth import synthesize
    >>> s = synthesize("three_planes", camera=Camera(pitch_x=28, grid="hex"), micro_images=(16, 14))
    >>> detect_lens_types(s.raw, s.camera).lens_types
    ()
    """
    from holo2d.preprocess import preprocess

    if camera.grid != "hex":
        return LensTypeDetection(info={"reason": "square grid: three interleaved types need a hexagonal one"})
    pre = preprocess(np.asarray(image), camera.replace(lens_types=()))
    try:
        k0, l0, K, L = _window(camera, pre.shape[:2])
    except Exception as exc:  # no complete micro-image: nothing to compare
        return LensTypeDetection(info={"reason": str(exc)})
    if K < 4 or L < 4:
        return LensTypeDetection(info={"reason": f"only {K} x {L} micro-images"})
    ks = np.arange(k0, k0 + K)[None, :] + np.zeros((L, 1), int)
    ls = np.arange(l0, l0 + L)[:, None] + np.zeros((1, K), int)
    S = sharpness(pre, camera, ks, ls)
    R = _neighbour_residual(S, ls[:, 0])
    colour = lens_colour(ks, ls, "hex", 3)
    tiles = _tiles(R, colour)
    if not tiles:
        return LensTypeDetection(info={"reason": "too few micro-images per tile"})
    F, eta2 = _f_ratio(tiles)
    conf = float(max(0.0, 1.0 - 1.0 / F)) if F > 0 else 0.0
    info = {"F": round(float(F), 3), "eta2": round(float(eta2), 3), "tiles": len(tiles),
            "sharpness_by_sublattice": [round(float(np.nanmean(R[colour == t])), 3) for t in range(3)]}
    if F < F_MIN or eta2 < ETA_MIN:
        info["reason"] = "the sub-lattices are equally sharp: one lens type"
        return LensTypeDetection(confidence=round(conf, 4), info=info)
    # ---- the focus of each sub-lattice, against the depth of each tile
    from holo2d.patches import patch_sizes
    gray = pre[..., :3].mean(axis=-1, dtype=np.float32) if pre.ndim == 3 else pre.astype(np.float32)
    sub = _sub_camera(camera, gray, k0, l0, K, L)
    lf = light_field(sub[0], sub[1])
    ps = patch_sizes(lf)
    M = _on_window(ps, sub, k0, l0, K, L)
    focus, depths = _fit_focus(R, colour, M, camera.pitch_x)
    info["depths"] = [round(float(depths[0]), 2), round(float(depths[1]), 2)]
    types = sorted((LensType(offset=(t, 0), focus_patch=round(float(focus[t]), 3)) for t in range(3)),
                   key=lambda lt: -lt.focus_patch)
    return LensTypeDetection(lens_types=tuple(types), confidence=round(conf, 4), info=info)


def _sub_camera(camera: Camera, gray: np.ndarray, k0, l0, K, L):
    """The window's part of the image and its camera; its micro-image (0, 0) is the
    camera's ``(k0, l0 - l0 % 2)`` (an even row: the hexagonal rows keep their parity)."""
    cx, cy = camera.centre(np.array([k0, k0 + K - 1]), np.array([l0, l0 + L - 1])[:, None])
    m = max(camera.pitch_x, camera.pitch_y)
    h, w = gray.shape
    x0 = int(max(0, math.floor(cx.min() - m)))
    y0 = int(max(0, math.floor(cy.min() - m)))
    x1 = int(min(w, math.ceil(cx.max() + m)))
    y1 = int(min(h, math.ceil(cy.max() + m)))
    le = l0 - l0 % 2
    ox, oy = camera.centre(k0, le)
    sub = camera.replace(offset_x=ox - x0, offset_y=oy - y0, crop=(0, 0, 0, 0), rotate180=False,
                         lens_types=())
    return gray[y0:y1, x0:x1], sub, (k0, le)


def _on_window(ps: np.ndarray, sub, k0, l0, K, L) -> np.ndarray:
    """The sub-camera's patch sizes (its complete micro-images) on the window's (L, K) grid."""
    sk0, sl0, SK, SL = sub[1].complete_range(sub[0].shape)
    ok0, ol0 = sub[2]
    out = np.full((L, K), np.nan)
    # sub (sk0 + i, sl0 + j) is the camera's (ok0 + sk0 + i, ol0 + sl0 + j)
    dk, dl = ok0 + sk0 - k0, ol0 + sl0 - l0
    i0, j0 = max(0, -dk), max(0, -dl)
    i1, j1 = min(SK, K - dk), min(SL, L - dl)
    if i1 > i0 and j1 > j0:
        out[j0 + dl:j1 + dl, i0 + dk:i1 + dk] = ps[j0:j1, i0:i1]
    return out


def _index_of(camera: Camera, x: float, y: float):
    """The (k, l) of the micro-image of ``camera`` centred nearest (x, y)."""
    t = math.radians(camera.rotation)
    dx, dy = x - camera.offset_x, y - camera.offset_y
    gx = math.cos(t) * dx + math.sin(t) * dy
    gy = -math.sin(t) * dx + math.cos(t) * dy
    l = int(round(gy / camera.pitch_y))
    shift = camera.pitch_x / 2 if (camera.grid == "hex" and l % 2) else 0.0
    return int(round((gx - shift) / camera.pitch_x)), l


def with_lens_types(image, camera: Camera, prior: dict):
    """The calibrated camera with its lens types, and their diagnostics (the calibration's hook).

    Given lens types (``prior["lens_types"]``, with the given offset they
    refer to) are moved onto the calibrated camera's numbering (the member
    micro-image of each type keeps its position); otherwise they are
    detected from the raw (:func:`detect_lens_types`).  ``camera``'s crop
    includes the given one; positions refer to the cropped image (SPEC §2).
    """
    given = prior.get("lens_types")
    if given and "offset_x" in prior and not camera.rotate180:
        before = camera.replace(offset_x=float(prior["offset_x"]), offset_y=float(prior["offset_y"]),
                                crop=tuple(prior.get("crop", (0, 0, 0, 0))), lens_types=())
        dx = camera.crop[2] - before.crop[2]
        dy = camera.crop[0] - before.crop[0]
        moved = []
        for t in (x if isinstance(x, LensType) else LensType(**dict(x)) for x in given):
            cx, cy = before.centre(*t.offset)
            moved.append(LensType(offset=_index_of(camera, cx - dx, cy - dy), focus_patch=t.focus_patch,
                                  depth_range=t.depth_range))
        return camera.replace(lens_types=tuple(moved)), {"from": "given", "confidence": 1.0}
    found = detect_lens_types(image, camera)
    info = dict(found.info, **{"from": "sharpness", "confidence": found.confidence})
    return camera.replace(lens_types=found.lens_types), info
