"""Calibration of a scene whose depth is slanted strip by strip (the content repeat changes
across the image and jumps at the strip borders, :func:`_calibrate_cases.strip_slant`): square
grid of pitch 33, 30 x 22 micro-images centred at 16.5 + 33 k.  The centres come from the lens
boundaries, not from content correlation, so they do not move with the depth; no column or
row of micro-images is lost to the crop."""

import pytest

from holo2d.calibrate.exact import centre_error
from holo2d.api import UNCERTAIN
from holo2d.calibrate import calibrate

from _calibrate_cases import strip_slant

COLS, ROWS = 30, 22




@pytest.fixture(scope="module", params=[False, True], ids=["upright", "inverted"])
def strips(request):
    return strip_slant(request.param, seed=3)


def test_strips_given_pitch(strips):
    raw, true = strips
    cal = calibrate(raw, given={"pitch": 33.0})
    assert centre_error(cal.camera, true, raw.shape[:2]) <= 0.1
    assert cal.diagnostics["micro_images"] == [COLS, ROWS]
    assert cal.camera.inverted == true.inverted


def test_strips_given_lattice_offset_is_one_fit(strips):
    raw, true = strips
    cal = calibrate(raw, given={"pitch": 33.0, "grid": "square", "rotation": 0.0})
    assert cal.diagnostics["offset_from"] == "lattice fit"
    assert centre_error(cal.camera, true, raw.shape[:2]) <= 0.1
    assert cal.diagnostics["micro_images"] == [COLS, ROWS]
    assert cal.confidence >= UNCERTAIN


def test_strips_from_the_raw_alone(strips):
    raw, true = strips
    cal = calibrate(raw)
    worst = centre_error(cal.camera, true, raw.shape[:2])
    assert cal.diagnostics["micro_images"] == [COLS, ROWS]
    # within 0.1 px, or the result says it is uncertain
    assert worst <= 0.1 or cal.confidence < UNCERTAIN, (worst, cal.confidence)
    assert worst <= 0.15
