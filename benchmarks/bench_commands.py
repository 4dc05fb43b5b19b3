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
micro-images (``--aperture 0.95``), the hardest common case, and the square pitch-75
raw of the real-size case.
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
