"""hiq and the raw-referenced score on the real Plenoptic 2.0 capture georgiev_253a.

DAPBe is plainly the best to the eye (both depths sharp); NIQE and BRISQUE
rate the visibly blurred SSPBe at M=14 above it.  hiq and the re-projection
score must rate DAPBe, and the default method where it is another, above
SSPBe at M=14 and SSPe at M=9, at the study's 1080-line condition.
"""
import json

import pytest

import holo2d
from holo2d import api
from holo2d.camera import Camera
from holo2d.methods import DEFAULT
from holo2d.metrics import hiq, reprojection_score

from conftest import REAL_DATA

FOLDER = REAL_DATA / "georgiev_253a"
pytestmark = pytest.mark.skipif(not (FOLDER / "source.json").exists(),
                                reason=f"real test data not found at {FOLDER} (set HOLO2D_REAL_DATA)")


@pytest.fixture(scope="module")
def scores():
    src = json.loads((FOLDER / "source.json").read_text())
    cam = Camera(pitch_x=src["pitch_x"], pitch_y=src["pitch_y"], offset_x=src["offset_x"],
                 offset_y=src["offset_y"], rotation=src["rotation_deg"], inverted=src["inverted"])
    lf = holo2d.prepare(FOLDER / src["file"], cam)
    out = {}
    for name, method, patch in (("dapbe", "dapbe", None), ("default", DEFAULT, None),
                                ("sspbe14", "sspbe", 14), ("sspe9", "sspe", 9)):
        if name == "default" and DEFAULT == "dapbe":
            continue
        img = api.render(lf, method, patch=patch, height=1080).image
        out[name] = {"hiq": hiq(img), "reprojection": reprojection_score(img, lf)}
    return out


@pytest.mark.parametrize("metric, margin", [("hiq", 0.01), ("reprojection", 0.03)])
@pytest.mark.parametrize("worse", ["sspbe14", "sspe9"])
@pytest.mark.parametrize("method", ["dapbe", "default"])
def test_all_in_focus_rated_above_single_patch_sizes(scores, method, worse, metric, margin):
    if method not in scores:
        pytest.skip(f"the default method is {DEFAULT}")
    assert scores[method][metric] > scores[worse][metric] + margin, scores
