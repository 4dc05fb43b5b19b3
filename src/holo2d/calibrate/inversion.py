"""Stage 6: inverted or upright micro-images, from the content shift between neighbours.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.camera import Camera
from holo2d.calibrate import _numeric as nm
from holo2d.calibrate.lattice import _directions, _lattice
from holo2d.calibrate.spectra import _subpixel


def _fits(a: np.ndarray, centres: np.ndarray, m: int) -> np.ndarray:
    """Which m x m windows around the centres lie inside the image."""
    h, w = a.shape[:2]
    x0 = np.round(centres[:, 0] - m / 2)
    y0 = np.round(centres[:, 1] - m / 2)
    return (x0 >= 0) & (y0 >= 0) & (x0 + m <= w) & (y0 + m <= h)


def _cells(a: np.ndarray, centres: np.ndarray, m: int) -> np.ndarray:
    """m x m gray samples (whole pixels) around each centre (all inside): (N, m, m)."""
    x0 = np.round(centres[:, 0] - m / 2).astype(int)
    y0 = np.round(centres[:, 1] - m / 2).astype(int)
    yy = y0[:, None, None] + np.arange(m)[None, :, None]
    xx = x0[:, None, None] + np.arange(m)[None, None, :]
    cells = a[yy, xx]
    if cells.ndim == 4:
        cells = cells.astype(np.float32) @ np.full(cells.shape[3], 1.0 / cells.shape[3], np.float32)
    return cells.astype(np.float32, copy=False)


def _neighbour_shift(a: np.ndarray, cam: Camera, max_pairs: int = 300):
    """Content shift between neighbouring micro-images (px), per neighbour direction.

    Micro-images ``k`` and ``k + v`` (v a lattice vector) are cut out
    (central 70 %), divided by the mean micro-image (vignetting), made
    mean-free and Hann-windowed; their normalised cross-power spectra are
    summed over up to ``max_pairs`` pairs and the peak of the inverse
    transform, within half a micro-image, is the shift of the content from
    ``k`` to ``k + v``.  Its component along ``v`` is ``+M`` for inverted and
    ``-M`` for upright micro-images (SPEC §3).  Returns
    ``[(shift along v, peak height), ...]``.
    """
    h, w = a.shape[:2]
    A = _lattice(cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid)
    p = min(np.linalg.norm(A[:, 0]), np.linalg.norm(A[:, 1]))
    m = max(6, int(round(0.7 * p)))
    k0, l0, K, L = cam.complete_range((h, w))
    stride = max(1, int(math.ceil(math.sqrt(K * L / max_pairs))))
    kk, ll = np.meshgrid(np.arange(k0, k0 + K, stride), np.arange(l0, l0 + L, stride))
    base = np.column_stack(cam.centre(kk.ravel(), ll.ravel()))
    win = np.outer(np.hanning(m + 2)[1:-1], np.hanning(m + 2)[1:-1]).astype(np.float32)
    # zero-padded to a fast length of at least 2 m: no lag within the search wraps around
    N = nm.next_fast_len(2 * m)
    c = N // 2
    yy, xx = np.mgrid[-c:N - c, -c:N - c]
    out = []
    for vec in _directions(A, cam.grid)[:2]:
        both = _fits(a, base, m) & _fits(a, base + vec, m)
        if both.sum() < 2:
            out.append((0.0, 0.0))
            continue
        c0 = _cells(a, base[both], m)
        c1 = _cells(a, base[both] + vec, m)
        flat = 0.5 * (c0.mean(axis=0) + c1.mean(axis=0))
        flat = flat + 0.05 * float(flat.mean()) + 1e-6
        n0 = c0 / flat
        n1 = c1 / flat
        n0 = (n0 - n0.mean(axis=(1, 2), keepdims=True)) * win
        n1 = (n1 - n1.mean(axis=(1, 2), keepdims=True)) * win
        e = np.sqrt((n0 ** 2).sum(axis=(1, 2)) * (n1 ** 2).sum(axis=(1, 2))) + 1e-12
        f0 = nm.rfft2(n0, s=(N, N))
        f1 = nm.rfft2(n1, s=(N, N))
        cross = (np.conj(f0) * f1 / e[:, None, None]).mean(axis=0)
        cc = np.fft.fftshift(nm.irfft2(cross, s=(N, N)))
        cc[np.hypot(yy, xx) > 0.45 * m] = -np.inf
        iy, ix = np.unravel_index(np.argmax(cc), cc.shape)
        dy, dx = _subpixel(cc, iy, ix)
        shift = np.array([ix + dx - c, iy + dy - c], float)
        out.append((float(shift @ (vec / np.linalg.norm(vec))), float(cc[iy, ix])))
    return out
