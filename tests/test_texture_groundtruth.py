"""Texture methods against synthetic ground truth (holo2d.synth, SPEC §4)."""
import numpy as np
import pytest
from skimage.transform import resize

from holo2d.camera import Camera, light_field
from holo2d.metrics import psnr, seam_index
from holo2d.render.texture import sspbe, sspe
from holo2d.synth import synthesize


def _masked_psnr(a, b, mask):
    return 10 * np.log10(1.0 / np.mean((a[mask] - b[mask]) ** 2))


@pytest.mark.parametrize("inverted", [False, True])
def test_single_plane_at_true_patch_size(inverted):
    s = synthesize("plane", camera=Camera(pitch_x=36, inverted=inverted), patch_size=10.0)
    lf = light_field(s.raw, s.camera)
    tiles = sspe(lf, patch=10)
    gt = s.gt(out_height=tiles.shape[0])
    assert psnr(tiles, gt) >= 35
    assert psnr(sspbe(lf, patch=10.0, out_height=tiles.shape[0]), gt) >= 35


@pytest.mark.parametrize("inverted", [False, True])
def test_pov_shift_reproduces_ground_truth_for_that_pov(inverted):
    s = synthesize("plane", camera=Camera(pitch_x=36, inverted=inverted), patch_size=10.0)
    lf = light_field(s.raw, s.camera)
    pov = (3.0, -2.0)
    img = sspbe(lf, patch=10.0, pov=pov, out_height=80)
    inner = (slice(8, -8), slice(8, -8))  # the border loses coverage when shifted
    assert psnr(img[inner], s.gt(pov=pov, out_height=80)[inner]) >= 35
    # and it is not the central view: the shift is real (3 * 36 / 10 = 10.8 X pixels)
    assert psnr(img[inner], s.gt(out_height=80)[inner]) < 20


def test_three_planes_each_layer_sharpest_at_its_patch_size():
    s = synthesize("three_planes")
    lf = light_field(s.raw, s.camera)
    gt = s.gt(out_height=80)
    pm = resize(s.patch_map(per="pixel"), gt.shape[:2], order=0, anti_aliasing=False,
                preserve_range=True)
    ms = [layer.patch_size for layer in s.scene.layers]
    scores = np.array([[_masked_psnr(sspbe(lf, patch=m, out_height=80), gt, np.abs(pm - mt) < 1e-3)
                        for mt in ms] for m in ms])
    # row = rendered M, column = layer region: the diagonal wins in every column
    assert (scores.argmax(axis=0) == np.arange(len(ms))).all(), scores


def test_out_of_focus_is_blurred_not_blocky():
    s = synthesize("plane", camera=Camera(pitch_x=36), patch_size=10.0)
    lf = light_field(s.raw, s.camera)
    wrong = 13.0  # 3 samples off the true patch size
    blocky = sspe(lf, patch=wrong)
    blurred = sspbe(lf, patch=wrong, out_height=blocky.shape[0])
    seam_sspe = seam_index(blocky, s.camera, lf.shape)
    seam_sspbe = seam_index(blurred, s.camera, lf.shape)
    assert seam_sspe > 1.5
    assert seam_sspbe < 1.2, (seam_sspe, seam_sspbe)
