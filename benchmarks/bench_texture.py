"""Speed and memory of the texture methods, against their targets.

Run:  python benchmarks/bench_texture.py [--reference]

A 7240 x 5433 RGB raw with pitch 75 (96 x 72 micro-images, the thesis's
Plenoptic 2.0 size) is rendered to a 1080-line output.  Each case runs in its
own process so that its peak resident memory is its own; times exclude file
decode and the first (JIT-cache-loading) call is reported separately.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

CASE = r'''
import json, resource, sys, time
import numpy as np
from holo2d.camera import Camera, light_field
from holo2d.render.projection import project_blend

sys.path.insert(0, sys.argv[2])                    # tests/: the test-only NumPy baseline
from _reference import project_blend_reference
from holo2d.render.texture import ave, sspe
name = sys.argv[1]
raw = np.random.default_rng(0).random((5433, 7240, 3), dtype=np.float32)
cam = Camera(pitch_x=75, offset_x=57.5, offset_y=53.5)
t0 = time.perf_counter()
lf = light_field(raw, cam)
fn = {"sspbe": lambda: project_blend(lf, 9.0, out_height=1080),
      "sspbe_numpy": lambda: project_blend_reference(lf, 9.0, out_height=1080),
      "sspe": lambda: sspe(lf, patch=9),
      "ave": lambda: ave(lf)}[name]
t1 = time.perf_counter(); fn(); first = time.perf_counter() - t1 + (t1 - t0)
runs = []
for _ in range(1 if name == "sspbe_numpy" else 3):
    t = time.perf_counter(); lf = light_field(raw, cam); fn(); runs.append(time.perf_counter() - t)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
print(json.dumps({"case": name, "first_s": first, "best_s": min(runs), "peak_gib": peak,
                  "raw_gib": raw.nbytes / 2**30}))
'''


def run(name):
    tests = str(Path(__file__).resolve().parents[1] / "tests")
    out = subprocess.run([sys.executable, "-c", CASE, name, tests], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    cases = ["sspbe", "sspe", "ave"] + (["sspbe_numpy"] if "--reference" in sys.argv else [])
    res = {c: run(c) for c in cases}
    for r in res.values():
        print(f"{r['case']:12s} first {r['first_s']:7.3f} s  best {r['best_s']:7.3f} s  "
              f"peak RSS {r['peak_gib']:.2f} GiB (raw float32 itself {r['raw_gib']:.2f} GiB)")
    if "sspbe_numpy" in res:
        print(f"sspbe compiled kernel vs straightforward NumPy: "
              f"{res['sspbe_numpy']['best_s'] / res['sspbe']['best_s']:.1f}x faster")
