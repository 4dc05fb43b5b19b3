"""DAPBe on the real Plenoptic 2.0 capture georgiev_253a (its source.json)."""
import json

import numpy as np
import pytest

import holo2d
from holo2d.camera import Camera
from holo2d.metrics import aqi, seam_index
from holo2d.render.texture import sspbe, sspe

from conftest import REAL_DATA

FOLDER = REAL_DATA / "georgiev_253a"
pytestmark = pytest.mark.skipif(not (FOLDER / "source.json").exists(),
                                reason=f"real test data not found at {FOLDER} (set HOLO2D_REAL_DATA)")


@pytest.fixture(scope="module")
def georgiev():
    src = json.loads((FOLDER / "source.json").read_text())
    cam = Camera(pitch_x=src["pitch_x"], pitch_y=src["pitch_y"], offset_x=src["offset_x"],
                 offset_y=src["offset_y"], rotation=src["rotation_deg"], inverted=src["inverted"])
    lf = holo2d.prepare(FOLDER / src["file"], cam)
    return src, cam, lf, holo2d.dapbe(lf, out_height=1080, return_intermediates=True)


def test_patch_map_separates_near_objects_from_can_and_wall(georgiev):
    src, _, lf, res = georgiev
    pm = res.patch_map
    L, K = pm.shape

    def region(r0, r1, c0, c1):
        return float(np.median(pm[int(r0 * L):int(r1 * L), int(c0 * K):int(c1 * K)]))
    wall = region(0.0, 0.33, 0.80, 1.0)      # top right, behind everything
    can = region(0.15, 0.33, 0.18, 0.42)     # the yellow can
    chain = region(0.0, 0.33, 0.50, 0.57)    # the chain hanging in front
    basket = region(0.75, 1.0, 0.60, 1.0)    # the basket rim, nearest
    assert wall < can < chain and can < basket, (wall, can, chain, basket)
    assert chain - can >= 3 and basket - can >= 3
    assert abs(np.median(pm) - src["typical_patch_size_px"]) <= 1


def test_fewer_seams_than_sspe_and_sharper_than_sspbe_at_every_single_patch_size(georgiev):
    _, cam, lf, res = georgiev
    seam_dapbe = seam_index(res.image, cam, lf.shape, extent=lf.extent)
    aqi_dapbe = aqi(res.image)
    for m in range(6, 17):
        assert seam_dapbe < seam_index(sspe(lf, patch=m), cam, lf.shape, extent=lf.extent), m
        assert aqi_dapbe > aqi(sspbe(lf, patch=m, out_height=1080)), m
