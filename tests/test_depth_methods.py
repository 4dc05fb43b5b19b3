"""DMe and DBe (thesis §3.3): the pieces on hand-made data, then synthetic ground truth.

Targets on ``three_planes`` (pitch 36, 16 x 12 micro-images, M = 6.1, 9.4, 13.0):

* DMe: patch sizes within ±1 of the truth for >= 85 % of the single-layer
  micro-images; image PSNR within 1.5 dB of DAPBe or better;
* DBe: per-pixel label (the candidate nearest the true M) right for >= 85 % of
  the pixels more than a quarter pitch from a depth edge; PSNR inside the
  depth-edge mask above DAPBe's;
* Bayer raw: DBe (demosaicing in the projection) above "bilinear demosaic,
  then DAPBe" inside the textured regions.
"""
import functools
import itertools

import numpy as np
import pytest
from scipy import ndimage

from holo2d import api
from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.io import read_image, write_image
from holo2d.methods import get as get_method
from holo2d.output import condition
from holo2d.patches.depth_labels import (coarse_depth_map, dme_template_size, fill_unreliable,
                                         graph_cut_labels, iterative_labels, match_disparity,
                                         series_peak, threshold_schedule, truncated_linear)
from holo2d.preprocess import preprocess
from holo2d.render.depth import dbe, dme, magnify_patches, project_per_channel, tile_patches
from holo2d.render.depth_terms import (bayer_masks, contrast_weights, data_terms, label_values,
                                       owned_samples)
from holo2d.render.texture import patch_samples, sspe
from holo2d.synth import BAYER_PATTERN, synthesize

PITCH = 36.0
GRID = (16, 12)            # (K, L) micro-images
OUT_HEIGHT = 144           # a third of the X plane's 432 lines


def psnr(a, b, mask=None):
    d = (np.asarray(a, np.float64) - b) ** 2
    return 10 * np.log10(1.0 / np.mean(d if mask is None else d[mask]))


# ====================================================== hand-made light fields
def shifted_raw(pitch=30, grid=(6, 5), m=7.0, seed=0, smooth=0.0, inverted=False):
    """A raw whose micro-image (k, l) shows one texture moved by ``m (k, l)`` samples.

    A scene element at offset ``o`` from ``c_k`` appears at ``o - m`` in the
    right neighbour and at ``o + m`` in the left one (upright, SPEC §3), so
    sample ``(u, v)`` of micro-image ``(k, l)`` shows texel ``(u + m k, v + m l)``;
    an inverted camera shows the same micro-images rotated by 180°.
    """
    K, L = grid
    rng = np.random.default_rng(seed)
    tex = rng.random((int(pitch + m * L) + 8, int(pitch + m * K) + 8))
    if smooth:
        tex = ndimage.gaussian_filter(tex, smooth)
        tex = (tex - tex.min()) / np.ptp(tex)
    raw = np.zeros((L * pitch, K * pitch), np.float32)
    uu, vv = np.meshgrid(np.arange(pitch, dtype=np.float64), np.arange(pitch, dtype=np.float64))
    for l in range(L):
        for k in range(K):
            mi = ndimage.map_coordinates(tex, [vv + m * l + 2, uu + m * k + 2], order=1)
            raw[l * pitch:(l + 1) * pitch, k * pitch:(k + 1) * pitch] = mi[::-1, ::-1] if inverted else mi
    return raw, Camera(pitch_x=pitch, inverted=inverted)


def test_template_size_rule():
    assert [dme_template_size(n) for n in (5, 12, 28, 36, 50, 75, 150)] == [3, 3, 5, 7, 9, 15, 29]
    with pytest.raises(InputError, match="too small"):
        dme_template_size(4)


@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
def test_ncc_matching_finds_a_hand_made_shift(inverted):
    raw, cam = shifted_raw(m=7.0, inverted=inverted)
    k, peak, ok = match_disparity(light_field(raw, cam), subpixel=False)
    assert ok.all()
    np.testing.assert_array_equal(k, 7.0)               # K_x and K_y, every micro-image
    assert np.all(peak > 0.95)                          # (n - 1) / n = 24 / 25 at the exact shift
    # with the refinement an exact integer shift stays within a fraction of a sample
    k, _, _ = match_disparity(light_field(raw, cam))
    assert np.abs(k - 7.0).max() < 0.3


