"""Thesis §4.2.2.1: the similarity map Sim(k, l, r, q) (Eq. 9-12)."""
import numpy as np
import pytest
from skimage.feature import match_template

from _plane import render_plane
from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.patches import (disparity, estimator, inconsistent_series, patch_sizes,
                            similarity_map)
from _reference import similarity_map_reference
from holo2d.patches.similarity import (FLAT_STD, NEIGHBOURS, lookup_geometry, ncc, neighbours,
                                       scaled_template_sizes)


def _rng(seed=0):
    return np.random.default_rng(seed)


# ------------------------------------------------------------------ Eq. 9-11
@pytest.mark.parametrize("p", [3, 7, 11])
def test_ncc_eq9_against_match_template(p):
    """Eq. 9 with Eq. 11's n-1 sigmas is (n-1)/n x the Pearson NCC of match_template."""
    rng = _rng(p)
    tpl = rng.random((p, p))
    window = rng.random((p + 6, p + 4))
    ref = match_template(window, tpl)           # every placement of tpl in window
    n = p * p
    ours = np.array([[ncc(tpl, window[j:j + p, i:i + p]) for i in range(ref.shape[1])]
                     for j in range(ref.shape[0])])
    np.testing.assert_allclose(ours, ref * (n - 1) / n, atol=1e-6)


def test_ncc_eq9_literal():
    """The printed formula, term by term (Eq. 9-11)."""
    rng = _rng(1)
    t, s = rng.random((5, 5)), rng.random((5, 5))
    n = t.size
    mt, ms = t.sum() / n, s.sum() / n                                      # Eq. 10
    st = np.sqrt(((t - mt) ** 2).sum() / (n - 1))                           # Eq. 11
    ss = np.sqrt(((s - ms) ** 2).sum() / (n - 1))
    expected = ((t - mt) * (s - ms) / (st * ss)).sum() / n                 # Eq. 9
    assert ncc(t, s) == pytest.approx(expected, abs=1e-12)
    assert ncc(t, 3 * t + 2) == pytest.approx((n - 1) / n)
    assert ncc(t, -t) == pytest.approx(-(n - 1) / n)


def test_ncc_flat_patches():
    t = _rng(2).random((5, 5))
    assert np.isnan(ncc(np.full((5, 5), 0.3), t))       # flat template: no information
    assert ncc(t, np.full((5, 5), 0.3)) == 0.0           # flat search patch: no match


@pytest.mark.parametrize("inverted", [False, True])
def test_similarity_map_entries_against_match_template(inverted):
    """Sim(k, l, r, q) on an aligned square grid equals match_template on the same windows.

    For the right neighbour of an upright micro-image the search patch at
    disparity q sits q samples left of the template position (toward the
    reference); inverted: q samples right (away from it).
    """
    rng = _rng(3)
    n = 35
    cam = Camera(pitch_x=n, inverted=inverted)
    lf = light_field(rng.random((3 * n, 3 * n)).astype(np.float32), cam)
    sim = similarity_map(lf)
    geo = lookup_geometry(lf)
    sizes = geo.sizes
    a = NEIGHBOURS.index("right")
    for i, p in enumerate(sizes):
        r = len(sizes) * a + i
        u0, v0, _ = geo.template[r]
        tpl = lf.data[1, 1, v0:v0 + p, u0:u0 + p].astype(np.float64)
        nb = lf.data[1, 2].astype(np.float64)
        strip = nb[v0:v0 + p, :]
        full = match_template(strip, tpl)[0]             # index = left edge of the search patch
        nn = p * p
        for q in range(sim.shape[-1]):
            left = u0 + q if inverted else u0 - q
            if 0 <= left and left + p <= n:
                assert sim[1, 1, r, q] == pytest.approx(full[left] * (nn - 1) / nn, abs=2e-5)
            else:
                assert np.isnan(sim[1, 1, r, q])


# ------------------------------------------------------------- geometry
def test_template_size_rule():
    assert scaled_template_sizes(75) == (7, 11, 15, 23)
    assert scaled_template_sizes(74.7) == (7, 11, 15, 23)
    assert scaled_template_sizes(36) == (3, 5, 7, 11)
    assert scaled_template_sizes(28) == (3, 5, 7, 9)        # 5, 5 made distinct
    assert scaled_template_sizes(10) == (3, 5, 7, 9)
    for pitch in range(10, 200):
        s = scaled_template_sizes(pitch)
        assert all(p % 2 == 1 for p in s) and list(s) == sorted(set(s)) and s[0] >= 3


