"""Rebuild holo2d's extraction-quality index ``hiq`` (``holo2d.metrics.hiq``) from diverse content.

Held-out protocol (fixed before any feature or hyper-parameter was chosen)
--------------------------------------------------------------------------
Every training scene has a *content source* and a *camera family*:

content sources (:data:`SOURCES`)
    ``photo``    scikit-image's natural photographs and photographed textures;
    ``noise``    procedural spectral noise (fractional Brownian, 1/f^beta, coloured);
    ``pattern``  gratings, checkers, plaids, dots and warped stripes;
    ``text``     text and line art (Pillow's font, lines, polygon outlines);
    ``smooth``   gradients and low-texture regions (soft blobs, very smooth noise);
    ``synth``    :func:`holo2d.synth.synthesize`'s scenes, rendered by
                 :mod:`holo2d.synth.render` (the generator the methods were designed with);
    ``cells``    Voronoi cell mosaics (flat cells, dark cracks, speckle).
camera families (:data:`CAMERA_FAMILIES`)
    ``square-upright``, ``square-inverted``, ``hex-upright``, ``hex-inverted``
    (grid x Keplerian inversion; pitch 14-80 px, circular or square apertures,
    vignetting, noise, blur and JPEG vary inside every family).

The **final test set** is every scene whose source is :data:`FINAL_SOURCE`
(``cells``) *or* whose camera family is :data:`FINAL_CAMERA` (``hex-inverted``).
These scenes are rendered with the rest but are never fitted on and never
scored while features, target or hyper-parameters are chosen: ``fit`` leaves
them out, and only ``final`` (run once, for the shipped model) rates them.
Development figures are leave-one-source-out and leave-one-camera-family-out
folds on the remaining scenes (scikit-learn's ``LeaveOneGroupOut``).  The real
capture georgiev_253a is a check only (docs/metrics.md), never training data.

Stages (cached under ``--cache``, default ``/tmp/holo2d-hiq-diverse``; a
rerun redoes only what is missing)::

    nice -n 10 python tools/train_hiq.py all --write --report src/holo2d/metrics/data/hiq_cv.json

runs, in turn:

``data``
    renders every scene of :func:`scene_list` (:func:`render_scene`: the raw,
    11 extractions, the ground truth) and computes the hiq features, SSIM and
    NIQE of every render (``--parts N --part i`` for parallel processes);
``reproject``
    the raw-referenced score of every render
    (:func:`holo2d.metrics.reprojection_score`);
``fit``
    the development folds (leave one source out, leave one camera family
    out; ``--variants`` compares the feature sets);
``final``
    fits the shipped model on every development scene, rates the final set
    once and, with ``--write``, writes ``src/holo2d/metrics/data/hiq_model.npz``;
``check``
    rates georgiev_253a's outputs at 1080 lines.

scikit-learn fits the model (:func:`fit_hgb`); the trees are exported to
NumPy node arrays (:func:`export_trees`) so that ``hiq`` predicts without it.
"""
from __future__ import annotations

#: the content sources of the training scenes (module docstring)
SOURCES = ("photo", "noise", "pattern", "text", "smooth", "synth", "cells")
#: the camera families (grid x inversion)
CAMERA_FAMILIES = ("square-upright", "square-inverted", "hex-upright", "hex-inverted")
#: the content source held out as the final test set
FINAL_SOURCE = "cells"
#: the camera family held out as the final test set
FINAL_CAMERA = "hex-inverted"

import argparse
import importlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "src" / "holo2d" / "metrics" / "data"
MASTER_SEED = 30
N_SCENES = 196
CACHE = "/tmp/holo2d-hiq-diverse"
#: scikit-image's photographs and photographed textures (``photo``)
PHOTOS = ("astronaut", "chelsea", "coffee", "rocket", "stereo_motorcycle", "hubble_deep_field",
          "retina", "immunohistochemistry", "coins", "moon", "camera", "brick", "gravel", "grass",
          "cell", "clock", "page")
#: the project's own scenes (``synth``)
SYNTH_SCENES = ("random", "three_planes", "slanted", "smooth", "periodic", "plane")


# --------------------------------------------------------------------------- content sources

def _norm(a, lo=0.03, hi=0.97):
    a = np.asarray(a, np.float64)
    a = (a - a.min()) / (a.max() - a.min() + 1e-12)
    return (lo + (hi - lo) * a).astype(np.float32)


def _colourise(g, rng, gray):
    """A gray field mapped to two or three random colours (or left gray)."""
    if gray:
        return g
    cols = rng.uniform(0.05, 0.95, (3, 3))
    t = g[..., None]
    out = np.where(t < 0.5, cols[0] + (cols[1] - cols[0]) * (2 * t), cols[1] + (cols[2] - cols[1]) * (2 * t - 1))
    return np.clip(out, 0, 1).astype(np.float32)


def _spectral(shape, beta, rng):
    """Gaussian noise with a ``1 / f^beta`` power spectrum (fractional Brownian surface)."""
    h, w = shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    amp = f ** (-beta / 2)
    amp[0, 0] = 0
    spec = (rng.standard_normal(amp.shape) + 1j * rng.standard_normal(amp.shape)) * amp
    return np.fft.irfft2(spec, s=(h, w))


