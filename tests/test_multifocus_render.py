"""Rendering multi-focus raws (SPEC §2 lens_types, docs/rpbe.md "Multi-focus cameras")."""
import math

import numpy as np
import pytest

from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.render.lens_types import type_weights
from holo2d.render.projection import project_blend, project_blend_edges

TYPES = [{"offset": (i, 0), "focus_patch": f} for i, f in enumerate((6, 9, 12))]


@pytest.fixture(scope="module")
def lf():
    raw = np.random.default_rng(3).random((200, 260, 3), np.float32)
    return light_field(raw, Camera(pitch_x=32, grid="hex", lens_types=TYPES))


def test_unit_weights_leave_the_kernel_byte_identical(lf):
    ps = np.full(lf.grid_shape, 8.0)
    ps[::2] = 7.3
    ref = project_blend(lf, ps, aperture=0.4, return_weights=True, return_variance=True)
    one = project_blend(lf, ps, aperture=0.4, return_weights=True, return_variance=True,
                        micro_weights=np.ones(lf.grid_shape))
    for a, b in zip(ref, one):
        assert a.tobytes() == b.tobytes()
    edge = np.zeros(lf.grid_shape, bool)
    edge[:, 2:4] = True
    e0 = project_blend_edges(lf, ps, ps - 1, ps + 1, edge, aperture=0.4)
    e1 = project_blend_edges(lf, ps, ps - 1, ps + 1, edge, aperture=0.4,
                             micro_weights=np.ones((3,) + lf.grid_shape))
    assert e0.tobytes() == e1.tobytes()


def test_weights_scale_each_micro_image(lf):
    ps = 8.0
    keep = lf.lens_types == 0
    masked = project_blend(lf, ps, aperture=0.7, micro_images=keep)
    zeroed = project_blend(lf, ps, aperture=0.7, micro_weights=keep.astype(float))
    np.testing.assert_array_equal(masked, zeroed)
    # a common factor cancels in the weighted mean (Eq. 27-28)
    w = np.where(keep, 1.0, 0.25)
    a = project_blend(lf, ps, aperture=0.7, micro_weights=w)
    b = project_blend(lf, ps, aperture=0.7, micro_weights=4 * w)
    np.testing.assert_allclose(a, b, atol=1e-6)
    # and a down-weighted micro-image moves the mean towards the others
    full = project_blend(lf, ps, aperture=0.7)
    assert np.abs(a - masked).mean() < np.abs(full - masked).mean()
    with pytest.raises(InputError, match="micro_weights"):
        project_blend(lf, ps, micro_weights=-w)
    with pytest.raises(InputError, match="micro_weights"):
        project_blend(lf, ps, micro_weights=np.ones((2, 2)))


def test_type_weights_favour_the_type_focused_at_the_patch_size(lf):
    t = lf.lens_types
    w = type_weights(lf, 9.0)
    assert np.all(w[t == 1] == 1.0) and np.all(w[t != 1] < 0.012)
    # half way between two foci both are equally sharp, the third far less
    w = type_weights(lf, 7.5)
    assert np.all(w[t == 0] == 1.0) and np.all(w[t == 1] == 1.0) and np.all(w[t == 2] < 0.012)
    assert math.isclose(float(type_weights(lf, 6.5)[t == 1][0]), math.exp(-0.5 * 2 ** 2))


def _psnr(a, b, border=4):
    a, b = a[border:-border, border:-border], b[border:-border, border:-border]
    return 10 * math.log10(1.0 / float(np.mean((a.astype(np.float64) - b) ** 2)))


def test_rpbe_uses_the_lens_types_of_a_multi_focus_raw():
    """A small held-out scene (benchmarks/bench_multifocus.py at 14 x 12 micro-images):
    seed 23 gives 22.27 dB ignoring the types, 23.37 with them, 25.31 through one ideal
    lens type."""
    from holo2d.preprocess import preprocess
    from holo2d.render.rpbe import rpbe
    from holo2d.synth import synthesize

    opts = dict(micro_images=(14, 12), seed=23, aperture=0.9)
    cam = Camera(pitch_x=32, grid="hex")
    multi = synthesize("random", camera=cam.replace(lens_types=TYPES), **opts)
    ideal = synthesize("random", camera=cam, **opts)
    gt = multi.gt()
    lf = light_field(preprocess(multi.raw, multi.camera), multi.camera)
    lfi = light_field(preprocess(ideal.raw, ideal.camera), ideal.camera)
    ignore = _psnr(rpbe(lf, lens_types=False), gt)
    types = _psnr(rpbe(lf), gt)
    ceiling = _psnr(rpbe(lfi), gt)
    assert types > ignore + 0.6, (ignore, types)
    assert types > ceiling - 2.5, (types, ceiling)
    # a one-type camera renders as before: lens_types=None is lens_types=False there
    assert rpbe(lfi).tobytes() == rpbe(lfi, lens_types=False).tobytes()
    with pytest.raises(InputError, match="lens_types"):
        rpbe(lfi, lens_types=True)


def test_sspbe_and_dapbe_take_the_lens_types_as_an_option(lf):
    from holo2d.render.dapbe import dapbe
    from holo2d.render.texture import focal_stack, sspbe

    plain = sspbe(lf, patch=9.0, aperture=0.7)
    typed = sspbe(lf, patch=9.0, aperture=0.7, lens_types=True)
    ref = project_blend(lf, 9.0, aperture=0.7, micro_weights=type_weights(lf, 9.0))
    assert typed.tobytes() == ref.tobytes() and plain.tobytes() != typed.tobytes()
    (m, img), = focal_stack(lf, [9.0], aperture=0.7, lens_types=True)
    assert img.tobytes() == typed.tobytes()
    # DAPBe stays the thesis's unless asked
    d = dapbe(lf, return_intermediates=True)
    assert d.image.tobytes() == project_blend(lf, d.patch_map).tobytes()
    dt = dapbe(lf, lens_types=True, patch_map=d.patch_map)
    assert dt.tobytes() == project_blend(lf, d.patch_map,
                                         micro_weights=type_weights(lf, d.patch_map)).tobytes()
