"""Speed and memory of DAPBe, against its first straightforward version.

Run:  python benchmarks/bench_dapbe.py [--repeat N] [--cold]

Two raws, each rendered once and handed to fresh processes (a user's
command: imports and numba's on-disk cache loading are paid in every
process; file decode is not timed):

* ``georgiev``: 7240 x 5433 RGB, pitch 75 (96 x 72 micro-images, the thesis's
  Plenoptic 2.0 content), to a 1080-line output.  Target < 3 s, < 3 GiB.
* ``vivant``: 1920 x 1080 RGB, pitch 28 (3D VIVANT frame size), to 1080
  lines.  Target < 0.3 s.

The scene is a textured surface whose patch size grows from 0.12 to 0.3
pitch across the image, so the NCC search, Eq. 18 and the projection see
realistic work.  ``fast`` is :func:`holo2d.render.dapbe.dapbe`; ``v1`` is the first
straightforward version: the NumPy similarity map
(``tests/_reference.py``, vectorised over micro-images, one
``(r, q)`` at a time) with the same estimator, optimisation and projection
kernel.  Each process times ``light_field`` + the whole pipeline (numba's
first-call initialisation and cache loading included); the wall time is the
median (and min) of ``--repeat`` processes (half as many for ``v1``), and
CPU time (user + system of all threads) is given beside it because on a
shared machine the wall time also counts other people's work.  ``--cold`` also times one
process with an empty numba cache (compilation included, a first-ever run).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CASES = {"georgiev": ((5433, 7240), 75.0), "vivant": ((1080, 1920), 28.0)}

CHILD = r'''
import json, resource, sys, time
t_import = time.perf_counter()
import numpy as np
from holo2d.camera import Camera, light_field
from holo2d.render.dapbe import dapbe
from holo2d.patches import disparity, estimator, optimise_patch_sizes, similarity_map
sys.path.insert(0, sys.argv[4])                    # tests/: the test-only NumPy baseline
from _reference import similarity_map_reference
from holo2d.render.projection import project_blend
t_import = time.perf_counter() - t_import
path, pitch, version = sys.argv[1], float(sys.argv[2]), sys.argv[3]
raw = np.load(path)                                   # decode: not timed
cam = Camera(pitch_x=pitch)

def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime

stages, stages_cpu = {}, {}
t0, c0 = time.perf_counter(), cpu()
lf = light_field(raw, cam)

def stage(name, fn):
    t, c = time.perf_counter(), cpu()
    out = fn()
    stages[name], stages_cpu[name] = time.perf_counter() - t, cpu() - c
    return out

sim = stage("similarity", lambda: (similarity_map if version == "fast" else similarity_map_reference)(lf))
theta = stage("estimator", lambda: estimator(sim))
ps = stage("optimise", lambda: optimise_patch_sizes(theta, disparity(theta)))
img = stage("projection", lambda: project_blend(lf, ps, out_height=1080))
wall, cpu_s = time.perf_counter() - t0, cpu() - c0
if version == "fast":                       # the public entry point gives the same image
    assert np.array_equal(img, dapbe(lf, out_height=1080))
    t, c = time.perf_counter(), cpu()             # steady state: no first-call initialisation
    similarity_map(lf)
    stages["similarity (2nd call)"], stages_cpu["similarity (2nd call)"] = time.perf_counter() - t, cpu() - c
print(json.dumps({"wall_s": wall, "cpu_s": cpu_s, "stages": stages, "stages_cpu": stages_cpu,
                  "import_s": t_import,
                  "peak_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
                  "raw_gib": raw.nbytes / 2**30, "grid": list(lf.grid_shape),
                  "out": list(img.shape), "median_ps": float(np.median(ps))}))
'''


def make_raw(shape, pitch, seed=0):
    """A textured slanted surface seen by an aligned square grid (SPEC §3 mapping).

    Micro-image k shows the texture around ``c_k * M_k / mu`` at unit spacing
    (upright), with ``M_k`` growing from 0.12 to 0.3 pitch left to right.
    """
    from scipy.ndimage import gaussian_filter

    H, W = shape
    n = int(round(pitch))
    K, L = W // n, H // n
    rng = np.random.default_rng(seed)
    m = 0.12 * pitch + 0.18 * pitch * (np.arange(K) + 0.5) / K
    th, tw = int(H * m.max() / pitch) + 2 * n, int(W * m.max() / pitch) + 2 * n
    tex = gaussian_filter(rng.random((th, tw, 3), dtype=np.float32), (1.2, 1.2, 0))
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    raw = np.zeros((H, W, 3), np.float32)
    for k in range(K):
        for l in range(L):
            cx, cy = (k + 0.5) * n, (l + 0.5) * n
            x0 = int(round(cx * m[k] / pitch)) + n // 2
            y0 = int(round(cy * m[k] / pitch)) + n // 2
            raw[l * n:(l + 1) * n, k * n:(k + 1) * n] = tex[y0:y0 + n, x0:x0 + n]
    return raw


def run(path, pitch, version, env=None):
    tests = str(Path(__file__).resolve().parents[1] / "tests")
    out = subprocess.run([sys.executable, "-c", CHILD, str(path), str(pitch), version, tests],
                         capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv):
    repeat = int(argv[argv.index("--repeat") + 1]) if "--repeat" in argv else 3
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (shape, pitch) in CASES.items():
            path = Path(tmp) / f"{name}.npy"
            np.save(path, make_raw(shape, pitch))
            run(path, pitch, "fast")                              # fill the numba cache
            if "--cold" in argv:
                env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"cold-cache-{name}"))
                results[(name, "cold")] = [run(path, pitch, "fast", env)]
            for version in ("fast", "v1"):
                n = repeat if version == "fast" else max(1, repeat // 2)
                results[(name, version)] = [run(path, pitch, version) for _ in range(n)]
    for (name, version), runs in results.items():
        w = sorted(r["wall_s"] for r in runs)
        c = sorted(r["cpu_s"] for r in runs)
        st = {k: np.median([r["stages"][k] for r in runs]) for k in runs[0]["stages"]}
        sc = {k: np.median([r["stages_cpu"][k] for r in runs]) for k in runs[0]["stages"]}
        r0 = runs[0]
        print(f"{name:8s} {version:4s} grid {r0['grid']} -> {r0['out']}: wall median {np.median(w):6.3f} s "
              f"(min {w[0]:.3f}), cpu {np.median(c):6.3f} s, peak {max(r['peak_gib'] for r in runs):.2f} GiB "
              f"(raw {r0['raw_gib']:.2f}), import {r0['import_s']:.2f} s; wall/cpu per stage: "
              + ", ".join(f"{k} {st[k]:.3f}/{sc[k]:.3f}" for k in st))
    for name in CASES:
        f, v = results[(name, "fast")], results[(name, "v1")]
        ws = np.median([r["wall_s"] for r in v]) / np.median([r["wall_s"] for r in f])
        cs = np.median([r["cpu_s"] for r in v]) / np.median([r["cpu_s"] for r in f])
        ss = (np.median([r["stages"]["similarity"] for r in v])
              / np.median([r["stages"]["similarity"] for r in f]))
        sc = (np.median([r["stages_cpu"]["similarity"] for r in v])
              / np.median([r["stages_cpu"]["similarity"] for r in f]))
        warm = (np.median([r["stages_cpu"]["similarity"] for r in v])
                / np.median([r["stages_cpu"]["similarity (2nd call)"] for r in f]))
        print(f"{name}: fast vs first version: whole pipeline {ws:.1f}x wall ({cs:.1f}x cpu), "
              f"similarity map {ss:.1f}x wall ({sc:.1f}x cpu; {warm:.1f}x cpu without the "
              f"fresh process's numba initialisation)")
    return results


def test_bench_dapbe():  # pragma: no cover - run on purpose: pytest benchmarks/bench_dapbe.py
    import pytest
    pytest.importorskip("numba")
    main(["--repeat", "1"])


if __name__ == "__main__":
    main(sys.argv[1:])
