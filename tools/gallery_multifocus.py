"""The multi-focus section of docs/gallery.md: a Raytrix R42 capture rendered with and without its lens types.

Run from the repository root::

    python tools/gallery_multifocus.py [--tlct /path/to/run_tlct.py]

Reads ``raytrix_r42_sc2_klein`` (the raw and its RayCalibData XML) from
../shared/data/real (or ``HOLO2D_REAL_DATA``), never copying them into the
repository, and writes small crops to docs/gallery/: the raw's micro-images,
the default method with the lens types ignored (every micro-image blended as
if sharp), the default method with them (each region from the type that is
sharp at its depth), and, where a TLCT driver is given, TLCT's multi-focus
render of the same camera.  It prints the markdown section, with a sharpness
figure per render: the mean gradient magnitude of the crop's luma (a blurred
type blended in lowers it).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import holo2d
from holo2d.raycalib import read_raycalib

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "gallery"
REAL = Path(os.environ.get("HOLO2D_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
NAME = "raytrix_r42_sc2_klein"
#: the crop shown, in output (X-plane) pixels: rows, columns
BOX = (slice(20, 300), slice(500, 900))


def sharpness(img: np.ndarray) -> float:
    """Mean gradient magnitude of the luma, in 8-bit levels per pixel."""
    g = img.mean(axis=2) if img.ndim == 3 else img
    gy, gx = np.gradient(g.astype(np.float64) * 255)
    return float(np.hypot(gx, gy).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tlct", help="run_tlct.py driver of a TLCT build (optional)")
    args = ap.parse_args(argv)
    raw_path = REAL / NAME / "sc2_klein.png"
    raw = holo2d.read(raw_path)
    cam = read_raycalib(REAL / NAME / "sc2_klein.xml", raw.shape)
    OUT.mkdir(parents=True, exist_ok=True)
    renders = {"ignored": holo2d.extract(raw, cam, lens_types=False),
               "types": holo2d.extract(raw, cam)}
    if args.tlct:
        with tempfile.TemporaryDirectory() as tmp:
            cam.save(Path(tmp) / "camera.toml")
            subprocess.run([sys.executable, args.tlct, str(raw_path), str(Path(tmp) / "camera.toml"),
                            "-o", str(Path(tmp) / "tlct.png"), "--mode", "multi", "--gt-frame"], check=True,
                           stdout=subprocess.DEVNULL)
            tlct = holo2d.read(Path(tmp) / "tlct.png")
        h, w = renders["types"].shape[:2]
        renders["tlct"] = tlct[:h, :w]
    cells, notes = [], []
    titles = {"ignored": "default, lens types ignored", "types": "default, lens types used",
              "tlct": "TLCT v1.7.0, multi-focus mode"}
    raw_crop = raw[200:320, 420:600]
    holo2d.write_image(OUT / "raytrix_raw.png", raw_crop)
    cells.append(("raw (micro-images)", "gallery/raytrix_raw.png"))
    for key, img in renders.items():
        crop = np.clip(img[BOX], 0, 1)
        holo2d.write_image(OUT / f"raytrix_{key}.png", crop)
        cells.append((titles[key], f"gallery/raytrix_{key}.png"))
        notes.append(f"{titles[key]}: {sharpness(crop):.2f}")
    print("| " + " | ".join(t for t, _ in cells) + " |")
    print("|" + "---|" * len(cells))
    print("| " + " | ".join(f"![]({p})" for _, p in cells) + " |")
    print()
    print("Sharpness (mean gradient magnitude of the crop's luma, 8-bit levels per pixel): "
          + "; ".join(notes) + ".")
    return 0


if __name__ == "__main__":
    sys.exit(main())
