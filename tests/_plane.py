"""A minimal, independent renderer of fronto-parallel textured planes for the patch tests.

Kept separate from :mod:`holo2d.synth` on purpose: the patch-size tests check the
geometry of §4.2.2.1 against this direct use of SPEC §3's mapping.  Sensor sample
``s`` of micro-image ``k`` (the nearest centre) sees ``X = c_k +/- (s - c_k) mu / M``;
the texture is band-limited noise defined in units of ``mu / M`` X-plane pixels so
that it has the same sample-scale detail at every ``M``.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates
from scipy.spatial import cKDTree


def noise_texture(size, seed=0, corr=1.2):
    rng = np.random.default_rng(seed)
    f = gaussian_filter(rng.standard_normal(size), corr, mode="wrap")
    f = (f - f.min()) / (f.max() - f.min())
    return f


def render_plane(camera, shape, M, seed=0, corr=1.2, layers=None):
    """Raw (pre-processed) image of a plane of patch size ``M`` seen by ``camera``.

    ``layers``: optional function ``(X, Y) -> M`` giving a patch size per X point
    (front-most wins is not modelled; used for piecewise planes split by X only).
    """
    H, W = shape
    ys, xs = np.mgrid[0:H, 0:W] + 0.5
    span = int((H + W) / min(camera.pitch_x, camera.pitch_y)) + 4
    k = np.arange(-2, span)
    l = np.arange(-2, span)
    cx, cy = camera.centre(k[None, :], l[:, None])
    cx, cy = np.broadcast_arrays(cx, cy)
    pts = np.stack([cx.ravel(), cy.ravel()], axis=1)
    _, idx = cKDTree(pts).query(np.stack([xs.ravel(), ys.ravel()], axis=1))
    c = pts[idx].reshape(H, W, 2)
    mu_x, mu_y = camera.mu
    sign = -1.0 if camera.inverted else 1.0
    dx = xs - c[..., 0]
    dy = ys - c[..., 1]
    if layers is None:
        m = np.full((H, W), float(M))
    else:
        # patch size of the scene point seen at the micro-image centre region
        m = np.full((H, W), float(M))
        for _ in range(3):  # fixed point: X depends on M(X)
            X = c[..., 0] + sign * dx * mu_x / m
            Y = c[..., 1] + sign * dy * mu_y / m
            m = layers(X, Y)
    # texture coordinates in "sample" units at this M: X * M / mu
    tx = c[..., 0] * m / mu_x + sign * dx
    ty = c[..., 1] * m / mu_y + sign * dy
    size = (int(np.nanmax(ty)) + 8, int(np.nanmax(tx)) + 8)
    tex = noise_texture(size, seed, corr)
    return map_coordinates(tex, [ty, tx], order=3, mode="reflect").astype(np.float32).clip(0, 1)
