"""Synthetic plenoptic 1.0 raws (micro-lens array in the image plane) with ground truth.

Each micro-image is an image of the main-lens pupil: sample ``(u, v)`` of
micro-lens ``(k, l)`` sees the scene at micro-lens position
``(k + a u, l + a v)`` (``a``: the refocus shift of the scene's plane, in
micro-lenses per sample; 0 = in focus on the micro-lens plane), weighted
by the pupil disc.  The ground truth is the scene sampled once per
micro-lens, which a sub-aperture view (``a = 0``) or a refocus with shift
``a`` (:func:`holo2d.render.plenoptic1.refocus`) recovers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from holo2d.camera import Camera
from holo2d.errors import InputError

__all__ = ["Plenoptic1", "plenoptic1_raw"]


@dataclass
class Plenoptic1:
    """A synthetic plenoptic 1.0 raw, its camera and its ground truth."""

    raw: np.ndarray      #: (L * pitch, K * pitch[, 3]) float32
    gt: np.ndarray       #: (L, K[, 3]) float32: the scene, one pixel per micro-lens
    camera: Camera
    shift: float         #: refocus shift of the scene (micro-lenses per sample)


def plenoptic1_raw(scene: np.ndarray | None = None, *, pitch: int = 15, micro_images=(32, 24),
                   shift: float = 0.0, pupil: float = 0.45, gain: float = 1.0,
                   noise: float = 0.0, seed: int = 0) -> Plenoptic1:
    """Render a plenoptic 1.0 raw of a flat scene.

    Parameters
    ----------
    scene : (H, W[, 3]) array, optional
        The scene; resampled (area average) to one pixel per micro-lens.
        Default: scikit-image's astronaut, gray.
    pitch : int
        Micro-image pitch in pixels (square grid, micro-image (0, 0) centred
        at ``(pitch / 2, pitch / 2)``).
    micro_images : (K, L)
        Micro-lenses per row and per column.
    shift : float
        Refocus shift ``a`` of the scene plane, micro-lenses per sample.
    pupil : float
        Radius of the pupil image as a fraction of the pitch.
    gain : float
        Scale of the raw values (a dim capture: e.g. 0.05).
    noise : float
        Standard deviation of added Gaussian noise (before ``gain``).
    seed : int
        Seed of the noise.
    """
    from scipy.ndimage import map_coordinates
    from skimage.transform import resize

    pitch = int(pitch)
    k, l_ = (int(v) for v in micro_images)
    if pitch < 3 or k < 2 or l_ < 2:
        raise InputError(f"a plenoptic 1.0 raw needs pitch >= 3 and at least 2x2 micro-images, "
                         f"got pitch {pitch}, {k}x{l_}")
    if scene is None:
        from holo2d.synth.catalogue import sample_image
        scene = sample_image("astronaut").mean(-1)
    scene = np.asarray(scene, np.float32)
    gt = resize(scene, (l_, k) + scene.shape[2:], order=1, anti_aliasing=True,
                preserve_range=True).astype(np.float32)
    s = np.arange(pitch) - (pitch - 1) / 2              # sample offsets from the centre
    uu, vv = np.meshgrid(s, s)
    r = np.hypot(uu, vv)
    disc = np.clip(pupil * pitch - r + 0.5, 0.0, 1.0)   # pupil disc, 1 px soft edge
    ky, kx = np.meshgrid(np.arange(l_), np.arange(k), indexing="ij")
    # position seen by sample (u, v) of micro-lens (k, l): (L, K, n, n)
    ys = ky[:, :, None, None] + shift * vv[None, None]
    xs = kx[:, :, None, None] + shift * uu[None, None]
    chans = [gt] if gt.ndim == 2 else [gt[..., c] for c in range(gt.shape[2])]
    out = []
    for ch in chans:
        val = map_coordinates(ch, [ys.ravel(), xs.ravel()], order=1, mode="nearest").reshape(ys.shape)
        out.append(val * disc)
    lf = np.stack(out, -1) if len(out) > 1 else out[0]
    if noise:
        lf = lf + np.random.default_rng(seed).normal(0.0, noise, lf.shape)
    # (L, K, v, u[, C]) -> (L * n, K * n[, C])
    axes = (0, 2, 1, 3) + ((4,) if lf.ndim == 5 else ())
    raw = np.transpose(lf, axes).reshape((l_ * pitch, k * pitch) + lf.shape[4:])
    raw = np.clip(raw * gain, 0.0, 1.0).astype(np.float32)
    cam = Camera(pitch_x=float(pitch), offset_x=pitch / 2, offset_y=pitch / 2)
    return Plenoptic1(raw=raw, gt=gt, camera=cam, shift=float(shift))