def test_disparity_range_respects_spec3():
    """A lookup is valid exactly while q + p/2 <= pitch/2 (central PoV, odd pitch)."""
    lf = light_field(np.zeros((150, 150), np.float32), Camera(pitch_x=75))
    geo = lookup_geometry(lf)
    assert geo.valid.shape == (16, 35)
    for r in range(16):
        p = geo.template[r, 2]
        q = np.arange(geo.valid.shape[1])
        np.testing.assert_array_equal(geo.valid[r], q + p / 2 <= 75 / 2)


def test_template_at_centre_plus_pov():
    lf = light_field(np.zeros((150, 150), np.float32), Camera(pitch_x=75))
    g0 = lookup_geometry(lf)
    g1 = lookup_geometry(lf, pov=(5, -3))
    np.testing.assert_array_equal(g1.template[:, 0] - g0.template[:, 0], 5)
    np.testing.assert_array_equal(g1.template[:, 1] - g0.template[:, 1], -3)
    # inverted: the PoV is given in the upright frame, the patch is at c - pov
    lfi = light_field(np.zeros((150, 150), np.float32), Camera(pitch_x=75, inverted=True))
    gi = lookup_geometry(lfi, pov=(5, -3))
    np.testing.assert_array_equal(gi.template[:, 0] - g0.template[:, 0], -5)
    np.testing.assert_array_equal(gi.template[:, 1] - g0.template[:, 1], 3)
    with pytest.raises(InputError):
        lookup_geometry(lf, pov=(40, 0))


def test_square_neighbours_and_border():
    lf = light_field(np.zeros((120, 160), np.float32), Camera(pitch_x=40))
    nb = neighbours(lf)                                      # (3, 4, 4, 2)
    up, down, left, right = (NEIGHBOURS.index(x) for x in ("up", "down", "left", "right"))
    assert nb[1, 1, up].tolist() == [0, 1]
    assert nb[1, 1, down].tolist() == [2, 1]
    assert nb[1, 1, left].tolist() == [1, 0]
    assert nb[1, 1, right].tolist() == [1, 2]
    assert nb[0, 0, up].tolist() == [-1, -1] and nb[0, 0, left].tolist() == [-1, -1]
    assert nb[2, 3, down].tolist() == [-1, -1] and nb[2, 3, right].tolist() == [-1, -1]


def test_hex_neighbours_follow_the_centres():
    """Hex grid: up = upper-left, down = lower-right neighbour, whatever the row parity."""
    cam = Camera(pitch_x=30, grid="hex")
    lf = light_field(np.zeros((200, 220), np.float32), cam)
    nb = neighbours(lf)
    c = lf.centres
    L, K = lf.grid_shape
    want = {"up": (-15, -cam.pitch_y), "down": (15, cam.pitch_y), "left": (-30, 0), "right": (30, 0)}
    for a, name in enumerate(NEIGHBOURS):
        for l in range(L):
            for k in range(K):
                ln, kn = nb[l, k, a]
                target = c[l, k] + want[name]
                if ln >= 0:
                    np.testing.assert_allclose(c[ln, kn], target, atol=1e-6)
                else:
                    assert not np.isclose(np.hypot(*(c - target).transpose(2, 0, 1)), 0).any()


def test_border_lookups_are_nan():
    lf = light_field(_rng(4).random((120, 160)).astype(np.float32), Camera(pitch_x=40))
    sim = similarity_map(lf)
    per = sim.shape[2] // 4
    for name, (l, k) in (("up", (0, 1)), ("left", (1, 0)), ("down", (2, 1)), ("right", (1, 3))):
        a = NEIGHBOURS.index(name)
        assert np.isnan(sim[l, k, a * per:(a + 1) * per]).all()
        others = [b for b in range(4) if b != a]
        assert all(np.isfinite(sim[l, k, b * per:(b + 1) * per]).any() for b in others)


def test_flat_template_series_is_nan():
    img = _rng(5).random((120, 120)).astype(np.float32)
    img[40:80, 40:80] = 0.5                                   # micro-image (1, 1) is flat
    sim = similarity_map(light_field(img, Camera(pitch_x=40)))
    assert np.isnan(sim[1, 1]).all()
    assert FLAT_STD > 0


