"""Calibration on synthetic raws: a sweep over the camera geometry.

Ten raws of :mod:`holo2d.synth` (``tests/_calibrate_cases.py``): pitch 12-80 px
(fractional), rotation -3..3 degrees, random offsets, square and hexagonal
grids, upright and inverted micro-images, sensor noise 0-0.02 and micro-lens
vignetting 0-0.4, about 24 micro-images across the height.  Required: pitch
error <= 0.02 px, rotation error <= 0.05 degrees, offset error <= 0.3 px
(modulo the lattice), grid type and inversion right.  A larger sweep is
``benchmarks/bench_calibrate.py --sweep``; five of its cases (up to 2000 px)
that went wrong before, each the case a fix was made for, are tested here as
well.
"""
import pytest

from holo2d.calibrate import calibrate

from _calibrate_cases import ci_cases, errors, random_cases, render


#: cases of the benchmark sweep (seed, index) that once failed: a slanted hexagonal scene whose
#: lattice directions disagreed; two lens scales whose profile combs tie; a hexagonal lens grid
#: under a fine hexagonal texture that outscored it when scored on more micro-images; a fine
#: texture that outscored the lens grid and then showed no lens harmonics (refused before, now
#: the next candidate); an offset 1.7 px off where the two boundary features disagreed
REGRESSIONS = [(2, 17), (4, 18), (1, 18), (5, 15), (5, 18)]


def _regression(seed, i):
    return random_cases(i + 1, seed=seed)[i]


@pytest.mark.parametrize("case", [pytest.param(c, id=c["id"]) for c in ci_cases()]
                         + [pytest.param(_regression(s, i), id=f"seed{s}-{_regression(s, i)['id']}")
                            for s, i in REGRESSIONS])
def test_sweep_case(case):
    synthetic = render(case)
    cal = calibrate(synthetic.raw)
    e = errors(cal.camera, synthetic.camera)
    assert e["grid"], (cal.camera.grid, synthetic.camera.grid)
    assert e["inverted"], (cal.camera.inverted, synthetic.camera.inverted)
    assert e["pitch"] <= 0.02, e
    assert e["rotation"] <= 0.05, e
    assert e["offset"] <= 0.3, e
