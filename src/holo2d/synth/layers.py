"""Layered scenes in the virtual-image (X) plane (SPEC §4).

A :class:`Scene` is a stack of :class:`Layer` s, front first.  Each layer is a
texture ``T_i`` defined in X coordinates (the pixel coordinates of the
pre-processed raw image, pixel centres at ``i + 0.5``), a coverage mask and a
patch size ``M_i`` (thesis §4.2.2.3: the disparity in sensor samples between
neighbouring micro-images; a larger ``M`` is nearer the camera and occludes).
``M_i`` is a constant, or a map over X for a surface of continuous depth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from holo2d.errors import InputError

__all__ = ["Layer", "Scene"]


@dataclass(frozen=True, eq=False)
class Layer:
    """One layer of a synthetic scene.

    Parameters
    ----------
    texture : (H, W[, 3]) float32 array
        Radiance in [0, 1].  Texel ``(i, j)`` covers the X-plane square
        ``origin + scale * [j, j + 1) x [i, i + 1)``; lookups are bilinear
        (texel centres at ``+0.5``) and clamp at the border.
    patch_size : float or (H, W) array
        The layer's patch size ``M`` in sensor samples, constant or per texel
        (a continuous-depth surface; evaluated per sensor sample, bilinearly).
    alpha : (H, W) array or None
        Coverage in [0, 1] on the texture's grid; ``None`` = opaque
        everywhere.  The layer covers X where the bilinear interpolation of
        ``alpha`` is ``>= 0.5``: this is what "alpha > 0" of SPEC §4 means
        here (a binary mask with sub-texel edges).
    origin : (float, float)
        X position ``(x, y)`` of the texture's top-left corner.
    scale : float
        X-plane pixels per texel.
    name : str
        A label (the source image, the shape), recorded in the metadata.
    """

    texture: np.ndarray
    patch_size: float | np.ndarray
    alpha: np.ndarray | None = None
    origin: tuple = (0.0, 0.0)
    scale: float = 1.0
    name: str = ""

    def __post_init__(self):
        set_ = object.__setattr__
        tex = np.ascontiguousarray(self.texture, dtype=np.float32)
        if tex.ndim not in (2, 3) or (tex.ndim == 3 and tex.shape[2] not in (1, 3)) or tex.size == 0:
            raise InputError(f"layer texture must be (H, W) or (H, W, 3), got shape {tex.shape}")
        if tex.ndim == 3 and tex.shape[2] == 1:
            tex = tex[..., 0]
        if not np.isfinite(tex).all():
            raise InputError("layer texture contains NaN or infinite values")
        set_(self, "texture", tex)
        hw = tex.shape[:2]
        m = self.patch_size
        if np.ndim(m) == 0:
            m = float(m)
            if not math.isfinite(m) or m <= 0:
                raise InputError(f"patch size M must be a positive number of samples, got {m}")
        else:
            m = np.ascontiguousarray(m, dtype=np.float32)
            if m.shape != hw:
                raise InputError(f"patch-size map of shape {m.shape} does not match the texture {hw}")
            if not np.isfinite(m).all() or m.min() <= 0:
                raise InputError("patch-size map must be positive and finite everywhere")
        set_(self, "patch_size", m)
        if self.alpha is not None:
            a = np.ascontiguousarray(self.alpha, dtype=np.float32)
            if a.shape != hw:
                raise InputError(f"alpha of shape {a.shape} does not match the texture {hw}")
            set_(self, "alpha", a)
        ox, oy = (float(v) for v in self.origin)
        set_(self, "origin", (ox, oy))
        sc = float(self.scale)
        if not math.isfinite(sc) or sc <= 0:
            raise InputError(f"layer scale must be positive, got {sc}")
        set_(self, "scale", sc)

    @property
    def channels(self) -> int:
        return 1 if self.texture.ndim == 2 else self.texture.shape[2]

    @property
    def varying(self) -> bool:
        """True when ``M`` varies over X (a continuous-depth layer)."""
        return isinstance(self.patch_size, np.ndarray)

    @property
    def m_range(self) -> tuple[float, float]:
        """``(min, max)`` of the layer's patch size."""
        if self.varying:
            return float(self.patch_size.min()), float(self.patch_size.max())
        return self.patch_size, self.patch_size

    def summary(self) -> dict:
        """A JSON-able description (for ``scene.json``)."""
        lo, hi = self.m_range
        return {"name": self.name, "patch_size": lo if lo == hi else [lo, hi],
                "texture_shape": list(self.texture.shape), "origin": list(self.origin),
                "scale": self.scale, "opaque": self.alpha is None}