def content_photo(shape, rng, gray):
    from skimage import data, transform
    name = PHOTOS[int(rng.integers(len(PHOTOS)))]
    img = getattr(data, name)()
    img = np.asarray(img[0] if name == "stereo_motorcycle" else img, np.float64)
    if img.max() > 1.5:
        img = img / (65535.0 if img.max() > 255 else 255.0)
    if img.ndim == 3:
        img = img[..., :3]
    h, w = shape
    s = max(h / img.shape[0], w / img.shape[1]) * rng.uniform(1.0, 1.8)
    if s < 1:
        img = transform.rescale(img, s, anti_aliasing=True, channel_axis=2 if img.ndim == 3 else None)
    else:
        img = transform.rescale(img, s, order=1, channel_axis=2 if img.ndim == 3 else None)
    r0 = int(rng.integers(0, img.shape[0] - h + 1))
    c0 = int(rng.integers(0, img.shape[1] - w + 1))
    img = img[r0:r0 + h, c0:c0 + w]
    if rng.random() < 0.5:
        img = img[:, ::-1]
    if img.ndim == 2 and not gray:
        img = _colourise(_norm(img), rng, False) if rng.random() < 0.3 else np.repeat(img[..., None], 3, 2)
    elif img.ndim == 3 and gray:
        img = img.mean(axis=2)
    return np.clip(img, 0, 1).astype(np.float32)


def content_noise(shape, rng, gray):
    beta = rng.uniform(1.2, 3.0)
    if gray:
        return _norm(_spectral(shape, beta, rng))
    mix = rng.uniform(0.2, 1.0, (3, 3))
    chans = [_spectral(shape, beta, rng) for _ in range(3)]
    return np.stack([_norm(sum(mix[i, j] * chans[j] for j in range(3))) for i in range(3)], axis=2)


def content_pattern(shape, rng, gray):
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    kind = int(rng.integers(5))
    t = rng.uniform(0, np.pi)
    u = x * np.cos(t) + y * np.sin(t)
    v = -x * np.sin(t) + y * np.cos(t)
    period = rng.uniform(4, 30)
    if kind == 0:      # sum of gratings
        g = sum(np.sin(2 * np.pi * (x * np.cos(a) + y * np.sin(a)) / p + rng.uniform(0, 6))
                for a, p in zip(rng.uniform(0, np.pi, 3), rng.uniform(4, 30, 3)))
    elif kind == 1:    # checker
        g = ((np.floor(u / period) + np.floor(v / period)) % 2).astype(np.float64)
    elif kind == 2:    # plaid
        g = (np.sin(2 * np.pi * u / period) > rng.uniform(-0.5, 0.5)) * 0.5 + \
            (np.sin(2 * np.pi * v / rng.uniform(4, 30)) > rng.uniform(-0.5, 0.5)) * 0.5
    elif kind == 3:    # dots
        r = rng.uniform(0.2, 0.45) * period
        g = (np.hypot((u % period) - period / 2, (v % period) - period / 2) < r).astype(np.float64)
    else:              # warped stripes
        warp = _spectral(shape, 3.0, rng)
        warp = warp / (warp.std() + 1e-9) * rng.uniform(2, 10)
        g = np.sin(2 * np.pi * (u + warp) / period)
    from scipy import ndimage
    g = ndimage.gaussian_filter(g.astype(np.float64), rng.uniform(0.3, 1.0))
    return _colourise(_norm(g), rng, gray)


def content_text(shape, rng, gray):
    from PIL import Image, ImageDraw, ImageFont
    h, w = shape
    bg = tuple(int(v) for v in rng.integers(150, 256, 3)) if rng.random() < 0.7 else \
        tuple(int(v) for v in rng.integers(0, 90, 3))
    im = Image.new("RGB", (w, h), bg)
    dr = ImageDraw.Draw(im)
    words = ("holoscopic", "plenoptic", "focus", "Lorem ipsum dolor", "sit amet", "0123456789",
             "ABCDEFGHIJ", "the quick brown fox", "jumps over", "micro-lens", "MTF", "x = c + s")
    ink = lambda: tuple(int(v) for v in (255 - np.array(bg) + rng.integers(-60, 60, 3)).clip(0, 255))
    y = int(rng.integers(0, 10))
    while y < h:
        size = int(rng.integers(9, 42))
        font = ImageFont.load_default(size=size)
        x = int(rng.integers(-20, 20))
        while x < w:
            txt = words[int(rng.integers(len(words)))]
            dr.text((x, y), txt, fill=ink(), font=font)
            x += int(font.getlength(txt)) + int(rng.integers(5, 30))
        y += int(size * rng.uniform(1.1, 1.8))
    for _ in range(int(rng.integers(3, 15))):        # line art
        pts = [tuple(int(v) for v in (rng.integers(0, w), rng.integers(0, h))) for _ in range(int(rng.integers(2, 6)))]
        dr.line(pts, fill=ink(), width=int(rng.integers(1, 4)))
    for _ in range(int(rng.integers(0, 6))):
        c = rng.integers(0, [w, h]); r = int(rng.integers(5, 60))
        dr.ellipse([int(c[0]) - r, int(c[1]) - r, int(c[0]) + r, int(c[1]) + r], outline=ink(),
                   width=int(rng.integers(1, 4)))
    a = np.asarray(im, np.float32) / 255.0
    return a.mean(axis=2) if gray else a


def content_smooth(shape, rng, gray):
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    t = rng.uniform(0, 2 * np.pi)
    g = (x * np.cos(t) + y * np.sin(t)) / max(h, w)
    if rng.random() < 0.5:
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        g = g + rng.uniform(0.5, 2) * np.hypot(x - cx, y - cy) / max(h, w)
    g = g + rng.uniform(0.2, 1.0) * _norm(_spectral(shape, rng.uniform(3.5, 4.5), rng))
    for _ in range(int(rng.integers(0, 5))):
        cx, cy, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(10, 80)
        g = g + rng.uniform(-0.4, 0.4) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * r * r))
    g = _norm(g, *sorted(rng.uniform(0.1, 0.9, 2)))
    out = _colourise(_norm(g), rng, gray)
    lo_, hi_ = sorted(rng.uniform(0.05, 0.95, 2))
    return (lo_ + (hi_ - lo_) * out).astype(np.float32)