def test_subpixel_refinement_on_a_fractional_shift():
    raw, cam = shifted_raw(m=6.5, smooth=1.5)
    lf = light_field(raw, cam)
    whole = coarse_depth_map(lf, subpixel=False).patch_map
    fine = coarse_depth_map(lf).patch_map
    assert np.abs(fine - 6.5).mean() < 0.15 < np.abs(whole - 6.5).mean()


def test_border_micro_images_use_the_other_neighbour():
    """The left column has no left neighbour and the bottom row none below: right / up instead."""
    raw, cam = shifted_raw(m=7.0)
    c = coarse_depth_map(light_field(raw, cam), subpixel=False)
    assert c.reliable.all() and np.isfinite(c.k).all()
    np.testing.assert_array_equal(c.patch_map, 7.0)


def test_fallback_replaces_unreliable_matches():
    raw, cam = shifted_raw(m=7.0)
    raw[60:90, 60:90] = 0.4                                       # (k, l) = (2, 2): flat
    raw[30:60, 90:120] = np.random.default_rng(9).random((30, 30))  # (3, 1): matches nothing
    c = coarse_depth_map(light_field(raw, cam), subpixel=False)
    assert not c.reliable[2, 2] and np.isnan(c.k[:, 2, 2]).all()  # flat template: no NCC at all
    assert not c.reliable[1, 3] and np.nanmax(c.peak[:, 1, 3]) < 0.5
    np.testing.assert_array_equal(c.patch_map, 7.0)             # median of the 8 neighbours


def test_fill_unreliable_grows_holes_shut_and_has_a_default():
    v = np.full((5, 5), 6.0)
    v[:, 3:] = 10.0
    ok = np.ones((5, 5), bool)
    ok[1:4, 1:4] = False                                         # a 3 x 3 hole
    out = fill_unreliable(np.where(ok, v, 99.0), ok, default=1.0)
    assert np.isfinite(out).all() and set(np.unique(out[1:4, 1:4])) <= {6.0, 8.0, 10.0}
    assert out[2, 2] in (6.0, 8.0, 10.0) and out[1, 1] == 6.0 and out[1, 3] == 10.0
    np.testing.assert_array_equal(fill_unreliable(v, np.zeros_like(ok), 3.0), 3.0)


def test_series_peak_reliability():
    q, v, ok = series_peak(np.array([[0.1, 0.4, 0.9, 0.5, 0.2],      # interior peak
                                     [0.9, 0.4, 0.3, 0.2, 0.1],      # at the start: out of range
                                     [0.1, 0.2, 0.3, 0.4, 0.9],      # at the end: out of range
                                     [np.nan] * 5]))                  # no lookup
    assert ok.tolist() == [True, False, False, False]
    assert 2.0 < q[0] < 2.5 and v[0] == 0.9                          # the vertex leans toward 0.5
    assert np.isnan(q[3]) and np.isnan(v[3])


def test_peak_threshold_decides_reliability():
    raw, cam = shifted_raw(m=7.0)
    lf = light_field(raw, cam)
    _, peak, ok = match_disparity(lf, min_ncc=0.5)
    assert ok.all() and peak.min() > 0.9
    _, _, ok = match_disparity(lf, min_ncc=0.99)      # above (n - 1) / n = 0.96: none is reliable
    assert not ok.any()
    c = coarse_depth_map(lf, min_ncc=0.99)
    assert not c.reliable.any()
    np.testing.assert_array_equal(c.patch_map, 0.25 * 30)   # no information at all: the default


# ---------------------------------------------------------------- modules 3-5
def test_magnify_at_the_largest_size_reads_sspe_patches():
    raw = np.random.default_rng(1).random((90, 120)).astype(np.float32)
    for inverted in (False, True):
        lf = light_field(raw, Camera(pitch_x=30, inverted=inverted))
        p = magnify_patches(lf, np.full(lf.grid_shape, 9.0))
        np.testing.assert_allclose(p, patch_samples(lf, 9), atol=1e-6)
        np.testing.assert_allclose(tile_patches(p), sspe(lf, patch=9), atol=1e-6)


