"""Super-resolution against RPBe and TLCT on fine-texture scenes: PSNR/SSIM vs ground truth, time.

Run:  python benchmarks/bench_superres.py [--seeds 101,102,...] [--no-tlct] [--json FILE]
      python benchmarks/bench_superres.py --seeds 107 --gallery docs/gallery   (docs/gallery.md's crops)

Scenes (:func:`fine_scene`, made here, never used to set the constants,
which came from ``random`` seed 11): 3-12 opaque or masked layers, front
first, at patch sizes 0.12-0.38 x the pitch, each textured from one of
three kinds of source, at one texel per X pixel so that the detail is as
fine as the X plane:

* scikit-image sample images (gravel, grass, brick, text, camera, rocket,
  coffee, astronaut, chelsea), tiled by mirroring at their own resolution;
* procedural noise: a sum of octaves of smoothed white noise, per channel;
* text: random characters drawn with Pillow's bundled font.

Cameras: hexagonal grids of pitch 26 and 32 (regular rows), upright and
inverted, circular micro-images (synth ``aperture`` 0.9), alternating with
the seed.  The raw is written as an 8-bit PNG and read back, so every
method sees the same 8-bit samples.

Scoring follows the TLCT comparison (``/work/wt/tlct/compare.py``): the
ground-truth frame, one pitch of border cut, cut further to the rectangle
TLCT covers; PSNR and SSIM (RGB, data range 1) at full size (r1.0, the X
plane, about the raw's resolution) and after an exact area downscale of
that rectangle to 0.35 (r0.35).  Times are wall seconds per call in this
process, RPBe and super-resolution alternated, best of 2.

Measured (load average about 5-9 on 2 cores, so the times are noisy; TLCT
v1.7.0, ``--mode one``; 4 CG steps; seeds 101-106, in this order)::

    | seed | pitch | inv | layers | M | RPBe r1.0 dB / SSIM | superres r1.0 | TLCT r1.0 | RPBe r0.35 dB | superres r0.35 | TLCT r0.35 | time RPBe / superres s |
    |---|---|---|---|---|---|---|---|---|---|---|---|
    | 103 | 26 | y | 9 | 3.4-9.8 | 16.51 / 0.328 | 16.74 / 0.366 | 15.53 / 0.199 | 21.52 | 21.81 | 19.41 | 0.045 / 0.527 |
    | 104 | 32 |  | 7 | 4.2-11.1 | 15.67 / 0.264 | 15.93 / 0.312 | 14.87 / 0.195 | 21.14 | 21.57 | 19.00 | 0.130 / 2.433 |
    | 105 | 26 |  | 10 | 3.3-9.8 | 15.81 / 0.269 | 15.95 / 0.317 | 15.08 / 0.176 | 21.36 | 21.61 | 19.48 | 0.110 / 1.362 |
    | 106 | 32 | y | 11 | 4.1-12.1 | 15.90 / 0.291 | 16.21 / 0.351 | 14.94 / 0.158 | 21.57 | 22.08 | 19.20 | 0.091 / 1.112 |
    | 101 | 26 |  | 10 | 3.3-9.8 | 20.02 / 0.585 | 20.42 / 0.609 | 18.81 / 0.477 | 23.82 | 24.45 | 21.59 | 0.061 / 0.789 |
    | 102 | 32 | y | 11 | 4.7-12.1 | 15.15 / 0.284 | 15.20 / 0.310 | 14.77 / 0.195 | 22.51 | 22.72 | 21.25 | 0.108 / 1.435 |

Super-resolution over RPBe: +0.05 to +0.40 dB, SSIM +0.02 to +0.06 at r1.0;
over TLCT: +0.4 to +1.6 dB, SSIM +0.11 to +0.19 at r1.0, +1.5 to +2.9 dB at
r0.35; 12-19x RPBe's time.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

import numpy as np
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from holo2d.camera import Camera, light_field
from holo2d.io import read_image, write_image
from holo2d.preprocess import preprocess
from holo2d.render.rpbe import rpbe
from holo2d.render.superres import superres
from holo2d.synth.catalogue import _Canvas, sample_image
from holo2d.synth.layers import Scene
from holo2d.synth.render import area_average, ground_truth, render_raw

TLCT_DIR = "/work/wt/tlct"
IMAGES = ("gravel", "grass", "brick", "text", "camera", "rocket", "coffee", "astronaut", "chelsea")


def _tile(img, size, rng):
    """``img`` mirrored and tiled to ``size`` at its own resolution, from a random phase."""
    th, tw = size
    reps = (math.ceil(th / img.shape[0]) + 2, math.ceil(tw / img.shape[1]) + 2)
    block = np.concatenate([img, img[::-1]], 0)
    block = np.concatenate([block, block[:, ::-1]], 1)
    big = np.tile(block, (reps[0], reps[1]) + (1,) * (img.ndim - 2))
    y, x = rng.integers(0, img.shape[0]), rng.integers(0, img.shape[1])
    return big[y:y + th, x:x + tw]


def _noise(size, rng):
    """Octaves of smoothed white noise, per channel, in [0, 1]."""
    from scipy import ndimage

    out = np.zeros(size + (3,), np.float32)
    for c in range(3):
        acc = np.zeros(size, np.float32)
        for octave, amp in ((0.7, 1.0), (1.5, 0.8), (3.0, 0.6), (8.0, 0.5)):
            acc += amp * ndimage.gaussian_filter(rng.standard_normal(size).astype(np.float32), octave) \
                * octave
        acc = (acc - acc.mean()) / (acc.std() + 1e-6)
        out[..., c] = np.clip(0.5 + 0.18 * acc, 0, 1)
    return out


def _text(size, rng):
    """Random dark characters on a light ground (Pillow's bundled font)."""
    from PIL import Image, ImageDraw, ImageFont

    th, tw = size
    bg = tuple(int(v) for v in rng.integers(170, 250, 3))
    fg = tuple(int(v) for v in rng.integers(0, 80, 3))
    img = Image.new("RGB", (tw, th), bg)
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    chars = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
    for y in range(0, th, 11):
        line = "".join(chars[int(i)] for i in rng.integers(0, len(chars), tw // 6 + 1))
        draw.text((int(rng.integers(-5, 1)), y), line, fill=fg, font=font)
    return np.asarray(img, np.float32) / 255.0


def fine_scene(shape, mu, seed):
    """A random stack of 3-12 fine-texture layers (module docstring)."""
    rng = np.random.default_rng([seed, 35])
    n = int(rng.integers(3, 13))
    free = max(0.26 - 0.015 * (n - 1), 0.02)
    fr = 0.12 + np.sort(rng.uniform(0, free, n)) + 0.015 * np.arange(n)
    ms = [float(f * mu) for f in fr[::-1]]
    cv = _Canvas.make(shape, mu, min(ms), 0.0, False)
    h, w = shape
    layers = []
    for i in range(n):
        kind = int(rng.integers(3))
        if kind == 0:
            name = IMAGES[int(rng.integers(len(IMAGES)))]
            tex = cv.colour(_tile(sample_image(name), cv.size, rng))
        elif kind == 1:
            name, tex = "noise", _noise(cv.size, rng)
        else:
            name, tex = "text", _text(cv.size, rng)
        tex = np.ascontiguousarray(tex, np.float32)
        if i == n - 1:
            layers.append(cv.layer(tex, ms[i], None, name))
            continue
        alpha = np.zeros(cv.size, np.float32)
        for _ in range(int(rng.integers(1, 3))):
            cu, cv_ = rng.uniform(0.1, 0.9, 2)
            if rng.integers(2):
                ru, rv = rng.uniform(0.06, 0.22, 2) * min(h, w)
                alpha = np.maximum(alpha, cv.ellipse(cu, cv_, ru, rv, float(rng.uniform(-90, 90))))
            else:
                du, dv = rng.uniform(0.06, 0.2, 2)
                alpha = np.maximum(alpha, cv.rectangle(cu - du, cv_ - dv, cu + du, cv_ + dv))
        layers.append(cv.layer(tex, ms[i], alpha, name))
    return Scene(tuple(layers), "fine", "fine-texture layers", {"seed": int(seed)})


def camera_for(seed):
    """Hex, pitch 26 or 32, upright or inverted, alternating with the seed."""
    pitch = 26.0 if seed % 2 else 32.0
    return Camera(pitch_x=pitch, pitch_y=pitch * math.sqrt(3) / 2, grid="hex",
                  offset_x=pitch / 2, offset_y=pitch * math.sqrt(3) / 4, inverted=bool((seed // 2) % 2))


def _rect(cover, border):
    """The largest centred rectangle inside ``cover`` with ``border`` cut: (r0, r1, c0, c1)."""
    h, w = cover.shape
    r0, r1, c0, c1 = border, h - border, border, w - border
    while r1 - r0 > 8 and c1 - c0 > 8 and not cover[r0:r1, c0:c1].all():
        sub = cover[r0:r1, c0:c1]
        bad = [(~sub[0]).sum(), (~sub[-1]).sum(), (~sub[:, 0]).sum(), (~sub[:, -1]).sum()]
        j = int(np.argmax(bad))
        if j == 0:
            r0 += 1
        elif j == 1:
            r1 -= 1
        elif j == 2:
            c0 += 1
        else:
            c1 -= 1
    return r0, r1, c0, c1


def _scores(gt, img, rect):
    r0, r1, c0, c1 = rect
    a, b = gt[r0:r1, c0:c1].astype(np.float64), np.clip(img[r0:r1, c0:c1], 0, 1).astype(np.float64)
    full = (peak_signal_noise_ratio(a, b, data_range=1.0),
            structural_similarity(a, b, channel_axis=2, data_range=1.0))
    hh, ww = a.shape[:2]
    small = (max(8, round(0.35 * hh)), max(8, round(0.35 * ww)))
    ext = (0.0, 0.0, float(ww), float(hh))
    sa, sb = area_average(a, (0, 0), ext, small), area_average(b, (0, 0), ext, small)
    low = (peak_signal_noise_ratio(sa, sb, data_range=1.0),
           structural_similarity(sa, sb, channel_axis=2, data_range=1.0))
    return tuple(float(v) for v in full + low)


def gallery(seed, folder, size=160, micro=(22, 20)):
    """Crops of the raw, RPBe, super-resolved and ground truth of one scene, 2x nearest."""
    cam = camera_for(seed)
    K, L = micro
    shape = (int(math.ceil((L - 1) * cam.pitch_y + cam.pitch_y + 1)),
             int(math.ceil((K - 1) * cam.pitch_x + 1.5 * cam.pitch_x + 1)))
    scene = fine_scene(shape, float(np.mean(cam.mu)), seed)
    raw = render_raw(scene, cam, shape, aperture=0.9)
    gt = ground_truth(scene, cam, shape)
    lf = light_field(preprocess(raw, cam), cam)
    img_r, img_s = rpbe(lf), superres(lf)
    x0, y0 = (int(v) for v in lf.extent[:2])
    r0, c0 = (gt.shape[0] - size) // 2, (gt.shape[1] - size) // 2
    crops = {"raw": raw[y0 + r0:y0 + r0 + size, x0 + c0:x0 + c0 + size]}
    for name, img in (("rpbe", img_r), ("superres", img_s), ("gt", gt)):
        crops[name] = img[r0:r0 + size, c0:c0 + size]
    os.makedirs(folder, exist_ok=True)
    out = {}
    for name, img in crops.items():
        big = np.repeat(np.repeat(np.clip(img, 0, 1), 2, 0), 2, 1)
        path = os.path.join(folder, f"superres_{name}.png")
        write_image(path, big)
        out[name] = path
    rect = (r0, r0 + size, c0, c0 + size)
    return out, _scores(gt, img_r, rect)[:2], _scores(gt, img_s, rect)[:2]


def run_case(seed, tlct=True, micro=(22, 20)):
    cam = camera_for(seed)
    K, L = micro
    shape = (int(math.ceil((L - 1) * cam.pitch_y + cam.pitch_y + 1)),
             int(math.ceil((K - 1) * cam.pitch_x + 1.5 * cam.pitch_x + 1)))
    scene = fine_scene(shape, float(np.mean(cam.mu)), seed)
    raw = render_raw(scene, cam, shape, aperture=0.9)
    gt = ground_truth(scene, cam, shape)
    with tempfile.TemporaryDirectory() as tmp:
        rp, cp = os.path.join(tmp, "raw.png"), os.path.join(tmp, "camera.toml")
        write_image(rp, raw)
        cam.save(cp)
        raw8 = read_image(rp)
        lf = light_field(preprocess(raw8, cam), cam)
        t_r, t_s = [], []
        for _ in range(2):
            t = time.perf_counter()
            img_r = rpbe(lf)
            t_r.append(time.perf_counter() - t)
            t = time.perf_counter()
            img_s = superres(lf)
            t_s.append(time.perf_counter() - t)
        if img_r.shape != gt.shape:
            raise SystemExit(f"output {img_r.shape} != gt {gt.shape}")
        cover = np.ones(gt.shape[:2], bool)
        img_t = None
        if tlct:
            sys.path.insert(0, TLCT_DIR)
            import run_tlct

            img_t, cover, _ = run_tlct.run(rp, cp, os.path.join(tmp, "tlct.png"), mode="one",
                                           gt_frame=True, verbose=False)
    rect = _rect(cover, int(math.ceil(cam.pitch_x)))
    row = {"seed": seed, "pitch": cam.pitch_x, "inverted": cam.inverted, "layers": len(scene.layers),
           "m_range": [round(v, 2) for v in scene.m_range],
           "textures": [l.name for l in scene.layers], "rect": list(rect),
           "rpbe": _scores(gt, img_r, rect), "superres": _scores(gt, img_s, rect),
           "t_rpbe": min(t_r), "t_superres": min(t_s)}
    if img_t is not None:
        row["tlct"] = _scores(gt, img_t, rect)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="101,102,103,104,105,106")
    ap.add_argument("--no-tlct", action="store_true")
    ap.add_argument("--json")
    ap.add_argument("--gallery", metavar="FOLDER", help="write the gallery crops of the first seed")
    args = ap.parse_args(argv)
    if args.gallery:
        paths, r, s_ = gallery(int(args.seeds.split(",")[0]), args.gallery)
        print(f"crop: RPBe {r[0]:.2f} dB / {r[1]:.3f}, superres {s_[0]:.2f} dB / {s_[1]:.3f}; {paths}")
        return
    rows = []
    print("| seed | pitch | inv | layers | M | RPBe r1.0 dB / SSIM | superres r1.0 | TLCT r1.0 | "
          "RPBe r0.35 dB | superres r0.35 | TLCT r0.35 | time RPBe / superres s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for s in (int(v) for v in args.seeds.split(",")):
        r = run_case(s, tlct=not args.no_tlct)
        rows.append(r)
        t = r.get("tlct", (float("nan"),) * 4)
        print(f"| {s} | {r['pitch']:g} | {'y' if r['inverted'] else ''} | {r['layers']} | "
              f"{r['m_range'][0]:.1f}-{r['m_range'][1]:.1f} | "
              f"{r['rpbe'][0]:.2f} / {r['rpbe'][1]:.3f} | {r['superres'][0]:.2f} / {r['superres'][1]:.3f} | "
              f"{t[0]:.2f} / {t[1]:.3f} | {r['rpbe'][2]:.2f} | {r['superres'][2]:.2f} | {t[2]:.2f} | "
              f"{r['t_rpbe']:.3f} / {r['t_superres']:.3f} |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