def content_cells(shape, rng, gray):
    from scipy import ndimage, spatial
    h, w = shape
    n = int(rng.integers(20, 400))
    pts = np.column_stack([rng.uniform(0, h, n), rng.uniform(0, w, n)])
    yy, xx = np.mgrid[0:h, 0:w]
    d, lab = spatial.cKDTree(pts).query(np.column_stack([yy.ravel(), xx.ravel()]), k=2)
    lab = lab[:, 0].reshape(h, w)
    crack = (d[:, 1] - d[:, 0]).reshape(h, w)
    cols = rng.uniform(0.1, 0.95, (n, 1 if gray else 3))
    img = cols[lab]
    width = rng.uniform(0.5, 3.0)
    img = img * (1 - rng.uniform(0.4, 0.9) * np.exp(-(crack / width) ** 2))[..., None]
    img = img + rng.uniform(0, 0.08) * rng.standard_normal(img.shape)
    img = ndimage.gaussian_filter(img, (0.6, 0.6, 0))
    img = np.clip(img, 0, 1).astype(np.float32)
    return img[..., 0] if gray else img


CONTENT = {"photo": content_photo, "noise": content_noise, "pattern": content_pattern,
           "text": content_text, "smooth": content_smooth, "cells": content_cells}


# --------------------------------------------------------------------------- scenes and cameras

