"""DAPBe (thesis chapter 4): the composition, its intermediates and its registration."""
import numpy as np
import pytest

from _plane import render_plane
from holo2d import methods
from holo2d.api import render
from holo2d.camera import Camera, light_field
from holo2d.render.dapbe import DapbeResult, dapbe
from holo2d.errors import InputError
from holo2d.patches import patch_sizes, similarity_map
from holo2d.render.projection import project_blend


@pytest.fixture(scope="module")
def lf():
    cam = Camera(pitch_x=35)
    return light_field(render_plane(cam, (245, 280), 9, seed=1), cam)


def test_dapbe_is_patch_sizes_then_the_shared_kernel(lf):
    img = dapbe(lf, out_height=120)
    ps = patch_sizes(lf)
    np.testing.assert_array_equal(img, project_blend(lf, ps, out_height=120))
    assert img.dtype == np.float32 and img.shape == (120, 137)


def test_intermediates(lf):
    res = dapbe(lf, out_height=100, return_intermediates=True)
    assert isinstance(res, DapbeResult)
    L, K = lf.grid_shape
    assert res.similarity.shape[:3] == (L, K, 16)
    Q = res.similarity.shape[3]
    assert res.estimator.shape == (L, K, Q)
    assert res.disparity.shape == res.patch_map.shape == res.branch.shape == (L, K)
    np.testing.assert_array_equal(res.similarity, similarity_map(lf))
    assert np.all(res.patch_map == 9) and np.all(res.disparity == 9)
    np.testing.assert_array_equal(res.image, dapbe(lf, out_height=100))
    assert res.patch_sizes is res.patch_map


def test_pov_recomputes_the_patch_sizes(lf):
    pov = (4.0, -3.0)
    res = dapbe(lf, pov=pov, out_height=100, return_intermediates=True)
    assert res.pov == pov
    np.testing.assert_array_equal(res.patch_map, patch_sizes(lf, pov))
    np.testing.assert_array_equal(res.image, project_blend(lf, res.patch_map, pov=pov, out_height=100))
    with pytest.raises(InputError):
        dapbe(lf, pov=(30, 0))


def test_given_patch_map_skips_the_estimation(lf):
    L, K = lf.grid_shape
    pm = np.full((L, K), 7.0)
    np.testing.assert_array_equal(dapbe(lf, out_height=90, patch_map=pm),
                                  project_blend(lf, 7.0, out_height=90))
    with pytest.raises(InputError):
        dapbe(lf, patch_map=np.ones((2, 2)))


def test_options_reach_the_stages(lf):
    a = dapbe(lf, out_height=90, aperture=0.5)
    np.testing.assert_array_equal(a, project_blend(lf, patch_sizes(lf), out_height=90, aperture=0.5))
    res = dapbe(lf, out_height=90, template_sizes=(5, 9), return_intermediates=True)
    assert res.similarity.shape[2] == 8


def test_registered_as_dapbe(lf):
    m = methods.get("dapbe")
    assert m.func is dapbe and m.has_patch_map and not m.takes_patch
    ext = render(lf, "dapbe", height=100, patch_map=True)
    assert ext.patch_map.shape == lf.grid_shape and ext.image.shape[0] == 100


def test_rgb_and_gray_give_the_same_patch_sizes():
    cam = Camera(pitch_x=35, inverted=True)
    g = render_plane(cam, (210, 245), 11, seed=4)
    rgb = np.repeat(g[..., None], 3, axis=-1)
    a = dapbe(light_field(g, cam), out_height=60, return_intermediates=True)
    b = dapbe(light_field(rgb, cam), out_height=60, return_intermediates=True)
    np.testing.assert_array_equal(a.patch_map, b.patch_map)
    np.testing.assert_allclose(b.image, np.repeat(a.image[..., None], 3, axis=-1), atol=1e-5)
