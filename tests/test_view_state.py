"""The viewer's state without a browser: what each view is, against ``holo2d.api.render``."""
from __future__ import annotations

import numpy as np
import pytest

from holo2d import api
from holo2d.errors import InputError
from holo2d.io import write_image
from holo2d.synth import synthesize
from holo2d.view.state import Viewer, ViewParams


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewstate")
    s = synthesize("three_planes", seed=12)
    write_image(d / "raw.png", s.raw, bits=16)
    s.camera.save(d / "cam.toml")
    return Viewer(d / "raw.png", d / "cam.toml")


def _extract(v, method, height, **kw):
    lf = api.prepare(api.read(v.raw), v.lf.camera)
    from holo2d.preprocess import exposure_gain, white_point
    image = api.read(v.raw)
    return api.render(lf, method, height=height, exposure=exposure_gain(image, white=white_point(image)),
                      **kw).image


def test_a_plenoptic_2_raw_refocuses_by_sspbe_at_the_focal_plane(viewer):
    assert viewer.optics == "p2" and viewer.info()["refocus"] == "sspbe"
    p = ViewParams(method="refocus", focus=9.5, height=120)
    assert np.array_equal(viewer.render(p), _extract(viewer, "sspbe", 120, patch=9.5))
    assert "--method sspbe --patch 9.5 --height 120" in viewer.command(p)


@pytest.mark.parametrize("height", [96, 200])
def test_a_view_at_any_height_is_extract_at_that_height(viewer, height):
    # the patch sizes are estimated once; the view at another height is extract's own
    p = ViewParams(aperture=2.5, focus=8.0, pov_x=1.0, height=height)
    want = _extract(viewer, "rpbe", height, pov=(1.0, 0.0), focus=8.0, dof=2.5)
    assert np.array_equal(viewer.render(p), want)
    assert f"--height {height}" in viewer.command(p)


def test_height_out_of_range_is_one_line(viewer):
    with pytest.raises(InputError, match="height must be between"):
        viewer.render(ViewParams(height=viewer.native[0] + 1))
