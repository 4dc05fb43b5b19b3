"""Super-resolved all-in-focus rendering (holo2d.render.superres) against synthetic ground truth."""
import functools

import numpy as np
import pytest
from scipy import ndimage

import holo2d
from holo2d.aperture import radial_gain
from holo2d.camera import Camera, light_field
from holo2d.preprocess import preprocess
from holo2d.render.rpbe import rpbe
from holo2d.render.superres import _items, box_operator, samples, superres
from holo2d.synth.catalogue import _Canvas, sample_image
from holo2d.synth.layers import Scene
from holo2d.synth.render import ground_truth, render_raw


def psnr(a, b, border=24):
    a = np.asarray(a, np.float64)[border:-border, border:-border]
    b = np.asarray(b, np.float64)[border:-border, border:-border]
    return 10 * np.log10(1.0 / np.mean((a - b) ** 2))


@functools.lru_cache(maxsize=None)
def fine(inverted=False):
    """Two fine-texture layers at one texel per X pixel: gravel over band-limited noise."""
    pitch = 24.0
    cam = Camera(pitch_x=pitch, pitch_y=pitch * np.sqrt(3) / 2, grid="hex", offset_x=12,
                 offset_y=pitch * np.sqrt(3) / 4, inverted=inverted)
    shape = (int(13 * cam.pitch_y), int(15.5 * pitch))
    mu = float(np.mean(cam.mu))
    m_front, m_back = 0.33 * mu, 0.2 * mu
    cv = _Canvas.make(shape, mu, m_back, 0.0, True)
    th, tw = cv.size
    grav = np.tile(sample_image("gravel"), (th // 512 + 1, tw // 512 + 1))[:th, :tw]
    rng = np.random.default_rng(5)
    noise = ndimage.gaussian_filter(rng.standard_normal((th, tw)), 1.2)
    noise = np.clip(0.5 + 0.5 * noise / noise.std() * 0.35, 0, 1).astype(np.float32)
    layers = (cv.layer(np.ascontiguousarray(grav, np.float32), m_front,
                       cv.rectangle(0.45, 0.15, 0.9, 0.85), "gravel"),
              cv.layer(noise, m_back, None, "noise"))
    scene = Scene(layers, "fine", "", {})
    raw = render_raw(scene, cam, shape, aperture=0.9)
    lf = light_field(preprocess(raw, cam), cam)
    return lf, ground_truth(scene, cam, shape)


@pytest.mark.parametrize("inverted", [False, True])
def test_superres_beats_rpbe_on_fine_texture(inverted):
    lf, gt = fine(inverted)
    gain = psnr(superres(lf), gt) - psnr(rpbe(lf), gt)
    print(f"superres - rpbe: {gain:.2f} dB")
    assert gain >= 0.6, gain


def test_box_operator_is_its_own_adjoint():
    """<A x, W y> = <x, A^T W y> for random footprints: the solver's normal equations are right."""
    rng = np.random.default_rng(0)
    h, w, n = 30, 40, 500
    pos = np.empty((n, 5), np.float32)
    pos[:, 0], pos[:, 1] = rng.uniform(-2, w + 2, n), rng.uniform(-2, h + 2, n)
    pos[:, 2:4] = rng.uniform(0.3, 4.0, (n, 2))
    pos[:, 4] = rng.uniform(0.1, 1.0, n)
    x = rng.random((h, w, 2))
    y = rng.random((n, 2)).astype(np.float32)
    _, ax = box_operator(x, pos, pos[:, 4], want_resid=True)           # A x
    aty, _ = box_operator(np.zeros_like(x), pos, pos[:, 4], -y)        # A^T W y
    lhs = float((ax * y * pos[:, 4, None]).sum())
    rhs = float((x * aty).sum())
    assert abs(lhs - rhs) < 1e-6 * abs(lhs)
    # A of a constant image is that constant wherever the footprint meets the image
    _, one = box_operator(np.full((h, w, 1), 0.7), pos, pos[:, 4], want_resid=True)
    inside = (pos[:, 0] + pos[:, 2] > 0) & (pos[:, 0] - pos[:, 2] < w) \
        & (pos[:, 1] + pos[:, 3] > 0) & (pos[:, 1] - pos[:, 3] < h)
    np.testing.assert_allclose(one[inside, 0], 0.7, atol=1e-9)


def test_samples_sit_at_their_virtual_image_positions():
    """With RPBe's patch sizes, the ground truth predicts the samples (SPEC §3 mapping)."""
    lf, gt = fine()
    res = rpbe(lf, return_intermediates=True)
    ps = res.patch_map
    z = np.zeros(ps.shape, bool)
    pos, val, _ = samples(lf, _items(ps, ps, ps, z), (0.0, 0.0), gt.shape[:2], radial_gain(lf))
    h, w = gt.shape[:2]
    inside = (pos[:, 0] > 0) & (pos[:, 0] < w) & (pos[:, 1] > 0) & (pos[:, 1] < h)
    pos, val = pos[inside], val[inside]
    _, r_gt = box_operator(gt[..., None].astype(np.float64), pos, pos[:, 4], val, want_resid=True)
    _, r_rp = box_operator(res.image[..., None].astype(np.float64), pos, pos[:, 4], val,
                           want_resid=True)
    # the true image predicts the samples better than RPBe's soft one (a sample of a
    # mis-placed or mis-sized footprint would not be)
    print(np.median(np.abs(r_gt)), np.median(np.abs(r_rp)))
    assert np.median(np.abs(r_gt)) < 0.7 * np.median(np.abs(r_rp))


def test_superres_is_a_method_with_a_patch_map():
    lf, gt = fine()
    from holo2d.api import render

    ex = render(lf, "superres", patch_map=True)
    assert ex.image.shape == gt.shape and ex.patch_map.shape == lf.grid_shape
    assert float(ex.image.min()) >= 0.0 and float(ex.image.max()) <= 1.0