def test_magnify_interpolates_a_smaller_patch():
    xx = np.tile((np.arange(120, dtype=np.float32) + 0.5) / 120, (90, 1))
    lf = light_field(xx, Camera(pitch_x=30))
    ps = np.full(lf.grid_shape, 9.0)
    ps[1, 2] = 4.5                                          # half the size: magnified 2x
    p = magnify_patches(lf, ps)
    assert p.shape == (3, 4, 9, 9)
    # output sample j at c + (j + 1/2 - 9/2) * 4.5 / 9 along x, on a linear ramp
    expected = (75.0 + (np.arange(9) + 0.5 - 4.5) * 0.5) / 120
    np.testing.assert_allclose(p[1, 2, 4], expected, atol=1e-6)


def test_hex_tiles_shift_odd_rows():
    p = np.arange(2 * 2 * 4 * 4, dtype=np.float32).reshape(2, 2, 4, 4)
    out = tile_patches(p, "hex")
    assert out.shape == (8, 10)
    np.testing.assert_array_equal(out[4:, 2:6], p[1, 0])
    np.testing.assert_array_equal(out[:4, :4], p[0, 0])


def test_dme_intermediates_and_given_map():
    raw, cam = shifted_raw(m=7.0)
    lf = light_field(raw, cam)
    res = dme(lf, out_height=70, return_intermediates=True, subpixel=False)
    assert res.m == 5 and res.tile == 7 and res.mosaic.shape == (5 * 7, 6 * 7)
    np.testing.assert_array_equal(res.patch_map, 7.0)
    np.testing.assert_allclose(res.mosaic, sspe(lf, patch=7), atol=1e-6)
    # placed in the X plane at T samples per micro-image, the mosaic itself
    np.testing.assert_allclose(dme(lf, out_height=35, subpixel=False), res.mosaic, atol=1e-6)
    assert res.image.shape == (70, 84)
    given = dme(lf, out_height=25, patch_map=np.full(lf.grid_shape, 5.0))
    np.testing.assert_allclose(given, sspe(lf, patch=5), atol=1e-6)


@pytest.mark.parametrize("camera", [Camera(pitch_x=30, grid="hex"), Camera(pitch_x=29.5, rotation=2.0),
                                    Camera(pitch_x=30, pitch_y=28)], ids=["hex", "rotated", "elliptical"])
def test_dme_tiles_follow_the_grid(camera):
    """Tiles land where their micro-images see, on any grid (cf. the side-by-side mosaic)."""
    s = synthesize("plane", camera=camera, micro_images=(8, 6), supersample=2)
    lf = light_field(preprocess(s.raw, s.camera), s.camera)
    res = dme(lf, out_height=72, return_intermediates=True)
    assert np.all(np.abs(res.patch_map - s.scene.layers[0].patch_size) <= 1)
    gt = s.gt(out_height=72)
    scaled = condition(res.mosaic, 72, gt.shape[1] / gt.shape[0])
    assert psnr(res.image, gt) > max(20.0, psnr(scaled, gt) + 5.0)


# ================================================================ DBe pieces
def test_threshold_schedule_grows_to_the_largest_term():
    best = np.random.default_rng(0).random(1000)
    k = threshold_schedule(best, rounds=4, first=0.4)
    assert np.all(np.diff(k) >= 0) and k[-1] == best.max()
    assert np.mean(best <= k[0]) == pytest.approx(0.4, abs=0.01)
    assert threshold_schedule(best, rounds=1).tolist() == [best.max()]
    for bad in (dict(rounds=0), dict(first=0.0), dict(first=1.5)):
        with pytest.raises(InputError):
            threshold_schedule(best, **bad)


def _energy(unary, V, weights, lab):
    e = unary[np.arange(lab.shape[0])[:, None], np.arange(lab.shape[1]), lab].sum()
    e += (weights[0][:, :-1] * V[lab[:, :-1], lab[:, 1:]]).sum()
    return e + (weights[1][:-1] * V[lab[:-1], lab[1:]]).sum()


def test_graph_cut_two_labels_is_the_exact_minimum():
    rng = np.random.default_rng(3)
    unary = rng.random((3, 4, 2))
    V = truncated_linear(2, 0.4)
    w = np.ones((2, 3, 4))
    lab = graph_cut_labels(unary, V, w, cycles=4)
    brute = min(_energy(unary, V, w, np.array(c).reshape(3, 4))
                for c in itertools.product((0, 1), repeat=12))
    assert _energy(unary, V, w, lab) == pytest.approx(brute)


