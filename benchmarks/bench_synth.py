"""Speed of the synthetic camera: ``python benchmarks/bench_synth.py``.

Targets (2-core machine): a 1200 x 900 raw of 3 layers at 4 x 4 super-sampling
in under 3 s; a 7240 x 5433 raw (Georgiev size, pitch 75) in under 60 s and
4 GiB.  Each case runs in a fresh subprocess (after one warm-up run that
compiles or loads the numba cache), so that the peak resident memory is the
case's own.  Prints a Markdown table.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

CASES = [
    # name, scene, pitch, (H, W), supersample
    ("1200x900, 3 layers, 4x4", "three_planes", 36.0, (900, 1200), 4),
    ("1200x900, slanted (per-sample M), 4x4", "slanted", 36.0, (900, 1200), 4),
    ("7240x5433, pitch 75, 3 layers, 4x4", "three_planes", 75.0, (5433, 7240), 4),
]

CHILD = r"""
import json, resource, sys, time
from holo2d.camera import Camera
from holo2d.synth import SCENES, render_raw, ground_truth
scene, pitch, h, w, ss = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
cam = Camera(pitch_x=pitch)
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
t0 = time.perf_counter()
sc = SCENES[scene]((h, w), pitch)
t1 = time.perf_counter()
c1 = cpu()
raw = render_raw(sc, cam, (h, w), supersample=ss)
t2 = time.perf_counter()
c2 = cpu()
gt = ground_truth(sc, cam, (h, w), out_height=1080)
t3 = time.perf_counter()
print(json.dumps({"scene_s": t1 - t0, "render_s": t2 - t1, "gt_s": t3 - t2, "render_cpu_s": c2 - c1,
                  "peak_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}))
"""


def run(scene, pitch, shape, ss):
    out = subprocess.run([sys.executable, "-c", CHILD, scene, str(pitch), str(shape[0]), str(shape[1]), str(ss)],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    run("plane", 36.0, (72, 72), 1)  # warm-up: compile / load the numba cache
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print("| case | scene build (s) | render_raw (s) | total (s) | render_raw CPU (s, both cores) "
          "| GT at 1080 rows (s) | peak memory (GiB) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, scene, pitch, shape, ss in CASES:
        r = run(scene, pitch, shape, ss)
        print(f"| {name} | {r['scene_s']:.2f} | {r['render_s']:.2f} | {r['scene_s'] + r['render_s']:.2f} "
              f"| {r['render_cpu_s']:.2f} | {r['gt_s']:.2f} | {r['peak_gib']:.2f} |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
