"""Synthetic raws for the calibration sweep (shared by the test and the benchmark).

A case is a camera (pitch, rotation, offset, grid, inversion), a scene of
:mod:`holo2d.synth`, sensor noise and micro-lens vignetting; the raw holds
about 24 micro-images across its height (at least 480, at most ``max_side`` px).
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.camera import Camera

SCENES = ("three_planes", "slanted", "random", "plane")


def make_case(i: int, pitch: float, rotation: float, *, grid: str, inverted: bool, noise: float,
              vignetting: float, max_side: int = 1200, cells: int = 24, seed: int = 0,
              aperture: float = 0.0, bayer: bool = False, scene: str | None = None,
              shape: tuple | None = None) -> dict:
    """One sweep case (a dict of the synthesize arguments and the true camera).

    ``aperture`` > 0 renders circular micro-images of that radius (relative to
    half the pitch) with dark gaps between them; ``bayer`` an RGGB mosaic.
    """
    rng = np.random.default_rng([seed, i])
    py = pitch * math.sqrt(3) / 2 if grid == "hex" else pitch
    cam = Camera(pitch_x=pitch, grid=grid, inverted=inverted, rotation=rotation,
                 offset_x=float(rng.uniform(0, pitch)), offset_y=float(rng.uniform(0, py)))
    h = int(np.clip(cells * pitch, 480, max_side))
    extra = (f"-a{aperture:.2f}" if aperture else "") + ("-bayer" if bayer else "")
    return {"id": f"{i:02d}-{grid}-p{pitch:.2f}-r{rotation:+.2f}-{'inv' if inverted else 'up'}"
                  f"-n{noise}-v{vignetting}{extra}",
            "scene": scene or SCENES[i % len(SCENES)], "camera": cam,
            "shape": shape or (h, int(round(1.3 * h))), "noise": noise, "vignetting": vignetting,
            "seed": i, "aperture": aperture, "bayer": bayer}


def ci_cases() -> list[dict]:
    """The ten cases of the test sweep: pitch 12-80, rotation -3..3, both grids and signs."""
    pitches = [12.3, 16.9, 22.6, 29.4, 36.1, 43.8, 51.2, 58.7, 66.5, 79.4]
    rotations = [-2.8, 1.9, -0.6, 2.4, -1.7, 0.3, -2.2, 2.9, -1.1, 0.8]
    inverted = [False, True, True, False, False, True, True, False, False, True]
    noise = [0.0, 0.01, 0.02, 0.01, 0.0, 0.02, 0.01, 0.0, 0.02, 0.01]
    vignetting = [0.0, 0.2, 0.4, 0.0, 0.2, 0.4, 0.0, 0.2, 0.4, 0.2]
    return [make_case(i, p, r, grid=("square", "hex")[i % 2], inverted=inv, noise=n, vignetting=v)
            for i, (p, r, inv, n, v) in enumerate(zip(pitches, rotations, inverted, noise, vignetting))]


def random_cases(n: int, seed: int = 1, max_side: int = 2000, apertures: bool = False) -> list[dict]:
    """``n`` random cases for the benchmark sweep.

    With ``apertures`` half of them (drawn from a second generator, so that
    the cameras and scenes are those of the plain sweep of the same seed)
    get circular micro-images, radius 0.8-0.95 of half the pitch.
    """
    rng = np.random.default_rng(seed)
    rng_a = np.random.default_rng([seed, 16])
    out = []
    for i in range(n):
        ap = float(rng_a.uniform(0.8, 0.95)) if rng_a.random() < 0.5 else 0.0
        out.append(make_case(i, float(rng.uniform(12, 80)), float(rng.uniform(-3, 3)),
                             grid=("square", "hex")[int(rng.integers(2))], inverted=bool(rng.integers(2)),
                             noise=float(rng.choice([0.0, 0.01, 0.02])),
                             vignetting=float(rng.choice([0.0, 0.2, 0.4])), max_side=max_side, seed=seed,
                             aperture=ap if apertures else 0.0))
    return out


def circular_cases(n: int, seed: int = 1) -> list[dict]:
    """``n`` raws of the circular class: hexagonal circular micro-images with dark gaps.

    Pitch 32 x 27.71, 40 x 31 micro-images, the three-planes or the slanted
    scene, upright and inverted; radius 0.8-0.95 of half the pitch,
    vignetting 0-0.4, noise 0-0.02, a Bayer mosaic in a third of them,
    rotation 0 (as ``holo2d synth`` writes them) in half and up to 1.5
    degrees in the others, random offsets.
    """
    rng = np.random.default_rng([seed, 32])
    out = []
    for i in range(n):
        rot = 0.0 if i % 2 == 0 else float(rng.uniform(-1.5, 1.5))
        out.append(make_case(i, 32.0, rot, grid="hex", inverted=bool(rng.integers(2)),
                             noise=float(rng.choice([0.0, 0.01, 0.02])),
                             vignetting=float(rng.choice([0.0, 0.2, 0.4])), seed=seed,
                             aperture=float(rng.uniform(0.8, 0.95)), bayer=bool(rng.random() < 1 / 3),
                             scene=("three_planes", "slanted")[i % 2],
                             shape=(int(round(31 * 32 * math.sqrt(3) / 2)), 40 * 32)))
    return out


def render(case: dict):
    """The raw image of a case (``holo2d.synth.synthesize``)."""
    from holo2d.synth import synthesize

    return synthesize(case["scene"], camera=case["camera"], shape=case["shape"], seed=case["seed"],
                      noise=case["noise"], vignetting=case["vignetting"], supersample=2,
                      aperture=case.get("aperture", 0.0), bayer=case.get("bayer", False))


def errors(found: Camera, true: Camera) -> dict:
    """Pitch (max over x, y), rotation and offset errors; the offset modulo the lattice.

    Offsets are compared in raw-image coordinates (the crop added back).
    """
    t = math.radians(true.rotation)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    A = R @ np.array([[true.pitch_x, true.pitch_x / 2 if true.grid == "hex" else 0.0], [0.0, true.pitch_y]])
    d = (np.array([found.offset_x + found.crop[2], found.offset_y + found.crop[0]])
         - np.array([true.offset_x + true.crop[2], true.offset_y + true.crop[0]]))
    n = np.round(np.linalg.solve(A, d))
    off = min(float(np.hypot(*(d - A @ (n + (i, j))))) for i in (-1, 0, 1) for j in (-1, 0, 1))
    return {"pitch": max(abs(found.pitch_x - true.pitch_x), abs(found.pitch_y - true.pitch_y)),
            "rotation": abs(found.rotation - true.rotation), "offset": off,
            "grid": found.grid == true.grid, "inverted": found.inverted == true.inverted}


def on_true_origin(found: Camera, true: Camera) -> Camera:
    """The detected grid on the whole raw, its origin at its micro-image nearest the true origin.

    The same lattice can start at any of its micro-images; an extraction's
    output frame follows the origin (on hexagonal grids an origin one row
    down shifts the output by half a micro-image), so a comparison with the
    ground truth of ``true`` needs the same origin.
    """
    up, _, left, _ = found.crop
    cam = found.replace(crop=(0, 0, 0, 0), offset_x=found.offset_x + left, offset_y=found.offset_y + up)
    x0, y0 = true.centre(0, 0)
    x0, y0 = x0 + true.crop[2], y0 + true.crop[0]
    t = math.radians(cam.rotation)
    dx, dy = x0 - cam.offset_x, y0 - cam.offset_y
    u, v = math.cos(t) * dx + math.sin(t) * dy, -math.sin(t) * dx + math.cos(t) * dy
    l0, k0 = round(v / cam.pitch_y), round(u / cam.pitch_x)
    best = min(((k, l) for k in range(k0 - 2, k0 + 3) for l in range(l0 - 2, l0 + 3)),
               key=lambda kl: math.dist(cam.centre(*kl), (x0, y0)))
    x, y = cam.centre(*best)
    return cam.replace(offset_x=float(x), offset_y=float(y))


def dapbe_psnr(synthetic, cameras, height: int = 200) -> list:
    """PSNR (dB) against the ground truth of DAPBe with each of ``cameras``.

    The width of an extraction follows the aspect of its X plane (thesis
    Eq. 21), which a pitch a few thousandths of a pixel off can round to
    one pixel more or less; such an output is resized to the ground
    truth's shape (the same frame, a 0.3 % scale) before comparing.  An
    output of another shape still (a wrong grid), or micro-images too small
    for DAPBe, give NaN.
    """
    import holo2d
    from holo2d.metrics import psnr
    from skimage.transform import resize

    from holo2d.errors import InputError

    gt = synthetic.gt(out_height=height)
    out = []
    for cam in cameras:
        try:
            img = holo2d.dapbe(holo2d.prepare(synthetic.raw, cam), out_height=height)
        except InputError:      # micro-images too small for DAPBe's templates
            out.append(float("nan"))
            continue
        if img.shape != gt.shape and abs(img.shape[1] - gt.shape[1]) <= 0.01 * gt.shape[1] + 1:
            img = resize(img, gt.shape, order=1, anti_aliasing=False, preserve_range=True).astype(img.dtype)
        # another frame altogether (a wrong grid): no comparison
        out.append(psnr(img, gt) if img.shape == gt.shape else float("nan"))
    return out


def strip_slant(inverted: bool, *, seed: int = 0, pitch: float = 33.0, cols: int = 30, rows: int = 22,
                strips: int = 4, m_range=(4.0, 15.0), noise: float = 0.01, supersample: int = 2):
    """A square raw of ``cols x rows`` micro-images (pitch 33, centres at 16.5 + 33 k) whose
    depth is slanted strip by strip: the patch size ``M`` ramps across each of ``strips``
    vertical strips side by side, up in one and down in the next, each over its own part of
    ``m_range`` (seeded), so that the content repeat ``p +- M`` changes across the image and
    jumps at the strip borders.  Returns ``(raw, true camera)``."""
    from holo2d.synth.catalogue import _Canvas, sample_image
    from holo2d.synth.layers import Scene
    from holo2d.synth.render import render_raw

    cam = Camera(pitch_x=pitch, offset_x=pitch / 2, offset_y=pitch / 2, inverted=inverted)
    shape = (int(rows * pitch), int(cols * pitch))
    rng = np.random.default_rng([seed, 0x5171])
    lo, hi = m_range
    cv = _Canvas.make(shape, 0.5 * sum(cam.mu), lo, 0.0, False)
    u, v = cv.grid()
    u = np.broadcast_to(u, np.broadcast_shapes(u.shape, v.shape))
    k = np.clip(np.floor(u * strips), 0, strips - 1).astype(int)
    t = u * strips - k                                   # 0..1 across each strip
    ends = rng.uniform(lo, hi, size=(strips, 2))
    ends.sort(axis=1)
    ends[1::2] = ends[1::2, ::-1]                       # up in one strip, down in the next
    mmap = (ends[k, 0] + (ends[k, 1] - ends[k, 0]) * np.clip(t, 0, 1)).astype(np.float32)
    mmap = np.clip(mmap + 0.0 * v, lo, hi).astype(np.float32)
    scene = Scene((cv.layer(cv.fit(sample_image("chelsea")), mmap, None, "chelsea in slanted strips"),),
                  "strip_slant", "slanted strips", {})
    raw = render_raw(scene, cam, shape, supersample, rng=np.random.default_rng([seed, 0x5EED]), noise=noise)
    return raw, cam
