"""Cost of the lens-type detection inside the calibration (holo2d.calibrate.lens_types).

Run:  python benchmarks/bench_lens_types.py [--repeat N] [--no-multi]

Per raw, ``calibrate(raw)`` is run ``--repeat`` times in one process after a
warm-up call; each run's ``diagnostics["seconds"]`` gives the whole
calibration and its lens-type stage, so the ratio is measured in the same
run (the machine is shared: compare the ratio, not the seconds).  Raws:

* the real Raytrix R42 crop (964 x 670, multi-focus), where present
  (``HOLO2D_REAL_DATA`` or ../shared/data/real);
* a one-type hexagonal raw of 40 x 31 micro-images, pitch 32 (``random``
  scene, circular micro-images): the detection stops after the sharpness
  test;
* the same camera with three lens types focused at 6, 9 and 12
  (``--no-multi`` skips it: it takes a while to render): sharpness, patch
  sizes and the focus fit.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _raws(multi: bool):
    from holo2d.camera import Camera
    from holo2d.synth import synthesize
    from conftest import REAL_DATA
    from holo2d.io import read_image
    r42 = REAL_DATA / "raytrix_r42_sc2_klein" / "sc2_klein.png"
    if r42.is_file():
        yield "R42 crop (real, 3 types)", read_image(r42)
    cam = Camera(pitch_x=32.0, grid="hex")
    kw = dict(micro_images=(40, 31), aperture=0.95, noise=0.01, supersample=2, seed=1)
    yield "hex 40x31 pitch 32, one type", synthesize("random", camera=cam, **kw).raw
    if multi:
        types = [{"offset": (c, 0), "focus_patch": f} for c, f in enumerate((6, 9, 12))]
        yield "hex 40x31 pitch 32, 3 types", synthesize("random", camera=cam.replace(lens_types=types), **kw).raw


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-multi", action="store_true")
    a = ap.parse_args(argv)
    from holo2d.calibrate import calibrate
    for name, raw in _raws(not a.no_multi):
        calibrate(raw)                                 # warm-up (compiled kernels)
        total, lens = [], []
        for _ in range(a.repeat):
            cal = calibrate(raw)
            s = cal.diagnostics["seconds"]
            total.append(s["total"])
            lens.append(s["lens_types"])
        lt = cal.diagnostics["lens_types"]
        ratio = statistics.median(l / t for l, t in zip(lens, total))
        print(f"{name}: calibrate {statistics.median(total):.3f} s, lens types {statistics.median(lens):.3f} s "
              f"({100 * ratio:.1f} % of it, median of {a.repeat}); found {len(cal.camera.lens_types)} types, "
              f"confidence {lt['confidence']:.3f}, F {lt.get('F')}")


if __name__ == "__main__":
    main()