def test_graph_cut_smooths_a_hand_made_data_term():
    unary = np.zeros((6, 6, 3))
    unary[:, :3] = [0.0, 1.0, 1.0]                     # left half: label 0
    unary[:, 3:] = [1.0, 1.0, 0.0]                     # right half: label 2
    unary[2, 1] = [0.6, 0.0, 0.6]                      # one noisy pixel prefers 1
    V = truncated_linear(3, 0.5)
    lab = graph_cut_labels(unary, V)
    expected = np.zeros((6, 6), int)
    expected[:, 3:] = 2
    np.testing.assert_array_equal(lab, expected)
    assert graph_cut_labels(unary, truncated_linear(3, 0.0))[2, 1] == 1   # no smoothness: argmin
    # a weak edge weight across the boundary: the same cut, cheaper
    w = np.ones((2, 6, 6))
    w[0, :, 2] = 0.0
    np.testing.assert_array_equal(graph_cut_labels(unary, V, w), expected)


def test_graph_cut_fixed_pixels_are_boundary_conditions():
    unary = np.zeros((4, 5, 3))                        # no data at all ...
    fixed = np.full((4, 5), -1)
    fixed[:, 0] = 2                                    # ... but the left column is fixed at 2
    active = np.zeros((4, 5), bool)
    active[:, 1:4] = True                              # column 4 is not in the graph
    lab = graph_cut_labels(unary, truncated_linear(3, 1.0), fixed=fixed, active=active)
    assert (lab[:, :4] == 2).all() and (lab[:, 4] == -1).all()


def test_iterative_labels_algorithm_1():
    rng = np.random.default_rng(5)
    base = rng.random((8, 8, 4)) + 1.0
    truth = rng.integers(0, 4, (8, 8))
    base[np.arange(8)[:, None], np.arange(8), truth] = rng.random((8, 8))   # best in [0, 1)
    seen = []

    def data_term(assigned):
        seen.append(None if assigned is None else assigned.copy())
        return base

    res = iterative_labels(data_term, 4, truncated_linear(4, 0.0), rounds=3, first=0.5)
    assert len(seen) == 3 and seen[0] is None
    best = base.min(-1)
    assert (res.rounds[best <= res.thresholds[0]] == 1).all()
    assert (res.rounds[best > res.thresholds[1]] == 3).all()
    assert (seen[1][best <= res.thresholds[0]] >= 0).all() and (seen[1][best > res.thresholds[0]] < 0).all()
    np.testing.assert_array_equal(res.labels, truth)     # no smoothness: the argmin
    assert res.thresholds[-1] == best.max()


