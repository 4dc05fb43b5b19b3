"""Speed of the study pipeline: the six synthetic scenes, cold and cached.

Target: the study of the 6 small synthetic scenes (the CI configuration of
``tests/test_study_pipeline.py``: H = 192, up to 2 planes, 2 workers) in well
under 3 minutes on 2 cores; a rerun (every image cached) in seconds.

Run as a script::

    python benchmarks/bench_study.py [--height 288] [--planes 5] [--workers 2]

or with pytest::

    pytest benchmarks/bench_study.py -m benchmark -s
"""
from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import pytest

SCENES = "synth:plane,three_planes,slanted,smooth,periodic,random"


def run(height=192, planes=2, workers=2, n_boot=200):
    """Time one fresh study and one rerun in a temporary folder; print and return the figures."""
    from holo2d.study.pipeline import run_study

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "report"
        t0 = time.perf_counter()
        first = run_study(SCENES, out, planes=planes, height=height, workers=workers,
                          n_boot=n_boot)
        t1 = time.perf_counter()
        again = run_study(SCENES, out, planes=planes, height=height, workers=workers,
                          n_boot=n_boot)
        t2 = time.perf_counter()
    per_image = {row["image"]: row["seconds"] for row in first["images"]}
    figures = {"outputs": len(first["records"]), "fresh_s": t1 - t0, "rerun_s": t2 - t1,
               "rerun_skipped": len(again["skipped"]), "per_image_s": per_image}
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpu, "
          f"H = {height}, planes <= {planes}, workers = {workers}")
    print(f"fresh study: {figures['outputs']} outputs in {figures['fresh_s']:.1f} s "
          f"(per image: " + ", ".join(f"{k} {v:.1f}" for k, v in per_image.items()) + ")")
    print(f"rerun: {figures['rerun_skipped']} of 6 images from the cache, "
          f"{figures['rerun_s']:.1f} s (report only)")
    for row in first["report"]["study"]["ranking"]:
        print(f"  {row['method']:6} PSNR {row['psnr_mean']:.2f} dB (rank {row['rank_psnr']}), "
              f"SSIM {row['ssim_mean']:.3f} (rank {row['rank_ssim']})")
    return figures


@pytest.mark.benchmark
def test_study_ci_configuration():
    figures = run()
    assert figures["fresh_s"] < 180
    assert figures["rerun_skipped"] == 6


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--planes", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--n-boot", type=int, default=200)
    a = ap.parse_args()
    run(a.height, a.planes, a.workers, a.n_boot)
