"""Speed of the shared projection / blending kernel: the scatter against the previous gather.

Run:  python benchmarks/bench_projection.py [--repeat N] [--reference] [--no-fresh]

Two cases, each rendered to a 1080-line output:

* ``vivant``: 1920 x 1080 RGB, pitch 28 (68 x 38 micro-images):
  ``synthesize('three_planes', camera=Camera(pitch_x=28), shape=(1080, 1920))``
  with DAPBe's own patch map (``dapbe(lf, return_intermediates=True).patch_map``).
* ``georgiev``: 7240 x 5433 RGB, pitch 75 (96 x 72), a uniform random raw, one
  patch size 9 (SSPBe).

``new`` is :func:`holo2d.render.projection.project_blend` (the scatter kernel,
one patch size per micro-image); ``old`` is the previous kernel, the
per-output-pixel gather ``_blend_kernel_gather`` (which still serves
``pixel_patch_size``), run through the same set-up on the same inputs
(``_render(..., gather=True)``).  Both run in this process, alternately, after
a warm-up call each (numba's cache loading excluded); the wall time
(``perf_counter``) and the CPU time (``process_time``: user + system of all
threads) of each call are taken, and their median and minimum over
``--repeat`` calls are printed.  The machine is shared, so the load average
before and after is printed too: on a loaded machine the wall time counts
other people's work; CPU time is the steadier figure.

The whole DAPBe pipeline of the ``vivant`` case (``light_field``, patch sizes,
projection) is timed in-process (steady state) and, unless ``--no-fresh``, in
fresh processes as a user's command would run it (numba's first-call
initialisation and cache loading included; imports and file decode excluded).
``--reference`` also gives the maximum difference of ``new`` against the NumPy
scatter ``project_blend_reference`` (slow: tens of seconds per case).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

OUT_HEIGHT = 1080

CHILD = r'''
import json, sys, time
import numpy as np
from holo2d.camera import Camera, light_field
from holo2d.patches import disparity, estimator, optimise_patch_sizes, similarity_map
from holo2d.render.projection import _patch_array, _render, output_shape, project_blend
raw = np.load(sys.argv[1])                              # decode: not timed
version, out_height = sys.argv[2], int(sys.argv[3])
t0, c0 = time.perf_counter(), time.process_time()
lf = light_field(raw, Camera(pitch_x=28))
ps = optimise_patch_sizes(theta := estimator(similarity_map(lf)), disparity(theta))
t1, c1 = time.perf_counter(), time.process_time()
if version == "new":
    img = project_blend(lf, ps, out_height=out_height)
else:
    img = _render(lf, _patch_array(lf, ps), np.zeros((0, 0)), (0.0, 0.0),
                  output_shape(lf, out_height), 1.0, False, gather=True)[0]
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({"wall": t2 - t0, "cpu": c2 - c0, "patch_wall": t1 - t0, "patch_cpu": c1 - c0,
                  "proj_wall": t2 - t1, "proj_cpu": c2 - c1}))
'''


def _timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def _stats(xs):
    return float(np.median(xs)), float(np.min(xs))


def _load():
    return "%.1f / %.1f / %.1f" % os.getloadavg()


def cases():
    from holo2d.camera import Camera, light_field
    from holo2d.render.dapbe import dapbe
    from holo2d.synth import synthesize

    s = synthesize("three_planes", camera=Camera(pitch_x=28), shape=(1080, 1920))
    lf = light_field(s.raw, Camera(pitch_x=28))
    ps = dapbe(lf, return_intermediates=True).patch_map
    yield "vivant", "1920x1080 RGB, pitch 28 (68x38), DAPBe patch map", s.raw, lf, ps
    raw = np.random.default_rng(0).random((5433, 7240, 3), dtype=np.float32)
    lf = light_field(raw, Camera(pitch_x=75))
    yield "georgiev", "7240x5433 RGB, pitch 75 (96x72), patch 9", raw, lf, 9.0


def main(argv):
    import numba

    from holo2d.render.dapbe import dapbe
    from holo2d.render.projection import _patch_array, _render, output_shape, project_blend

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _reference import project_blend_reference   # the test-only NumPy baseline

    repeat = int(argv[argv.index("--repeat") + 1]) if "--repeat" in argv else 5
    print(f"numba {numba.__version__}, {numba.get_num_threads()} threads, "
          f"{os.cpu_count()} CPUs; load average (1/5/15 min) before: {_load()}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, label, raw, lf, ps in cases():
            new = lambda: project_blend(lf, ps, out_height=OUT_HEIGHT)  # noqa: E731
            old = lambda: _render(lf, _patch_array(lf, ps), np.zeros((0, 0)), (0.0, 0.0),  # noqa: E731
                                  output_shape(lf, OUT_HEIGHT), 1.0, False, gather=True)[0]
            a, b = new(), old()                                 # warm-up (cache loading)
            diff = float(np.abs(a - b).max())
            t = {"new": ([], []), "old": ([], [])}
            load0 = _load()
            for _ in range(repeat):
                for version, fn in (("new", new), ("old", old)):
                    _, wall, cpu = _timed(fn)
                    t[version][0].append(wall)
                    t[version][1].append(cpu)
            load1 = _load()
            row = {"case": name, "label": label, "out": list(a.shape), "diff_old": diff,
                   "load": f"{load0} → {load1}"}
            for version in ("new", "old"):
                row[version] = {"wall": _stats(t[version][0]), "cpu": _stats(t[version][1])}
            if "--reference" in argv:
                ref = project_blend_reference(lf, ps, out_height=OUT_HEIGHT)
                row["diff_reference"] = float(np.abs(a - ref).max())
            if name == "vivant":
                dapbe(lf, out_height=OUT_HEIGHT)
                pw, pc = [], []
                for _ in range(repeat):
                    _, wall, cpu = _timed(lambda: dapbe(lf, out_height=OUT_HEIGHT))
                    pw.append(wall)
                    pc.append(cpu)
                row["pipeline"] = {"wall": _stats(pw), "cpu": _stats(pc)}
                if "--no-fresh" not in argv:
                    path = Path(tmp) / "vivant.npy"
                    np.save(path, raw)
                    fresh = {}
                    for version in ("new", "old"):
                        runs = [json.loads(subprocess.run(
                            [sys.executable, "-c", CHILD, str(path), version, str(OUT_HEIGHT)],
                            capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
                            for _ in range(max(1, repeat // 2 + 1))]
                        fresh[version] = {k: _stats([r[k] for r in runs]) for k in runs[0]}
                    row["fresh"] = fresh
            rows.append(row)
            print(json.dumps(row))
    print(f"load average after: {_load()}")
    print()
    print("| case | kernel | wall median (min) | CPU median (min), all threads | old / new, wall / CPU "
          "| max abs diff | load average (1/5/15) before → after |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        n, o = r["new"], r["old"]
        ratio = f"{o['wall'][0] / n['wall'][0]:.1f}x / {o['cpu'][0] / n['cpu'][0]:.1f}x"
        diff = f"{r['diff_old']:.1e} vs old" + (f", {r['diff_reference']:.1e} vs reference"
                                                 if "diff_reference" in r else "")
        print(f"| {r['label']} → {r['out'][0]}x{r['out'][1]} | scatter (new) | {n['wall'][0]:.3f} s "
              f"({n['wall'][1]:.3f}) | {n['cpu'][0]:.3f} s ({n['cpu'][1]:.3f}) | {ratio} | {diff} "
              f"| {r['load']} |")
        print(f"| same | gather (old) | {o['wall'][0]:.3f} s ({o['wall'][1]:.3f}) | {o['cpu'][0]:.3f} s "
              f"({o['cpu'][1]:.3f}) | | | |")
    for r in rows:
        if "pipeline" in r:
            p = r["pipeline"]
            print(f"\nDAPBe pipeline ({r['case']}), in-process steady state: wall {p['wall'][0]:.3f} s "
                  f"(min {p['wall'][1]:.3f}), CPU {p['cpu'][0]:.3f} s (min {p['cpu'][1]:.3f})")
        for version, f in r.get("fresh", {}).items():
            print(f"DAPBe pipeline ({r['case']}), fresh process, {version} kernel: wall "
                  f"{f['wall'][0]:.3f} s (min {f['wall'][1]:.3f}), CPU {f['cpu'][0]:.3f} s; "
                  f"patch sizes {f['patch_wall'][0]:.3f} / {f['patch_cpu'][0]:.3f} s, "
                  f"projection {f['proj_wall'][0]:.3f} / {f['proj_cpu'][0]:.3f} s (wall / CPU)")


if __name__ == "__main__":
    main(sys.argv[1:])
