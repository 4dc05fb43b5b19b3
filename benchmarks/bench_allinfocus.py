"""All-in-focus quality against ground truth: RPBe (the default), DAPBe, the best single-M SSPBe.

Run:  python benchmarks/bench_allinfocus.py [--seed S] [--quick] [--ablation] [--json FILE]

The scene classes RPBe was made for, rendered with :func:`holo2d.synth.synthesize`
(SPEC §4 ground truth):

* ``hexc``: hexagonal grid, pitch 32, 40 x 31 circular micro-images
  (``aperture`` 0.9: dark gaps between the lenses), three planes (M about
  6, 9, 12) and a slanted plane (M 6-13), upright and inverted, clean and
  noisy (Gaussian 0.01 and vignetting 0.3);
* ``hex``: the same grid without apertures;
* ``square``: pitch 36, 30 x 22 micro-images, three planes and the slant;
* ``smooth``: large untextured regions (square);
* ``plane``: a single plane (square).

Every method gets the true camera.  Scores are PSNR and SSIM against the
ground truth at two output scales (the X plane, ~1.0x the raw, and 0.33x),
4 border pixels left out; ``sspbe*`` is the best single patch size over
the scene's M range in steps of 0.5, chosen against the ground truth (an
oracle: no automatic method can pick better).  ``pitch pattern`` is
:func:`pitch_pattern`: the error's power at the micro-lens lattice's
frequencies over the power of its ring (about 1 = no pattern at the pitch;
the JSON also has the periodic seam index of
:func:`holo2d.metrics.seam.periodic_seam`).  Times are per call in this
process (numba compiled beforehand), DAPBe and RPBe alternated.

Seeds: the constants of :mod:`holo2d.render.rpbe` were set on seeds
201-207; report with seeds never used there (default 301).
``--ablation`` renders RPBe with each component switched off in turn
(docs/rpbe.md).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from skimage.metrics import structural_similarity

from holo2d.camera import Camera, light_field
from holo2d.preprocess import preprocess
from holo2d.render.dapbe import dapbe
from holo2d.render.projection import project_blend
from holo2d.render.rpbe import rpbe
from holo2d.synth import synthesize

#: (name, scene, grid, pitch, micro-images, scene options, render options)
CASES = [
    ("hexc-3planes", "three_planes", "hex", 32.0, (40, 31), {}, {"aperture": 0.9}),
    ("hexc-slant", "slanted", "hex", 32.0, (40, 31), {"m_range": (6, 13)}, {"aperture": 0.9}),
    ("hex-3planes", "three_planes", "hex", 32.0, (40, 31), {}, {}),
    ("square-3planes", "three_planes", "square", 36.0, (30, 22), {}, {}),
    ("square-slant", "slanted", "square", 36.0, (30, 22), {}, {}),
    ("smooth", "smooth", "square", 36.0, (30, 22), {}, {}),
    ("plane", "plane", "square", 36.0, (30, 22), {}, {}),
]
NOISY = {"noise": 0.01, "vignetting": 0.3}
ABLATION = [("RPBe", {}), ("- depth edges (R6)", {"edges": False}),
            ("- lens aperture (R4)", {"lens_aperture": False}),
            ("- sub-pixel (R1)", {"subpixel": False}),
            ("- regularisation (R2-R3)", {"regularise": False}),
            ("spread 1.0 (DAPBe's Eq. 26)", {"spread": 1.0})]


def scores(img, gt, b=4):
    a, g = img[b:-b, b:-b].astype(np.float64), gt[b:-b, b:-b].astype(np.float64)
    p = 10 * np.log10(1.0 / np.mean((a - g) ** 2))
    s = structural_similarity(g, a, data_range=1.0, channel_axis=-1 if a.ndim == 3 else None)
    return float(p), float(s)


def seam(img):
    try:
        from holo2d.metrics.seam import periodic_seam
        return float(periodic_seam(img).get("index", np.nan))
    except Exception:  # noqa: BLE001 - optional column
        return float("nan")


def pitch_pattern(img, gt, lf):
    """Energy of the error ``img - gt`` at the micro-lens lattice's first-order frequencies.

    The luminance error's power spectrum at the reciprocal-lattice vectors
    of the micro-image grid (scaled to the output), each the maximum of a
    3 x 3 neighbourhood, over the median power of the ring of radii within
    +/- 20 % of theirs: about 1 when the error has no pattern at the pitch,
    large for a honeycomb or checker pattern.
    """
    e = np.asarray(img, np.float64) - gt
    if e.ndim == 3:
        e = e.mean(axis=-1)
    e = e - e.mean()
    h, w = e.shape
    power = np.abs(np.fft.fft2(e)) ** 2
    cam = lf.camera
    x0, y0, x1, y1 = lf.extent
    sx, sy = w / (x1 - x0), h / (y1 - y0)
    t = np.radians(cam.rotation)
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    a1 = rot @ [cam.pitch_x, 0.0]
    a2 = rot @ ([cam.pitch_x / 2, cam.pitch_y] if cam.grid == "hex" else [0.0, cam.pitch_y])
    A = np.array([[a1[0] * sx, a2[0] * sx], [a1[1] * sy, a2[1] * sy]])
    B = np.linalg.inv(A).T                       # columns: reciprocal vectors, cycles / px
    freqs = [B[:, 0], B[:, 1]] + ([B[:, 0] - B[:, 1]] if cam.grid == "hex" else [])
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    radius = np.hypot(fx, fy)
    ratios = []
    for f in freqs:
        i, j = int(round(f[1] * h)) % h, int(round(f[0] * w)) % w
        peak = max(power[(i + di) % h, (j + dj) % w] for di in (-1, 0, 1) for dj in (-1, 0, 1))
        r = np.hypot(*f)
        ring = power[(radius > 0.8 * r) & (radius < 1.2 * r)]
        ratios.append(peak / max(np.median(ring), 1e-30))
    return float(np.mean(ratios))


def best_sspbe(lf, gt, m_range, out_height, step=0.5):
    best = (-np.inf, 0.0, None)
    for m in np.arange(np.floor(m_range[0]), np.ceil(m_range[1]) + step / 2, step):
        img = project_blend(lf, float(m), out_height=out_height)
        p, s = scores(img, gt)
        if p > best[0]:
            best = (p, s, float(m))
    return best


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def run_case(case, inverted, noisy, seed, ablation=False, scales=(1.0, 0.33), step=0.5):
    name, scene, grid, pitch, mi, sopts, ropts = case
    cam = Camera(pitch_x=pitch, grid=grid, inverted=inverted)
    opts = dict(sopts, **ropts, **(NOISY if noisy else {}))
    s = synthesize(scene, camera=cam, micro_images=mi, seed=seed, **opts)
    lf = light_field(preprocess(s.raw, s.camera), s.camera)
    h_full = int(round(lf.extent[3] - lf.extent[1]))
    rows = []
    for scale in scales:
        h = h_full if scale == 1.0 else int(round(scale * h_full))
        gt = s.gt(out_height=h)
        d, td = timed(lambda: dapbe(lf, out_height=h))
        r, tr = timed(lambda: rpbe(lf, out_height=h))
        d, td2 = timed(lambda: dapbe(lf, out_height=h))
        pd, sd = scores(d, gt)
        pr, sr = scores(r, gt)
        pb, sb, mb = best_sspbe(lf, gt, s.scene.m_range, h, step)
        row = {"case": name, "inverted": inverted, "noisy": noisy, "scale": scale,
               "dapbe": [pd, sd], "rpbe": [pr, sr], "sspbe_best": [pb, sb, mb],
               "seam": {"gt": seam(gt), "dapbe": seam(d), "rpbe": seam(r)},
               "pattern": {"dapbe": pitch_pattern(d, gt, lf), "rpbe": pitch_pattern(r, gt, lf)},
               "time": {"dapbe": min(td, td2), "rpbe": tr}}
        if ablation and scale == 1.0:
            row["ablation"] = {label: scores(rpbe(lf, out_height=h, **kw), gt)
                               for label, kw in ABLATION}
        rows.append(row)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=301)
    ap.add_argument("--quick", action="store_true", help="upright clean only, one scale")
    ap.add_argument("--two", action="store_true",
                    help="two variants only: upright clean and inverted noisy")
    ap.add_argument("--sspbe-step", type=float, default=0.5, help="M step of the SSPBe oracle")
    ap.add_argument("--one-scale", action="store_true", help="the X-plane scale (1.0) only")
    ap.add_argument("--ablation", action="store_true")
    ap.add_argument("--cases", default="", help="comma-separated case names (default all)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    cases = [c for c in CASES if not a.cases or c[0] in a.cases.split(",")]
    variants = ([(False, False)] if a.quick else [(False, False), (True, True)] if a.two
                else [(False, False), (True, False), (False, True), (True, True)])
    scales = (1.0,) if a.quick or a.one_scale else (1.0, 0.33)
    # compile the kernels before anything is timed
    warm = synthesize("plane", camera=Camera(pitch_x=32, grid="hex"), micro_images=(12, 10))
    wlf = light_field(warm.raw, warm.camera)
    dapbe(wlf), rpbe(wlf)
    rows = []
    print("| case | inv | noisy | scale | DAPBe dB / SSIM | RPBe dB / SSIM | best SSPBe dB / SSIM (M) "
          "| pitch pattern DAPBe / RPBe | time DAPBe / RPBe s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for case in cases:
        for inverted, noisy in variants:
            for r in run_case(case, inverted, noisy, a.seed, a.ablation, scales, a.sspbe_step):
                rows.append(r)
                pt = r["pattern"]
                print(f"| {r['case']} | {'y' if inverted else ''} | {'y' if noisy else ''} | "
                      f"{r['scale']:.2f} | {r['dapbe'][0]:.2f} / {r['dapbe'][1]:.3f} | "
                      f"{r['rpbe'][0]:.2f} / {r['rpbe'][1]:.3f} | {r['sspbe_best'][0]:.2f} / "
                      f"{r['sspbe_best'][1]:.3f} ({r['sspbe_best'][2]:g}) | {pt['dapbe']:.1f} / "
                      f"{pt['rpbe']:.1f} | {r['time']['dapbe']:.2f} / "
                      f"{r['time']['rpbe']:.2f} |", flush=True)
    if a.ablation:
        print("\n| RPBe without | mean dB | mean SSIM | dB vs full |")
        print("|---|---|---|---|")
        abl = [r["ablation"] for r in rows if "ablation" in r]
        full = np.mean([r["RPBe"][0] for r in abl])
        for label, _ in ABLATION:
            p = np.mean([r[label][0] for r in abl])
            s = np.mean([r[label][1] for r in abl])
            print(f"| {label} | {p:.2f} | {s:.3f} | {p - full:+.2f} |")
    ratio = np.median([r["time"]["rpbe"] / r["time"]["dapbe"] for r in rows])
    gain = np.mean([r["rpbe"][0] - r["dapbe"][0] for r in rows])
    print(f"\nmedian time RPBe / DAPBe {ratio:.2f}x; mean gain over DAPBe {gain:+.2f} dB")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