# ------------------------------------------------- against a known plane
@pytest.mark.parametrize("cam", [
    Camera(pitch_x=35), Camera(pitch_x=35, inverted=True),
    Camera(pitch_x=34),                                       # even: template half a sample off
    Camera(pitch_x=35, grid="hex"), Camera(pitch_x=35, grid="hex", inverted=True),
    Camera(pitch_x=35.4, rotation=3.0, inverted=True),        # fractional, rotated: bilinear
    Camera(pitch_x=36, pitch_y=34),
], ids=["square", "inverted", "even", "hex", "hex-inverted", "rotated", "anisotropic"])
@pytest.mark.parametrize("M", [6, 10, 13])
def test_plane_peaks_at_its_patch_size(cam, M):
    """On a plane of patch size M every consistent series peaks at q = M (±1), and Disp = M."""
    lf = light_field(render_plane(cam, (260, 280), M, seed=M), cam)
    sim = similarity_map(lf)
    bad = inconsistent_series(sim)
    peak = np.nanargmax(np.where(np.isfinite(sim), sim, -2), axis=-1)
    assert np.mean(np.abs(peak - M)[~bad] <= 1) > 0.95
    d = disparity(estimator(sim))
    assert np.all(d == M)


def test_disparity_is_independent_of_pov():
    cam = Camera(pitch_x=35)
    lf = light_field(render_plane(cam, (245, 245), 9, seed=2), cam)
    for pov in [(0, 0), (6, -4), (-8, 8)]:
        d = disparity(estimator(similarity_map(lf, pov=pov)))
        assert np.mean(d == 9) > 0.95
        assert np.all(patch_sizes(lf, pov) == 9)              # Eq. 18 mends the odd corner


def test_rgb_uses_luma():
    cam = Camera(pitch_x=35)
    g = render_plane(cam, (210, 210), 9, seed=3)
    rgb = np.stack([g, g ** 2, 1 - g], axis=-1)
    luma = 0.299 * g + 0.587 * g ** 2 + 0.114 * (1 - g)
    a = similarity_map(light_field(rgb, cam))
    b = similarity_map(light_field(luma.astype(np.float32), cam))
    np.testing.assert_allclose(a, b, atol=2e-5)


@pytest.mark.parametrize("cam, pov, sizes", [
    (Camera(pitch_x=30), (2, -1), None),                              # line kernel, all four
    (Camera(pitch_x=30, inverted=True), (0, 0), None),
    (Camera(pitch_x=30), (13, 0), None),                              # clamped: not concentric
    (Camera(pitch_x=30), (0, 0), (4, 6, 9)),                          # even sizes
    (Camera(pitch_x=29.5, grid="hex", inverted=True), (2, -1), None),  # diagonals: bilinear
    (Camera(pitch_x=30.3, rotation=2.0), (0, 0), None),
], ids=["square", "inverted", "clamped", "even", "hex", "rotated"])
def test_compiled_kernel_matches_reference(cam, pov, sizes):
    lf = light_field(_rng(6).random((180, 200, 3)).astype(np.float32), cam)
    a = similarity_map(lf, pov=pov, template_sizes=sizes)
    b = similarity_map_reference(lf, pov=pov, template_sizes=sizes)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a, b, atol=2e-5, equal_nan=True)


def test_the_grid_geometry_kept_between_frames_is_that_grid_s(monkeypatch):
    # a video's frames share their grid's geometry (kept by similarity_map); frames of other
    # grids, PoVs or sizes alternating with them get their own
    from holo2d.patches import similarity as S
    raw = _rng(8).random((180, 200, 3)).astype(np.float32)
    cases = [(Camera(pitch_x=30), (0, 0)), (Camera(pitch_x=29.5, grid="hex"), (0, 0)),
             (Camera(pitch_x=30), (2, -1)), (Camera(pitch_x=30, offset_x=16.0), (0, 0))]
    fresh = []
    for cam, pov in cases:   # each with nothing kept
        monkeypatch.setattr(S, "_GEOMETRY", {})
        fresh.append(similarity_map(light_field(raw, cam), pov=pov))
    assert len({f.shape for f in fresh}) > 1 or not all(
        np.array_equal(fresh[0], f, equal_nan=True) for f in fresh[1:])
    monkeypatch.setattr(S, "_GEOMETRY", {})
    for rep in range(2):
        for (cam, pov), sim in zip(cases[::-1] if rep else cases, fresh[::-1] if rep else fresh):
            np.testing.assert_array_equal(similarity_map(light_field(raw, cam), pov=pov), sim)
    assert len(S._GEOMETRY) == 4
    kept = next(iter(S._GEOMETRY.values()))
    assert not any(a.flags.writeable for a in kept if isinstance(a, np.ndarray))
    similarity_map(light_field(raw, Camera(pitch_x=31)))   # a fifth grid: the oldest goes
    assert len(S._GEOMETRY) == 4


def test_template_sizes_option():
    lf = light_field(_rng(7).random((120, 120)).astype(np.float32), Camera(pitch_x=40))
    assert similarity_map(lf, template_sizes=(5, 9)).shape[:3] == (3, 3, 8)
    with pytest.raises(InputError):
        similarity_map(lf, template_sizes=(41,))
