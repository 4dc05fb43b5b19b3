"""Speed of the depth-based methods DMe and DBe, against their targets.

Run:  python benchmarks/bench_depth.py [--large] [--only dme|dbe]

A synthetic ``three_planes`` raw of 1920 x 1080 with pitch 28 (68 x 38
micro-images; RGB, and the same scene as an RGGB mosaic for DBe's
demosaicing) is extracted to a 1080-line output through ``holo2d.api.render``
(the path the CLI takes, output conditioning included).  ``--large`` adds a
7240 x 5433 raw with pitch 75 (96 x 72 micro-images, the thesis's Plenoptic
2.0 size) and one with pitch 28 (258 x 194 micro-images).

Each case runs in its own process; the raw is rendered once beforehand and
its rendering time is not counted.  Reported: the first call (which loads the
numba caches), the best of three further calls (wall clock), the CPU time of
that call (all threads) and the load average, since the machine is shared.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CASE = r'''
import json, os, sys, time
import numpy as np
from holo2d import api
from holo2d.camera import Camera, light_field
from holo2d.preprocess import preprocess
path, pitch, method, bayer = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4] == "1"
raw = np.load(path)
cam = Camera(pitch_x=pitch)
opts = {"bayer": "RGGB"} if bayer else {}
def run():
    lf = light_field(preprocess(raw, cam), cam)
    return api.render(lf, method, height=1080, **opts)
t = time.perf_counter(); run(); first = time.perf_counter() - t
best = (float("inf"), 0.0)
for _ in range(3):
    t, c = time.perf_counter(), time.process_time()
    run()
    best = min(best, (time.perf_counter() - t, time.process_time() - c))
print(json.dumps({"first_s": first, "best_s": best[0], "cpu_s": best[1], "load": os.getloadavg()[0]}))
'''

RAWS = {
    "1920x1080 p28": ((1080, 1920), 28.0, 2),
    "7240x5433 p75": ((5433, 7240), 75.0, 1),
    "7240x5433 p28": ((5433, 7240), 28.0, 1),
}


def make_raw(folder: Path, name: str, bayer: bool) -> Path:
    import numpy as np

    from holo2d.camera import Camera
    from holo2d.synth import synthesize
    shape, pitch, ss = RAWS[name]
    s = synthesize("three_planes", camera=Camera(pitch_x=pitch), shape=shape, supersample=ss,
                   bayer=bayer)
    path = folder / f"{name.replace(' ', '_')}_{int(bayer)}.npy"
    np.save(path, s.raw)
    return path


def run(path: Path, pitch: float, method: str, bayer: bool) -> dict:
    out = subprocess.run([sys.executable, "-c", CASE, str(path), str(pitch), method, str(int(bayer))],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    names = list(RAWS) if "--large" in sys.argv else ["1920x1080 p28"]
    cases = [("dme", False), ("dbe", False), ("dbe", True)]
    if "--only" in sys.argv:
        only = sys.argv[sys.argv.index("--only") + 1]
        cases = [c for c in cases if c[0] == only]
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            pitch = RAWS[name][1]
            raws = {b: make_raw(Path(tmp), name, b) for b in {bayer for _, bayer in cases}}
            for method, bayer in cases:
                r = run(raws[bayer], pitch, method, bayer)
                label = f"{method}{' (RGGB mosaic)' if bayer else ''}"
                print(f"{name:14s} {label:18s} first {r['first_s']:6.2f} s  best {r['best_s']:6.2f} s  "
                      f"cpu {r['cpu_s']:6.2f} s  load {r['load']:.1f}", flush=True)
