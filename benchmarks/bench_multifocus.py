"""Multi-focus (Raytrix-type) cameras: RPBe with and without the lens types, against the ceiling.

Run:  nice python benchmarks/bench_multifocus.py [--seeds 401,402,403,404]
      [--kinds random,slanted,periodic,three_planes] [--micro-images 40x31] [--dapbe]
      [--tlct /path/to/run_tlct.py] [--json FILE]

Scenes (:func:`holo2d.synth.synthesize`, SPEC §2 and §4): hexagonal grid,
upright, pitch 32, 40 x 31 circular micro-images (``aperture`` 0.9), three
lens types on the three sub-lattices focused at patch sizes 6, 9 and 12,
each blurring a point of patch size M by a disc of |M - M_t| samples (thin
lens).  Scene kinds: ``random`` (2-4 layers at M 3.8-12.2, one scene per
seed), ``slanted`` (M 6-13 continuously), ``periodic`` (gratings and bricks
at M 10.6, 8.3, 6.4) and ``three_planes`` (M 11.5, 8.3, 5.4); the last three
are the same scene whatever the seed, so they run once (the first seed).

Columns, PSNR dB / SSIM against the all-in-focus ground truth:

* ``ignore``: the default method (RPBe) with the lens types ignored
  (``lens_types=False``): every micro-image blended as if it were sharp;
* ``types``: the default method as it runs on a multi-focus camera;
* ``ceiling``: the same scene rendered through one ideal lens type (the
  camera without lens types, no defocus), default method;
* ``dapbe`` / ``dapbe+types`` (``--dapbe``): the thesis's method, and the
  same with its ``lens_types`` option;
* ``--tlct DRIVER``: TLCT v1.7.0 (the MPEG reference renderer) in its
  multi-focus and one-type modes, run as a separate program through the
  driver script ``run_tlct.py`` (``run(raw, camera, out, mode, gt_frame)``),
  scored with ``types`` on the same pixels: TLCT's coverage less one pitch
  at the border, the bounding box of which is cropped for both.

Scales: ``r1.0`` the X plane (full size), ``r0.35`` both the render and the
ground truth area-averaged to 0.35 of it (exact box integration); 4 border
pixels of the full-size image left out (1 at 0.35).

Tuning: the constants of the lens-type rendering (docs/rpbe.md T1-T5:
``TYPE_TAU`` 1.0, ``TYPE_SPREAD`` 0.55, ``TYPE_RELIEF`` 0.5, ``TYPE_SMOOTH``
2.0 in :mod:`holo2d.render.rpbe`; ``DECONV_NSR`` 0.03, ``DECONV_MAX`` 3 in
:mod:`holo2d.render.lens_types`) were set on ``three_planes`` and
``random`` seeds 12-16 only, so ``three_planes`` is a tuning scene;
``random`` seeds 401-404 and 501-504, ``slanted`` and ``periodic`` were
never used while tuning.

Figures (``--tlct``, then ``--seeds 501,502,503,504 --kinds random --tlct``; every row
but three_planes never used while tuning; a 2-core machine shared with other jobs, so no
timings):

PSNR dB (SSIM in docs/rpbe.md); the last two columns are ``types`` and TLCT's
multi-focus mode on TLCT's covered pixels.

| scene | seed | ignore r1.0 | types r1.0 | ceiling r1.0 | ignore r0.35 | types r0.35 | ceiling r0.35 | types vs TLCT-mf r1.0 | r0.35 |
|---|---|---|---|---|---|---|---|---|---|
| random | 401 | 26.17 | 31.11 | 33.04 | 26.47 | 31.96 | 34.12 | 31.55 vs 26.48 | 32.44 vs 26.80 |
| random | 402 | 30.22 | 31.27 | 32.89 | 31.42 | 32.95 | 34.93 | 30.92 vs 28.27 | 33.14 vs 29.54 |
| random | 403 | 28.10 | 31.31 | 33.51 | 28.72 | 32.74 | 35.30 | 31.31 vs 28.37 | 32.76 vs 29.10 |
| random | 404 | 30.73 | 33.44 | 34.38 | 31.89 | 35.57 | 36.83 | 33.19 vs 29.82 | 35.13 vs 30.81 |
| slanted | 401 | 35.59 | 38.09 | 39.58 | 36.92 | 39.90 | 41.71 | 37.89 vs 34.80 | 39.49 vs 35.90 |
| periodic | 401 | 16.69 | 16.20 | 19.13 | 17.34 | 16.87 | 19.97 | 16.29 vs 17.16 | 16.99 vs 17.85 |
| three_planes (tuning) | 401 | 25.62 | 27.07 | 27.98 | 27.17 | 29.19 | 30.52 | 26.84 vs 24.56 | 28.88 vs 25.90 |
| random | 501 | 36.97 | 39.03 | 41.75 | 38.14 | 40.94 | 44.20 | 38.83 vs 35.76 | 40.79 vs 36.77 |
| random | 502 | 30.79 | 34.03 | 34.86 | 31.85 | 36.11 | 37.28 | 33.74 vs 30.03 | 35.45 vs 30.94 |
| random | 503 | 37.45 | 38.31 | 39.15 | 40.00 | 41.88 | 43.28 | 37.89 vs 35.74 | 42.10 vs 37.98 |
| random | 504 | 30.91 | 31.62 | 33.91 | 32.33 | 33.67 | 36.87 | 31.39 vs 29.59 | 33.41 vs 30.79 |

r1.0, held-out scenes (random 401-404, slanted, periodic): mean gain over ignoring the types
+2.32 dB; gap to the ceiling mean 1.85 dB, worst 2.93 dB (periodic; 2.20 without it); over TLCT
multi-focus +2.71 dB (periodic -0.87, the others +2.65 to +5.07)
r0.35, same scenes: mean gain +2.87 dB; gap to the ceiling mean 2.14 dB, worst 3.10 dB (2.56
without periodic); over TLCT multi-focus +3.32 dB (periodic -0.86, the others +3.59 to +5.64)
fresh seeds 501-504: gap to the ceiling mean 1.67 dB at r1.0 (0.83-2.72), 2.26 at r0.35
(1.17-3.26); over TLCT multi-focus +1.80 to +3.71 dB at r1.0, +2.62 to +4.51 at r0.35

Before T3-T5 (type weights and the wider kernel alone), the held-out gap to the ceiling was
2.50 dB mean at r1.0 (worst 3.74) and 2.97 at r0.35 (worst 4.20).
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
from skimage.metrics import structural_similarity

from holo2d.camera import Camera, light_field
from holo2d.preprocess import preprocess
from holo2d.render.dapbe import dapbe
from holo2d.render.rpbe import rpbe
from holo2d.synth import area_average, synthesize

FOCI = (6.0, 9.0, 12.0)
PITCH = 32.0
APERTURE = 0.9
KINDS = {"random": {}, "slanted": {"m_range": (6.0, 13.0)}, "periodic": {}, "three_planes": {}}
#: scene kinds that the seed does not change
FIXED = ("slanted", "periodic", "three_planes")
SCALES = (1.0, 0.35)


def camera(lens_types: bool) -> Camera:
    """The hexagonal camera of the benchmark, with or without its three lens types."""
    types = [{"offset": (i, 0), "focus_patch": f} for i, f in enumerate(FOCI)] if lens_types else ()
    return Camera(pitch_x=PITCH, grid="hex", lens_types=types)


def downscale(img, scale):
    """Area average (exact box integration) to ``scale`` of the size."""
    if scale == 1.0:
        return img
    h, w = img.shape[:2]
    return area_average(img, (0, 0), (0.0, 0.0, float(w), float(h)),
                        (int(round(scale * h)), int(round(scale * w))))


def scores(img, gt, scale, border=4):
    """PSNR and SSIM at ``scale``, ``border`` full-size pixels (scaled, at least 1) left out."""
    b = max(1, int(round(border * scale))) if border else 0
    a = downscale(img, scale).astype(np.float64)
    g = downscale(gt, scale).astype(np.float64)
    if b:
        a, g = a[b:-b, b:-b], g[b:-b, b:-b]
    p = 10 * math.log10(1.0 / float(np.mean((a - g) ** 2)))
    s = structural_similarity(g, a, data_range=1.0, channel_axis=-1 if a.ndim == 3 else None)
    return round(p, 2), round(float(s), 3)


def scene_pair(kind, seed, micro_images=(40, 31)):
    """The multi-focus raw and the same scene through one ideal lens type."""
    opts = dict(KINDS[kind], micro_images=micro_images, seed=seed, aperture=APERTURE)
    return (synthesize(kind, camera=camera(True), **opts),
            synthesize(kind, camera=camera(False), **opts))


def lf_of(s):
    return light_field(preprocess(s.raw, s.camera), s.camera)


def run(kind, seed, micro_images=(40, 31), with_dapbe=False, tlct=None):
    multi, ideal = scene_pair(kind, seed, micro_images)
    gt = multi.gt()
    lf, lfi = lf_of(multi), lf_of(ideal)
    renders = {"ignore": rpbe(lf, lens_types=False), "types": rpbe(lf), "ceiling": rpbe(lfi)}
    if with_dapbe:
        renders["dapbe"] = dapbe(lf)
        renders["dapbe+types"] = dapbe(lf, lens_types=True)
    row = {"kind": kind, "seed": seed,
           **{f"{name}@{scale}": scores(img, gt, scale)
              for name, img in renders.items() for scale in SCALES}}
    if tlct:
        row.update(tlct_scores(multi, renders["types"], gt, tlct))
    return row


def tlct_scores(multi, types_img, gt, driver):
    """TLCT (multi-focus and one-type modes) and ``types_img`` on TLCT's covered pixels."""
    import importlib
    import tempfile
    from pathlib import Path

    from holo2d.io import write_image

    sys.path.insert(0, str(Path(driver).parent))
    mod = importlib.import_module(Path(driver).stem)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        raw, cam = Path(tmp) / "raw.png", Path(tmp) / "camera.toml"
        write_image(raw, multi.raw, bits=16)
        multi.camera.save(cam)
        for mode in ("multi", "one"):
            img, cover, _ = mod.run(str(raw), str(cam), str(Path(tmp) / f"{mode}.png"), mode=mode,
                                    gt_frame=True, verbose=False)
            b = int(math.ceil(PITCH))
            m = np.zeros(cover.shape, bool)
            m[b:-b, b:-b] = True
            m &= cover
            rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
            box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
            for scale in SCALES:
                # no border cut inside the crop: the crop already leaves a pitch out
                out[f"tlct-{mode}@{scale}"] = scores(np.asarray(img, np.float32)[box], gt[box],
                                                     scale, border=0)
                if mode == "multi":
                    out[f"types-crop@{scale}"] = scores(types_img[box], gt[box], scale, border=0)
            out["tlct-coverage"] = round(float(m[box].mean()), 3)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="401,402,403,404")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--micro-images", default="40x31")
    ap.add_argument("--dapbe", action="store_true")
    ap.add_argument("--tlct", metavar="DRIVER", help="run_tlct.py of a TLCT build")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    mi = tuple(int(v) for v in args.micro_images.lower().split("x"))
    rows = []
    names = ["ignore", "types", "ceiling"] + (["dapbe", "dapbe+types"] if args.dapbe else [])
    names += ["types-crop", "tlct-multi", "tlct-one"] if args.tlct else []
    print("| scene | seed | " + " | ".join(f"{n} r{s}" for s in SCALES for n in names) + " |")
    print("|---|---|" + "---|" * (len(names) * len(SCALES)))
    for kind in args.kinds.split(","):
        seeds = [int(s) for s in args.seeds.split(",")]
        for seed in seeds[:1] if kind in FIXED else seeds:
            row = run(kind, seed, mi, args.dapbe, args.tlct)
            rows.append(row)
            cells = [f"{row[f'{n}@{s}'][0]:.2f} / {row[f'{n}@{s}'][1]:.3f}" for s in SCALES for n in names]
            print(f"| {kind} | {seed} | " + " | ".join(cells) + " |", flush=True)
    held = [r for r in rows if r["kind"] != "three_planes"]
    for s in SCALES:
        gain = np.mean([r[f"types@{s}"][0] - r[f"ignore@{s}"][0] for r in held])
        gap = np.mean([r[f"ceiling@{s}"][0] - r[f"types@{s}"][0] for r in held])
        worst = max(r[f"ceiling@{s}"][0] - r[f"types@{s}"][0] for r in held)
        line = (f"r{s}, held-out scenes: mean gain over ignoring the types {gain:+.2f} dB; gap to "
                f"the ceiling mean {gap:.2f} dB, worst {worst:.2f} dB")
        if args.tlct:
            over = np.mean([r[f"types-crop@{s}"][0] - r[f"tlct-multi@{s}"][0] for r in held])
            line += f"; over TLCT multi-focus {over:+.2f} dB"
        print(line)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
