"""Speed and accuracy of the automatic calibration (issue 6).

Run:  python benchmarks/bench_calibrate.py [--repeat N] [--sweep N] [--seed S]

* Speed: a 7240 x 5433 RGB raw (pitch 74.7, square, inverted, rotation
  0.4 degrees, vignetting 0.2, noise 0.01, the ``three_planes`` scene of
  :mod:`holo2d.synth`) is rendered once (cached in the temp folder) and
  ``calibrate(raw)`` is timed ``--repeat`` times in one process after a
  warm-up call: median and min wall time, CPU time (user + system, both
  cores) beside it because the machine is shared.  Target: under 2 s.
* ``--sweep N``: N random raws (pitch 12-80, rotation -3..3, both grids and
  signs, noise 0-0.02, vignetting 0-0.4, about 24 micro-images across,
  at most 2000 px) and the distribution of the errors against the issue's
  limits (pitch 0.02 px, rotation 0.05 deg, offset 0.3 px).
* ``--dapbe`` (with ``--sweep``): per case also the PSNR against the
  ground truth (SPEC §4, 200 px high) of DAPBe with the detected camera
  (its origin moved to its micro-image nearest the true origin, so that
  both outputs have the same frame) and with the true one; the issue asks
  for at most 0.3 dB between them.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _calibrate_cases import dapbe_psnr, errors, on_true_origin, random_cases, render  # noqa: E402

from holo2d.calibrate import calibrate  # noqa: E402
from holo2d.camera import Camera  # noqa: E402

BIG = Camera(pitch_x=74.7, rotation=0.4, inverted=True, offset_x=30.2, offset_y=41.7)


def big_raw() -> np.ndarray:
    cache = Path(tempfile.gettempdir()) / "holo2d_bench_calibrate_7240x5433.npy"
    if cache.exists():
        return np.load(cache)
    from holo2d.synth import synthesize

    t = time.perf_counter()
    raw = synthesize("three_planes", camera=BIG, shape=(5433, 7240), seed=3, supersample=1,
                     vignetting=0.2, noise=0.01).raw
    print(f"rendered 7240x5433 in {time.perf_counter() - t:.1f} s (cached in {cache})")
    np.save(cache, raw)
    return raw


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def speed(repeat: int) -> None:
    raw = big_raw()
    load = os.getloadavg()[0]
    t = time.perf_counter()
    first = calibrate(raw)
    t_first = time.perf_counter() - t
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = cpu(), time.perf_counter()
        cal = calibrate(raw)
        walls.append(time.perf_counter() - t0)
        cpus.append(cpu() - c0)
    cam = cal.camera
    assert cam == first.camera
    print(f"7240x5433 RGB, pitch 74.7: wall median {np.median(walls):.2f} s (min {min(walls):.2f}), "
          f"CPU {np.median(cpus):.2f} s, first call {t_first:.2f} s; load average {load:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after")
    print(f"  found pitch {cam.pitch_x:.4f} x {cam.pitch_y:.4f}, rotation {cam.rotation:.4f}, "
          f"inverted {cam.inverted}, confidence {cal.confidence:.2f}; stages {cal.diagnostics['seconds']}")


def sweep(n: int, seed: int, with_dapbe: bool = False) -> None:
    rows, fails = [], []
    for case in random_cases(n, seed=seed):
        s = render(case)
        t = time.perf_counter()
        try:
            cam = calibrate(s.raw).camera
        except Exception as exc:  # a failure is a result here
            fails.append((case["id"], repr(exc)))
            continue
        e = errors(cam, s.camera)
        e["seconds"] = time.perf_counter() - t
        e["ok"] = e["pitch"] <= 0.02 and e["rotation"] <= 0.05 and e["offset"] <= 0.3 and e["grid"] and e["inverted"]
        rows.append((case, e))
        extra = ""
        if with_dapbe:
            e["psnr_true"], e["psnr_auto"] = dapbe_psnr(s, [s.camera, on_true_origin(cam, s.camera)])
            extra = f" DAPBe {e['psnr_true']:.2f} / {e['psnr_auto']:.2f} dB"
        print(f"{'ok ' if e['ok'] else 'BAD'} {case['id']:48s} {case['scene']:12s} pitch {e['pitch']:.4f} "
              f"rot {e['rotation']:.4f} offset {e['offset']:.3f} grid {e['grid']} inv {e['inverted']} "
              f"{e['seconds']:.2f} s{extra}", flush=True)
    ok = sum(e["ok"] for _, e in rows)
    print(f"\n{ok} of {n} within all limits; {len(fails)} raised: {fails}")
    for key in ("pitch", "rotation", "offset"):
        v = np.array([e[key] for _, e in rows])
        print(f"  {key}: median {np.median(v):.4f}, 90th percentile {np.percentile(v, 90):.4f}, max {v.max():.4f}")
    print(f"  grid right {sum(e['grid'] for _, e in rows)}/{len(rows)}, "
          f"inversion right {sum(e['inverted'] for _, e in rows)}/{len(rows)}")
    runs = [e for _, e in rows if np.isfinite(e["psnr_true"])] if with_dapbe else []
    if runs:
        loss = np.array([e["psnr_true"] - e["psnr_auto"] for e in runs])
        print(f"  DAPBe loss (true - detected camera) on the {len(runs)} raws DAPBe can extract "
              f"({len(rows) - len(runs)} have micro-images too small for its templates): median "
              f"{np.nanmedian(loss):+.3f} dB, max {np.nanmax(loss):+.3f} dB, within 0.3 dB "
              f"{int(np.sum(loss <= 0.3))}/{len(runs)}, another frame (wrong grid) {int(np.isnan(loss).sum())}")
        ok = [e["psnr_true"] - e["psnr_auto"] for e in runs if e["ok"]]
        if ok:
            print(f"  ... on the raws within all calibration limits: max {max(ok):+.3f} dB, "
                  f"within 0.3 dB {sum(x <= 0.3 for x in ok)}/{len(ok)}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sweep", type=int, default=0, help="also run a sweep of N random raws")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--dapbe", action="store_true", help="with --sweep: DAPBe PSNR, detected vs true camera")
    args = ap.parse_args(argv)
    if not args.no_speed:
        speed(args.repeat)
    if args.sweep:
        sweep(args.sweep, args.seed, args.dapbe)


if __name__ == "__main__":
    main()