def scene_list(n=N_SCENES, seed=MASTER_SEED) -> list:
    """Every scene's source, camera family, camera, layout and degradations, from ``seed``.

    Sources cycle through :data:`SOURCES`; the family is drawn.  Cameras:
    pitch 14-80 px (log-uniform, to 0.1 px), a small rotation in a third of
    them, square or hex grid and upright or inverted micro-images (the
    family), no field stop / a disc / a square, thin-lens radius 0-0.5
    half-pitches focused inside the scene's depth range, extra vignetting in
    a third.  Raws of 200-340 px a side (at least 4 x 3 micro-images).
    Degradations of the raw: sensor noise 0-0.02 (and shot noise), a
    Gaussian blur of 0.3-0.9 px in a quarter, JPEG at quality 40-92 in a
    quarter.  Layouts: 1-6 layers, slanted back planes and slanted
    foreground shapes, ellipses, rectangles, polygons, bars and rings.
    Output height: the X extent's, 0.6 or 1.5 of it.
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        source = SOURCES[i % len(SOURCES)]
        family = CAMERA_FAMILIES[int(rng.integers(len(CAMERA_FAMILIES)))]
        pitch = round(float(np.exp(rng.uniform(np.log(14), np.log(80)))), 1)
        side = rng.uniform(200, 340, 2)
        grid = family.split("-")[0]
        py = pitch * (math.sqrt(3) / 2 if grid == "hex" else 1.0)
        spec = {
            "id": f"d{i:03d}-{source}-{family}", "source": source, "family": family,
            "seed": int(rng.integers(1, 10 ** 6)), "pitch": pitch, "grid": grid,
            "inverted": family.endswith("inverted"),
            "rotation": round(float(rng.uniform(-1, 1)), 2) if rng.random() < 0.33 else 0.0,
            "offset": [round(float(v), 2) for v in rng.uniform(0.3, 0.7, 2)],
            "micro_images": [max(4, int(side[0] // pitch)), max(3, int(side[1] // py))],
            "aperture": str(rng.choice(["none", "circle", "square"])),
            "aperture_size": round(float(rng.uniform(0.8, 1.0)), 2),
            "lens_radius": round(float(rng.choice([0.0, rng.uniform(0.05, 0.5)])), 3),
            "vignetting": round(float(rng.uniform(0.1, 0.6)), 2) if rng.random() < 0.33 else 0.0,
            "lens_distance": round(float(rng.uniform(2, 5)), 2),
            "noise": float(rng.choice([0.0, 0.0, 0.003, 0.008, 0.015, 0.02])),
            "poisson": float(rng.choice([0, 0, 0, 300, 1000])),
            "blur": round(float(rng.uniform(0.3, 0.9)), 2) if rng.random() < 0.25 else 0.0,
            "jpeg": int(rng.integers(40, 93)) if rng.random() < 0.25 else 0,
            "gray": bool(rng.random() < 0.15),
            "n_layers": int(rng.integers(1, 7)),
            "m_low": round(float(rng.uniform(0.12, 0.24)), 3),
            "m_span": round(float(rng.uniform(0.06, 0.2)), 3),
            "height_factor": float(rng.choice([0.6, 1.0, 1.0, 1.5])),
        }
        out.append(spec)
    return out


def _camera(spec):
    from holo2d.camera import Camera
    grid = spec["grid"]
    py = spec["pitch"] * (math.sqrt(3) / 2 if grid == "hex" else 1.0)
    return Camera(pitch_x=spec["pitch"], grid=grid, inverted=spec["inverted"],
                  rotation=spec["rotation"], offset_x=spec["offset"][0] * spec["pitch"] + spec["pitch"],
                  offset_y=spec["offset"][1] * py + py)


def _shape_mask(kind, h, w, rng):
    from skimage import draw
    m = np.zeros((h, w), np.float32)
    cy, cx = rng.uniform(0.1, 0.9) * h, rng.uniform(0.1, 0.9) * w
    s = min(h, w)
    if kind == "ellipse":
        rr, cc = draw.ellipse(cy, cx, rng.uniform(0.06, 0.3) * s, rng.uniform(0.06, 0.3) * s,
                              shape=(h, w), rotation=rng.uniform(0, np.pi))
    elif kind == "rectangle":
        a, b = rng.uniform(0.05, 0.3, 2) * s
        rr, cc = draw.polygon([cy - a, cy - a, cy + a, cy + a], [cx - b, cx + b, cx + b, cx - b], (h, w))
    elif kind == "polygon":
        k = int(rng.integers(3, 8))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.08, 0.3, k) * s
        rr, cc = draw.polygon(cy + rad * np.sin(ang), cx + rad * np.cos(ang), (h, w))
    elif kind == "bar":
        t = rng.uniform(0, np.pi)
        y, x = np.mgrid[0:h, 0:w]
        d = np.abs((x - cx) * np.sin(t) - (y - cy) * np.cos(t))
        m[d < rng.uniform(0.03, 0.12) * s] = 1
        return m
    else:  # ring
        y, x = np.mgrid[0:h, 0:w]
        r = np.hypot(x - cx, y - cy)
        r0 = rng.uniform(0.08, 0.25) * s
        m[(r > r0) & (r < r0 * rng.uniform(1.2, 1.8))] = 1
        return m
    m[rr, cc] = 1
    return m


def build_scene(spec, shape):
    """The layered scene of ``spec`` (not ``synth``) for a pre-processed raw of ``shape``."""
    from holo2d.synth.layers import Layer, Scene
    rng = np.random.default_rng(spec["seed"])
    mu = spec["pitch"]
    n = spec["n_layers"]
    lo = max(2.5, spec["m_low"] * mu)
    hi = max(lo + 1.0, (spec["m_low"] + spec["m_span"]) * mu)
    ms = np.sort(rng.uniform(lo, hi, n))[::-1]
    ms[0], ms[-1] = hi, lo
    margin = int(min(400, 0.5 * mu * mu / lo + 4))
    h, w = shape[0] + 2 * margin, shape[1] + 2 * margin
    make = CONTENT[spec["source"]]
    layers = []
    for i, m in enumerate(ms):
        tex = make((h, w), rng, spec["gray"])
        back = i == n - 1
        alpha = None
        if not back:
            alpha = np.zeros((h, w), np.float32)
            for _ in range(int(rng.integers(1, 4))):
                kind = str(rng.choice(["ellipse", "rectangle", "polygon", "bar", "ring"]))
                sub = _shape_mask(kind, shape[0], shape[1], rng)
                alpha[margin:margin + shape[0], margin:margin + shape[1]] = np.maximum(
                    alpha[margin:margin + shape[0], margin:margin + shape[1]], sub)
        patch = float(m)
        if (back and rng.random() < 0.4) or (not back and rng.random() < 0.2):
            # a slanted plane: M linear over X, within the scene's range
            y, x = np.mgrid[0:h, 0:w].astype(np.float32)
            t = rng.uniform(0, 2 * np.pi)
            r = (x * np.cos(t) + y * np.sin(t))
            r = (r - r.min()) / (r.max() - r.min())
            span = rng.uniform(0.3, 1.0) * (hi - lo)
            base = np.clip(m - span / 2, lo, hi - span)
            patch = (base + span * r).astype(np.float32)
        layers.append(Layer(tex, patch, alpha, origin=(-margin, -margin), name=spec["source"]))
    return Scene(tuple(layers), spec["source"])


# --------------------------------------------------------------------------- rendering

def render_plan(m_lo, m_hi) -> list:
    """``(method, patch, tag)``: the default (RPBe), DAPBe, AVe, SSPBe at five sizes, SSPe at three.

    SSPBe from ``0.75 m_lo`` to ``1.15 m_hi``, SSPe at whole sizes across
    ``[m_lo, m_hi]`` (at least 2).
    """
    from holo2d.methods import DEFAULT
    plan = [(DEFAULT, None, "default"), ("dapbe", None, "dapbe"), ("ave", None, "ave")]
    for m in np.linspace(0.75 * m_lo, 1.15 * m_hi, 5):
        plan.append(("sspbe", round(float(m), 2), f"sspbe-M{m:.2f}"))
    for m in sorted({max(2, int(round(v))) for v in np.linspace(m_lo, m_hi, 3)}):
        plan.append(("sspe", float(m), f"sspe-M{m}"))
    return plan


def to_u8(img, bits=8):
    """Quantise as ``holo2d.io.write_image`` does (round half up, clipped)."""
    top = 255 if bits == 8 else 65535
    a = np.clip(np.asarray(img, np.float64), 0, 1) * top + 0.5
    return np.floor(a).astype(np.uint8 if bits == 8 else np.uint16)


def degrade(raw, spec, rng):
    """Optical blur, shot and read noise, JPEG compression of the raw, then 8 bits."""
    from scipy import ndimage
    a = np.asarray(raw, np.float64)
    if spec["blur"] > 0:
        a = ndimage.gaussian_filter(a, (spec["blur"], spec["blur"]) + (0,) * (a.ndim - 2))
    if spec["poisson"] > 0:
        a = rng.poisson(np.clip(a, 0, None) * spec["poisson"]) / spec["poisson"]
    if spec["noise"] > 0:
        a = a + rng.standard_normal(a.shape) * spec["noise"]
    u8 = to_u8(a)
    if spec["jpeg"]:
        import io
        from PIL import Image
        buf = io.BytesIO()
        Image.fromarray(u8).save(buf, "JPEG", quality=int(spec["jpeg"]))
        u8 = np.asarray(Image.open(io.BytesIO(buf.getvalue())))
    return u8.astype(np.float32) / 255.0


def make_raw(spec):
    """The degraded 8-bit raw of one scene, its camera, depth range and ground-truth function."""
    from holo2d.synth.synthetic import default_shape

    rng = np.random.default_rng(spec["seed"] + 1)
    cam = _camera(spec)
    shape = default_shape(cam, tuple(spec["micro_images"]))
    if spec["source"] == "synth":
        from holo2d.synth import synthesize
        name = SYNTH_SCENES[spec["seed"] % len(SYNTH_SCENES)]
        opts = {"vignetting": spec["vignetting"], "aperture": 0.95 if spec["aperture"] != "none" else 0.0,
                "defocus": 0.1 if spec["lens_radius"] > 0.25 else 0.0}
        syn = synthesize(name, camera=cam, seed=spec["seed"], micro_images=tuple(spec["micro_images"]),
                         supersample=3, gray=spec["gray"], **opts)
        raw, m_range, gt_of = syn.raw, syn.scene.m_range, lambda hh: syn.gt(out_height=hh)
    else:
        from holo2d.synth.raytrace import trace_ground_truth, trace_raw
        scene = build_scene(spec, shape)
        m_range = scene.m_range
        raw = trace_raw(scene, cam, shape, rays=9, lens_radius=spec["lens_radius"],
                        focus=float(rng.uniform(*m_range)), aperture=spec["aperture"],
                        aperture_size=spec["aperture_size"], lens_distance=spec["lens_distance"],
                        vignetting=spec["vignetting"], rng=rng)
        gt_of = lambda hh: trace_ground_truth(scene, cam, shape, hh, rng=rng)
    return degrade(raw, spec, rng), cam, m_range, gt_of


def render_scene(spec) -> dict:
    """The raw of one scene (8-bit), its extractions (8-bit) and its ground truth (16-bit)."""
    from holo2d import api
    from holo2d.output import condition

    raw, cam, m_range, gt_of = make_raw(spec)
    lf = api.prepare(raw, cam)
    x0, y0, x1, y1 = lf.extent
    height = max(160, int(round(spec["height_factor"] * (y1 - y0))))
    gt = condition(gt_of(height), height, (x1 - x0) / (y1 - y0), "crop")
    images, tags = [], []
    for method, patch, tag in render_plan(*m_range):
        try:
            img = api.render(lf, method, patch=patch, height=height).image
        except Exception as exc:  # noqa: BLE001 - a method that cannot run here is left out
            print(f"  {spec['id']} {tag}: {exc}", file=sys.stderr)
            continue
        images.append(to_u8(img))
        tags.append(tag)
    return {"gt": to_u8(gt, 16), "images": np.stack(images), "tags": np.array(tags, dtype=str),
            "m_range": np.array(m_range), "raw": to_u8(raw)}


def scene_metrics(d) -> dict:
    """SSIM to the ground truth and the published NIQE of every render of a scene."""
    from holo2d import metrics
    gt = d["gt"].astype(np.float64) / 65535.0
    ssim, niqe = [], []
    for img in d["images"]:
        ssim.append(metrics.ssim(img, gt))
        try:
            niqe.append(metrics.niqe(img))
        except Exception:  # noqa: BLE001 - an image NIQE cannot rate
            niqe.append(np.nan)
    return {"ssim": np.array(ssim), "niqe": np.array(niqe)}


def _save(path, **data):
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **data)
    os.replace(tmp, path)


def stage_data(args) -> None:
    """Render every scene (cached) and compute its features and metrics (cached by version)."""
    hiq_module = importlib.import_module("holo2d.metrics.hiq")
    cache = Path(args.cache)
    (cache / "renders").mkdir(parents=True, exist_ok=True)
    (cache / "features").mkdir(parents=True, exist_ok=True)
    specs = scene_list()
    sel = specs[args.part::args.parts] if args.parts > 1 else specs
    for spec in sel[: args.limit or None]:
        t0 = time.perf_counter()
        rpath = cache / "renders" / f"{spec['id']}.npz"
        if not rpath.exists():
            _save(rpath, **render_scene(spec))
        elif "raw" not in np.load(rpath).files:      # cached before the raw was kept
            _save(rpath, **dict(np.load(rpath)), raw=to_u8(make_raw(spec)[0]))
        mpath = cache / "features" / f"{spec['id']}.metrics.npz"
        fpath = cache / "features" / f"{spec['id']}.hiq-v{hiq_module.FEATURE_VERSION}.npz"
        d = None
        if not mpath.exists():
            d = dict(np.load(rpath))
            _save(mpath, **scene_metrics(d))
        if not fpath.exists():
            d = d or dict(np.load(rpath))
            _save(fpath, features=np.stack([hiq_module.hiq_features(i) for i in d["images"]]))
        print(f"{spec['id']}: {time.perf_counter() - t0:.1f} s", flush=True)


def load_dataset(cache) -> dict:
    """Features, SSIM, NIQE, scene, source and family of every cached render."""
    hiq_module = importlib.import_module("holo2d.metrics.hiq")
    cache = Path(cache)
    cols = {k: [] for k in ("features", "ssim", "niqe", "reprojection", "scene", "source", "family",
                            "tag")}
    for spec in scene_list():
        rpath = cache / "renders" / f"{spec['id']}.npz"
        mpath = cache / "features" / f"{spec['id']}.metrics.npz"
        fpath = cache / "features" / f"{spec['id']}.hiq-v{hiq_module.FEATURE_VERSION}.npz"
        if not (rpath.exists() and mpath.exists() and fpath.exists()):
            continue
        tags = [str(t) for t in np.load(rpath)["tags"]]
        m, f = np.load(mpath), np.load(fpath)["features"]
        cols["features"].append(f)
        cols["ssim"].append(m["ssim"])
        cols["niqe"].append(m["niqe"])
        ppath = cache / "features" / f"{spec['id']}.reproj-v{REPROJECTION_VERSION}.npz"
        cols["reprojection"].append(np.load(ppath)["score"] if ppath.exists() else np.full(len(tags), np.nan))
        cols["tag"] += tags
        for k in ("scene", "source", "family"):
            cols[k] += [spec["id" if k == "scene" else k]] * len(tags)
    out = {k: np.concatenate(v) if k in ("features", "ssim", "niqe", "reprojection") else np.array(v)
           for k, v in cols.items()}
    return out




#: settings of the raw-referenced score beyond its defaults (radius 0.25, match radius 0.15,
#: depth from the raw alone: chosen on development scenes, docs/metrics.md)
REPROJECTION = {}
REPROJECTION_VERSION = 2


def stage_reproject(args) -> None:
    """The raw-referenced score (:func:`holo2d.metrics.reprojection_score`) of every render (cached)."""
    from holo2d import api
    from holo2d.metrics.reprojection import reprojection_score
    cache = Path(args.cache)
    specs = scene_list()
    sel = specs[args.part::args.parts] if args.parts > 1 else specs
    for spec in sel[: args.limit or None]:
        rpath = cache / "renders" / f"{spec['id']}.npz"
        path = cache / "features" / f"{spec['id']}.reproj-v{REPROJECTION_VERSION}.npz"
        if path.exists() or not rpath.exists():
            continue
        t0 = time.perf_counter()
        d = np.load(rpath)
        lf = api.prepare(d["raw"].astype(np.float32) / 255.0, _camera(spec))
        _save(path, score=np.array([reprojection_score(i, lf, **REPROJECTION) for i in d["images"]]))
        print(f"{spec['id']}: {time.perf_counter() - t0:.1f} s", flush=True)


# --------------------------------------------------------------------------- learning

#: the gradient-boosting settings (scikit-learn's HistGradientBoostingRegressor)
HGB = {"max_depth": 3, "learning_rate": 0.05, "max_iter": 300, "min_samples_leaf": 20,
       "l2_regularization": 1.0, "max_bins": 64}
#: feature groups (by name prefix of ``holo2d.metrics.hiq.FEATURE_NAMES``)
GROUPS = {"seam": ("seam_", "periodicity_", "pattern_", "seam_index"),
          "sharpness": ("sharp", "blurred_share", "band_", "gradient", "laplacian",
                        "fine_over_band", "contrast"),
          "ghost": ("ghost_", "echo", "cepstrum_", "edge_echo_"),
          "detail": ("detail_",), "noise": ("noise",), "nss": ("brisque_",)}


def group_columns(names, groups):
    """Indices of the features whose names start with a prefix of one of ``groups``."""
    pre = tuple(p for g in groups for p in GROUPS[g])
    return [i for i, n in enumerate(names) if n.startswith(pre)]


def scene_target(y, scenes):
    """SSIM centred and scaled to unit spread within each scene, ``(y - mean) / (std + 0.001)``.

    The figure of merit (per-scene Spearman) weighs every scene alike; on raw
    SSIM the scenes whose renders lie far apart would decide the trees.
    """
    t = np.zeros(len(y))
    for sc in np.unique(scenes):
        q = scenes == sc
        t[q] = (y[q] - y[q].mean()) / (y[q].std() + 1e-3)
    return t


def _scene_mean(f, scenes):
    out = np.zeros(len(f))
    for sc in np.unique(scenes):
        q = scenes == sc
        out[q] = f[q].mean()
    return out


#: trees fitted between two updates of the scene offsets (:func:`fit_hgb`)
CHUNK = 10


def fit_hgb(x, y, scenes, seed=MASTER_SEED, fixed_effects=True, **params):
    """Gradient boosting (scikit-learn's HistGradientBoostingRegressor) within scenes.

    The target is SSIM standardised within each scene (:func:`scene_target`).
    With ``fixed_effects`` every scene may keep its own offset: every
    :data:`CHUNK` trees the boosting goes on (``warm_start``) against ``t +
    mean_s F``, so its residuals are ``t - (F - mean_s F)``, the within-scene
    errors only.  Without it the trees must also bring every scene's mean to
    0, i.e. explain from one image what differs between scenes, which they
    cannot and which the ranking within a scene does not need.
    """
    from sklearn.ensemble import HistGradientBoostingRegressor
    p = {**HGB, **params}
    t = scene_target(y, scenes)
    if not fixed_effects:
        est = HistGradientBoostingRegressor(**p, random_state=seed, early_stopping=False)
        return est.fit(x, t)
    total = p.pop("max_iter")
    est = HistGradientBoostingRegressor(**p, max_iter=CHUNK, random_state=seed,
                                        early_stopping=False, warm_start=True)
    est.fit(x, t)
    while est.max_iter < total:
        offset = _scene_mean(est.predict(x), scenes)
        est.set_params(max_iter=min(total, est.max_iter + CHUNK))
        est.fit(x, t + offset)
    return est


def export_trees(est) -> dict:
    """The fitted trees as NumPy node arrays for :func:`holo2d.metrics.hiq.predict_trees`.

    scikit-learn sends ``x <= t`` left; the predictor sends ``x < t`` left,
    so thresholds become ``nextafter(t, +inf)``.  Leaf values already carry
    the learning rate; the baseline goes into the intercept.
    """
    trees = [p[0].nodes for p in est._predictors]
    width = max(len(t) for t in trees)
    arr = {k: np.zeros((len(trees), width), tp) for k, tp in
           (("feature", np.int64), ("threshold", np.float64), ("left", np.int64),
            ("right", np.int64), ("value", np.float64))}
    depth = 0
    for i, t in enumerate(trees):
        n = len(t)
        leaf = t["is_leaf"].astype(bool)
        arr["feature"][i, :n] = np.where(leaf, -1, t["feature_idx"])
        arr["threshold"][i, :n] = np.nextafter(t["num_threshold"], np.inf)
        arr["left"][i, :n] = np.where(leaf, np.arange(n), t["left"])
        arr["right"][i, :n] = np.where(leaf, np.arange(n), t["right"])
        arr["value"][i, :n] = np.where(leaf, t["value"], 0.0)
        arr["feature"][i, n:] = -1
        depth = max(depth, int(t["depth"].max()))
    return {**arr, "rate": np.float64(1.0), "depth": np.int64(depth),
            "baseline": np.float64(np.ravel(est._baseline_prediction)[0])}


def fit_model(x, y, scenes, columns, seed=MASTER_SEED, **params) -> dict:
    """The shipped form: exported trees over the chosen feature columns, scaled to SSIM.

    ``hiq = gain F + intercept``, ``F`` the trees' sum, the least-squares fit
    of SSIM over the training renders (the trees rank within scenes; the
    scale makes the values read as SSIM estimates).
    """
    from holo2d.metrics.hiq import predict_trees
    est = fit_hgb(x[:, columns], y, scenes, seed, **params)
    model = export_trees(est)
    raw = predict_trees(x[:, columns], model) + model["baseline"]
    gain, intercept = np.polyfit(raw, y, 1)
    if gain <= 0:
        gain, intercept = 1.0, float(y.mean() - raw.mean())
    return {**model, "columns": np.asarray(columns, np.int64), "gain": np.float64(gain),
            "intercept": np.float64(intercept + gain * model["baseline"])}


def spearman(a, b) -> float:
    from scipy.stats import spearmanr
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0:
        return float("nan") if ok.sum() < 3 else 0.0
    return float(spearmanr(a[ok], b[ok]).statistic)


def per_scene(scores, d, mask, sign=1):
    """``{scene: Spearman(sign * score, SSIM)}`` over the scenes in ``mask``."""
    out = {}
    for sc in np.unique(d["scene"][mask]):
        q = mask & (d["scene"] == sc)
        out[str(sc)] = spearman(sign * scores[q], d["ssim"][q])
    return out


def summary(rs: dict) -> dict:
    v = np.array(list(rs.values()), np.float64)
    return {"scenes": int(v.size), "mean": float(np.nanmean(v)), "median": float(np.nanmedian(v)),
            "min": float(np.nanmin(v)), "below_0.6": int(np.sum(v < 0.6))}


def held_out(d, mask, by, columns, seed=MASTER_SEED, **params):
    """Every render of ``mask`` rated by a model fitted without its ``by`` group (LeaveOneGroupOut)."""
    from sklearn.model_selection import LeaveOneGroupOut
    idx = np.flatnonzero(mask)
    pred = np.full(len(d["ssim"]), np.nan)
    x = d["features"][:, columns]
    for tr, te in LeaveOneGroupOut().split(idx, groups=d[by][idx]):
        est = fit_hgb(x[idx[tr]], d["ssim"][idx[tr]], d["scene"][idx[tr]], seed, **params)
        pred[idx[te]] = est.predict(x[idx[te]])
    return pred


def table(d, mask, preds: dict, by) -> dict:
    """Per group of ``by``: each metric's per-scene Spearman summary."""
    out = {}
    for g in list(np.unique(d[by][mask])) + ["all"]:
        q = mask & ((d[by] == g) if g != "all" else True)
        out[str(g)] = {k: summary(per_scene(v, d, q, sign)) for k, (v, sign) in preds.items()}
    return out


def print_table(title, tab):
    keys = list(next(iter(tab.values())))
    print(f"\n{title}")
    print(f"{'group':18s} {'scenes':>6s} " + " ".join(f"{k + ' mean/min/<0.6':>24s}" for k in keys))
    for g, row in tab.items():
        n = row[keys[0]]["scenes"]
        print(f"{g:18s} {n:6d} " + " ".join(
            f"{row[k]['mean']:10.3f} {row[k]['min']:7.3f} {row[k]['below_0.6']:5d}" for k in keys))


def development_mask(d):
    """The scenes that may be looked at: neither the final source nor the final camera family."""
    return (d["source"] != FINAL_SOURCE) & (d["family"] != FINAL_CAMERA)


def stage_fit(args) -> None:
    """Leave-one-source-out and leave-one-camera-family-out figures on the development scenes."""
    from holo2d.metrics.hiq import FEATURE_NAMES
    d = load_dataset(args.cache)
    dev = development_mask(d)
    print(f"{dev.sum()} development renders of {len(np.unique(d['scene'][dev]))} scenes "
          f"({len(d['ssim'])} renders cached, the final set not looked at)")
    variants = {name: group_columns(FEATURE_NAMES, groups) for name, groups in
                VARIANTS.items()} if args.variants else {"hiq": group_columns(FEATURE_NAMES, SHIPPED)}
    report = {}
    for name, cols in variants.items():
        for by in ("source", "family"):
            pred = held_out(d, dev, by, cols)
            tab = table(d, dev, {name: (pred, 1), "reprojection": (d["reprojection"], 1),
                                 "niqe": (d["niqe"], -1)}, by)
            print_table(f"{name} ({len(cols)} features), leave one {by} out", tab)
            report[f"{name}/{by}"] = tab
    if args.report:
        write_report(args.report, "development", report)


def write_report(path, section, data) -> None:
    """Put ``data`` under ``section`` of the JSON report at ``path`` (the other sections kept)."""
    path = Path(path)
    old = json.loads(path.read_text()) if path.exists() else {}
    old[section] = data
    path.write_text(json.dumps(old, indent=1) + "\n")



#: feature sets compared on the development folds (``fit --variants``)
VARIANTS = {"all": tuple(GROUPS), "no_nss": ("seam", "sharpness", "ghost", "detail", "noise"),
            "core": ("seam", "sharpness", "ghost"),
            "core_detail": ("seam", "sharpness", "ghost", "detail")}
#: the feature set of the shipped model (chosen on the development folds)
SHIPPED = VARIANTS["all"]


def stage_final(args) -> None:
    """The shipped model: fitted on every development scene, rated once on the final test set."""
    from holo2d.metrics.hiq import FEATURE_NAMES, predict
    d = load_dataset(args.cache)
    dev = development_mask(d)
    cols = group_columns(FEATURE_NAMES, SHIPPED)
    model = fit_model(d["features"][dev], d["ssim"][dev], d["scene"][dev], cols)
    model["columns"] = np.asarray(cols, np.int64)
    pred = predict(d["features"], model)
    preds = {"hiq": (pred, 1), "reprojection": (d["reprojection"], 1), "niqe": (d["niqe"], -1)}
    if args.old_model:
        with np.load(args.old_model) as f:
            old = {k: np.array(f[k]) for k in f.files}
        preds["previous hiq"] = (predict(d["features"], old), 1)
    parts = {"final source (cells), other cameras": (d["source"] == FINAL_SOURCE) & (d["family"] != FINAL_CAMERA),
             "final camera (hex-inverted), other sources": (d["family"] == FINAL_CAMERA) & (d["source"] != FINAL_SOURCE),
             "both": (d["family"] == FINAL_CAMERA) & (d["source"] == FINAL_SOURCE),
             "final set": ~dev}
    report = {"development_renders": int(dev.sum()), "final_renders": int((~dev).sum())}
    for name, q in parts.items():
        tab = table(d, q, preds, "source")
        print_table(f"{name}: {len(np.unique(d['scene'][q]))} scenes", tab)
        report[name] = tab
    per = per_scene(pred, d, ~dev)
    worst = sorted(per.items(), key=lambda t: t[1])[:5]
    print("lowest final scenes:", ", ".join(f"{a} {b:.2f}" for a, b in worst))
    report["final_per_scene"] = per
    if args.report:
        write_report(args.report, "final", report)
    if args.write:
        np.savez_compressed(DATA / "hiq_model.npz", names=np.array(FEATURE_NAMES),
                            **{k: (v.astype(np.int16) if k in ("feature", "left", "right") else v)
                               for k, v in model.items()})
        print(f"wrote hiq_model.npz: {model['feature'].shape[0]} trees of depth <= "
              f"{int(model['depth'])} on {len(cols)} features")



REAL = Path(os.environ.get("HOLO2D_REAL_DATA", ROOT.parent.parent / "shared" / "data" / "real"))


def stage_check(args) -> None:
    """georgiev_253a at 1080 lines: hiq and NIQE of the default, DAPBe and single patch sizes.

    The capture's dominant patch size is about 9 px (source.json: the content
    of a micro-image recurs 9 px further in the next); single-focus outputs
    at patch sizes away from it should rate lower (Spearman of hiq with
    ``-|M - 9|`` over SSPBe and SSPe), and the default above SSPBe M=14 and
    SSPe M=9.
    """
    import holo2d
    from holo2d import api
    from holo2d.camera import Camera
    from holo2d.methods import DEFAULT
    from holo2d.metrics import hiq, niqe, reprojection_score
    folder = REAL / "georgiev_253a"
    src = json.loads((folder / "source.json").read_text())
    cam = Camera(pitch_x=src["pitch_x"], pitch_y=src["pitch_y"], offset_x=src["offset_x"],
                 offset_y=src["offset_y"], rotation=src["rotation_deg"], inverted=src["inverted"])
    lf = holo2d.prepare(folder / src["file"], cam)
    rows = [("default", DEFAULT, None), ("dapbe", "dapbe", None)]
    rows += [(f"sspbe-M{m}", "sspbe", m) for m in (6, 9, 12, 14)]
    rows += [(f"sspe-M{m}", "sspe", m) for m in (6, 9, 12, 14)]
    out = {}
    for tag, method, patch in rows:
        img = api.render(lf, method, patch=patch, height=1080).image
        out[tag] = {"hiq": hiq(img), "niqe": niqe(img), "reprojection": reprojection_score(img, lf)}
        print(f"{tag:12s} hiq {out[tag]['hiq']:.3f}  reprojection {out[tag]['reprojection']:.3f}"
              f"  NIQE {out[tag]['niqe']:.2f}", flush=True)
    for kind in ("sspbe", "sspe"):
        tags = [t for t in out if t.startswith(kind + "-")]
        target = [-abs(float(t.split("M")[1]) - 9) for t in tags]
        for metric, sign in (("hiq", 1), ("reprojection", 1), ("niqe", -1)):
            r = spearman(sign * np.array([out[t][metric] for t in tags]), np.array(target))
            print(f"{kind} patch sizes, Spearman of {metric} with -|M - 9|: {r:.2f}")
    for metric in ("hiq", "reprojection"):
        ok = out["default"][metric] > max(out["sspbe-M14"][metric], out["sspe-M9"][metric])
        print(f"{metric}: default above SSPBe M=14 and SSPe M=9: {ok}")


# --------------------------------------------------------------------------- command line

def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("stage", choices=["data", "reproject", "fit", "final", "check", "all"])
    p.add_argument("--cache", default=CACHE)
    p.add_argument("--limit", type=int, default=0, help="data: only the first N scenes")
    p.add_argument("--parts", type=int, default=1, help="data: split the scenes into N parts ...")
    p.add_argument("--part", type=int, default=0, help="... and do this one (parallel runs)")
    p.add_argument("--write", action="store_true", help="final: write the shipped model")
    p.add_argument("--report", help="fit/final: write the figures as JSON")
    p.add_argument("--variants", action="store_true", help="fit: compare the feature sets")
    p.add_argument("--old-model", help="final: also rate with this model file (the previous one)")
    args = p.parse_args(argv)
    if args.stage in ("data", "all"):
        stage_data(args)
    if args.stage in ("reproject", "all"):
        stage_reproject(args)
    if args.stage in ("fit", "all"):
        stage_fit(args)
    if args.stage in ("final", "all"):
        stage_final(args)
    if args.stage in ("check", "all"):
        stage_check(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