def test_owned_samples_follow_eq20():
    lf = light_field(np.zeros((60, 90), np.float32), Camera(pitch_x=30))
    vals = np.array([5.0, 10.0])
    grid = np.full((60, 90), -1)                       # the X plane at its own resolution
    grid[34, 55] = 1                                   # X = (55.5, 34.5), label M = 10
    own = owned_samples(lf, grid, vals)
    # micro-image (k, l) sees X at s = c + (X - c) M / mu: pixel (48, 41) in (1, 1),
    # (68, 41) in (2, 1), (28, 41) in (0, 1), and row 21 in the upper micro-images
    ys, xs = np.nonzero(own == 1)
    assert set(zip(ys.tolist(), xs.tolist())) == {(y, x) for y in (21, 41) for x in (28, 48, 68)}
    assert (own == 0).sum() == 0
    # label 0 (M = 5) everywhere: a sample is owned when it lands inside the X plane
    everything = owned_samples(lf, np.zeros((60, 90), int), vals)
    y, x = np.mgrid[0:60, 0:90] + 0.5
    cx, cy = 15 + 30 * (x // 30), 15 + 30 * (y // 30)
    X, Y = cx + (x - cx) * 30 / 5, cy + (y - cy) * 30 / 5
    inside = (X >= 0) & (X < 90) & (Y >= 0) & (Y < 60)
    np.testing.assert_array_equal(everything, np.where(inside, 0, -1))


def test_data_term_is_lowest_at_the_true_shift():
    raw, cam = shifted_raw(m=7.0, smooth=1.0)
    lf = light_field(raw, cam)
    vals = np.arange(4.0, 11.0)
    e = data_terms(lf, vals, depth_height=50)
    inner = e[10:-10, 10:-10]
    assert (vals[inner.argmin(-1)] == 7.0).mean() > 0.95
    assert np.isnan(data_terms(lf, [7.0], free=np.zeros(raw.shape, bool), depth_height=20)).all()


def test_label_values_and_contrast_weights():
    assert label_values(np.full((3, 3), 8.0), 28).tolist() == [7.0, 8.0, 9.0]
    wide = label_values(np.array([[1.0, 60.0]]), 150)
    assert wide.size == 16 and wide[0] == 2 and wide[-1] == 61
    g = np.zeros((4, 4))
    g[:, 2:] = 1.0
    w = contrast_weights(g)
    assert w[0, 0, 1] < 0.1 and w[0, 0, 0] == 1.0 and (w[1] == 1.0).all()


def test_bayer_masks_follow_crop_and_rotation():
    m = bayer_masks((4, 4), "RGGB")
    assert m.sum(-1).min() == 1 and m[..., 1].sum() == 8
    assert m[0, 0, 0] == 1 and m[1, 1, 2] == 1 and m[0, 1, 1] == 1
    assert bayer_masks((4, 4), "BGGR")[0, 0, 2] == 1
    cropped = bayer_masks((4, 4), "RGGB", Camera(pitch_x=2, crop=(1, 0, 0, 0)))
    np.testing.assert_array_equal(cropped, bayer_masks((5, 4), "RGGB")[1:])
    rot = bayer_masks((3, 4), "RGGB", Camera(pitch_x=2, rotate180=True))
    np.testing.assert_array_equal(rot, bayer_masks((3, 4), "RGGB")[::-1, ::-1])
    with pytest.raises(InputError, match="Bayer pattern"):
        bayer_masks((2, 2), "RGBW")


def test_demosaicing_projection_of_a_uniform_colour():
    """Each colour from its own samples: a uniform colour comes back exactly."""
    colour = np.array([0.8, 0.5, 0.2], np.float32)
    m = bayer_masks((90, 120), "RGGB")
    lf = light_field((m * colour).sum(-1).astype(np.float32), Camera(pitch_x=30))
    out = project_per_channel(lf, np.full((45, 60), 7.0), out_height=45, bayer="RGGB")
    np.testing.assert_allclose(out, np.broadcast_to(colour, out.shape), atol=1e-5)


def test_dbe_options_are_checked():
    lf = light_field(np.random.default_rng(0).random((90, 120, 3)).astype(np.float32),
                     Camera(pitch_x=30))
    with pytest.raises(InputError, match="2-D mosaic"):
        dbe(lf, bayer="RGGB")
    with pytest.raises(InputError, match="candidate patch sizes"):
        dbe(lf, labels=[0.0, 5.0])


# ============================================================ synthetic truth
@functools.lru_cache(maxsize=None)
def scene(inverted=False, bayer=False):
    s = synthesize("three_planes", camera=Camera(pitch_x=PITCH, inverted=inverted),
                   micro_images=GRID, bayer=bayer)
    return s, light_field(preprocess(s.raw, s.camera), s.camera)


@functools.lru_cache(maxsize=None)
def dapbe_result(inverted=False):
    s, lf = scene(inverted)
    return api.render(lf, "dapbe", height=OUT_HEIGHT, patch_map=True)


def one_layer(s, half):
    """Micro-images whose centre region (±half samples) sees one layer (true M within ±1)."""
    m0 = s.patch_map()
    ok = np.isfinite(m0)
    for dx, dy in itertools.product(np.linspace(-half, half, 5), repeat=2):
        ok &= np.abs(s.patch_map(pov=(dx, dy)) - m0) <= 1
    return m0, ok


@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
def test_dme_against_ground_truth(inverted):
    s, lf = scene(inverted)
    res = api.render(lf, "dme", height=OUT_HEIGHT, patch_map=True)
    m0, ok = one_layer(s, dme_template_size(36) / 2)
    share = np.mean(np.abs(res.patch_map - m0)[ok] <= 1)
    gt = s.gt(out_height=OUT_HEIGHT)
    ours, ref = psnr(res.image, gt), psnr(dapbe_result(inverted).image, gt)
    print(f"DMe {'inverted' if inverted else 'upright'}: {share:.1%} of {ok.sum()} single-layer "
          f"micro-images within ±1; PSNR {ours:.2f} dB vs DAPBe {ref:.2f} dB")
    assert ok.sum() > 0.6 * ok.size
    assert share >= 0.85
    assert ours >= ref - 1.5


@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
def test_dbe_against_ground_truth(inverted):
    s, lf = scene(inverted)
    res = dbe(lf, out_height=OUT_HEIGHT, return_intermediates=True)
    truth = s.patch_map(per="pixel", out_height=OUT_HEIGHT)
    nearest = res.values[np.abs(res.values[None, None, :] - truth[..., None]).argmin(-1)]
    away = ~s.edges(width=PITCH / 4, out_height=OUT_HEIGHT)
    share = np.mean((res.patch_map == nearest)[away])
    edges = s.edges(out_height=OUT_HEIGHT)
    gt = s.gt(out_height=OUT_HEIGHT)
    ours, ref = psnr(res.image, gt, edges), psnr(dapbe_result(inverted).image, gt, edges)
    print(f"DBe {'inverted' if inverted else 'upright'}: labels right for {share:.1%} of the pixels "
          f"away from depth edges; PSNR at depth edges {ours:.2f} dB vs DAPBe {ref:.2f} dB; "
          f"overall {psnr(res.image, gt):.2f} dB")
    assert res.patch_map.shape == gt.shape[:2] and (res.rounds >= 1).all()
    assert share >= 0.85
    assert ours > ref + 1.0


def bilinear_demosaic(raw, pattern):
    """The textbook bilinear demosaic (normalised convolution of each colour's samples)."""
    m = bayer_masks(raw.shape, pattern)
    k = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], np.float64) / 4
    return np.stack([ndimage.convolve(raw * m[..., c], k, mode="mirror")
                     / ndimage.convolve(m[..., c], k, mode="mirror") for c in range(3)],
                    axis=-1).astype(np.float32)


