"""Named synthetic scenes built from scikit-image's bundled sample images.

Every builder has the signature ``builder(shape, mu, *, seed=0, gray=False,
margin=0.0, **options) -> Scene``: ``shape = (H, W)`` is the X plane to
compose the scene in (the pre-processed image), ``mu`` the mean micro-image
scale (``camera.mu``), ``margin`` extra X pixels the textures must cover
beyond the plane (e.g. incomplete border micro-images).  Patch sizes are
fractions of ``mu`` in the range of real cameras (SPEC §3: ``M / mu`` of
about 0.1-0.4), so a scene keeps its meaning at any pitch; at ``mu = 36`` the
layers lie at ``M`` of about 6-14 samples.

Textures extend beyond the plane far enough that every micro-image, and
every PoV, sees texture: a border micro-image sees up to
``mu^2 / (2 M_min)`` X pixels past its centre.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from holo2d.errors import InputError
from holo2d.synth.layers import Layer, Scene

__all__ = ["SCENES", "SceneBuilder", "scene_names", "build_scene", "sample_image"]

MAX_TEXELS = 3072  # longest texture side; larger planes use texels of several X pixels


# --------------------------------------------------------------- helpers
@functools.lru_cache(maxsize=None)
def sample_image(name: str) -> np.ndarray:
    """A scikit-image sample image as float32 [0, 1] (bundled, never downloaded)."""
    import skimage.data

    img = getattr(skimage.data, name)()
    if img.dtype == bool:
        return img.astype(np.float32)
    img = np.asarray(img, np.float32) / (255.0 if img.dtype == np.uint8 else 1.0)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    img.setflags(write=False)
    return img


def _interp_matrix(coords: np.ndarray, n_in: int, zero_outside: bool = False):
    """Sparse linear-interpolation weights: row j samples position ``coords[j]``
    (input pixel centres at ``0, 1, ...``), clamped or zero beyond the input."""
    from scipy import sparse

    c = np.asarray(coords, np.float64)
    i0 = np.floor(c).astype(np.int64)
    f = c - i0
    rows = np.repeat(np.arange(c.size), 2)
    cols = np.stack([i0, i0 + 1], axis=1).ravel()
    wts = np.stack([1 - f, f], axis=1).ravel()
    if zero_outside:
        keep = (cols >= 0) & (cols < n_in)
        rows, cols, wts = rows[keep], cols[keep], wts[keep]
    else:
        cols = np.clip(cols, 0, n_in - 1)
    return sparse.csr_matrix((wts.astype(np.float32), (rows, cols)), shape=(c.size, n_in))


def _resize_matrix(n_out: int, n_in: int):
    """Resampling weights from ``n_in`` to ``n_out`` pixels: exact area averaging when
    shrinking, linear interpolation when enlarging."""
    if n_out < n_in:
        from holo2d.synth.render import area_matrix
        return area_matrix(n_out, 0.0, float(n_in), 0, n_in)
    return _interp_matrix((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, n_in)


def _separable(img: np.ndarray, ay, ax) -> np.ndarray:
    """``ay @ img @ ax.T`` over the first two axes of an (h, w[, C]) image."""
    img = np.asarray(img, np.float32)
    h, w = img.shape[:2]
    rest = img.shape[2:]
    t = ay @ img.reshape(h, -1)
    oh = t.shape[0]
    t = t.reshape((oh, w) + rest).swapaxes(0, 1).reshape(w, -1)
    t = (ax @ t).reshape((ax.shape[0], oh) + rest).swapaxes(0, 1)
    return np.ascontiguousarray(t, dtype=np.float32)


@dataclass(frozen=True)
class _Canvas:
    """The texel grid shared by a scene's layers."""

    shape: tuple      # (H, W) of the X plane
    origin: tuple     # X of texel (0, 0)'s corner
    scale: float      # X pixels per texel
    size: tuple       # (th, tw)
    gray: bool

    @classmethod
    def make(cls, shape, mu, m_min, margin, gray):
        h, w = shape
        pad = 0.5 * mu * mu / m_min + mu + float(margin)
        scale = max(1.0, (max(h, w) + 2 * pad) / MAX_TEXELS)
        pad_t = int(math.ceil(pad / scale))
        th = int(math.ceil(h / scale)) + 2 * pad_t
        tw = int(math.ceil(w / scale)) + 2 * pad_t
        return cls((h, w), (-pad_t * scale, -pad_t * scale), scale, (th, tw), gray)

    def axes(self):
        """X-plane coordinates of the texel centres: ``(xs[None, :], ys[:, None])``."""
        th, tw = self.size
        xs = self.origin[0] + (np.arange(tw, dtype=np.float32) + 0.5) * np.float32(self.scale)
        ys = self.origin[1] + (np.arange(th, dtype=np.float32) + 0.5) * np.float32(self.scale)
        return xs[None, :], ys[:, None]

    def grid(self):
        """Unit coordinates ``(u, v)`` of the texel centres (0..1 across the plane), broadcastable."""
        xs, ys = self.axes()
        return xs / self.shape[1], ys / self.shape[0]

    def xy(self):
        """X-plane coordinates ``(x, y)`` of the texel centres, full ``(th, tw)`` arrays."""
        xs, ys = self.axes()
        return np.broadcast_arrays(xs, ys)

    def colour(self, img: np.ndarray) -> np.ndarray:
        if self.gray:
            return img if img.ndim == 2 else (img @ np.array([0.2125, 0.7154, 0.0721], np.float32))
        return img if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)

    def fit(self, img: np.ndarray, box=None, flip=False) -> np.ndarray:
        """Fit ``img`` to the plane and extend it by mirroring to the canvas.

        The image (optionally cut to ``box = (r0, r1, c0, c1)``, fractions) is
        cropped centrally to the plane's aspect, resized to the plane, and
        mirrored beyond it, so the content seen by every micro-image is
        natural and continuous.
        """
        th, tw = self.size
        pad_t = int(round(-self.origin[0] / self.scale))
        ph, pw = th - 2 * pad_t, tw - 2 * pad_t
        ih, iw = img.shape[:2]
        if box is not None:
            r0, r1, c0, c1 = box
            img = img[int(r0 * ih):max(int(r1 * ih), int(r0 * ih) + 8),
                      int(c0 * iw):max(int(c1 * iw), int(c0 * iw) + 8)]
            ih, iw = img.shape[:2]
        aspect = pw / ph
        if iw / ih > aspect:
            cw = max(1, int(round(ih * aspect)))
            img = img[:, (iw - cw) // 2:(iw - cw) // 2 + cw]
        else:
            ch = max(1, int(round(iw / aspect)))
            img = img[(ih - ch) // 2:(ih - ch) // 2 + ch]
        if flip:
            img = img[:, ::-1]
        out = _separable(img, _resize_matrix(ph, img.shape[0]), _resize_matrix(pw, img.shape[1]))
        out = np.pad(out, [(pad_t, pad_t), (pad_t, pad_t)] + [(0, 0)] * (out.ndim - 2), mode="symmetric")
        return self.colour(np.clip(out, 0, 1).astype(np.float32))

    def layer(self, texture, m, alpha=None, name=""):
        return Layer(texture, m, alpha, self.origin, self.scale, name)

    # masks: soft coverage whose 0.5-contour is the analytic boundary
    def _soft(self, sd_px: np.ndarray) -> np.ndarray:
        return np.clip(0.5 + sd_px / self.scale, 0.0, 1.0).astype(np.float32)

    def ellipse(self, cu, cv, ru, rv, angle=0.0) -> np.ndarray:
        """Inside of an ellipse given in X pixels via unit-plane centre, radii in pixels."""
        x, y = self.xy()
        h, w = self.shape
        dx, dy = x - cu * w, y - cv * h
        t = math.radians(angle)
        a = (math.cos(t) * dx + math.sin(t) * dy) / ru
        b = (-math.sin(t) * dx + math.cos(t) * dy) / rv
        r = np.hypot(a, b)
        return self._soft((1.0 - r) * min(ru, rv))

    def rectangle(self, u0, v0, u1, v1, radius=0.0) -> np.ndarray:
        """A (rounded) rectangle given in unit-plane coordinates."""
        xs, ys = self.axes()
        h, w = self.shape
        cx, cy = 0.5 * (u0 + u1) * w, 0.5 * (v0 + v1) * h
        hx, hy = 0.5 * (u1 - u0) * w - radius, 0.5 * (v1 - v0) * h - radius
        qx, qy = np.abs(xs - cx) - hx, np.abs(ys - cy) - hy
        outside = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2)
        inside = np.minimum(np.maximum(qx, qy), 0)
        return self._soft(-(outside + inside - radius))

    def silhouette(self, mask: np.ndarray, u0, v0, u1, v1) -> np.ndarray:
        """A binary image mask placed (stretched) into a unit-plane box."""
        from scipy import ndimage

        xs, ys = self.axes()
        h, w = self.shape
        mh, mw = mask.shape
        col = (xs[0] / w - u0) / (u1 - u0) * mw - 0.5
        row = (ys[:, 0] / h - v0) / (v1 - v0) * mh - 0.5
        smooth = ndimage.gaussian_filter(mask.astype(np.float32), 0.7)
        return _separable(smooth, _interp_matrix(row, mh, True), _interp_matrix(col, mw, True))


def _ms(mu, fractions, given):
    if given is None:
        return [f * mu for f in fractions]
    vals = [float(v) for v in (given if np.ndim(given) else [given])]
    if len(vals) != len(fractions) or min(vals) <= 0:
        raise InputError(f"give {len(fractions)} positive patch sizes, front first, got {given!r}")
    return vals


# --------------------------------------------------------------- scenes
def plane(shape, mu, *, seed=0, gray=False, margin=0.0, patch_size=None, image="astronaut"):
    """A single fronto-parallel textured plane (patch size about 0.28 mu, even)."""
    m = float(patch_size) if patch_size is not None else 2.0 * math.floor(0.14 * mu + 0.5)
    if m <= 0:
        raise InputError(f"patch size must be positive, got {patch_size!r}")
    cv = _Canvas.make(shape, mu, m, margin, gray)
    return Scene((cv.layer(cv.fit(sample_image(image)), m, name=image),), "plane",
                 plane.__doc__.splitlines()[0], {"image": image})


def three_planes(shape, mu, *, seed=0, gray=False, margin=0.0, patch_sizes=None):
    """Three textured planes with occlusions: a horse in front of a card in front of coffee."""
    m1, m2, m3 = _ms(mu, (0.36, 0.26, 0.17), patch_sizes)
    cv = _Canvas.make(shape, mu, m3, margin, gray)
    horse = ~(sample_image("horse") > 0.5)
    layers = (
        cv.layer(cv.fit(sample_image("immunohistochemistry")), m1,
                 cv.silhouette(horse, 0.42, 0.36, 0.98, 0.96), "immunohistochemistry in horse silhouette"),
        cv.layer(cv.fit(sample_image("astronaut")), m2,
                 cv.rectangle(0.06, 0.08, 0.62, 0.62, radius=0.05 * min(shape)), "astronaut in rounded rectangle"),
        cv.layer(cv.fit(sample_image("coffee")), m3, None, "coffee"),
    )
    return Scene(layers, "three_planes", three_planes.__doc__.splitlines()[0], {})


def slanted(shape, mu, *, seed=0, gray=False, margin=0.0, m_range=None):
    """A slanted textured surface: M grows continuously from 0.15 mu (left) to 0.38 mu (right)."""
    lo, hi = (0.15 * mu, 0.38 * mu) if m_range is None else (float(m_range[0]), float(m_range[1]))
    if not 0 < lo < hi:
        raise InputError(f"m_range must be (low, high) with 0 < low < high, got {m_range!r}")
    m_min = lo - 0.1 * (hi - lo)
    if m_min <= 0:
        raise InputError(f"m_range {m_range!r} too wide: the surface would reach M <= 0 past the border")
    cv = _Canvas.make(shape, mu, m_min, margin, gray)
    u, v = cv.grid()
    ramp = 0.8 * np.clip(u, -0.1, 1.05) + 0.2 * np.clip(v, -0.1, 1.05)
    mmap = (lo + (hi - lo) * ramp).astype(np.float32)
    return Scene((cv.layer(cv.fit(sample_image("chelsea")), mmap, None, "chelsea on a slanted surface"),),
                 "slanted", slanted.__doc__.splitlines()[0], {"m_range": [lo, hi]})


def smooth(shape, mu, *, seed=0, gray=False, margin=0.0, patch_sizes=None):
    """Large untextured regions: a flat disc and a smooth gradient around one textured card."""
    m1, m2, m3 = _ms(mu, (0.34, 0.25, 0.17), patch_sizes)
    cv = _Canvas.make(shape, mu, m3, margin, gray)
    u, v = np.broadcast_arrays(*cv.grid())
    th, tw = cv.size
    sky = np.stack([0.35 + 0.3 * np.clip(v, 0, 1), 0.55 + 0.2 * np.clip(u, 0, 1),
                    0.85 - 0.3 * np.clip(v, 0, 1)], axis=-1).astype(np.float32)
    disc = np.empty((th, tw, 3), np.float32)
    disc[...] = (0.85, 0.4, 0.25)
    h, w = shape
    r = 0.26 * min(h, w)
    layers = (
        cv.layer(cv.colour(disc), m1, cv.ellipse(0.68, 0.64, r, r), "flat disc"),
        cv.layer(cv.fit(sample_image("camera")), m2, cv.rectangle(0.08, 0.1, 0.5, 0.48), "camera card"),
        cv.layer(cv.colour(sky), m3, None, "smooth gradient"),
    )
    return Scene(layers, "smooth", smooth.__doc__.splitlines()[0], {})


def periodic(shape, mu, *, seed=0, gray=False, margin=0.0, patch_sizes=None, period=5.0):
    """Fine periodic textures (a trap for NCC): gratings of 4-5 sensor samples, and bricks."""
    m1, m2, m3 = _ms(mu, (0.33, 0.26, 0.2), patch_sizes)
    period = float(period)
    if not period > 1:
        raise InputError(f"period must be > 1 sample, got {period}")
    cv = _Canvas.make(shape, mu, m3, margin, gray)
    x, y = cv.xy()
    p3 = period * mu / m3  # X period of the background: `period` samples on the sensor
    g = np.sin(2 * np.pi * x / p3) * np.sin(2 * np.pi * y / p3)
    back = np.stack([0.5 + 0.35 * g, 0.5 + 0.3 * g, 0.45 - 0.25 * g], axis=-1)
    p1 = (period - 1) * mu / m1
    s = np.sin(2 * np.pi * (x + 0.3 * y) / p1)
    front = np.stack([0.5 + 0.4 * s, 0.45 - 0.3 * s, 0.5 + 0.2 * s], axis=-1)
    layers = (
        cv.layer(cv.colour(front.astype(np.float32)), m1, cv.rectangle(0.52, 0.12, 0.92, 0.55),
                 f"stripes, {period - 1:g} samples"),
        cv.layer(cv.fit(sample_image("brick")), m2, cv.rectangle(0.08, 0.5, 0.7, 0.9), "bricks"),
        cv.layer(cv.colour(back.astype(np.float32)), m3, None, f"grating, {period:g} samples"),
    )
    return Scene(layers, "periodic", periodic.__doc__.splitlines()[0], {"period": period})


_POOL = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "camera",
         "brick", "coins", "moon", "text", "gravel", "retina")


