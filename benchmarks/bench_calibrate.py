"""Speed and accuracy of the automatic calibration.

Run:  python benchmarks/bench_calibrate.py [--repeat N] [--sweep N] [--seed S] [--apertures]
      [--circular N] [--dapbe] [--real] [--no-speed] [--stages [--stage-raws NAMES]]
      [--commands CASES [--baseline-src DIR]]

* ``--stages``: three raws of :mod:`holo2d.synth` (the ``three_planes``
  scene, one sample per pixel, cached in the temp folder): 1296 x 864 and
  6000 x 3996 hexagonal, pitch 32, circular micro-images (radius 0.92 of
  half the pitch, vignetting 0.2, noise 0.01); 7200 x 5400 square, pitch 75
  (vignetting 0.2, noise 0.01).  For each: ``calibrate`` from the raw alone,
  with pitch, grid and rotation given (the offset one fit of the tiles'
  phases; the inversion still detected), and with the whole geometry given
  (inversion too); per run the stage times of ``diagnostics["seconds"]`` and
  the largest distance, corner to corner, of a detected micro-image centre
  from the true one.  Measured on the shared 2-core machine, load 3-5, with
  ``OPENBLAS_NUM_THREADS=1`` (as the command line runs), each version
  (``before``: 804e1a6; ``after``: this one) in its own process, alternating,
  two rounds (both given):

  | raw | version | from the raw alone | worst centre | pitch, grid, rotation given | worst centre |
  |---|---|---|---|---|---|
  | 1296 x 864 hex | before | 2.11, 1.56 s (lattice 1.20, 0.97; refine 0.84, 0.52) | 0.044 px | 0.143, 0.127 s (offset 0.08) | 0.031 px |
  | 1296 x 864 hex | after | 1.31, 1.41 s (lattice 0.70, 0.67; refine 0.53, 0.63; fit 0.02-0.03) | 0.058 px | 0.076, 0.123 s (offset 0.021, 0.033) | 0.057 px |
  | 6000 x 3996 hex | before | 4.21, 3.28 s (lattice 2.90, 2.08; refine 1.26, 1.16) | 0.138 px | 0.095, 0.113 s (offset 0.055, 0.067) | 0.141 px |
  | 6000 x 3996 hex | after | 1.97, 3.05 s (lattice 1.54, 2.58; refine 0.25, 0.27; fit 0.13, 0.14) | 0.064 px | 0.092, 0.132 s (offset 0.044, 0.068) | 0.036 px |
  | 7200 x 5400 square | before | 1.67, 1.22 s (lattice 1.09, 0.80; inversion 0.16, 0.17) | 0.905 px (confidence 0.83) | 0.260, 0.280 s (offset 0.11, 0.10) | 0.289 px |
  | 7200 x 5400 square | after | 1.48, 1.73 s (lattice 0.77, 0.96; fit 0.18, 0.21; inversion 0.32, 0.34) | 0.445 px (confidence 0.83) | 0.264, 0.304 s (offset 0.075, 0.091) | 0.381 px |

  With the whole geometry given: 0.014-0.057 s for both.  The 7200 x 5400 rows
  are a later pair of rounds (load 1-3), after the fit's tiles were read through
  the shared block-averaged gray image.  Why the
  7200 x 5400 raw stays 0.4 px off (its whole-pixel pitch and one sample per
  pixel put every boundary on the same pixel edge): docs/calibration.md, The
  lattice fit.

* ``--commands small,big,square75``: whole commands in fresh processes on the
  raws of ``benchmarks/bench_commands.py`` (``holo2d synth``: hexagonal
  circular micro-images of pitch 32, 1296 x 864 and 6000 x 3996; square pitch
  75, 7240 x 5433): a process that only imports the command line and decodes
  the raw, ``holo2d calibrate RAW --json``, ``holo2d extract`` with the camera
  file and from the raw alone; alternating with ``--baseline-src`` (804e1a6's
  ``src``); medians of 3 (small) and 2 (big, square75) runs, load 1-3:

  | case | version | decode only | calibrate minus decode | extract, raw alone minus camera file | calibrate peak GiB | decode peak GiB |
  |---|---|---|---|---|---|---|
  | small | before | 0.16 s | 1.23 s | 1.37 s | 0.22 | 0.05 |
  | small | after | 0.16 s | 0.93 s | 0.96 s | 0.18 | 0.05 |
  | big | before | 0.91 s | 3.29 s | 1.80 s | 0.64 | 0.41 |
  | big | after | 0.95 s | 1.86 s | 2.57 s | 0.62 | 0.41 |
  | square75 | before | 0.94 s | 3.22 s | 3.91 s | 0.82 | 0.58 |
  | square75 | after | 1.06 s | 2.33 s | 3.56 s | 0.64 | 0.58 |

  The extract columns of the big raw scatter by seconds from run to run (its
  render takes 3.8-6.4 s), so their difference is loose.  Worst centre on these
  raws (their ``camera.toml``), in one process: small 0.051 -> 0.072 px, big
  0.081 -> 0.064 px, square75 0.116 -> 0.096 px (confidence 0.82 both).

* Speed: a 7240 x 5433 RGB raw (pitch 74.7, square, inverted, rotation
  0.4 degrees, vignetting 0.2, noise 0.01, the ``three_planes`` scene of
  :mod:`holo2d.synth`) is rendered once (cached in the temp folder) and
  ``calibrate(raw)`` is timed ``--repeat`` times in one process after a
  warm-up call: median and min wall time, CPU time (user + system, both
  cores) beside it because the machine is shared.  Target: under 2 s.
* ``--sweep N``: N random raws (pitch 12-80, rotation -3..3, both grids and
  signs, noise 0-0.02, vignetting 0-0.4, about 24 micro-images across,
  at most 2000 px) and the distribution of the errors against the
  limits (pitch 0.02 px, rotation 0.05 deg, offset 0.3 px).
* ``--apertures`` (with ``--sweep``): half the raws (the same cameras and
  scenes as without it) get circular micro-images with dark gaps, radius
  0.8-0.95 of half the pitch.
* ``--circular N``: N raws of the circular class (hexagonal circular
  micro-images, pitch 32 x 27.71, 40 x 31 of them, upright and inverted,
  vignetting, noise, Bayer mosaics): pitch within 0.05 px, grid and
  inversion right.
* Every sweep also counts the wrong grids (a lattice more than 1 px off or
  of the other type) and their confidence: none may reach 0.9 (the confidence below which a grid is warned about);
  a refused raw (InputError) is no wrong grid.
* ``--real``: the seven real-image checks' images, with the detected
  aperture radius and the time per image.
* ``--dapbe`` (with ``--sweep`` or ``--circular``): per case also the PSNR against the
  ground truth (SPEC §4, 200 px high) of DAPBe with the detected camera
  (its origin moved to its micro-image nearest the true origin, so that
  both outputs have the same frame) and with the true one; at most 0.3 dB
  between them is the target.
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
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _calibrate_cases import (circular_cases, dapbe_psnr, errors, on_true_origin, random_cases,  # noqa: E402
                              render)

from holo2d.calibrate.exact import centre_error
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


def sweep(cases, with_dapbe: bool = False, pitch_limit: float = 0.02, offset_limit: float = 0.3) -> None:
    rows, fails = [], []
    for case in cases:
        s = render(case)
        t = time.perf_counter()
        try:
            cal = calibrate(s.raw)
        except Exception as exc:  # a failure is a result here
            fails.append((case["id"], repr(exc)))
            print(f"REFUSED {case['id']}: {exc}", flush=True)
            continue
        cam = cal.camera
        e = errors(cam, s.camera)
        e["seconds"] = time.perf_counter() - t
        e["confidence"] = cal.confidence
        e["wrong_grid"] = e["pitch"] > 1.0 or not e["grid"]
        e["ok"] = (e["pitch"] <= pitch_limit and e["rotation"] <= 0.05 and e["offset"] <= offset_limit
                   and e["grid"] and e["inverted"])
        e["psnr_true"] = e["psnr_auto"] = float("nan")
        rows.append((case, e))
        extra = ""
        if with_dapbe and not case.get("bayer"):
            e["psnr_true"], e["psnr_auto"] = dapbe_psnr(s, [s.camera, on_true_origin(cam, s.camera)])
            extra = f" DAPBe {e['psnr_true']:.2f} / {e['psnr_auto']:.2f} dB"
        radius = "-" if cam.aperture_radius is None else f"{cam.aperture_radius:.2f}"
        print(f"{'ok ' if e['ok'] else 'BAD'} {case['id']:56s} {case['scene']:12s} pitch {e['pitch']:.4f} "
              f"rot {e['rotation']:.4f} offset {e['offset']:.3f} grid {e['grid']} inv {e['inverted']} "
              f"conf {cal.confidence:.2f} radius {radius} {e['seconds']:.2f} s{extra}", flush=True)
    n = len(cases)
    ok = sum(e["ok"] for _, e in rows)
    print(f"\n{ok} of {n} within all limits (pitch {pitch_limit} px, rotation 0.05 deg, offset "
          f"{offset_limit} px, grid, inversion); {len(fails)} refused: {fails}")
    wrong = [(c["id"], round(e["confidence"], 2)) for c, e in rows if e["wrong_grid"]]
    print(f"  wrong grids {len(wrong)}: {wrong}; at confidence >= 0.9: "
          f"{sum(1 for _, cf in wrong if cf >= 0.9)}")
    if not rows:
        return
    for key in ("pitch", "rotation", "offset"):
        v = np.array([e[key] for _, e in rows])
        print(f"  {key}: median {np.median(v):.4f}, 90th percentile {np.percentile(v, 90):.4f}, max {v.max():.4f}")
    print(f"  grid right {sum(e['grid'] for _, e in rows)}/{len(rows)}, "
          f"inversion right {sum(e['inverted'] for _, e in rows)}/{len(rows)}")
    circ = [(c, e) for c, e in rows if c.get("aperture")]
    if circ:
        print(f"  circular micro-images: {sum(e['ok'] for _, e in circ)}/{len(circ)} within all limits, "
              f"pitch within 0.05 px with grid and inversion right "
              f"{sum(e['pitch'] <= 0.05 and e['grid'] and e['inverted'] for _, e in circ)}/{len(circ)}")
    runs = [e for _, e in rows if np.isfinite(e["psnr_true"])] if with_dapbe else []
    if runs:
        loss = np.array([e["psnr_true"] - e["psnr_auto"] for e in runs])
        print(f"  DAPBe loss (true - detected camera) on the {len(runs)} raws DAPBe can extract "
              f"({len(rows) - len(runs)} Bayer or with micro-images too small for its templates): median "
              f"{np.nanmedian(loss):+.3f} dB, max {np.nanmax(loss):+.3f} dB, within 0.3 dB "
              f"{int(np.sum(loss <= 0.3))}/{len(runs)}, another frame (wrong grid) {int(np.isnan(loss).sum())}")
        ok = [e["psnr_true"] - e["psnr_auto"] for e in runs if e["ok"]]
        if ok:
            print(f"  ... on the raws within all calibration limits: max {max(ok):+.3f} dB, "
                  f"within 0.3 dB {sum(x <= 0.3 for x in ok)}/{len(ok)}")


STAGE_RAWS = {
    "1296x864 hex p32": (Camera(pitch_x=32.0, grid="hex", offset_x=13.7, offset_y=9.2, inverted=True),
                         (864, 1296), dict(aperture=0.92, vignetting=0.2, noise=0.01)),
    "6000x3996 hex p32": (Camera(pitch_x=32.0, grid="hex", offset_x=21.3, offset_y=5.4, inverted=True),
                          (3996, 6000), dict(aperture=0.92, vignetting=0.2, noise=0.01)),
    "7200x5400 square p75": (Camera(pitch_x=75.0, offset_x=30.2, offset_y=41.7, inverted=True),
                             (5400, 7200), dict(vignetting=0.2, noise=0.01)),
}




def stage_raw(name: str) -> np.ndarray:
    """The raw of ``STAGE_RAWS[name]`` (rendered once, cached in the temp folder)."""
    cam, shape, opts = STAGE_RAWS[name]
    cache = Path(tempfile.gettempdir()) / f"holo2d_bench_calibrate_{name.replace(' ', '_')}.npy"
    if cache.exists():
        return np.load(cache)
    from holo2d.synth import synthesize
    raw = synthesize("three_planes", camera=cam, shape=shape, supersample=1, seed=3, **opts).raw
    np.save(cache, raw)
    return raw


def stages(names=None) -> None:
    """The three raws of ``--stages``: stage times and the worst centre per way of calling."""
    for name in names or STAGE_RAWS:
        cam, shape, _ = STAGE_RAWS[name]
        raw = stage_raw(name)
        lattice = {"pitch": cam.pitch_x, "grid": cam.grid, "rotation": cam.rotation}
        whole = dict(lattice, offset_x=cam.offset_x, offset_y=cam.offset_y, inverted=cam.inverted)
        for label, given in (("raw alone", None), ("lattice given", lattice), ("whole geometry", whole)):
            t = time.perf_counter()
            cal = calibrate(raw, given=given)
            dt = time.perf_counter() - t
            print(f"{name:22s} {label:15s} {dt:6.3f} s  worst centre {centre_error(cal.camera, cam, shape):.3f} px  "
                  f"confidence {cal.confidence:.2f}  stages {cal.diagnostics['seconds']}", flush=True)
        del raw


def commands(repeat: int, baseline_src: Path | None, cases: str) -> None:
    """``holo2d calibrate RAW --json`` and ``holo2d extract RAW`` (with and without the camera
    file) as whole commands in fresh processes, against a process that only imports the
    command line and decodes the same raw: the calibration's own cost is the difference.
    Every run alternates with one of ``--baseline-src`` (another checkout's ``src``) where
    given, after one warm-up each; medians of ``repeat`` runs."""
    from bench_commands import CASES, median, run, scene

    data = Path("/tmp/holo2d-bench-commands")
    data.mkdir(parents=True, exist_ok=True)
    base_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    versions = {"current": base_env}
    if baseline_src:
        versions["baseline"] = dict(base_env, PYTHONPATH=str(baseline_src))
    exe = [sys.executable, "-m", "holo2d"]
    print(f"load average before: {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs")
    print("| case | version | decode only s | calibrate --json s | calibrate minus decode s | "
          "extract, camera file s | extract, raw alone s | raw alone minus camera file s | "
          "calibrate peak GiB | decode peak GiB |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for case in cases.split(","):
        d = scene(data, case)
        raw = str(d / "raw.png")
        out = str(data / f"{case}_cal_out.png")
        cmds = {"decode": [sys.executable, "-c", "import sys, holo2d.cli; from holo2d.io import read_image; "
                           "read_image(sys.argv[1])", raw],
                "calibrate": exe + ["calibrate", raw, "--json"],
                "camera": exe + ["extract", raw, "-o", out, "--camera", str(d / "camera.toml"), "-y",
                                 *CASES[case][1]],
                "alone": exe + ["extract", raw, "-o", out, "-y", *CASES[case][1]]}
        runs = {v: {k: [] for k in cmds} for v in versions}
        for v, env in versions.items():
            for cmd in cmds.values():
                run(cmd, env)
        for _ in range(repeat):
            for k, cmd in cmds.items():
                for v, env in versions.items():
                    runs[v][k].append(run(cmd, env))
        for v in versions:
            r = runs[v]
            w = {k: median(r[k], "wall") for k in cmds}
            print(f"| {case} | {v} | {w['decode']:.2f} | {w['calibrate']:.2f} | "
                  f"{w['calibrate'] - w['decode']:.2f} | {w['camera']:.2f} | {w['alone']:.2f} | "
                  f"{w['alone'] - w['camera']:.2f} | {median(r['calibrate'], 'rss'):.2f} | "
                  f"{median(r['decode'], 'rss'):.2f} |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def real() -> None:
    """The real images of the calibration checks: camera, confidence, aperture radius, time."""
    import json

    from holo2d.io import read_image
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from conftest import REAL_DATA

    for src_json in sorted(REAL_DATA.glob("*/source.json")):
        src = json.loads(src_json.read_text())
        img = read_image(src_json.parent / src["file"])
        white = read_image(src_json.parent / src["white_image"]) if "white_image" in src else None
        for w in ([None, white] if white is not None else [None]):
            t = time.perf_counter()
            cal = calibrate(img, white=w)
            dt = time.perf_counter() - t
            c = cal.camera
            radius = "none" if c.aperture_radius is None else f"{c.aperture_radius:.2f} px"
            print(f"{src_json.parent.name:24s}{' (white)' if w is not None else '        '} pitch "
                  f"{c.pitch_x:.3f} x {c.pitch_y:.3f} ({src['pitch_x']} x {src['pitch_y']}), {c.grid}, "
                  f"{'inverted' if c.inverted else 'upright'}, confidence {cal.confidence:.2f}, aperture "
                  f"radius {radius} ({cal.diagnostics['aperture'].get('reason', 'dark gaps')}), {dt:.2f} s",
                  flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sweep", type=int, default=0, help="also run a sweep of N random raws")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--dapbe", action="store_true", help="with --sweep / --circular: DAPBe PSNR, detected vs true camera")
    ap.add_argument("--apertures", action="store_true", help="with --sweep: circular micro-images in half the raws")
    ap.add_argument("--circular", type=int, default=0, help="N raws of the circular hexagonal class")
    ap.add_argument("--real", action="store_true", help="the real images: camera, aperture radius, time")
    ap.add_argument("--stages", action="store_true", help="stage times on three synthetic raws (1 to 39 Mpx)")
    ap.add_argument("--stage-raws", default=None, help="with --stages: some of the raws, by name, comma-separated")
    ap.add_argument("--commands", default=None, help="whole commands on these cases of bench_commands.py "
                    "(e.g. small,big,square75): calibrate and extract from the raw alone, against decoding")
    ap.add_argument("--baseline-src", type=Path, default=None, help="with --commands: another checkout's src")
    args = ap.parse_args(argv)
    if not args.no_speed:
        speed(args.repeat)
    if args.sweep:
        sweep(random_cases(args.sweep, seed=args.seed, apertures=args.apertures), args.dapbe)
    if args.circular:
        sweep(circular_cases(args.circular, seed=args.seed), args.dapbe, pitch_limit=0.05)
    if args.real:
        real()
    if args.stages:
        stages(args.stage_raws.split(",") if args.stage_raws else None)
    if args.commands:
        commands(args.repeat, args.baseline_src, args.commands)


if __name__ == "__main__":
    main()
