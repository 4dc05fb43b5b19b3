"""Calibration on the real holoscopic images of ../shared/data/real (issue 6).

One test per folder: the detected pitch (x and y) must agree with the value
in its ``source.json`` within ``pitch_tolerance_px`` (how well that value is
known), the grid type must match, and so must the inversion where
``source.json`` states it as true or false.  Skipped, with the reason, only
where the shared folder is absent (set ``HOLO2D_REAL_DATA`` to move it).
"""
import json

import pytest

from holo2d.calibrate import calibrate
from holo2d.io import read_image

from conftest import REAL_DATA

FOLDERS = sorted(p.parent.name for p in REAL_DATA.glob("*/source.json")) if REAL_DATA.is_dir() else []
MISSING = pytest.mark.skip(reason=f"real test data not found at {REAL_DATA} (set HOLO2D_REAL_DATA)")

pytestmark = pytest.mark.real


def _source(name):
    return json.loads((REAL_DATA / name / "source.json").read_text())


def _check(cam, src):
    tol = src["pitch_tolerance_px"]
    assert abs(cam.pitch_x - src["pitch_x"]) <= tol, (cam.pitch_x, src["pitch_x"], tol)
    assert abs(cam.pitch_y - src["pitch_y"]) <= tol, (cam.pitch_y, src["pitch_y"], tol)
    assert cam.grid == src["grid"]


@pytest.mark.parametrize("name", FOLDERS or [pytest.param("real-data", marks=MISSING)])
def test_detected_geometry_matches_source_json(name):
    src = _source(name)
    cal = calibrate(read_image(REAL_DATA / name / src["file"]))
    cam = cal.camera
    _check(cam, src)
    if isinstance(src.get("inverted"), bool):
        assert cam.inverted == src["inverted"]
    assert 0.0 <= cal.confidence <= 1.0
    cam.validate(read_image(REAL_DATA / name / src["file"]).shape)


@pytest.mark.parametrize("name", [n for n in FOLDERS if "white_image" in _source(n)]
                         or [pytest.param("real-data", marks=MISSING)])
def test_white_image_gives_the_recorded_pitch(name):
    src = _source(name)
    raw = read_image(REAL_DATA / name / src["file"])
    white = read_image(REAL_DATA / name / src["white_image"])
    cam = calibrate(raw, white=white).camera
    _check(cam, src)
    # the white image of a light-field microscope: brightest at the centres
    if src.get("offset_x") is not None:
        d = [(cam.offset_x + cam.crop[2] - src["offset_x"]) % cam.pitch_x,
             (cam.offset_y + cam.crop[0] - src["offset_y"]) % cam.pitch_y]
        d = [min(v, p - v) for v, p in zip(d, (cam.pitch_x, cam.pitch_y))]
        assert max(d) <= 1.0, d
