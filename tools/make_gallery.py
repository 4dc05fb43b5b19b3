"""Make docs/gallery.md: raw crop, patch-size map, RPBe (the default), DAPBe, the best single-M SSPBe.

Run from the repository root:  python tools/make_gallery.py
Reads the real capture from ../shared/data/real (never copied into the repo;
only small renders are written) and a synthetic scene from holo2d.synth.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from skimage.transform import resize

import holo2d
from holo2d.camera import Camera
from holo2d.metrics import aqi, psnr
from holo2d.metrics.seam import seam_index
from holo2d.render.rpbe import rpbe
from holo2d.render.texture import sspbe
from holo2d.synth import synthesize

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "gallery"
REAL = ROOT.parent / "shared" / "data" / "real" / "georgiev_253a"
HEIGHT = 480


def colour_map(pm, shape):
    lo, hi = np.percentile(pm, [1, 99])
    v = np.clip((pm - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = colormaps["viridis"](v)[..., :3]
    return resize(rgb, shape[:2], order=0, anti_aliasing=False).astype(np.float32)


def save(name, img):
    holo2d.write_image(OUT / name, np.clip(img, 0, 1))
    return f"gallery/{name}"


def row(title, lf, raw_crop, res, new, candidates, note):
    best_m, best = max(((m, sspbe(lf, patch=m, out_height=HEIGHT)) for m in candidates),
                       key=lambda t: aqi(t[1]))
    cells = [save(f"{title}_raw.png", raw_crop),
             save(f"{title}_patch_map.png", colour_map(new.patch_map, new.image.shape)),
             save(f"{title}_rpbe.png", new.image),
             save(f"{title}_dapbe.png", res.image),
             save(f"{title}_sspbe.png", best)]
    return best_m, best, cells


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    lines = ["# Gallery", "",
             "Made by `python tools/make_gallery.py`. Columns: a crop of the raw holoscopic image "
             "(micro-images), the RPBe patch-size map (viridis: yellow = larger patch = nearer), "
             "the all-in-focus RPBe image (the default method, docs/rpbe.md), the thesis's DAPBe, "
             "and the sharpest single-patch-size SSPBe image (highest AQI over the range). "
             "Outputs are 480 lines here; nothing was tuned by hand.",
             ""]
    if (REAL / "source.json").exists():
        src = json.loads((REAL / "source.json").read_text())
        cam = Camera(pitch_x=src["pitch_x"], pitch_y=src["pitch_y"], offset_x=src["offset_x"],
                     offset_y=src["offset_y"], rotation=src["rotation_deg"], inverted=src["inverted"])
        raw = holo2d.read(REAL / src["file"])
        lf = holo2d.prepare(raw, cam)
        res = holo2d.dapbe(lf, out_height=HEIGHT, return_intermediates=True)
        new = rpbe(lf, out_height=HEIGHT, return_intermediates=True)
        crop = raw[1100:1100 + 450, 900:900 + 400]
        m, best, cells = row("georgiev", lf, crop, res, new, range(6, 17), "")
        # the plain wall on the left at the thesis's 1080 lines: DAPBe's box outlines
        wall = {name: f(lf, out_height=1080) for name, f in (("dapbe", holo2d.dapbe),
                                                             ("rpbe", rpbe))}
        seams = {k: seam_index(v, cam, lf.shape, extent=lf.extent) for k, v in wall.items()}
        wall_cells = [save(f"georgiev_wall_{k}.png", v[520:820, 0:260]) for k, v in wall.items()]
        lines += ["## Real Plenoptic 2.0 capture `georgiev_253a`", "",
                  f"Geometry from its `source.json` (pitch {src['pitch_x']}, inverted). "
                  f"Best SSPBe: M = {m}. AQI: RPBe {aqi(new.image):.6f}, DAPBe "
                  f"{aqi(res.image):.6f}, SSPBe {aqi(best):.6f}.",
                  "", "| raw (crop) | patch-size map (RPBe) | RPBe | DAPBe | best SSPBe |",
                  "|---|---|---|---|---|",
                  "| " + " | ".join(f"![]({c})" for c in cells) + " |", "",
                  "The plain wall on the left, 1080-line output, crop of rows 520-820 and columns "
                  "0-260 (not resized): DAPBe's patch sizes of 1-26 in the flat wall draw square "
                  "box outlines; RPBe's regularised sub-pixel patch sizes do not. Patch-seam index "
                  f"(docs/metrics.md, lower is better): DAPBe {seams['dapbe']:.3f}, RPBe "
                  f"{seams['rpbe']:.3f}.", "", "| DAPBe | RPBe |", "|---|---|",
                  "| " + " | ".join(f"![]({c})" for c in wall_cells) + " |", "",
                  "Image: `253a-crop.jpg` from github.com/eholk/PlenopticJS (GPL-3.0 repository, "
                  "provenance of the image undocumented; presumed Georgiev/Lumsdaine prototype). "
                  "Shown here reduced, for evaluation only.", ""]
    s = synthesize("three_planes", camera=Camera(pitch_x=36), micro_images=(24, 18))
    lf = holo2d.prepare(s.raw, s.camera)
    h = 288
    res = holo2d.dapbe(lf, out_height=h, return_intermediates=True)
    new = rpbe(lf, out_height=h, return_intermediates=True)
    gt = s.gt(out_height=h)
    scores = {m: psnr(sspbe(lf, patch=m, out_height=h), gt) for m in np.arange(5, 15, 0.5)}
    m_best = max(scores, key=scores.get)
    cells = [save("three_planes_raw.png", s.raw[:180, :180]),
             save("three_planes_patch_map.png", colour_map(new.patch_map, new.image.shape)),
             save("three_planes_rpbe.png", new.image),
             save("three_planes_dapbe.png", res.image),
             save("three_planes_sspbe.png", sspbe(lf, patch=m_best, out_height=h)),
             save("three_planes_gt.png", gt)]
    lines += ["## Synthetic `three_planes` (ground truth known)", "",
              f"PSNR against the ground truth: RPBe {psnr(new.image, gt):.2f} dB, DAPBe "
              f"{psnr(res.image, gt):.2f} dB, best SSPBe (M = {m_best:g}) {scores[m_best]:.2f} dB.",
              "", "| raw (crop) | patch-size map (RPBe) | RPBe | DAPBe | best SSPBe | ground truth |",
              "|---|---|---|---|---|---|", "| " + " | ".join(f"![]({c})" for c in cells) + " |", ""]
    (ROOT / "docs" / "gallery.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
