"""DAPBe against synthetic ground truth (SPEC §3-§4).

Scenes at pitch 36 (M / pitch <= 0.37), 32 x 24 micro-images, upright and inverted:

* ``three_planes`` (M = 6.1, 9.4, 13.0) and ``slanted`` (M from 5.6 to 13.5):
  the patch size is within ±1 of the true M for >= 90 % of the micro-images
  whose centre region (the largest NCC template) lies on one layer, and the
  all-in-focus image beats the best single-M SSPBe (best over the whole M
  range, in steps of 0.5) by >= 2 dB PSNR at the output size;
* ``smooth``: the textured card is right, the untextured disc and gradient
  are where NCC is ambiguous (thesis §6.1.1, Analysis IV); the error is
  measured and reported, not hidden.
"""
import functools

import numpy as np
import pytest

from holo2d.camera import Camera, light_field
from holo2d.render.dapbe import dapbe
from holo2d.preprocess import preprocess
from holo2d.render.projection import project_blend
from holo2d.synth import synthesize

PITCH = 36.0
GRID = (32, 24)          # (K, L) micro-images
OUT_HEIGHT = 288         # a third of the X-plane height


def psnr(a, b):
    return 10 * np.log10(1.0 / np.mean((np.asarray(a, np.float64) - b) ** 2))


@functools.lru_cache(maxsize=None)
def scene(name, inverted):
    s = synthesize(name, camera=Camera(pitch_x=PITCH, inverted=inverted), micro_images=GRID)
    lf = light_field(preprocess(s.raw, s.camera), s.camera)
    res = dapbe(lf, out_height=OUT_HEIGHT, return_intermediates=True)
    return s, lf, res


def one_layer(s, half, tol=1.0):
    """Micro-images whose centre region (±half samples) sees one layer: the true M at the
    centre and at a 3 x 3 grid of offsets over the region agree within ``tol``."""
    m0 = s.patch_map()
    ok = np.isfinite(m0)
    for dx in (-half, 0, half):
        for dy in (-half, 0, half):
            ok &= np.abs(s.patch_map(pov=(dx, dy)) - m0) <= tol
    return m0, ok


def best_sspbe(s, lf):
    gt = s.gt(out_height=OUT_HEIGHT)
    m = s.patch_map()
    score = {}

    def at(M):
        if M not in score:
            score[M] = psnr(project_blend(lf, M, out_height=OUT_HEIGHT), gt)
        return score[M]

    # every whole M over the scene's range and one beyond, then the half steps around the best
    best = max(np.arange(np.floor(np.nanmin(m)) - 1, np.ceil(np.nanmax(m)) + 2), key=at)
    best = max((best - 0.5, best, best + 0.5), key=at)
    return at(best), float(best)


@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
@pytest.mark.parametrize("name", ["three_planes", "slanted"])
def test_patch_size_within_one_of_truth(name, inverted):
    s, lf, res = scene(name, inverted)
    half = max(_sizes(lf)) / 2
    m0, ok = one_layer(s, half)
    assert np.nanmin(m0) <= 6.2 and np.nanmax(m0) >= 12.9          # M spans 6-13
    assert np.nanmax(m0) / PITCH <= 0.4
    share = np.mean(np.abs(res.patch_map - m0)[ok] <= 1)
    print(f"{name} {'inverted' if inverted else 'upright'}: {share:.1%} of {ok.sum()} "
          f"one-layer micro-images within ±1")
    assert ok.sum() > 0.6 * ok.size
    assert share >= 0.9


@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
@pytest.mark.parametrize("name", ["three_planes", "slanted"])
def test_beats_the_best_single_patch_size(name, inverted):
    s, lf, res = scene(name, inverted)
    gt = s.gt(out_height=OUT_HEIGHT)
    assert res.image.shape == gt.shape
    ours = psnr(res.image, gt)
    best, best_m = best_sspbe(s, lf)
    print(f"{name} {'inverted' if inverted else 'upright'}: DAPBe {ours:.2f} dB, "
          f"best SSPBe {best:.2f} dB (M = {best_m}), gain {ours - best:.2f} dB")
    assert ours >= best + 2.0


@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
def test_smooth_scene_error_is_reported(inverted):
    """Textured card: right.  Flat disc and smooth gradient: NCC is ambiguous.

    The figures are in docs/benchmarks.md ("DAPBe"): all of the card's
    micro-images within ±1, against well under half of the gradient's and the
    disc's (whose flat templates give no disparity: Eq. 18 branch 3).
    """
    s, lf, res = scene("smooth", inverted)
    m = s.patch_map()
    err = np.abs(res.patch_map - m)
    report = {}
    for label, M in (("disc", 0.34 * PITCH), ("card", 0.25 * PITCH), ("gradient", 0.17 * PITCH)):
        sel = np.isclose(m, M, atol=0.05)
        report[label] = (float(np.mean(err[sel] <= 1)), float(err[sel].mean()))
    print("smooth", "inverted" if inverted else "upright",
          {k: f"{a:.0%} within ±1, mean |error| {b:.2f}" for k, (a, b) in report.items()})
    assert report["card"][0] >= 0.9
    # the ambiguity is real and visible in the numbers: do not let it silently vanish
    # or grow without the documentation being updated
    assert report["gradient"][0] < 0.9 and report["disc"][0] < 0.9
    assert np.isnan(res.disparity[np.isclose(m, 0.34 * PITCH, atol=0.05)]).mean() > 0.5
    assert np.all(np.isfinite(res.patch_map)) and np.all(res.patch_map >= 1)


def _sizes(lf):
    from holo2d.patches.similarity import lookup_geometry
    return lookup_geometry(lf).sizes


def test_hex_grid_and_pov():
    """Hexagonal, inverted, and a PoV off the centre: the patch sizes follow the truth there too."""
    s = synthesize("three_planes", camera=Camera(pitch_x=PITCH, grid="hex", inverted=True),
                   micro_images=(24, 20))
    lf = light_field(preprocess(s.raw, s.camera), s.camera)
    m0, ok = one_layer(s, max(_sizes(lf)) / 2)
    res = dapbe(lf, out_height=160, return_intermediates=True)
    assert np.mean(np.abs(res.patch_map - m0)[ok] <= 1) >= 0.9
    pov = (6.0, 0.0)
    res = dapbe(lf, pov=pov, out_height=160, return_intermediates=True)
    assert np.nanmean(np.abs(res.patch_map - s.patch_map(pov=pov)) <= 1) >= 0.85