@dataclass(frozen=True, eq=False)
class Scene:
    """A stack of layers, front (larger M) first, and its metadata.

    Parameters
    ----------
    layers : sequence of Layer
        Front first: at each X the first layer that covers it wins.  All
        layers must have the same number of channels (1 or 3).
    name, description : str
    meta : dict
        Whatever the builder wants recorded (sources, seed, ...).
    """

    layers: tuple
    name: str = "custom"
    description: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        layers = tuple(self.layers)
        if not layers or not all(isinstance(l, Layer) for l in layers):
            raise InputError("a scene needs at least one Layer")
        if len({l.channels for l in layers}) != 1:
            raise InputError("all layers of a scene must have the same number of channels")
        object.__setattr__(self, "layers", layers)

    @property
    def channels(self) -> int:
        return self.layers[0].channels

    @property
    def m_range(self) -> tuple[float, float]:
        """``(min, max)`` patch size over all layers."""
        r = [l.m_range for l in self.layers]
        return min(a for a, _ in r), max(b for _, b in r)

    def summary(self) -> dict:
        return {"name": self.name, "description": self.description,
                "layers": [l.summary() for l in self.layers], "meta": self.meta}

    def replace_layers(self, layers) -> "Scene":
        return Scene(tuple(layers), self.name, self.description, dict(self.meta))


def _alpha_classes(alpha: np.ndarray) -> np.ndarray:
    """uint8 class of each bilinear cell of ``alpha`` (with clamped border cells):
    1 when its 4 taps are all >= 0.5, 0 when all < 0.5, 2 on an edge."""
    ap = np.pad(alpha, 1, mode="edge")
    mn = np.minimum(np.minimum(ap[:-1, :-1], ap[1:, :-1]), np.minimum(ap[:-1, 1:], ap[1:, 1:]))
    mx = np.maximum(np.maximum(ap[:-1, :-1], ap[1:, :-1]), np.maximum(ap[:-1, 1:], ap[1:, 1:]))
    cls = np.full(mn.shape, 2, np.uint8)
    cls[mn >= 0.5] = 1
    cls[mx < 0.5] = 0
    return cls


def pack(layers):
    """Flat buffers of the layers for the compiled kernels (see ``_kernels``)."""
    nc = layers[0].channels
    n = len(layers)
    lf = np.zeros((n, 4), np.float64)
    li = np.zeros((n, 6), np.int64)
    tex, alp, cls, mm = [], [], [], []
    t_off = a_off = c_off = m_off = 0
    for i, l in enumerate(layers):
        h, w = l.texture.shape[:2]
        lf[i] = (l.origin[0], l.origin[1], l.scale, l.m_range[0] if not l.varying else 0.0)
        li[i, 0], li[i, 1], li[i, 2] = t_off, h, w
        tex.append(l.texture.reshape(-1))
        t_off += h * w * nc
        li[i, 3] = li[i, 5] = -1
        if l.alpha is not None:
            li[i, 3], li[i, 5] = a_off, c_off
            alp.append(l.alpha.reshape(-1))
            cls.append(_alpha_classes(l.alpha).reshape(-1))
            a_off += h * w
            c_off += (h + 1) * (w + 1)
        li[i, 4] = -1
        if l.varying:
            li[i, 4] = m_off
            mm.append(l.patch_size.reshape(-1))
            m_off += h * w
    cat = lambda parts, dt: np.concatenate(parts) if parts else np.zeros(1, dt)  # noqa: E731
    return (lf, li, cat(tex, np.float32), cat(alp, np.float32), cat(cls, np.uint8),
            cat(mm, np.float32), nc)