def random(shape, mu, *, seed=0, gray=False, margin=0.0, n_layers=None):
    """A random stack of 2-4 textured layers with random shapes and depths (from the seed)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 5)) if n_layers is None else int(n_layers)
    if not 1 <= n <= 8:
        raise InputError(f"n_layers must be 1..8, got {n_layers!r}")
    # distinct depths in 0.12-0.38 mu, at least 0.03 mu apart, front first
    free = 0.26 - 0.03 * (n - 1)
    cuts = np.sort(rng.uniform(0, free, n))
    fr = 0.12 + cuts + 0.03 * np.arange(n)
    ms = [float(f * mu) for f in fr[::-1]]
    cv = _Canvas.make(shape, mu, min(ms), margin, gray)
    names = rng.choice(len(_POOL), n, replace=n > len(_POOL))
    h, w = shape
    layers = []
    for i in range(n):
        img = _POOL[int(names[i])]
        r0, c0 = rng.uniform(0, 0.4, 2)
        box = (r0, r0 + rng.uniform(0.5, 1.0 - r0), c0, c0 + rng.uniform(0.5, 1.0 - c0))
        tex = cv.fit(sample_image(img), box=box, flip=bool(rng.integers(2)))
        if i == n - 1:
            layers.append(cv.layer(tex, ms[i], None, img))
            continue
        alpha = np.zeros(cv.size, np.float32)
        shapes = []
        for _ in range(int(rng.integers(1, 4))):
            cu, cv_ = rng.uniform(0.1, 0.9, 2)
            if rng.integers(2):
                ru, rv = rng.uniform(0.08, 0.3, 2) * min(h, w)
                ang = float(rng.uniform(-90, 90))
                alpha = np.maximum(alpha, cv.ellipse(cu, cv_, ru, rv, ang))
                shapes.append("ellipse")
            else:
                du, dv = rng.uniform(0.1, 0.3, 2)
                alpha = np.maximum(alpha, cv.rectangle(cu - du, cv_ - dv, cu + du, cv_ + dv))
                shapes.append("rectangle")
        layers.append(cv.layer(tex, ms[i], alpha, f"{img} in {'+'.join(shapes)}"))
    return Scene(tuple(layers), "random", random.__doc__.splitlines()[0], {"seed": int(seed)})


# --------------------------------------------------------------- registry
@dataclass(frozen=True)
class SceneBuilder:
    """A named scene: ``SCENES[name](shape, mu, **options) -> Scene``."""

    name: str
    func: Callable
    description: str

    def __call__(self, shape, mu, **options) -> Scene:
        import inspect

        params = inspect.signature(self.func).parameters
        bad = sorted(set(options) - set(params))
        if bad:
            ok = [p for p in params if p not in ("shape", "mu")]
            raise InputError(f"scene '{self.name}' has no option {', '.join(bad)}; its options: {', '.join(ok)}")
        h, w = (int(v) for v in shape)
        mu = float(mu)
        if h < 1 or w < 1 or not mu > 0:
            raise InputError(f"scene size must be positive and mu > 0, got {shape!r}, {mu!r}")
        return self.func((h, w), mu, **options)


SCENES = {f.__name__: SceneBuilder(f.__name__, f, f.__doc__.splitlines()[0])
          for f in (plane, three_planes, slanted, smooth, periodic, random)}


def scene_names() -> list[str]:
    return list(SCENES)


def build_scene(name: str, shape, mu, **options) -> Scene:
    """Build the named scene; an unknown name is an InputError listing the names."""
    try:
        builder = SCENES[name]
    except KeyError:
        raise InputError(f"unknown scene '{name}'; choose one of {', '.join(SCENES)} "
                         "(holo2d synth --list)") from None
    return builder(shape, mu, **options)