def test_dbe_on_a_bayer_raw_beats_demosaic_then_dapbe():
    s, lf = scene(bayer=True)
    assert s.raw.ndim == 2 and s.metadata["bayer_pattern"] == BAYER_PATTERN
    gt = s.gt(out_height=OUT_HEIGHT)
    luma = gt @ np.array([0.299, 0.587, 0.114])
    local = ndimage.uniform_filter(luma ** 2, 5) - ndimage.uniform_filter(luma, 5) ** 2
    textured = np.sqrt(np.maximum(local, 0)) > 0.05
    ours = dbe(lf, out_height=OUT_HEIGHT, bayer=BAYER_PATTERN)
    first = light_field(bilinear_demosaic(preprocess(s.raw, s.camera), BAYER_PATTERN), s.camera)
    ref = api.render(first, "dapbe", height=OUT_HEIGHT).image
    a, b = psnr(ours, gt, textured), psnr(ref, gt, textured)
    print(f"Bayer raw, textured {textured.mean():.0%} of the image: DBe {a:.2f} dB, "
          f"bilinear demosaic + DAPBe {b:.2f} dB")
    assert ours.shape == gt.shape and textured.mean() > 0.3
    assert a > b + 1.0


# ============================================================== registry, CLI
def test_registered_with_patch_maps():
    for name in ("dme", "dbe"):
        m = get_method(name)
        assert m.has_patch_map and not m.takes_patch


def test_pov_moves_the_view():
    s, lf = scene()
    a = dbe(lf, pov=(-4, 0), out_height=48, return_intermediates=True)
    b = dbe(lf, pov=(4, 0), out_height=48, return_intermediates=True)
    assert a.pov == (-4.0, 0.0) and not np.allclose(a.image, b.image)
    c = dme(lf, pov=(4, 0), return_intermediates=True)
    assert c.pov == (4.0, 0.0) and c.image.shape[2] == 3


@pytest.mark.parametrize("method", ["dme", "dbe"])
def test_cli_stereo_and_patch_map(cli, tmp_path, method):
    s = synthesize("plane", camera=Camera(pitch_x=24), micro_images=(6, 4), supersample=2)
    raw = tmp_path / "raw.png"
    write_image(raw, s.raw, bits=16)
    out, pm = tmp_path / "o.png", tmp_path / "pm.npy"
    assert cli(["extract", raw, "-o", out, "--pitch", 24, "--method", method, "--height", 48,
                "--stereo", 4, "--patch-map", pm, "-q"]) == 0
    left, right = read_image(tmp_path / "o_left.png"), read_image(tmp_path / "o_right.png")
    assert left.shape == (48, 72, 3) and not np.array_equal(left, right)
    m = np.load(pm)
    assert np.isfinite(m).all() and np.all(np.abs(m - s.scene.layers[0].patch_size) <= 1.5)
