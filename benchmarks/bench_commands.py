"""Whole commands, process start to file written: wall, CPU, cores busy, peak memory.

    python benchmarks/bench_commands.py [--baseline-src DIR] [--repeat 3] [--cases small,big,...]

Each case runs ``holo2d ...`` as a user would, in a fresh process, ``--repeat``
times, and reports the median wall time, the CPU time (user + system, all
threads), cores busy (CPU / wall) and the peak resident memory of the process.
With ``--baseline-src`` (the ``src`` folder of another holo2d checkout, e.g.
``git archive <commit> src | tar -x -C /tmp/base``) every run of the current
version alternates with one of the baseline (``PYTHONPATH=DIR``, same venv),
after one warm-up run of each (the baseline's numba cache), and the ratios are
of the two medians: run on the same machine at the same time, so the load of
the machine weighs on both alike.

The scenes are made with ``holo2d synth`` into ``--data`` (default
/tmp/holo2d-bench-commands) on first use: hexagonal grids of circular
micro-images (``--aperture 0.95``), and the square pitch-75
raw of the real-size case.  ``--data`` may point at a folder of scenes made
before with the same synth arguments (``small/``, ``big/``).

Measured (2 cores, shared with other jobs: load average 8-9, so the absolute
times are 2-3x an idle machine's; the ratios are of alternated runs)::

    python benchmarks/bench_commands.py --baseline-src /tmp/base/src --repeat 5 \
        --cases small,big --data /tmp/scenes

    case   what                                       wall, baseline/current   CPU ratio    peak GiB
    small  1296 x 864 hex, --camera                   0.89x and 1.08x (2 runs)  0.96x, 1.02x  0.08 -> 0.07
    big    6000 x 3996 hex, --camera, --height 3996   1.05x and 1.05x           1.05x, 0.96x  0.90 -> 0.64

    (the second run's absolute figures: small 0.95 -> 1.07 s wall, 0.46 -> 0.48 s CPU;
    big 11.4 -> 10.8 s wall, 4.48 -> 4.26 s CPU)

The memory comes from the 4D samples of a hexagonal grid made a band of
micro-image rows at a time (:meth:`holo2d.camera.LightField.data_bands`)
rather than a whole 0.27 GiB copy; what is left at the peak (in the blending
kernel) is the float32 raw (0.27 GiB), the float32 output (0.27 GiB) and
0.05 GiB of interpreter and libraries: a 0.55 GiB peak needs the output
rendered and quantised in bands (the kernel's ``rows=``) by the method
itself.  The output bytes equal the baseline's (sha256, both cases).  On
the small case no change shows through the load (the decode overlaps the
imports; tempfile, json, concurrent.futures and shutil are not imported on
that path).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES = {
    # name: (synth args, extract args)
    "small": (["three_planes", "--grid", "hex", "--pitch", "32", "--aperture", "0.95",
               "--shape", "1296x864", "--seed", "401"], ["--height", "796"]),
    "big": (["three_planes", "--grid", "hex", "--pitch", "32", "--aperture", "0.95",
             "--shape", "6000x3996", "--seed", "402"], ["--height", "3996", "--fit", "none"]),
    "square75": (["three_planes", "--pitch", "75", "--shape", "7240x5433", "--seed", "403"],
                 ["--height", "1080"]),
}


def scene(data: Path, name: str) -> Path:
    out = data / name
    if not (out / "raw.png").exists():
        subprocess.run([sys.executable, "-m", "holo2d", "synth", *CASES[name][0], "-o", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
    return out


def run(cmd, env) -> dict:
    """One process: wall seconds, CPU seconds (user + system), peak RSS in GiB."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{err}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss": usage.ru_maxrss / 2**20}


def median(runs, key):
    return statistics.median(r[key] for r in runs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-src", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", default="help,small,big,square75")
    ap.add_argument("--data", type=Path, default=Path("/tmp/holo2d-bench-commands"))
    ap.add_argument("--method", default=None, help="extract --method (default: holo2d's)")
    args = ap.parse_args(argv)
    args.data.mkdir(parents=True, exist_ok=True)
    # the children may write and use byte code, as the package has it after `pip install .`
    # (which compiles it): with PYTHONDONTWRITEBYTECODE set, every run would compile holo2d's
    # sources again (0.2 s of a small command, measured)
    base_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    versions = {"current": base_env}
    if args.baseline_src:
        versions["baseline"] = dict(base_env, PYTHONPATH=str(args.baseline_src))
    exe = [sys.executable, "-m", "holo2d"]
    print(f"load average before: {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs")
    print("| case | version | wall median (min-max) s | CPU s | cores busy | peak GiB |")
    print("|---|---|---|---|---|---|")
    results = {}
    for case in args.cases.split(","):
        if case == "help":
            cmds = {"": exe + ["--help"]}
        else:
            d = scene(args.data, case)
            out = args.data / f"{case}_out.png"
            method = ["--method", args.method] if args.method else []
            cmds = {"": exe + ["extract", str(d / "raw.png"), "-o", str(out), "--camera",
                               str(d / "camera.toml"), "-y", *method, *CASES[case][1]]}
        runs = {v: [] for v in versions}
        for v, env in versions.items():            # warm-up: caches, page cache
            run(cmds[""], env)
        for _ in range(args.repeat):
            for v, env in versions.items():
                runs[v].append(run(cmds[""], env))
        for v in versions:
            r = runs[v]
            wall = [x["wall"] for x in r]
            print(f"| {case} | {v} | {median(r, 'wall'):.2f} ({min(wall):.2f}-{max(wall):.2f}) | "
                  f"{median(r, 'cpu'):.2f} | {median(r, 'cpu') / median(r, 'wall'):.2f} | "
                  f"{median(r, 'rss'):.2f} |", flush=True)
        results[case] = runs
        if "baseline" in versions:
            b, c = runs["baseline"], runs["current"]
            print(f"| {case} | ratio baseline / current | {median(b, 'wall') / median(c, 'wall'):.2f}x"
                  f" | {median(b, 'cpu') / median(c, 'cpu'):.2f}x | | "
                  f"{median(b, 'rss') / median(c, 'rss'):.2f}x |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return results


if __name__ == "__main__":
    main()
