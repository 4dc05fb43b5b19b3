"""Per-frame speed of video / sequence extraction, and the single-frame command.

Run:  python benchmarks/bench_sequence.py [--frames N] [--repeat R]

Frames: 1920 x 1080 RGB, pitch 28 (68 x 38 micro-images, the 3D VIVANT video
frame size of thesis Table 5.6), the textured slanted surface of
``bench_dapbe.make_raw`` with a new texture per frame, written as 16-bit PNGs.

* ``command, 1 frame``: ``holo2d extract f000.png -o out.png --camera cam.toml``
  as a user runs it, a fresh process each time (interpreter start, imports,
  numba's start-up and cache loading, PNG decode and encode all counted);
  median and min of ``--repeat`` runs, CPU time (user + sys) beside it.
* ``floor``: a fresh process that imports numpy and numba and makes the
  first call of one trivial cached ``@njit`` function: what any numba-based
  command pays before its first kernel runs.
* ``sequence``: ``holo2d extract frames/ -o out/ --camera cam.toml`` over N
  frames in one fresh process; per frame = (total - first frame's start-up)
  / N is not separable from outside, so the process reports its own timings:
  the whole run, and the steady per-frame time after the first frame.
  ``--repeat`` such processes: each one's steady time, and the median run in
  full (the figure quoted is that median: one process can be much slower than the next).
* ``serial loop``: in that same process, the same frames extracted by the
  plain loop read -> prepare -> render -> write (no prefetch, one frame at a
  time on all threads, no writer thread): the baseline for
  :func:`holo2d.sequence.extract_sequence`'s pipelining (a reader one frame
  ahead, two frames rendering at once on half the threads each, a writer).

Measured with ``--frames 12 --repeat 2`` on 2 cores shared with other jobs
(load average 8-9, so about 5x an idle machine's times): steady 0.46 and
0.48 s/frame pipelined, serial loop 0.56 s/frame at 0.22 s of CPU a frame;
same bytes.  A warm frame on one thread (min of 7, same load): decode 22 ms,
similarity map 21 ms, blending kernel about 80 ms, PNG encode 25 ms of CPU:
the kernel is what 0.05 s/frame on two cores has to cut.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_dapbe import make_raw  # noqa: E402

FLOOR = r'''
import time
t0 = time.perf_counter()
import numpy as np
import numba
@numba.njit(cache=True)
def f(a):
    s = 0.0
    for i in range(a.size):
        s += a[i]
    return s
f(np.ones(3))
print(time.perf_counter() - t0)
'''

CHILD = r'''
import json, resource, sys, time
t0 = time.perf_counter()
from pathlib import Path
import holo2d.cli  # noqa: F401  the command line's process settings (OpenBLAS on one thread)
from holo2d import api
from holo2d.camera import Camera
from holo2d.io import read_image, write_image
from holo2d.sequence import extract_sequence
frames, out, cam = Path(sys.argv[1]), Path(sys.argv[2]), Camera.load(sys.argv[3])
times = []
import holo2d.sequence as seq
real = seq.write_image
def stamp(*a, **k):
    real(*a, **k)
    times.append(time.perf_counter())
seq.write_image = stamp
res = extract_sequence(frames, out / "pipelined", cam)
whole = time.perf_counter() - t0
steady = (times[-1] - times[0]) / (len(times) - 1)
cpu = lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
paths = sorted(frames.glob("*.png"))
(out / "serial").mkdir()
t, c = time.perf_counter(), cpu()
for p in paths:
    lf = api.prepare(read_image(p), cam)
    # the sequence's defaults: the default method, 1080 lines, cropped
    write_image(out / "serial" / p.name, api.render(lf, height=1080, fit="crop").image)
serial = (time.perf_counter() - t) / len(paths)
serial_cpu = (cpu() - c) / len(paths)
same = all((out / "serial" / p.name).read_bytes() == (out / "pipelined" / p.name).read_bytes()
           for p in paths)
print(json.dumps({"frames": len(paths), "whole_s": whole, "steady_s": steady,
                  "serial_s": serial, "serial_cpu_s": serial_cpu, "same_bytes": same}))
'''


# the children may write and use byte code, as the package has it after `pip install .`
_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def _timed(cmd):
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=_ENV)
    wall = time.perf_counter() - t
    if r.returncode:
        raise RuntimeError(r.stderr)
    return wall, r.stdout


def main(argv):
    n = int(argv[argv.index("--frames") + 1]) if "--frames" in argv else 20
    repeat = int(argv[argv.index("--repeat") + 1]) if "--repeat" in argv else 5
    from holo2d.camera import Camera
    from holo2d.io import write_image

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        frames = tmp / "frames"
        frames.mkdir()
        for i in range(n):
            write_image(frames / f"f{i:03d}.png", make_raw((1080, 1920), 28.0, seed=i), bits=16)
        Camera(pitch_x=28.0).save(tmp / "cam.toml")
        holo2d = [sys.executable, "-m", "holo2d"]
        _timed(holo2d + ["extract", str(frames / "f000.png"), "-o", str(tmp / "warm.png"),
                         "--camera", str(tmp / "cam.toml")])          # fill numba's cache
        cmd = [_timed(holo2d + ["extract", str(frames / "f000.png"), "-o", str(tmp / f"o{r}.png"),
                                "--camera", str(tmp / "cam.toml")])[0] for r in range(repeat)]
        (tmp / "floor.py").write_text(FLOOR)
        _timed([sys.executable, str(tmp / "floor.py")])              # fill its cache
        floor = [float(_timed([sys.executable, str(tmp / "floor.py")])[1]) for _ in range(repeat)]
        seqs = []
        for r in range(repeat):   # the figure quoted is a median of runs: one process each
            out = tmp / f"out{r}"
            out.mkdir()
            _, stdout = _timed([sys.executable, "-c", CHILD, str(frames), str(out),
                                str(tmp / "cam.toml")])
            seqs.append(json.loads(stdout.strip().splitlines()[-1]))
        steady = [s["steady_s"] for s in seqs]
        seq = seqs[int(np.argsort(steady)[len(steady) // 2])]   # the median run
    print(f"command, 1 frame (fresh process, all included): median {np.median(cmd):.3f} s, "
          f"min {min(cmd):.3f} s over {repeat}")
    print(f"floor: numpy + numba import + first cached call: median {np.median(floor):.3f} s, "
          f"min {min(floor):.3f} s")
    print(f"sequence of {seq['frames']} frames, {repeat} processes: steady s/frame (pipelined) "
          f"{', '.join(f'{s:.3f}' for s in steady)}")
    print(f"sequence of {seq['frames']} frames (one process, the median run): whole "
          f"{seq['whole_s']:.2f} s, "
          f"steady {seq['steady_s']:.3f} s/frame (pipelined); serial loop in the same process "
          f"{seq['serial_s']:.3f} s/frame (cpu {seq['serial_cpu_s']:.3f} s); "
          f"ratio {seq['serial_s'] / seq['steady_s']:.2f}x; same bytes: {seq['same_bytes']}")


if __name__ == "__main__":
    main(sys.argv[1:])
