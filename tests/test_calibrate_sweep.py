"""Calibration on synthetic raws (issue 6): a sweep over the camera geometry.

Ten raws of :mod:`holo2d.synth` (``tests/_calibrate_cases.py``): pitch 12-80 px
(fractional), rotation -3..3 degrees, random offsets, square and hexagonal
grids, upright and inverted micro-images, sensor noise 0-0.02 and micro-lens
vignetting 0-0.4, about 24 micro-images across the height.  Required: pitch
error <= 0.02 px, rotation error <= 0.05 degrees, offset error <= 0.3 px
(modulo the lattice), grid type and inversion right.  A larger sweep is
``benchmarks/bench_calibrate.py --sweep``.
"""
import pytest

from holo2d.calibrate import calibrate

from _calibrate_cases import ci_cases, errors, render


@pytest.mark.parametrize("case", [pytest.param(c, id=c["id"]) for c in ci_cases()])
def test_sweep_case(case):
    synthetic = render(case)
    cal = calibrate(synthetic.raw)
    e = errors(cal.camera, synthetic.camera)
    assert e["grid"], (cal.camera.grid, synthetic.camera.grid)
    assert e["inverted"], (cal.camera.inverted, synthetic.camera.inverted)
    assert e["pitch"] <= 0.02, e
    assert e["rotation"] <= 0.05, e
    assert e["offset"] <= 0.3, e
