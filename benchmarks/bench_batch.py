"""Throughput of ``holo2d batch`` on 1 and 2 local worker processes, and Dask's cost per task.

Run:  python benchmarks/bench_batch.py [--raws N] [--micro-images K,L] [--pitch P] [--json]

Inputs: N synthetic raws (``holo2d.synth`` scene ``random``, a new seed each,
K x L complete micro-images of pitch P: 160 x 200 px by default) in 3 folders,
each with a ``camera.toml``, written as 8-bit PNGs; extraction options
``--height 48`` (small outputs: the test's) unless ``--height`` is given.

* ``serial``: the same extractions in this process, one after the other, by
  ``holo2d extract``'s own command function (what a batch task runs): the
  baseline of one core without Dask.
* ``batch, W workers``: :func:`holo2d.batch.run_batch` on a ``LocalCluster`` of
  W processes of one thread, started and warmed (modules imported, one
  extraction each) before the clock starts: wall time, raws per second, the
  sum of the tasks' own times, and the overhead per task
  ``(wall * W - sum of task times) / N`` (scheduling, transfers, the manifest).
* ``no-op tasks``: ``client.map`` of a function that returns at once over
  ``--noop`` tasks, gathered with ``as_completed`` as the batch does: the
  scheduler's round trip per task, which bounds any batch from below.
* ``client bookkeeping``: a rerun where everything is skipped (no cluster
  started): walking the inputs, stat, manifest read and write, per input.
* ``--full``: one capture of real size (7240 x 5433 RGB, pitch 75: the
  textured surface of ``bench_dapbe.make_raw``, 8-bit PNG) through one batch
  task in this process with one numba thread, as a worker thread runs it
  (``--height 1080``): file size, SHA-256 time, decode time, whole task time
  (median of ``--repeat``), output size: the I/O per raw and the throughput
  per worker core of docs/batch.md.

The machine is shared: quote the ratios (measured in one run) rather than the
absolute numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def make_dataset(root: Path, n: int, micro_images, pitch: float) -> list[Path]:
    from holo2d.camera import Camera
    from holo2d.io import write_image
    from holo2d.synth import synthesize

    cam = Camera(pitch_x=pitch)
    raws = []
    for i in range(n):
        d = root / f"plane{i % 3}"
        d.mkdir(parents=True, exist_ok=True)
        cam.save(d / "camera.toml")
        s = synthesize("random", camera=cam, micro_images=micro_images, supersample=1, seed=i)
        write_image(d / f"raw{i:03d}.png", s.raw, bits=8)
        raws.append(d / f"raw{i:03d}.png")
    return raws


def serial(raws, ds: Path, out: Path, settings) -> float:
    """Every raw through the batch task's own extraction, in this process; seconds."""
    from holo2d.batch import _extract, find_inputs, plan_jobs

    jobs = plan_jobs(find_inputs([ds]), out, settings)
    _extract(jobs[0], settings)                        # warm: imports, numba cache
    shutil.rmtree(out)
    t0 = time.perf_counter()
    for job in jobs:
        _extract(job, settings)
    return time.perf_counter() - t0


def _warm(path):
    from holo2d.batch import BatchJob, run_task  # noqa: F401 -- imports and numba's cache
    import holo2d.extraction  # noqa: F401
    return os.getpid()


def batch(ds: Path, out: Path, settings, workers: int, noop: int) -> dict:
    import logging

    from distributed import Client, LocalCluster, as_completed

    from holo2d.batch import _extract, find_inputs, plan_jobs, run_batch
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        client.run(_warm, None)
        warm_jobs = plan_jobs(find_inputs([ds]), out / "warm", settings)[:workers]
        (out / "warm").mkdir(parents=True)
        client.gather(client.map(_extract, warm_jobs, s=settings, pure=False))
        shutil.rmtree(out / "warm")
        t0 = time.perf_counter()
        res = run_batch([ds], out, settings, scheduler=cluster.scheduler_address)
        wall = time.perf_counter() - t0
        assert res.count("done") == len(res.records), res.failed
        task = sum(r["time"] for r in res.records.values())
        n = len(res.records)
        t0 = time.perf_counter()
        futs = client.map(_noop, range(noop), pure=False)
        for _ in as_completed(futs):
            pass
        noop_wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    return {"workers": workers, "raws": n, "wall_s": wall, "raws_per_s": n / wall,
            "task_s_sum": task, "task_s_mean": task / n,
            "overhead_ms_per_task": 1000 * (wall * workers - task) / n,
            "noop_ms_per_task": 1000 * noop_wall / noop}


def _noop(i):
    return i


def bookkeeping(ds: Path, out: Path, settings) -> dict:
    from holo2d.batch import run_batch
    t0 = time.perf_counter()
    res = run_batch([ds], out, settings)
    wall = time.perf_counter() - t0
    assert res.count("skipped") == len(res.records)
    return {"rerun_s": wall, "rerun_ms_per_input": 1000 * wall / len(res.records)}


