"""Speed of the quality metrics: one 1920x1080 image, and a 52-image 1080p set.

Targets: NIQE, BRISQUE and AQI of a 1920 x 1080 image each under 1 s, hiq
under 0.5 s; the metrics of a 52-image study set (thesis Table 5.8 size,
1080p) under a minute.

hiq with the model learnt by scikit-learn (300 trees, tools/train_hiq.py),
``hd_image(0)``, 5 runs alternated with NIQE, load average 6.7 on 2 cores
(AMD EPYC, shared): hiq median 0.57 s (fastest 0.39 s), NIQE 0.40 s (0.16
s) in the same runs, 1.44x NIQE's median; the baseline model (1500 hand-fitted trees)
was 1.41x (0.45 s against 0.32 s at load 1.0).  The features are the same
and the trees take under 1 ms, so unloaded hiq stays at about 0.45 s.

Run with pytest-benchmark::

    pytest benchmarks/bench_metrics.py -m benchmark --benchmark-only

or as a script, which prints the figures recorded in docs/benchmarks.md::

    python benchmarks/bench_metrics.py
"""
from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from holo2d.metrics import aqi, brisque, hiq, niqe

N_SET = 52
SIZE = (1080, 1920)


def hd_image(seed: int = 0) -> np.ndarray:
    """A 1920 x 1080 RGB test image: a scikit-image photograph scaled up, with noise."""
    from skimage import data, transform
    bases = (data.astronaut, data.coffee, data.chelsea, data.rocket)
    base = bases[seed % len(bases)]()
    img = transform.resize(base, SIZE, order=1, anti_aliasing=False)
    img = img + np.random.default_rng(seed).normal(0, 0.01 * (seed % 5), img.shape)
    return np.clip(img, 0, 1).astype(np.float32)


def write_set(folder: Path, n: int = N_SET) -> list:
    from holo2d.io import write_image
    paths = []
    for i in range(n):
        p = folder / f"img{i:02d}.png"
        write_image(p, hd_image(i))
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def image():
    img = hd_image(0)
    niqe(img[:200, :200]), brisque(img[:200, :200]), aqi(img[:200, :200])  # compile/load
    hiq(img[:200, :200])
    return img


@pytest.mark.benchmark
@pytest.mark.parametrize("metric", [niqe, brisque, aqi, hiq], ids=lambda f: f.__name__)
def test_metric_1080p(benchmark, image, metric):
    benchmark.pedantic(metric, args=(image,), rounds=5, iterations=1, warmup_rounds=1)
    assert benchmark.stats["median"] < (0.5 if metric is hiq else 1.0)


@pytest.mark.benchmark
def test_study_set_52_images(benchmark, tmp_path_factory, image):
    from holo2d.cli import main
    paths = write_set(tmp_path_factory.mktemp("set"))

    def run():
        try:
            main(["metrics", "-q", "--json", "-j", "0", *map(str, paths)])
        except SystemExit as exc:
            assert exc.code == 0

    benchmark.pedantic(run, rounds=1, iterations=1)
    assert benchmark.stats["median"] < 60.0


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def main() -> None:
    import contextlib
    import io

    from holo2d.cli import main as cli_main

    img = hd_image(0)
    for f in (niqe, brisque, aqi, hiq):
        f(img[:200, :200])
    print(f"machine: {_machine()}")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    for f in (niqe, brisque, aqi, hiq):
        times, cpu = [], []
        for _ in range(5):
            t, c = time.perf_counter(), time.process_time()
            f(img)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        print(f"{f.__name__:8s} 1920x1080: median {np.median(times):.3f} s wall "
              f"(min {min(times):.3f} s), median {np.median(cpu):.3f} s CPU, 5 runs")
    with tempfile.TemporaryDirectory() as tmp:
        paths = write_set(Path(tmp))
        for jobs in ("1", "2"):
            t, c = time.perf_counter(), time.process_time()
            with contextlib.redirect_stdout(io.StringIO()):
                try:
                    cli_main(["metrics", "-q", "--json", "-j", jobs, *map(str, paths)])
                except SystemExit as exc:
                    assert exc.code == 0
            total = time.perf_counter() - t
            cpu = time.process_time() - c
            print(f"holo2d metrics -j {jobs} on {N_SET} 1080p PNGs "
                  f"(read + NIQE + BRISQUE + AQI): {total:.1f} s wall"
                  + (f", {cpu:.1f} s CPU" if jobs == "1" else ""))
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
