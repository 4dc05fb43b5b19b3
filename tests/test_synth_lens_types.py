"""The multi-focus synthetic camera (SPEC §2 ``lens_types``): thin-lens defocus per lens type."""
import math

import numpy as np
import pytest
from scipy import ndimage

from holo2d.camera import Camera, light_field
from holo2d.synth import synthesize
from holo2d.synth.render import disc_kernel

PITCH = 32.0
HEX = Camera(pitch_x=PITCH, pitch_y=PITCH * math.sqrt(3) / 2, grid="hex")


def _types(*focus):
    return [{"offset": (i, 0), "focus_patch": f} for i, f in enumerate(focus)]


def _interior(raw, camera, radius=9.0):
    """Per complete micro-image: the (L, K) type map and the raw samples within
    ``radius`` of each centre, as a list of (type, values)."""
    lf = light_field(raw, camera)
    types = lf.lens_types
    c = lf.centres
    yy, xx = np.mgrid[0:raw.shape[0], 0:raw.shape[1]] + 0.5
    out = []
    for l in range(types.shape[0]):
        for k in range(types.shape[1]):
            cx, cy = c[l, k]
            sel = (xx - cx) ** 2 + (yy - cy) ** 2 <= radius * radius
            out.append((int(types[l, k]), sel))
    return out


@pytest.fixture(scope="module")
def plane_pair():
    kw = dict(patch_size=8, aperture=0.95, micro_images=(9, 8), seed=4)
    sharp = synthesize("plane", camera=HEX, **kw)
    multi = synthesize("plane", camera=HEX.replace(lens_types=_types(8, 10, 13)), **kw)
    return sharp, multi


def test_the_type_focused_at_the_layer_is_as_sharp_as_one_type(plane_pair):
    sharp, multi = plane_pair
    cells = _interior(multi.raw, multi.camera)
    focused = np.zeros(sharp.raw.shape[:2], bool)
    for t, sel in cells:
        if t == 0:
            focused |= sel
    assert focused.sum() > 2000
    np.testing.assert_allclose(multi.raw[focused], sharp.raw[focused], atol=2e-3)
    # the other types differ (they are blurred), and the ground truth is all in focus
    assert np.abs(multi.raw[~focused] - sharp.raw[~focused]).mean() > 0.01
    np.testing.assert_array_equal(multi.gt(), sharp.gt())


def _blur_diameter(sharp, multi, cells, t):
    """The disc diameter (sensor samples) that best turns the one-type raw into
    the type-t micro-images of the multi-focus raw."""
    sel = np.zeros(sharp.raw.shape[:2], bool)
    for tt, s in cells:
        if tt == t:
            sel |= s
    best = None
    for d in np.arange(0.0, 7.01, 0.25):
        k = disc_kernel(d)[..., None]
        cand = ndimage.convolve(sharp.raw, k, mode="nearest")
        err = float(np.mean((cand[sel] - multi.raw[sel]) ** 2))
        if best is None or err < best[1]:
            best = (d, err)
    return best


@pytest.mark.parametrize("t,diameter", [(1, 2.0), (2, 5.0)])
def test_the_other_types_are_blurred_by_a_disc_of_their_focus_distance(plane_pair, t, diameter):
    sharp, multi = plane_pair
    cells = _interior(multi.raw, multi.camera, radius=8.0)
    d, err = _blur_diameter(sharp, multi, cells, t)
    assert abs(d - diameter) <= 0.5, (d, diameter)
    # the disc explains the blur: what is left is far below the blur itself
    sel = np.zeros(sharp.raw.shape[:2], bool)
    for tt, s in cells:
        sel |= s if tt == t else False
    change = float(np.mean((sharp.raw[sel] - multi.raw[sel]) ** 2))
    assert err < 0.1 * change


def test_one_render_per_type_keeps_single_type_bytes():
    kw = dict(micro_images=(6, 5), seed=2)
    a = synthesize("three_planes", camera=HEX, **kw)
    b = synthesize("three_planes", camera=HEX, **kw)
    np.testing.assert_array_equal(a.raw, b.raw)
    # a camera of one lens type focused everywhere is defocused everywhere but the focus
    one = synthesize("plane", camera=HEX.replace(lens_types=_types(8)), patch_size=8, **kw)
    ref = synthesize("plane", camera=HEX, patch_size=8, **kw)
    np.testing.assert_allclose(one.raw, ref.raw, atol=1e-6)


def test_the_camera_of_a_multi_focus_scene_carries_its_types(tmp_path):
    s = synthesize("random", camera=HEX.replace(lens_types=_types(6, 9, 12)), micro_images=(6, 5))
    assert [t["focus_patch"] for t in s.metadata["camera"]["lens_types"]] == [6, 9, 12]
    s.camera.save(tmp_path / "camera.toml")
    assert Camera.load(tmp_path / "camera.toml").lens_types == s.camera.lens_types