def full_size(tmp: Path, repeat: int) -> dict:
    """One real-size capture through the batch task, one numba thread (a worker thread)."""
    import hashlib
    import statistics

    import numba

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_dapbe import make_raw

    from holo2d.batch import _extract, find_inputs, plan_jobs
    from holo2d.camera import Camera
    from holo2d.cli_batch import settings_from_args
    from holo2d.io import read_image, write_image

    ds = tmp / "full"
    ds.mkdir()
    raw = make_raw((5433, 7240), 75.0)
    write_image(ds / "raw.png", raw, bits=8)
    Camera(pitch_x=75.0).save(ds / "camera.toml")
    size = (ds / "raw.png").stat().st_size
    t0 = time.perf_counter()
    hashlib.sha256((ds / "raw.png").read_bytes()).hexdigest()
    t_hash = time.perf_counter() - t0
    t0 = time.perf_counter()
    read_image(ds / "raw.png")
    t_decode = time.perf_counter() - t0
    settings = settings_from_args(["--height", 1080])
    numba.set_num_threads(1)
    times, cpus, out_size = [], [], 0
    for i in range(repeat + 1):                      # the first: warm-up (numba cache)
        [job] = plan_jobs(find_inputs([ds]), tmp / f"full_out{i}", settings)
        t0, c0 = time.perf_counter(), time.process_time()
        written, _ = _extract(job, settings)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        out_size = sum(p.stat().st_size for p in written)
    return {"full_raw_bytes": size, "full_sha256_s": t_hash, "full_decode_s": t_decode,
            "full_task_s": statistics.median(times[1:]), "full_task_first_s": times[0],
            "full_task_cpu_s": statistics.median(cpus[1:]), "full_out_bytes": out_size}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--raws", type=int, default=36)
    ap.add_argument("--micro-images", default="10,8")
    ap.add_argument("--pitch", type=float, default=20.0)
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--noop", type=int, default=2000)
    ap.add_argument("--full", action="store_true", help="also one real-size capture")
    ap.add_argument("--full-only", action="store_true", help="only the real-size capture")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    import logging

    import distributed  # noqa: F401 -- its loggers are set on import; quiet them after
    from holo2d.cli_batch import settings_from_args

    logging.getLogger("distributed").setLevel(logging.ERROR)

    settings = settings_from_args(["--height", a.height])
    mi = tuple(int(v) for v in a.micro_images.split(","))
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        if a.full_only:
            full = full_size(tmp, a.repeat)
            print(json.dumps(full, indent=1))
            return
        raws = make_dataset(tmp / "ds", a.raws, mi, a.pitch)
        raw_bytes = sum(p.stat().st_size for p in raws) / len(raws)
        t_serial = serial(raws, tmp / "ds", tmp / "serial", settings)
        out_bytes = sum(p.stat().st_size for p in (tmp / "serial").rglob("*.png")) / len(raws)
        rows = []
        for w in (1, 2):
            rows.append(batch(tmp / "ds", tmp / f"out{w}", settings, w, a.noop))
        book = bookkeeping(tmp / "ds", tmp / "out2", settings)
        if a.full:
            book.update(full_size(tmp, a.repeat))
    result = {"raws": a.raws, "raw_px": [mi[1] * a.pitch, mi[0] * a.pitch],
              "raw_bytes_mean": raw_bytes, "out_bytes_mean": out_bytes,
              "serial_s": t_serial, "serial_s_per_raw": t_serial / a.raws, "batch": rows, **book,
              "cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]}
    if a.json:
        print(json.dumps(result, indent=1))
        return
    print(f"{a.raws} raws of {result['raw_px'][1]:.0f} x {result['raw_px'][0]:.0f} px "
          f"({raw_bytes / 1024:.0f} KiB PNG in, {out_bytes / 1024:.1f} KiB out); "
          f"load average {result['load_1min']:.1f} on {result['cpus']} CPUs")
    print(f"serial in one process: {t_serial:.2f} s, {1000 * t_serial / a.raws:.0f} ms per raw")
    for r in rows:
        print(f"batch, {r['workers']} worker(s): {r['wall_s']:.2f} s, {r['raws_per_s']:.1f} raws/s, "
              f"task {1000 * r['task_s_mean']:.0f} ms mean, overhead "
              f"{r['overhead_ms_per_task']:.1f} ms per task; no-op task "
              f"{r['noop_ms_per_task']:.2f} ms")
    print(f"2 vs 1 worker: x{rows[0]['wall_s'] / rows[1]['wall_s']:.2f}; "
          f"1 worker vs serial: x{t_serial / rows[0]['wall_s']:.2f}")
    print(f"rerun, all skipped: {book['rerun_s']:.2f} s, {book['rerun_ms_per_input']:.1f} ms "
          "per input")
    if a.full:
        print(f"real size 7240 x 5433: raw PNG {book['full_raw_bytes'] / 2**20:.1f} MiB, SHA-256 "
              f"{book['full_sha256_s']:.2f} s, decode {book['full_decode_s']:.2f} s, whole task "
              f"{book['full_task_s']:.2f} s median (first {book['full_task_first_s']:.2f} s), CPU "
              f"{book['full_task_cpu_s']:.2f} s, "
              f"output {book['full_out_bytes'] / 2**20:.2f} MiB")


if __name__ == "__main__":
    sys.exit(main())
