"""Calibration on the real holoscopic images of ../shared/data/real (their source.json).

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


@pytest.mark.parametrize("name", [n for n in FOLDERS if n == "georgiev_253a"]
                         or [pytest.param("georgiev_253a", marks=MISSING)])
def test_a_given_pitch_gives_the_grid_of_full_detection(name):
    """``--pitch 74.679 --inverted`` is a prior, not the whole camera (the offset
    was reset to pitch / 2, 3.45 px off, and the rotation to 0)."""
    src = _source(name)
    img = read_image(REAL_DATA / name / src["file"])
    auto = calibrate(img).camera
    given = calibrate(img, given={"pitch": 74.679, "inverted": True}).camera
    assert given.pitch_x == given.pitch_y == 74.679 and given.inverted and given.grid == auto.grid
    assert abs(given.rotation - auto.rotation) < 0.005
    d = [(given.offset_x + given.crop[2]) - (auto.offset_x + auto.crop[2]),
         (given.offset_y + given.crop[0]) - (auto.offset_y + auto.crop[0])]
    d = [abs((v + 0.5 * p) % p - 0.5 * p) for v, p in zip(d, (auto.pitch_x, auto.pitch_y))]
    assert max(d) < 0.1, d
